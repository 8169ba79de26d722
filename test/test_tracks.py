"""The reference section of a config and the shapes it names (core/tracks.py)."""

import math
import pathlib

from gradnmpc_ros import get_model
from gradnmpc_ros.core.tracks import lemniscate, model_inputs, reference_from_config
import numpy as np
import pytest
import yaml

REPO = pathlib.Path(__file__).resolve().parents[1]
TRACKING = sorted(p for p in (REPO / 'config').glob('*.yaml')
                  if 'reference' in yaml.safe_load(p.read_text()))


def test_the_four_tracking_configs_ship():
    assert {p.stem for p in TRACKING} == {'unicycle_figure8', 'unicycle_square',
                                          'double_chain_sinusoid', 'satellite_slew'}


@pytest.mark.parametrize('path', TRACKING, ids=lambda p: p.stem)
def test_a_tracking_config_starts_on_its_reference_within_its_bounds(path):
    data = yaml.safe_load(path.read_text())
    controller = data['/**/controller']['ros__parameters']
    model = get_model(controller['model'], ts=controller['ts'])
    u_max = controller['u_max'] or None
    reference = reference_from_config(model, data['reference'], u_max)
    # (a path's first heading is its first chord's, within 1e-5 of the tangent's)
    np.testing.assert_allclose(reference.states[0], data['/**/sim']['ros__parameters']['x0'],
                               atol=1e-5)
    if u_max is not None:
        assert np.all(np.abs(reference.inputs) <= np.asarray(u_max))


def test_the_figure_8_is_2_by_1_m_closed_with_peak_speed_and_the_omega_bound():
    path = REPO / 'config' / 'unicycle_figure8.yaml'
    data = yaml.safe_load(path.read_text())
    reference = reference_from_config(get_model('unicycle'), data['reference'], [1.0, 2.0])
    xy = reference.states[:, :2]
    np.testing.assert_allclose(xy.max(axis=0) - xy.min(axis=0), [2.0, 1.0], atol=1e-4)
    np.testing.assert_allclose(xy[-1], xy[0], atol=1e-12)
    np.testing.assert_allclose(reference.inputs[:, 0].max(), 0.5)
    np.testing.assert_allclose(np.abs(reference.inputs[:, 1]).max(), 1.6)


def test_lemniscate_is_gerono_s_curve():
    points = lemniscate(4.0, 2.0, 5)  # s = 0, pi / 2, pi, 3 pi / 2, 2 pi
    np.testing.assert_allclose(points, [[0, 0], [2, 0], [0, 0], [-2, 0], [0, 0]], atol=1e-12)
    np.testing.assert_allclose(lemniscate(4.0, 2.0, 9)[1], [math.sqrt(2.0), 1.0])  # s = pi / 4


def test_model_inputs_solve_g_x_u_for_the_rate():
    # double chain along x1 = t, x2 = 0.3, x3 = 0.3 t: exactly u = (1, 0, 0), eq. (30)
    model = get_model('double_chain')
    times = np.linspace(0.0, 1.0, 11)
    states = np.column_stack([times, np.full_like(times, 0.3), 0.3 * times,
                              np.zeros_like(times), np.zeros_like(times)])
    inputs = model_inputs(model, times, states)
    expected = np.vstack([np.tile([1.0, 0.0, 0.0], (10, 1)), [[0.0, 0.0, 0.0]]])  # last: u_d
    np.testing.assert_allclose(inputs, expected, atol=1e-12)


def test_model_inputs_need_a_continuous_time_model():
    with pytest.raises(ValueError, match="'grimm' is discrete-time"):
        model_inputs(get_model('grimm'), [0.0, 1.0], [[1.0, 0.0], [2.0, 0.0]])


def test_a_sinusoid_is_offset_plus_rate_plus_sine():
    model = get_model('grimm')
    section = {'kind': 'sinusoid', 'duration': 1.0, 'frequency': 0.5, 'offset': [1.0, 0.0],
               'rate': [0.0, 2.0], 'amplitude': [0.5, 0.0], 'phase': [0.25, 0.0]}
    reference = reference_from_config(model, {'ros__parameters': section}, ts=0.1)
    assert len(reference) == 11
    np.testing.assert_allclose(reference.state(0.3),
                               [1.0 + 0.5 * math.sin(math.pi * 0.3 + 0.25), 0.6])


def test_a_path_section_is_the_path_reference_of_its_poses():
    section = {'kind': 'path', 'poses': [0.0, 0.0, 2.0, 0.0], 'speed': 0.5, 'laps': 1}
    reference = reference_from_config(get_model('unicycle'), section)
    np.testing.assert_allclose(reference.end_time, 4.0)
    np.testing.assert_allclose(reference.goal, [2.0, 0.0, 0.0])


BAD_SECTIONS = [
    ('not a mapping', [1, 2], 'must be a mapping'),
    ('kind', {'kind': 'spiral'}, 'kind must be one of path, lemniscate'),
    ('unknown key', {'kind': 'path', 'poses': [0, 0], 'speed': 1, 'sped': 1},
     r"unknown keys \['sped'\]"),
    ('missing key', {'kind': 'path', 'poses': [0, 0]}, "missing key 'speed'"),
    ('odd poses', {'kind': 'path', 'poses': [0, 0, 1], 'speed': 1},
     r'2 numbers per row \(got 3'),
    ('laps', {'kind': 'path', 'poses': [0, 0, 1, 0], 'speed': 1, 'laps': 0}, 'laps must be'),
    ('states size', {'kind': 'states', 'times': [0, 1], 'states': [0, 0, 0, 1, 0]},
     '3 numbers per row'),
    ('feedforward', {'kind': 'states', 'times': [0], 'states': [0, 0, 0],
                     'feedforward': 'yes'}, "feedforward must be 'none' or 'model'"),
    ('both', {'kind': 'states', 'times': [0], 'states': [0, 0, 0], 'inputs': [0, 0],
              'feedforward': 'model'}, 'not both'),
    ('bad times', {'kind': 'states', 'times': [1, 0], 'states': [0, 0, 0, 1, 0, 0]},
     'times must increase'),
    ('sinusoid size', {'kind': 'sinusoid', 'duration': 1, 'frequency': 1, 'rate': [1]},
     'rate must have 3 values'),
]


@pytest.mark.parametrize('section, message', [case[1:] for case in BAD_SECTIONS],
                         ids=[case[0] for case in BAD_SECTIONS])
def test_a_bad_reference_section_is_refused_with_one_line(section, message):
    with pytest.raises(ValueError, match=message) as info:
        reference_from_config(get_model('unicycle'), section)
    assert '\n' not in str(info.value)


def test_the_python_example_of_the_tracking_page_runs(capsys):
    page = (REPO / 'doc' / 'tracking.md').read_text()
    code = page.split('```python\n')[1].split('```')[0]
    exec(compile(code, 'doc/tracking.md', 'exec'), {})
    printed = capsys.readouterr().out.splitlines()
    assert printed[0].startswith("<Reference 'unicycle' ")
    assert printed[1] == '0.0 0.0'
