"""The offline command-line tools, one module per command: ``analysis/cli/<command>.py`` is the
command ``<command>`` (the console script of that name in setup.py, or ``python -m
gyrocompass_ros.analysis.cli.<command>``) and has ``main(argv=None) -> int``.  A command's
options, its parser and its printing live here, for every input it takes (the strapdown IMU's
too); what it computes lives in ``analysis.replay``, ``analysis.montecarlo`` and ``core``."""
