"""Tests of gradnmpc_ros.logs.plot: what each figure draws, overlays, the table, the CLI."""

import os
from pathlib import Path
import re
import subprocess
import sys

from gradnmpc_ros.logs import plot
from gradnmpc_ros.logs.mcap_io import LogWriter, MAGIC
from mcap.reader import make_reader
import numpy as np
import pytest
from rosbags.typesys import get_typestore, Stores


STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types
REPO = Path(__file__).resolve().parents[1]
TICK = 10_000_000
START = 1_700_000_000_000_000_000


@pytest.fixture(autouse=True)
def _ament_prefix(monkeypatch):
    """Point the ament index at the venv, where the interface packages are installed."""
    prefixes = os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
    if sys.prefix not in prefixes:
        monkeypatch.setenv('AMENT_PREFIX_PATH', os.pathsep.join([sys.prefix] + prefixes))


def _cdr(msg, name):
    return bytes(STORE.serialize_cdr(msg, name))


def _state(x, stamp_ns=0):
    stamp = T['builtin_interfaces/msg/Time'](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
    header = T['std_msgs/msg/Header'](stamp=stamp, frame_id='')
    return _cdr(T['sensor_msgs/msg/JointState'](
        header=header, name=['x', 'y', 'theta'], position=np.asarray(x, dtype=float),
        velocity=np.zeros(0), effort=np.zeros(0)), 'sensor_msgs/msg/JointState')


def _array(values):
    layout = T['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0)
    return _cdr(T['std_msgs/msg/Float64MultiArray'](layout=layout,
                                                    data=np.asarray(values, dtype=float)),
                'std_msgs/msg/Float64MultiArray')


def _float(value):
    return _cdr(T['std_msgs/msg/Float64'](data=float(value)), 'std_msgs/msg/Float64')


def run_data(ticks=50, scale=1.0):
    """Return synthetic per-tick arrays of a unicycle run (states, inputs, metrics)."""
    k = np.arange(ticks)
    states = scale * np.stack([5.0 * 0.9 ** k, np.cos(k / 5.0) * 0.9 ** k, 0.95 ** k], axis=1)
    inputs = np.stack([0.3 * np.sin(k / 3.0), -0.2 * np.cos(k / 4.0)], axis=1)
    return {'states': states, 'inputs': inputs, 'predicted_error': 0.8 ** k + 1e-9,
            'state_error': np.linalg.norm(states, axis=1), 'step_size': 0.5 ** (k % 4),
            'sigma_min': 1.0 + 0.01 * k}


def write_run(path, data, u_max=(0.3, 0.3), with_state_error=True, prefix='', lockstep=False,
              gap=None, goal=(), goals=()):
    """
    Write a log with one message per tick on each topic of the run, 10 ms apart.

    ``lockstep``: the states are stamped k * 10 ms but logged 1 ms apart, as a lockstep run
    that goes ten times faster than real time. ``gap=(k0, k1)``: no command for ticks k0..k1-1.
    ``goal``: the controller's goal parameter; ``goals``: messages on the goal topic.
    """
    metrics = ['predicted_error', 'step_size', 'sigma_min'] + \
        (['state_error'] if with_state_error else [])
    with LogWriter(path, chunk_size=4096) as writer:
        writer.add_parameters(f'{prefix}/controller', {'u_max': list(u_max), 'horizon': 10,
                                                       'model': 'unicycle', 'goal': list(goal)},
                              START)
        if goals:
            writer.add_channel(f'{prefix}/goal', 'std_msgs/msg/Float64MultiArray')
        for k, values in enumerate(goals):
            writer.write(f'{prefix}/goal', START + k, _array(values))
        writer.add_channel(f'{prefix}/state', 'sensor_msgs/msg/JointState')
        writer.add_channel(f'{prefix}/cmd', 'std_msgs/msg/Float64MultiArray')
        for name in metrics:
            writer.add_channel(f'{prefix}/controller/{name}', 'std_msgs/msg/Float64')
        for k in range(len(data['states'])):
            stamp = START + k * (TICK // 10 if lockstep else TICK)
            writer.write(f'{prefix}/state', stamp,
                         _state(data['states'][k], k * TICK if lockstep else 0))
            if gap is None or not gap[0] <= k < gap[1]:
                writer.write(f'{prefix}/cmd', stamp + 1, _array(data['inputs'][k]))
            for name in metrics:
                writer.write(f'{prefix}/controller/{name}', stamp + 2, _float(data[name][k]))
    return path


@pytest.fixture
def two_runs(tmp_path):
    """Return a constrained and an unconstrained log and their data."""
    first, second = run_data(), run_data(ticks=40, scale=2.0)
    a = write_run(tmp_path / 'constrained.mcap', first)
    b = write_run(tmp_path / 'free.mcap', second, u_max=(), with_state_error=False)
    return (a, first), (b, second)


def _line(ax, label):
    (line,) = [x for x in ax.lines if x.get_label() == label]
    return line


def test_load_run_reads_what_was_recorded(two_runs):
    (path, data), _ = two_runs
    (run,) = plot.load_runs(path)
    assert run.name == 'constrained' and run.state_names == ('x', 'y', 'theta')
    np.testing.assert_array_equal(run.states, data['states'])
    np.testing.assert_array_equal(run.inputs, data['inputs'])
    np.testing.assert_allclose(run.state_t, np.arange(50) * 0.01)
    np.testing.assert_array_equal(run.metrics['predicted_error'][1], data['predicted_error'])
    np.testing.assert_array_equal(run.u_max, [0.3, 0.3])


def test_a_lockstep_log_is_drawn_on_the_simulated_time_line(tmp_path):
    data = run_data()
    (run,) = plot.load_runs(write_run(tmp_path / 'fast.mcap', data, lockstep=True))
    np.testing.assert_allclose(run.state_t, np.arange(50) * 0.01)
    np.testing.assert_allclose(run.input_t, run.state_t)
    np.testing.assert_allclose(run.metrics['predicted_error'][0], run.state_t)


def test_error_figure_overlays_predicted_and_actual_on_a_log_scale(two_runs):
    (a, first), (b, second) = two_runs
    runs = plot.load_runs(a) + plot.load_runs(b)
    fig = plot.error_figure(runs)
    (ax,) = fig.axes   # 0.49 s and 0.39 s: one shared time axis
    assert ax.get_yscale() == 'log'
    assert ax.get_xlabel() == 'time since the run started [s]'
    assert sorted(x.get_label() for x in ax.lines) == [
        'constrained: actual', 'constrained: predicted', 'free: actual', 'free: predicted']
    np.testing.assert_array_equal(_line(ax, 'constrained: predicted').get_ydata(),
                                  first['predicted_error'])
    np.testing.assert_array_equal(_line(ax, 'constrained: actual').get_ydata(),
                                  first['state_error'])
    # The free run has no state_error topic: it is computed from state and the goal (origin).
    np.testing.assert_allclose(_line(ax, 'free: actual').get_ydata(), second['state_error'])
    assert _line(ax, 'constrained: predicted').get_color() == \
        _line(ax, 'constrained: actual').get_color() != _line(ax, 'free: actual').get_color()
    # One short legend above the panels (covering no data): run names and the two line styles.
    assert ax.get_legend() is None
    (legend,) = fig.legends
    assert [t.get_text() for t in legend.get_texts()] == [
        'constrained', 'free', 'predicted ||e_k,M||', 'actual ||x - x_d||']


def test_runs_of_very_different_durations_get_their_own_time_axes(tmp_path):
    short = write_run(tmp_path / 'fast.mcap', run_data(ticks=13))
    long = write_run(tmp_path / 'slow-20261212-163402.mcap', run_data(ticks=1400))
    runs = plot.load_runs(short) + plot.load_runs(long)
    assert [r.name for r in runs] == ['fast', 'slow']   # the time stamp is not in the label
    errors = plot.error_figure(runs)
    assert [ax.get_title() for ax in errors.axes] == ['fast', 'slow']
    assert errors.axes[0].get_xlim()[1] < 0.2 < 10.0 < errors.axes[1].get_xlim()[1]
    states = plot.state_figure(runs)
    assert len(states.axes) == 6   # three states x two runs, each column its own time axis
    assert states.axes[0].get_xlim()[1] < 0.2 and states.axes[1].get_xlim()[1] > 10.0


def test_the_error_axis_is_floored_above_rounding_noise(tmp_path):
    data = run_data()
    data['predicted_error'] = 10.0 ** -np.arange(50.0)   # down to 1e-49
    (run,) = plot.load_runs(write_run(tmp_path / 'deep.mcap', data))
    (ax,) = plot.error_figure([run]).axes
    floor = plot.ERROR_FLOOR * 5.0   # the largest error drawn is |x0| = 5
    assert ax.get_ylim()[0] == pytest.approx(floor / 2.0)
    drawn = _line(ax, 'deep: predicted').get_ydata()
    assert drawn.min() == pytest.approx(floor)   # the deep tail lies on the floor
    np.testing.assert_array_equal(drawn[:12], data['predicted_error'][:12])


def test_lines_break_where_no_command_was_sent(tmp_path):
    data = run_data()
    path = write_run(tmp_path / 'gap.mcap', data, gap=(10, 30))
    (run,) = plot.load_runs(path)
    (ax, _) = plot.input_figure([run]).axes
    x, y = ax.lines[0].get_xdata(), ax.lines[0].get_ydata()
    assert np.isnan(y).sum() == 1   # one break, in the 0.1-0.3 s gap
    where = int(np.nonzero(np.isnan(y))[0][0])
    assert x[where - 1] == pytest.approx(0.09) and x[where + 1] == pytest.approx(0.30)
    # The states kept coming: their lines are whole.
    assert not any(np.isnan(ax.lines[0].get_ydata()).any()
                   for ax in plot.state_figure([run]).axes)


def test_broken_inserts_nan_only_in_gaps():
    t, v = plot.broken(np.array([0.0, 0.01, 0.02, 0.5, 0.51]), np.arange(5.0), 0.03)
    np.testing.assert_allclose(t, [0.0, 0.01, 0.02, 0.26, 0.5, 0.51])
    assert np.isnan(v[3]) and not np.isnan(np.delete(v, 3)).any()
    t2, v2 = plot.broken(np.array([0.0, 0.01]), np.ones((2, 3)), 0.03)
    assert v2.shape == (2, 3)


def test_input_figure_has_one_axes_per_input_and_the_bounds_when_constrained(two_runs):
    (a, first), (b, _second) = two_runs
    fig = plot.input_figure(plot.load_runs(a) + plot.load_runs(b))
    assert len(fig.axes) == 2
    assert [ax.get_ylabel() for ax in fig.axes] == ['v [m/s]', 'omega [rad/s]']
    for j, ax in enumerate(fig.axes):
        np.testing.assert_array_equal(_line(ax, 'constrained').get_ydata(), first['inputs'][:, j])
        bounds = [x for x in ax.lines if x.get_linestyle() == ':']
        assert sorted(float(x.get_ydata()[0]) for x in bounds) == [-0.3, 0.3]
        assert len(ax.lines) == 4
        assert ax.get_legend() is None
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ['constrained', 'free']


def test_state_figure_labels_axes_with_the_joint_names_and_units(two_runs):
    (a, first), _ = two_runs
    fig = plot.state_figure(plot.load_runs(a))
    assert [ax.get_ylabel() for ax in fig.axes] == ['x [m]', 'y [m]', 'theta [rad]']
    for i, ax in enumerate(fig.axes):
        np.testing.assert_array_equal(ax.lines[0].get_ydata(), first['states'][:, i])
    assert not fig.legends   # one run: nothing to tell apart


def test_an_unwound_angle_is_annotated_with_its_turns(tmp_path):
    data = run_data()
    data['states'][:, 2] = np.linspace(120.0, 0.0, 50)
    fig = plot.state_figure(plot.load_runs(write_run(tmp_path / 'spin.mcap', data)))
    theta = fig.axes[2]
    assert 'unwrapped' in ' '.join(t.get_text() for t in theta.texts)
    (turns,) = theta.child_axes
    assert turns.get_ylabel() == 'turns'
    calm = plot.state_figure(plot.load_runs(write_run(tmp_path / 'calm.mcap', run_data())))
    assert not calm.axes[2].texts and not calm.axes[2].child_axes


def test_path_figure_draws_x_against_y_and_is_skipped_without_a_path(two_runs, tmp_path):
    (a, first), _ = two_runs
    fig = plot.path_figure(plot.load_runs(a))
    line = _line(fig.axes[0], 'constrained')
    np.testing.assert_array_equal(line.get_xdata(), first['states'][:, 0])
    np.testing.assert_array_equal(line.get_ydata(), first['states'][:, 1])
    with LogWriter(tmp_path / 'metrics.mcap') as writer:
        writer.add_channel('/controller/predicted_error', 'std_msgs/msg/Float64')
        writer.write('/controller/predicted_error', START, _float(1.0))
    assert plot.path_figure(plot.load_runs(tmp_path / 'metrics.mcap')) is None


def test_step_figure_shows_step_size_and_sigma_min_on_log_axes(two_runs):
    (a, first), _ = two_runs
    fig = plot.step_figure(plot.load_runs(a))
    assert [ax.get_yscale() for ax in fig.axes] == ['log', 'log']
    np.testing.assert_array_equal(fig.axes[0].lines[0].get_ydata(), first['step_size'])
    np.testing.assert_array_equal(fig.axes[1].lines[0].get_ydata(), first['sigma_min'])


def test_whatif_log_holds_two_runs(tmp_path):
    path = tmp_path / 'whatif.mcap'
    data = run_data(ticks=10)
    write_run(path, data)
    other = write_run(tmp_path / 'w.mcap', run_data(ticks=10, scale=3.0), prefix='/whatif')
    # Merge the two into one file as replay --what-if does (original and whatif/ topics).
    merged = tmp_path / 'merged.mcap'
    from gradnmpc_ros.logs.mcap_io import LogReader
    with LogWriter(merged) as writer:
        for source in (path, other):
            log = LogReader(source)
            for node, params in log.parameters().items():
                writer.add_parameters(node, params, START)
            for topic, info in log.channels.items():
                writer.add_channel(topic, info.type_name)
            for raw in log.raw_messages():
                writer.write(raw.topic, raw.log_time_ns, raw.data)
    runs = plot.load_runs(merged)
    assert [r.name for r in runs] == ['merged', 'merged (what-if)']
    np.testing.assert_array_equal(runs[1].states, 3.0 * data['states'])
    # The original log next to its what-if log: the original run is drawn once, not twice.
    overlay = plot.load_runs(path) + runs
    assert [r.name for r in plot.distinct(overlay)] == ['whatif', 'merged (what-if)']
    figures = plot.make_figures(overlay)
    assert sorted(x.get_label() for x in figures['errors'].axes[0].lines) == [
        'merged (what-if): actual', 'merged (what-if): predicted', 'whatif: actual',
        'whatif: predicted']
    assert len(figures['states'].axes[0].lines) == 2


def test_plot_runs_writes_every_figure_in_the_format(two_runs, tmp_path):
    (a, _), (b, _) = two_runs
    written = plot.plot_runs([a, b], tmp_path / 'figs', fmt='svg')
    assert sorted(p.name for p in written) == ['errors.svg', 'inputs.svg', 'path.svg',
                                               'states.svg', 'step.svg']
    assert all(p.read_text().lstrip().startswith('<?xml') for p in written)


def test_convergence_tick_is_where_the_error_stays_below_the_tolerance():
    assert plot.convergence_tick([5, 0.5, 2, 0.4, 0.3], 1.0) == 3
    assert plot.convergence_tick([0.1, 0.2], 1.0) == 0
    assert plot.convergence_tick([0.1, 2.0], 1.0) is None
    assert plot.convergence_tick([], 1.0) is None


def test_convergence_table_of_a_log(two_runs):
    (a, first), _ = two_runs
    (row,) = plot.convergence_table(a, tolerance=1.5)
    expected = plot.convergence_tick(first['state_error'], 1.5)
    assert row.converged_tick == expected and row.ticks == 50
    assert row.converged_time == pytest.approx(expected * 0.01)
    assert '| constrained | 50 |' in plot.format_convergence([row])


@pytest.mark.parametrize('goal, goals, used', [
    ((1.0, 0.0, 0.5), (), (1.0, 0.0, 0.5)),                           # the goal parameter
    ((1.0, 0.0, 0.5), ((3.0, 3.0, 0.0), (2.0, -1.0, 0.25)), (2.0, -1.0, 0.25)),  # the last sent
], ids=['parameter', 'topic'])
def test_the_error_from_states_is_to_the_goal_the_log_recorded(tmp_path, goal, goals, used):
    # No state_error topic: |x - x_d| is computed from the states and the log's own goal, not
    # the model's default (the origin) nor any config's.
    data = run_data()
    path = write_run(tmp_path / 'moved.mcap', data, with_state_error=False, goal=goal,
                     goals=goals)
    expected = np.linalg.norm(data['states'] - np.asarray(used), axis=1)
    assert np.max(np.abs(expected - np.linalg.norm(data['states'], axis=1))) > 0.1
    (row,) = plot.convergence_table(path, tolerance=1.5)
    assert (row.converged_tick, row.final_error) == (plot.convergence_tick(expected, 1.5),
                                                     pytest.approx(expected[-1]))
    (ax,) = plot.error_figure(plot.load_runs(path)).axes
    np.testing.assert_allclose(_line(ax, 'moved: actual').get_ydata(), expected)


def _cli(*args):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get(
        'PYTHONPATH', '')]), MPLBACKEND='')
    env.pop('MPLBACKEND')
    return subprocess.run([sys.executable, '-m', 'gradnmpc_ros.logs.plot', *map(str, args)],
                          capture_output=True, text=True, timeout=120, env=env)


