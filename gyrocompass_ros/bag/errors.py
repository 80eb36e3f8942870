"""The one exception the bag layer raises."""


class BagError(Exception):
    """A bag cannot be written, read or recovered.

    The message is one line that names the path or topic concerned and, where there is
    one, what to do about it, so a command-line tool can print it as it is.
    """
