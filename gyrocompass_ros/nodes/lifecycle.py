"""Running a node: ``main()`` of every gyrocompass_ros node (:func:`run_node`).

``-h``/``--help`` from the node's schemas; ``rclpy.init`` without rclpy's signal handlers
(:func:`init_rclpy`), SIGINT/SIGTERM noticed between callbacks (:class:`StopSignals`),
``/clock`` messages rclpy cannot turn into a time refused (:func:`guard_clock`), the spin
loop, and a clean end: exit status 0, or 1 with one error line for a refused start-up
parameter.  The parameters themselves are ``nodes.ros_params``'.
"""
from __future__ import annotations

from pathlib import Path

from gyrocompass_ros.core.schema import ParameterError
from gyrocompass_ros.nodes.ros_params import usage, warn_unknown_parameters


def wants_help(args=None) -> bool:
    """True if ``-h``/``--help`` is among the non-ROS arguments (``sys.argv`` by default)."""
    import sys

    args = sys.argv[1:] if args is None else list(args)
    in_ros = False
    for token in args:
        if token == '--ros-args':
            in_ros = True
        elif token == '--':
            in_ros = False
        elif not in_ros and token in ('-h', '--help'):
            return True
    return False


# ---------------------------------------------------------------------------- running
SIGNAL_POLL_S = 0.1      # longest wait before a SIGINT/SIGTERM is noticed


class StopSignals:
    """SIGINT/SIGTERM set :attr:`stop` instead of interrupting whatever runs.

    rclpy's own handlers shut the context down at once, from the signal: a timer or
    callback in flight then fails (``publisher's context is invalid``).  With these,
    the spin loop notices the event between callbacks and the node is destroyed
    before the context is shut down.  While :attr:`interrupting` is set (no spin loop
    yet, e.g. a node constructor reading a bag), a signal raises KeyboardInterrupt as
    well, so nothing that blocks there outlives it.  The previous handlers come back
    on exit.
    """

    def __init__(self):
        import threading

        self.stop = threading.Event()
        self.interrupting = False
        self._previous = {}

    def _handle(self, *_) -> None:
        self.stop.set()
        if self.interrupting:
            raise KeyboardInterrupt

    def __enter__(self) -> 'StopSignals':
        import signal

        for signum in (signal.SIGINT, signal.SIGTERM):
            self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        import signal

        for signum, handler in self._previous.items():
            signal.signal(signum, handler)


def init_rclpy(name: str, args=None) -> bool:
    """``rclpy.init`` without rclpy's signal handlers; False (one error line) if rcl
    refuses the arguments (e.g. ``-p output_dir:=`` or an unreadable params file)."""
    import sys

    import rclpy
    from rclpy.signals import SignalHandlerOptions

    argv = sys.argv if args is None else list(args)
    for before, token in zip(argv, argv[1:]):
        if before in ('-p', '--param') and token.endswith(':=') and token.count(':=') == 1:
            # rcl's refusal is two lines without the reason; say it in one
            print(f"{name}: parameter '{token[:-2]}' has no value (for an empty string "
                  f"write -p \"{token}''\")", file=sys.stderr)
            return False
        if before == '--params-file' and not Path(token).is_file():     # a FIFO would block rcl
            kind = 'no such file' if not Path(token).exists() else 'not a regular file'
            print(f'{name}: params file {token}: {kind}', file=sys.stderr)
            return False
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except RuntimeError as exc:         # RCLError
        print(f'{name}: {" ".join(str(exc).split())}', file=sys.stderr)
        return False
    return True


CLOCK_REPORT_EVERY = 100      # a refused /clock message is logged the first time and every 100th


class ClockGuard:
    """The ``/clock`` callback :func:`guard_clock` installs; ``refused`` counts the
    messages it dropped."""

    def __init__(self, node, callback):
        self._node, self._callback = node, callback
        self.refused = 0

    def __call__(self, msg) -> None:
        if msg.clock.sec < 0:
            self.refused += 1
            if self.refused == 1 or self.refused % CLOCK_REPORT_EVERY == 0:
                self._node.get_logger().warning(
                    f'/clock message at {msg.clock.sec} s {msg.clock.nanosec} ns refused '
                    f'(a negative time); {self.refused} so far, the clock keeps its last time')
            return
        self._callback(msg)


