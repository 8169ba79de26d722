"""
The ``experiment`` tool: one example end to end (simulator, controller, recorder), then a summary.

Its rooms: :mod:`.config` (the params file), :mod:`.watch` (what the watcher sees, the stop
rule), :mod:`.verdict` (the summary, what the log lost, the exit status), :mod:`.run` (the nodes
brought up, watched and stopped) and :mod:`.cli` (the command line; its docstring is the tool's
reference). The names tools and tests use are handed on here.
"""

from gradnmpc_ros.experiment.cli import default_output, main
from gradnmpc_ros.experiment.config import Config, ConfigError, EXPERIMENT_DEFAULTS
from gradnmpc_ros.experiment.run import run
from gradnmpc_ros.experiment.verdict import (EXIT_BAD_CONFIG, EXIT_CONVERGED, EXIT_INCOMPLETE,
                                             EXIT_NOT_CONVERGED, incomplete, log_losses,
                                             summary)
from gradnmpc_ros.experiment.watch import Watch

__all__ = [
    'Config', 'ConfigError', 'default_output', 'EXIT_BAD_CONFIG', 'EXIT_CONVERGED',
    'EXIT_INCOMPLETE', 'EXIT_NOT_CONVERGED', 'EXPERIMENT_DEFAULTS', 'incomplete', 'log_losses',
    'main', 'run', 'summary', 'Watch',
]
