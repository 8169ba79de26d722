"""
The shared ``main()`` body of the nodes: init, spin until Ctrl-C or SIGTERM, clean shutdown.

rclpy's own SIGINT handler shuts the context down while a callback may still be running, which
then fails inside the callback ("publisher's context is invalid"); here SIGINT and SIGTERM only
set a flag that the spin loop reads between callbacks, so the nodes stop between callbacks. The
handlers are installed explicitly because a parent process may have left SIGINT ignored.

The executor is rclpy's EventsExecutor where the installed rclpy has it (Jazzy's
``rclpy.experimental``): it dispatches each event as it comes instead of rebuilding a wait set
of every entity on every wake-up, which cuts the cost of a 100 Hz node several times and lets
many nodes share one process (the ``fleet``). Its ``spin()`` runs in C++ and does not return to
Python for a signal, so the nodes spin one event at a time (``spin_once``) in the main thread.
"""

import signal
import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.signals import SignalHandlerOptions

WAKE_PERIOD = 0.1  # [s] longest wait in the executor before Python looks at signals again


def make_executor(context=None):
    """Return an EventsExecutor if rclpy has one, else a SingleThreadedExecutor."""
    try:
        from rclpy.experimental.events_executor import EventsExecutor
    except ImportError:
        from rclpy.executors import SingleThreadedExecutor
        return SingleThreadedExecutor(context=context)
    return EventsExecutor(context=context)


class _StopRequest:
    """Set by SIGINT/SIGTERM; the spin loop looks at it between callbacks."""

    def __init__(self):
        self.signal = None

    def __call__(self, signum, frame):
        self.signal = signum


def spin_until_signal(executor, stop, context=None):
    """
    Spin ``executor`` one event at a time until ``stop`` is set or the context shuts down.

    The signal handler only sets ``stop``, so the callback it interrupts runs to its end.
    """
    context = context or rclpy.get_default_context()
    while context.ok() and stop.signal is None:
        executor.spin_once(timeout_sec=WAKE_PERIOD)


def run_nodes(factory, args=None, name='node', config_errors=(ValueError,)):
    """
    Build the nodes with ``factory()`` and spin them on one executor; return the exit code.

    Parameters
    ----------
    factory : callable
        ``factory(nodes)`` appends the nodes it makes to the list ``nodes`` (after
        ``rclpy.init``; those made before a failure are destroyed too).
    args : list of str, optional
        Command line for ``rclpy.init`` (default ``sys.argv``).
    name : str
        Prefix of the one-line error message.
    config_errors : tuple of exception types
        Raised by ``factory`` for a bad configuration: printed as one line, exit code 2.

    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = _StopRequest()
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    nodes = []
    try:
        factory(nodes)
        executor = make_executor()
        for node in nodes:
            executor.add_node(node)
        spin_until_signal(executor, stop)
        executor.shutdown()
    except config_errors as error:
        print(f'{name}: bad configuration: {error}', file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def run_node(factory, args=None, name='node', config_errors=(ValueError,)):
    """Build one node with ``factory()`` and spin it (see :func:`run_nodes`)."""
    return run_nodes(lambda nodes: nodes.append(factory()), args, name, config_errors)
