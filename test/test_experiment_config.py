"""Tests of gradnmpc_ros.experiment.config: what a params file must hold to drive an experiment."""

import pathlib

from gradnmpc_ros.experiment import main
from gradnmpc_ros.experiment.config import Config, ConfigError
import pytest

REPO = pathlib.Path(__file__).resolve().parents[1]
GOOD = (REPO / 'config' / 'unicycle.yaml').read_text()
FIGURE8 = (REPO / 'config' / 'tracking' / 'unicycle_figure8.yaml').read_text()


def write(tmp_path, text, name='case.yaml'):
    """Write a config file and return its path."""
    path = tmp_path / name
    path.write_text(text)
    return path


BAD_CONFIGS = [
    ('missing', None, 'no such file'),
    ('not yaml', 'a: [b', 'not valid YAML'),
    ('not a mapping', '- 1\n', 'mapping'),
    ('no controller', GOOD.split('/**/controller:')[0], 'no /\\*\\*/controller section'),
    ('unknown parameter', GOOD.replace('    horizon: 10', '    horizon: 10\n    horizn: 3'),
     "unknown parameter 'horizn'"),
    ('out of range', GOOD.replace('    horizon: 10', '    horizon: 0'), 'horizon'),
    ('wrong length', GOOD.replace('    x0: [0.0, 5.0, 0.0]', '    x0: [0.0, 5.0]'), 'x0'),
    ('models differ', GOOD.replace('/**/controller:\n  ros__parameters:\n    model: unicycle',
                                   '/**/controller:\n  ros__parameters:\n    model: grimm'),
     'differ'),
    ('unknown experiment key', GOOD.replace('    tolerance: 0.01', '    tolerence: 0.01'),
     'unknown experiment keys'),
    ('bad experiment value', GOOD.replace('    tolerance: 0.01', '    tolerance: -1'),
     'tolerance must be a number > 0'),
    ('bad reference', FIGURE8.replace('    speed: 0.5', '    sped: 0.5'),
     r"case.yaml: reference \(lemniscate\): unknown keys \['sped'\]"),
]


@pytest.mark.parametrize('case, text, match', BAD_CONFIGS, ids=[c[0] for c in BAD_CONFIGS])
def test_a_bad_config_is_refused_with_its_reason(tmp_path, case, text, match):
    path = tmp_path / 'missing.yaml' if text is None else write(tmp_path, text)
    with pytest.raises(ConfigError, match=match):
        Config(path)


def test_every_shipped_config_is_accepted():
    for path in sorted((REPO / 'config').glob('*.yaml')):
        config = Config(path)
        assert config.experiment['max_time'] > 0 and config.goal.shape == (
            config.model.state_dim,)
        assert config.reference is None


def test_a_tracking_config_holds_its_reference_and_parks_at_its_end():
    for path in sorted((REPO / 'config' / 'tracking').glob('*.yaml')):
        config = Config(path)
        assert config.reference is not None, path
        assert config.goal.tolist() == config.reference.goal.tolist(), path
        assert config.experiment['max_time'] > config.reference.end_time, path


def test_a_bad_config_exits_2_with_one_line(tmp_path, capsys):
    path = write(tmp_path, GOOD.replace('    horizon: 10', '    horizon: -3'))
    assert main([str(path), '--no-record']) == 2
    err = capsys.readouterr().err
    assert err.startswith('experiment: ') and 'horizon' in err and err.count('\n') == 1


def test_a_tracking_config_in_one_process_is_refused_with_one_line(capsys):
    path = REPO / 'config' / 'tracking' / 'unicycle_figure8.yaml'
    assert main([str(path), '--one-process', '--no-record']) == 2
    err = capsys.readouterr().err
    assert err.startswith('experiment: --one-process does not send a reference') and \
        err.count('\n') == 1, err