def test_cli_writes_png_and_prints_the_files(two_runs, tmp_path):
    (a, _), _ = two_runs
    done = _cli(a, '-o', tmp_path / 'out', '--convergence', '1.0')
    assert done.returncode == 0, done.stderr
    assert (tmp_path / 'out' / 'errors.png').read_bytes()[:4] == b'\x89PNG'
    assert '| constrained |' in done.stdout


def _truncated(tmp_path):
    path = write_run(tmp_path / 'full.mcap', run_data())
    data = path.read_bytes()
    (tmp_path / 'cut.mcap').write_bytes(data[:len(data) // 2])
    return tmp_path / 'cut.mcap'


def _corrupt(tmp_path):
    path = write_run(tmp_path / 'full.mcap', run_data())
    data = bytearray(path.read_bytes())
    with open(path, 'rb') as handle:
        chunk = make_reader(handle).get_summary().chunk_indexes[1]
    data[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= 0xFF
    (tmp_path / 'corrupt.mcap').write_bytes(bytes(data))
    return tmp_path / 'corrupt.mcap'


def _file(tmp_path, data):
    path = tmp_path / 'given.mcap'
    path.write_bytes(data)
    return path


def _no_topics(tmp_path):
    with LogWriter(tmp_path / 'nothing.mcap') as writer:
        writer.add_channel('/chatter', 'std_msgs/msg/String')
    return tmp_path / 'nothing.mcap'


BAD = [
    ('missing', lambda p: p / 'missing.mcap', 'no such file'),
    ('empty', lambda p: _file(p, b''), 'empty'),
    ('not mcap', lambda p: _file(p, b'hello'), 'not an MCAP'),
    ('magic only', lambda p: _file(p, MAGIC), 'header'),
    ('truncated', _truncated, 'no MCAP footer.*--allow-truncated'),
    ('corrupt', _corrupt, 'corrupt|CRC|summary'),
    ('nothing to plot', _no_topics, 'nothing to plot'),
]


@pytest.mark.parametrize('case, make, message', BAD, ids=[b[0] for b in BAD])
def test_cli_bad_input_is_one_line_and_exit_2(tmp_path, case, make, message):
    path = make(tmp_path)
    done = _cli(path, '-o', tmp_path / 'out')
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('plot: error: ')
    assert str(path) in lines[0]
    assert re.search(message, lines[0]), lines[0]


def test_cli_plots_the_complete_chunks_of_a_truncated_log_when_allowed(tmp_path):
    path = _truncated(tmp_path)
    done = _cli(path, '-o', tmp_path / 'out', '--allow-truncated')
    assert done.returncode == 0, done.stderr
    (run,) = plot.load_runs(path, allow_truncated=True)
    assert run.truncated and 0 < len(run.state_t) < 50


def test_cli_help_exits_zero():
    done = _cli('--help')
    assert done.returncode == 0 and '--format' in done.stdout


def test_every_figure_of_a_run_spans_the_same_time_line_from_its_start(tmp_path):
    # The controller's metrics begin later than the states (it was not ticking yet): the
    # figures still share one origin, the run's start, and one end.
    data = run_data()
    path = tmp_path / 'late.mcap'
    with LogWriter(path) as writer:
        writer.add_channel('/state', 'sensor_msgs/msg/JointState')
        writer.add_channel('/controller/predicted_error', 'std_msgs/msg/Float64')
        for k in range(50):
            writer.write('/state', START + k * TICK, _state(data['states'][k]))
            if k >= 20:
                writer.write('/controller/predicted_error', START + k * TICK + 1,
                             _float(data['predicted_error'][k]))
    runs = plot.load_runs(path)
    limits = {name: fig.axes[0].get_xlim() for name, fig in plot.make_figures(runs).items()
              if name != 'path'}
    assert set(limits.values()) == {limits['states']} and limits['errors'][0] == 0.0
