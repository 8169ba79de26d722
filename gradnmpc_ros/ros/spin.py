"""
The shared ``main()`` body of the nodes: init, spin until Ctrl-C or SIGTERM, clean shutdown.

rclpy's own SIGINT handler shuts the context down while a callback may still be running, which
then fails inside the callback ("publisher's context is invalid"); here SIGINT and SIGTERM raise
KeyboardInterrupt in the spinning thread instead, so the node stops between callbacks. The
handlers are installed explicitly because a parent process may have left SIGINT ignored.
"""

import signal
import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.signals import SignalHandlerOptions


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
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    node = None
    try:
        node = factory()
        rclpy.spin(node)
    except config_errors as error:
        print(f'{name}: bad configuration: {error}', file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
