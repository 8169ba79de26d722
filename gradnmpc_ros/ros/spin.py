"""
The shared ``main()`` body of the nodes: init, spin until Ctrl-C or SIGTERM, clean shutdown.

rclpy's own SIGINT handler shuts the context down while a callback may still be running, which
then fails inside the callback ("publisher's context is invalid"). Raising KeyboardInterrupt
from a Python handler is not safe either: it surfaces wherever the interpreter happens to be,
and inside a finalizer (``Future.__del__``) Python prints "Exception ignored" and swallows it,
so the node ticks on. Here SIGINT and SIGTERM only set a flag once the node spins; the spin
loop waits at most ``SPIN_POLL`` seconds at a time, sees the flag and stops between callbacks.
A signal during start-up (before spinning) or a second signal raises KeyboardInterrupt at once.
The handlers are installed explicitly because a parent process may have left SIGINT ignored.
"""

import signal
import sys

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

SPIN_POLL = 0.1  # [s, wall] longest wait in the executor before the stop flag is looked at


class _StopFlag:
    """What the signal handler sets, by phase: 'starting', 'spinning' or 'stopping'."""

    def __init__(self):
        self.requested = False
        self.phase = 'starting'

    def handler(self, signum, frame):
        """Ask the spin loop to stop; while starting, or on a second signal, interrupt now."""
        if self.phase == 'stopping':
            return
        if self.requested or self.phase == 'starting':
            raise KeyboardInterrupt
        self.requested = True


def run_node(factory, args=None, name='node', config_errors=(ValueError,)):
    """
    Build the node with ``factory()`` and spin it; return the process exit code.

    Parameters
    ----------
    factory : callable
        Returns the node (after ``rclpy.init``).
    args : list of str, optional
        Command line for ``rclpy.init`` (default ``sys.argv``).
    name : str
        Prefix of the one-line error message.
    config_errors : tuple of exception types
        Raised by ``factory`` for a bad configuration: printed as one line, exit code 2.

    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = _StopFlag()
    signal.signal(signal.SIGINT, stop.handler)
    signal.signal(signal.SIGTERM, stop.handler)
    node = None
    executor = None
    try:
        node = factory()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        stop.phase = 'spinning'
        while not stop.requested and rclpy.ok():
            executor.spin_once(timeout_sec=SPIN_POLL)
    except config_errors as error:
        print(f'{name}: bad configuration: {error}', file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        stop.phase = 'stopping'
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
