"""
The executables' entry points: each tool's ``main()``, loaded so that a Ctrl-C meanwhile is quiet.

A tool installs its own signal handlers in its ``main()`` (:mod:`gradnmpc_ros.processes`,
:mod:`gradnmpc_ros.ros.spin`), but only after its modules are imported: numpy, rclpy, matplotlib
and numba take a second or more on a busy machine, and a Ctrl-C then was a KeyboardInterrupt
traceback. An executable installed from :data:`TOOLS` (``setup.py``) first makes SIGINT and
SIGTERM end it at once with one line, ``<tool>: interrupted (SIGINT) while starting``, and
the status a shell gives a process stopped by that signal (130, 143), then imports the tool,
puts the previous handlers back and calls its ``main()``, which behaves as it always did.

This module is outside the package on purpose: importing ``gradnmpc_ros`` imports numpy.
"""

import importlib
import os
import signal
import sys

#: executable name -> ``module:function`` of its main (the package's contract, setup.py's)
TOOLS = {
    'sim': 'sim_nodes.simulator_node:main',
    'controller': 'gradnmpc_ros.controller_node:main',
    'fleet': 'sim_nodes.fleet:main',
    'experiment': 'gradnmpc_ros.experiment:main',
    'record': 'gradnmpc_ros.logs.recorder_node:main',
    'replay': 'gradnmpc_ros.logs.replay_node:main',
    'plot': 'gradnmpc_ros.logs.plot:main',
    'reindex': 'gradnmpc_ros.logs.reindex:main',
    'paper': 'gradnmpc_ros.paper:main',
    'sweep': 'gradnmpc_ros.sweep.cli:main',
}

_LOADING_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def load(tool, target):
    """
    Import ``target`` (``'module:function'``) with SIGINT and SIGTERM ending the process quietly.

    Returns the function; the signal handlers are the caller's again by then.
    """
    def stop(signum, frame):
        sys.stderr.write(f'{tool}: interrupted ({signal.Signals(signum).name}) while starting\n')
        sys.stderr.flush()
        os._exit(128 + signum)  # nothing of the tool runs yet: nothing to stop or to finish

    previous = {sig: signal.signal(sig, stop) for sig in _LOADING_SIGNALS}
    try:
        module, _, function = target.partition(':')
        return getattr(importlib.import_module(module), function)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def run(tool):
    """Load ``tool``'s main (:func:`load`) and return what it returns (the exit status)."""
    return load(tool, TOOLS[tool])()


def __getattr__(name):
    """Return the entry point of the executable ``name`` (``gradnmpc_ros_entry:sim``, ...)."""
    if name not in TOOLS:
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    return lambda: run(name)
