"""
The shared ``main()`` body of the nodes: help, init, spin until Ctrl-C or SIGTERM, clean shutdown.

``-h``/``--help`` prints the node's usage, parameters and examples and exits 0 without starting
anything. A bad start-up (a missing or malformed ``--params-file``, a ``-p`` value of the wrong
type, a parameter name the node does not have, any other bad configuration) is one line on
stderr and exit code 2, never an RCLError traceback.

rclpy's own SIGINT handler shuts the context down while a callback may still be running, which
then fails inside the callback ("publisher's context is invalid"). Raising KeyboardInterrupt
from a Python handler is not safe either: it surfaces wherever the interpreter happens to be,
and inside a finalizer (``Future.__del__``) Python prints "Exception ignored" and swallows it,
so the node ticks on. Here SIGINT and SIGTERM only set a flag once the node spins; the spin
loop waits at most ``SPIN_POLL`` seconds at a time, sees the flag and stops between callbacks.
A signal during start-up (before spinning) or a second signal raises KeyboardInterrupt at once.
The handlers are installed explicitly because a parent process may have left SIGINT ignored.

The executor is rclpy's EventsExecutor where the installed rclpy has it (Jazzy's
``rclpy.experimental``): it dispatches each event as it comes instead of rebuilding a wait set
of every entity on every wake-up, which cuts the cost of a 100 Hz node several times and lets
many nodes share one process (the ``fleet``, :func:`run_nodes`).
"""

import os
import re
import signal
import sys
import tempfile
import time

from gradnmpc_ros.ros import cli, lifecycle
from gradnmpc_ros.ros.params import ParameterError
import rclpy
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.signals import SignalHandlerOptions

RCLError = _rclpy.RCLError
FLUSH_TIMEOUT = 0.2  # [s, wall] a stopping node's wait for readers to take its last messages
#: [s, wall] of that, at most, for /diagnostics: its readers acknowledge only at the writer's
#: next heartbeat, seconds away for a topic sent once a second, so waiting longer buys nothing.
DIAGNOSTICS_FLUSH = 0.02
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


def make_executor(context=None):
    """Return an EventsExecutor if rclpy has one, else a SingleThreadedExecutor."""
    try:
        from rclpy.experimental.events_executor import EventsExecutor
    except ImportError:
        return SingleThreadedExecutor(context=context)
    return EventsExecutor(context=context)


def init_ros(argv, name):
    """
    Check the params files of ``argv`` and ``rclpy.init`` with it; raise StartupError if bad.

    rcl's own parse errors (a malformed ``-p`` rule, a params file rcl refuses) become one line
    without its C source locations.
    """
    _, ros_args = cli.split_ros_args(argv[1:])
    for path in cli.params_files(ros_args):
        problem = cli.check_params_file(path)
        if problem is not None:
            raise cli.StartupError(problem)
    # rcl logs "Failed to parse global arguments" to stderr before it raises: hold stderr
    # back during init and pass it on only if init succeeded (the error is our one line).
    held = tempfile.TemporaryFile()
    saved = os.dup(2)
    sys.stderr.flush()
    os.dup2(held.fileno(), 2)
    try:
        rclpy.init(args=cli.with_shipped_params_files(argv),
                   signal_handler_options=SignalHandlerOptions.NO)
    except RCLError as error:
        raise cli.StartupError(_rcl_line(error)) from None
    else:
        held.seek(0)
        os.write(saved, held.read())
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        held.close()


def _as_tuple(errors):
    """Return an exception type or a tuple of them as a tuple."""
    return errors if isinstance(errors, tuple) else (errors,)


def _rcl_line(error):
    """Return rcl's message without ``failed to initialize rcl:`` and its source locations."""
    text = ' '.join(str(error).split())
    text = re.sub(r',? at [^,]*\.c:\d+', '', text)
    text = text.replace('failed to initialize rcl: ', '')
    return f'bad ROS arguments: {text}'


def check_declared(nodes, argv, prog):
    """
    Raise StartupError if the nodes were given a parameter that none of them declares.

    One ``-p`` reaches every node of a process (a fleet's simulators and controllers): a name
    is refused only when no node declares it.
    """
    _, ros_args = cli.split_ros_args(argv[1:])
    overrides, declared, known = [], [], []
    for node in nodes:
        for name in getattr(node, '_parameter_overrides', None) or {}:
            overrides.append(name)
            if node.has_parameter(name):
                declared.append(name)
        known += [name for name in node._parameters if name not in known]  # noqa: SLF001
    unknown = cli.unknown_parameters(list(dict.fromkeys(overrides)), declared)
    if unknown:
        raise cli.StartupError(cli.unknown_parameter_message(unknown[0], known, ros_args, prog))
    for node in nodes:
        for path in cli.params_files(ros_args):
            others = cli.sections_for(path, node.get_name())
            if others is not None:
                node.get_logger().warning(
                    f'params file {path} has no section for node {node.get_name()!r} (it has '
                    f'{", ".join(others)}): none of its parameters apply to this node')