def guard_clock(node) -> ClockGuard | None:
    """Drop ``/clock`` messages that rclpy cannot turn into a time, with a warning.

    rclpy's ``TimeSource.clock_callback`` builds ``Time.from_msg(msg.clock)``, which
    raises ``ValueError`` for a negative time; the exception leaves the executor and
    ends whichever node runs on sim time (the alignment, a recorder on sim time), from
    one message of any ``/clock`` publisher.  The guard replaces that callback on the
    node's time source (the subscription it has now, and any it makes when
    ``use_sim_time`` is set later) by a :class:`ClockGuard`, which refuses such a message
    and passes the others on unchanged.  Calling it again returns the same guard; without
    rclpy's private attributes it does nothing and returns None.
    """
    source = getattr(node, '_time_source', None)
    callback = getattr(source, 'clock_callback', None)
    if callback is None or isinstance(callback, ClockGuard):
        return callback
    guard = ClockGuard(node, callback)
    source.clock_callback = guard
    subscription = getattr(source, '_clock_sub', None)
    if subscription is not None:
        subscription.callback = guard
    return guard


def on_clock_jump_back(node, callback):
    """Call ``callback(jump)`` when the node's clock goes backwards (a bag looped, a simulator
    reset: rcl calls it from the /clock callback), not when sim time is switched on or off.
    Returns the handle, which must be kept for the callback to stay registered."""
    from rclpy.clock import ClockChange, JumpThreshold
    from rclpy.duration import Duration

    def on_jump(jump) -> None:
        if jump.clock_change not in (ClockChange.ROS_TIME_ACTIVATED, ClockChange.ROS_TIME_DEACTIVATED):
            callback(jump)
    return node.get_clock().create_jump_callback(
        JumpThreshold(min_forward=None, min_backward=Duration(nanoseconds=-1), on_clock_change=False),
        post_callback=on_jump)


def spin_until_stopped(executor, stop, done=None, poll_s: float = SIGNAL_POLL_S) -> None:
    """Spin ``executor`` until the event ``stop`` is set, ``done()`` is true or the
    context is shut down."""
    while not stop.is_set() and executor.context.ok() and not (done is not None and done()):
        executor.spin_once(timeout_sec=poll_s)


def run_node(node_class, name: str, args=None, *, done=None, after_spin=None,
             errors=(ParameterError,), level: str = 'fatal', exit_status=None) -> int:
    """``main()`` of a node built from schema parameters (ros2/demos style).

    ``-h``/``--help`` prints the usage from ``node_class.SCHEMAS`` and returns 0.
    Spins ``node_class()`` (its ``/clock`` guarded: :func:`guard_clock`) until
    SIGINT/SIGTERM, shutdown or ``done(node)``, calls
    ``after_spin(executor, node)`` (e.g. to drain what the subscriptions hold), then
    closes (``node.close()`` if it has one), destroys it and shuts down: exit status 0,
    or ``exit_status(node)``, no traceback, whatever callback was in flight.  An
    exception of ``errors`` (a refused start-up parameter by default) is one log line
    at ``level`` (``'fatal'`` or ``'error'``) and exit status 1, and so is an argument
    rcl refuses (e.g. an unreadable params file).
    """
    import sys

    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    if wants_help(args):
        sys.stdout.write(usage(name, node_class.USAGE, node_class.SCHEMAS))
        return 0
    with StopSignals() as signals:
        if not init_rclpy(name, args):
            return 1
        node = executor = None
        try:
            signals.interrupting = True          # constructing: a signal ends it at once
            try:
                node = node_class()
            finally:
                signals.interrupting = False
            guard_clock(node)
            warn_unknown_parameters(node)
            executor = SingleThreadedExecutor()
            executor.add_node(node)
            spin_until_stopped(executor, signals.stop,
                               done=None if done is None else (lambda: done(node)))
            if after_spin is not None:
                after_spin(executor, node)
        except errors as exc:
            # one call site per severity (rclpy refuses two severities from one line)
            if level == 'error':
                rclpy.logging.get_logger(name).error(str(exc))
            else:
                rclpy.logging.get_logger(name).fatal(str(exc))
            return 1
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            if executor is not None:
                # its guard conditions go while the context is valid: left to the garbage
                # collector after the shutdown, their destruction raises (a traceback on stderr)
                executor.shutdown()
            if node is not None:
                if hasattr(node, 'close'):
                    node.close()
                node.destroy_node()
            rclpy.try_shutdown()
    return exit_status(node) if exit_status is not None and node is not None else 0
