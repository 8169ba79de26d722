"""
The parts of a params file an experiment needs: the nodes' sections and its own.

A config is a ROS params file with ``/**/sim`` and ``/**/controller`` sections (checked against
the nodes' one table, :mod:`gradnmpc_ros.ros.params`, as the nodes would check them) and an
optional ``experiment`` section: the stop rule of the run (:data:`EXPERIMENT_DEFAULTS`). An
optional ``reference`` section makes it a tracking run (:mod:`.track`): the reference is built
here (:func:`~gradnmpc_ros.core.tracks.reference_from_config`), its last point is the goal.
"""

import pathlib

from gradnmpc_ros import get_model
import numpy as np
import yaml


EXPERIMENT_DEFAULTS = {'tolerance': 0.01, 'settle_time': 0.5, 'max_time': 30.0,
                       'startup_timeout': 30.0, 'stall_timeout': 10.0}
EXPERIMENT_HELP = {
    'tolerance': 'state error |x - x_d| that counts as converged (--tolerance)',
    'settle_time': 'simulated seconds the error must stay below the tolerance',
    'max_time': 'simulated seconds after which the run stops, not converged (--duration)',
    'startup_timeout': 'wall-clock seconds for the nodes to come up',
    'stall_timeout': 'wall-clock seconds without a state after which the run is stopped',
}


class ConfigError(ValueError):
    """A config file that cannot drive an experiment (the message names the problem)."""


class Config:
    """
    The parts of a params file an experiment needs.

    Parameters
    ----------
    path : path-like
        ROS params file with ``/**/sim``, ``/**/controller`` and ``experiment`` sections.

    Raises
    ------
    ConfigError
        Missing file, not YAML, a missing section, or a value the shared table refuses.

    """

    def __init__(self, path):
        from gradnmpc_ros.ros.params import CONTROLLER_PARAMS, SIM_PARAMS
        self.path = pathlib.Path(path)
        if not self.path.is_file():
            raise ConfigError(f'{self.path}: no such file')
        try:
            data = yaml.safe_load(self.path.read_text())
        except yaml.YAMLError as error:
            raise ConfigError(f'{self.path}: not valid YAML ({error})') from None
        if not isinstance(data, dict):
            raise ConfigError(f'{self.path}: expected a mapping of node sections')
        self.sim = self._section(data, 'sim', SIM_PARAMS)
        self.controller = self._section(data, 'controller', CONTROLLER_PARAMS)
        extra = data.get('experiment', {}) or {}
        extra = extra.get('ros__parameters', extra) if isinstance(extra, dict) else None
        if not isinstance(extra, dict):
            raise ConfigError(f'{self.path}: the experiment section must be a mapping')
        unknown = sorted(set(extra) - set(EXPERIMENT_DEFAULTS))
        if unknown:
            raise ConfigError(f'{self.path}: unknown experiment keys {unknown} '
                              f'(known: {sorted(EXPERIMENT_DEFAULTS)})')
        self.experiment = {**EXPERIMENT_DEFAULTS, **extra}
        for key, value in self.experiment.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
                raise ConfigError(f'{self.path}: experiment {key} must be a number > 0 '
                                  f'(got {value!r})')
        self._check(None)  # kinds and ranges first: the model is built from model and ts
        if self.sim['model'] != self.controller['model']:
            raise ConfigError(f"{self.path}: sim model {self.sim['model']!r} and controller "
                              f"model {self.controller['model']!r} differ")
        try:
            self.model = get_model(self.controller['model'], ts=self.controller['ts'])
        except ValueError as error:
            raise ConfigError(f'{self.path}: {error}') from None
        self._check({'n': self.model.state_dim, 'm': self.model.input_dim})
        goal = self.controller['goal']
        self.goal = np.asarray(goal, dtype=float) if goal else self.model.default_goal
        self.reference_section = data.get('reference')
        self.reference = None
        if self.reference_section is not None:
            from gradnmpc_ros.core.tracks import reference_from_config
            try:
                self.reference = reference_from_config(
                    self.model, self.reference_section, list(self.controller['u_max']) or None)
            except ValueError as error:
                raise ConfigError(f'{self.path}: {error}') from None
            self.goal = self.reference.goal

    def _check(self, dims):
        """Raise ConfigError for the first value the shared table refuses (lengths with dims)."""
        from gradnmpc_ros.ros.params import CONTROLLER_PARAMS, SIM_PARAMS
        for name, table, values in (('sim', SIM_PARAMS, self.sim),
                                    ('controller', CONTROLLER_PARAMS, self.controller)):
            problem = table.check_values(values, dims)
            if problem is not None:
                raise ConfigError(f'{self.path}: {name}: {problem}')

    def _section(self, data, node, table):
        """Merge the node's sections (``/**/node``, ``node``, ...) over the table defaults."""
        from gradnmpc_ros.ros.params import plain_value
        values = table.defaults()
        found = False
        for key, section in data.items():
            if str(key).rstrip('/').split('/')[-1] != node:
                continue
            params = (section or {}).get('ros__parameters') if isinstance(section, dict) else None
            if not isinstance(params, dict):
                raise ConfigError(f'{self.path}: section {key!r} has no ros__parameters mapping')
            found = True
            for name, value in params.items():
                if name == 'use_sim_time':
                    continue
                if name not in table.by_name:
                    raise ConfigError(f'{self.path}: {key}: unknown parameter {name!r}')
                values[name] = plain_value(table[name].type, value)
        if not found:
            raise ConfigError(f'{self.path}: no /**/{node} section')
        return values