def _final_reports(nodes, timeout=FLUSH_TIMEOUT):
    """
    Let each node say its last word, then give the readers what was sent: lose nothing at stop.

    Every node with a ``final_report()`` makes it first (the controller publishes /diagnostics
    once more, the whole run's totals), all of them before any waiting, so that each report is
    made whatever the flush takes. Then every publisher waits, within ``timeout`` seconds for
    all together, until its reliable readers have acknowledged what it sent: a recorder still
    running takes the last commands and states, which a node destroyed at once would drop. A
    failure there (the context already shut down) does not stop the shutdown. The wait is
    short: a reader that took a message acknowledges it at the writer's next heartbeat, which
    for a topic sent once a second (/diagnostics) can be seconds away, and a reliable local
    reader has a stream's last messages within milliseconds (measured: /state 5 ms). So the
    streams wait first and /diagnostics last, at most ``DIAGNOSTICS_FLUSH`` (it had taken the
    whole ``timeout`` of every stop with a reader of it; a local reader has the report as it is
    published).
    """
    def failed(node, error):  # shutting down: say it, and go on
        print(f'{node.get_name()}: not flushed at stop: {error}', file=sys.stderr)

    for node in nodes:
        report = getattr(node, 'final_report', None)
        try:
            if report is not None:
                report()
        except Exception as error:
            failed(node, error)
    deadline = time.monotonic() + timeout
    # The streams first (acknowledged within milliseconds), /diagnostics last and briefly
    # (a stable sort: otherwise in the nodes' order).
    waits = sorted(((node, publisher) for node in nodes for publisher in node.publishers),
                   key=lambda pair: pair[1].topic_name == '/diagnostics')
    for node, publisher in waits:
        left = deadline - time.monotonic()
        if publisher.topic_name == '/diagnostics':
            left = min(left, DIAGNOSTICS_FLUSH)
        if left <= 0.0:
            return
        try:
            publisher.wait_for_all_acked(Duration(seconds=left))
        except Exception as error:
            failed(node, error)


def run_node(factory, args=None, name='node', config_errors=(ValueError,), parser=None):
    """
    Build one node with ``factory()`` and spin it (see :func:`run_nodes`).

    With ``--managed`` (a parser that has it, :func:`gradnmpc_ros.ros.cli.node_parser`) the
    node class ``factory`` runs as a lifecycle node (:func:`gradnmpc_ros.ros.lifecycle.managed`).
    """
    argv = list(sys.argv if args is None else args)
    if parser is not None:
        try:
            options = parser.parse_args(cli.split_ros_args(argv[1:])[0])
        except SystemExit as done:  # --help (0) or a bad argument (2, argparse printed it)
            return done.code if isinstance(done.code, int) else cli.EXIT_BAD_ARGUMENTS
        if getattr(options, 'managed', False):
            try:
                factory = lifecycle.managed(factory)
            except ImportError as error:
                print(f'{name}: {error}', file=sys.stderr)
                return cli.EXIT_BAD_ARGUMENTS
    return run_nodes(lambda nodes: nodes.append(factory()), argv, name, config_errors)


def run_nodes(factory, args=None, name='node', config_errors=(ValueError,), parser=None):
    """
    Build the nodes with ``factory(nodes)``, spin them on one executor; return the exit code.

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
    parser : argparse.ArgumentParser, optional
        The node's command line (:func:`gradnmpc_ros.ros.cli.node_parser`): ``--help`` prints
        it and returns 0 before anything starts; unknown non-ROS arguments return 2.

    """
    argv = list(sys.argv if args is None else args)
    if parser is not None:
        try:
            parser.parse_args(cli.split_ros_args(argv[1:])[0])
        except SystemExit as done:  # --help (0) or a bad argument (2, argparse printed it)
            return done.code if isinstance(done.code, int) else cli.EXIT_BAD_ARGUMENTS
    try:
        init_ros(argv, name)
    except cli.StartupError as error:
        print(f'{name}: {error}', file=sys.stderr)
        return cli.EXIT_BAD_ARGUMENTS
    stop = _StopFlag()
    signal.signal(signal.SIGINT, stop.handler)
    signal.signal(signal.SIGTERM, stop.handler)
    nodes = []
    executor = None
    try:
        factory(nodes)
        check_declared(nodes, argv, name)
        executor = make_executor()
        for node in nodes:
            executor.add_node(node)
        stop.phase = 'spinning'
        while not stop.requested and rclpy.ok():
            executor.spin_once(timeout_sec=SPIN_POLL)
    except ParameterError as error:
        _, ros_args = cli.split_ros_args(argv[1:])
        print(f'{name}: bad configuration: {error} ({cli.source_of(error.name, ros_args)}; '
              f'`{name} --help` lists the parameters)', file=sys.stderr)
        return cli.EXIT_BAD_ARGUMENTS
    except (cli.StartupError, ParameterException) + _as_tuple(config_errors) as error:
        prefix = '' if isinstance(error, cli.StartupError) else 'bad configuration: '
        print(f'{name}: {prefix}{error}', file=sys.stderr)
        return cli.EXIT_BAD_ARGUMENTS
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        stop.phase = 'stopping'
        if executor is not None:
            _final_reports(nodes)
            executor.shutdown(timeout_sec=1.0)
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
