"""Tests of gradnmpc_ros.logs.figures: what each figure draws and how runs overlay."""

from gradnmpc_ros.logs.figures import (
    error_figure, input_figure, make_figures, path_figure, state_figure, step_figure)
from gradnmpc_ros.logs.layout import ERROR_FLOOR
from gradnmpc_ros.logs.mcap_io import LogWriter
from gradnmpc_ros.logs.runs import load_runs
from matplotlib.colors import to_hex
import numpy as np
from plot_samples import (  # noqa: F401 - ament_prefix: autouse
    ament_prefix, float_msg, line_of, run_data, START, state_msg, TICK, two_run_logs, write_run)
import pytest

two_runs = pytest.fixture(name='two_runs')(two_run_logs)


def test_error_figure_overlays_predicted_and_actual_on_a_log_scale(two_runs):
    (a, first), (b, second) = two_runs
    runs = load_runs(a) + load_runs(b)
    fig = error_figure(runs)
    (ax,) = fig.axes   # 0.49 s and 0.39 s: one shared time axis
    assert ax.get_yscale() == 'log'
    assert ax.get_xlabel() == 'time since the run started [s]'
    assert sorted(x.get_label() for x in ax.lines) == [
        'constrained: actual', 'constrained: predicted', 'free: actual', 'free: predicted']
    np.testing.assert_array_equal(line_of(ax, 'constrained: predicted').get_ydata(),
                                  first['predicted_error'])
    np.testing.assert_array_equal(line_of(ax, 'constrained: actual').get_ydata(),
                                  first['state_error'])
    # The free run has no state_error topic: it is computed from state and the goal (origin).
    np.testing.assert_allclose(line_of(ax, 'free: actual').get_ydata(), second['state_error'])
    # Predicted and actual error of a run in two colours (its own and a lighter partner), so
    # they stay apart where they overlap; every line its own colour.
    colors = {x.get_label(): to_hex(x.get_color()) for x in ax.lines}
    assert len(set(colors.values())) == 4, colors
    assert colors['constrained: predicted'] == to_hex('C0')
    # Where they coincide, the thin predicted line shows on the wide band of the actual error.
    predicted, actual = line_of(ax, 'free: predicted'), line_of(ax, 'free: actual')
    assert predicted.get_zorder() > actual.get_zorder()
    assert predicted.get_linewidth() < actual.get_linewidth()
    # One legend below the panels (covering no data): each run's two lines.
    assert ax.get_legend() is None
    (legend,) = fig.legends
    assert [t.get_text() for t in legend.get_texts()] == [
        'constrained: predicted ||e_k,M||', 'constrained: actual ||x - x_d||',
        'free: predicted ||e_k,M||', 'free: actual ||x - x_d||']
    assert [to_hex(h.get_color()) for h in legend.legend_handles] == [
        colors['constrained: predicted'], colors['constrained: actual'],
        colors['free: predicted'], colors['free: actual']]


def test_runs_of_very_different_durations_get_their_own_time_axes(tmp_path):
    short = write_run(tmp_path / 'fast.mcap', run_data(ticks=13))
    long = write_run(tmp_path / 'slow-20261212-163402.mcap', run_data(ticks=1400))
    runs = load_runs(short) + load_runs(long)
    assert [r.name for r in runs] == ['fast', 'slow']   # the time stamp is not in the label
    errors = error_figure(runs)
    assert [ax.get_title() for ax in errors.axes] == ['fast', 'slow']
    assert errors.axes[0].get_xlim()[1] < 0.2 < 10.0 < errors.axes[1].get_xlim()[1]
    states = state_figure(runs)
    assert len(states.axes) == 6   # three states x two runs, each column its own time axis
    assert states.axes[0].get_xlim()[1] < 0.2 and states.axes[1].get_xlim()[1] > 10.0


def test_the_error_axis_is_floored_above_rounding_noise(tmp_path):
    data = run_data()
    data['predicted_error'] = 10.0 ** -np.arange(50.0)   # down to 1e-49
    (run,) = load_runs(write_run(tmp_path / 'deep.mcap', data))
    (ax,) = error_figure([run]).axes
    floor = ERROR_FLOOR * 5.0   # the largest error drawn is |x0| = 5
    assert ax.get_ylim()[0] == pytest.approx(floor / 2.0)
    drawn = line_of(ax, 'deep: predicted').get_ydata()
    assert drawn.min() == pytest.approx(floor)   # the deep tail lies on the floor
    np.testing.assert_array_equal(drawn[:12], data['predicted_error'][:12])


def test_lines_break_where_no_command_was_sent(tmp_path):
    data = run_data()
    path = write_run(tmp_path / 'gap.mcap', data, gap=(10, 30))
    (run,) = load_runs(path)
    (ax, _) = input_figure([run]).axes
    x, y = ax.lines[0].get_xdata(), ax.lines[0].get_ydata()
    assert np.isnan(y).sum() == 1   # one break, in the 0.1-0.3 s gap
    where = int(np.nonzero(np.isnan(y))[0][0])
    assert x[where - 1] == pytest.approx(0.09) and x[where + 1] == pytest.approx(0.30)
    # The states kept coming: their lines are whole.
    assert not any(np.isnan(ax.lines[0].get_ydata()).any()
                   for ax in state_figure([run]).axes)


def test_input_figure_has_one_axes_per_input_and_the_bounds_when_constrained(two_runs):
    (a, first), (b, _second) = two_runs
    fig = input_figure(load_runs(a) + load_runs(b))
    assert len(fig.axes) == 2
    assert [ax.get_ylabel() for ax in fig.axes] == ['v [m/s]', 'omega [rad/s]']
    for j, ax in enumerate(fig.axes):
        np.testing.assert_array_equal(line_of(ax, 'constrained').get_ydata(),
                                      first['inputs'][:, j])
        bounds = [x for x in ax.lines if x.get_linestyle() == ':']
        assert sorted(float(x.get_ydata()[0]) for x in bounds) == [-0.3, 0.3]
        assert len(ax.lines) == 4
        assert ax.get_legend() is None
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ['constrained', 'free']


def test_state_figure_labels_axes_with_the_joint_names_and_units(two_runs):
    (a, first), _ = two_runs
    fig = state_figure(load_runs(a))
    assert [ax.get_ylabel() for ax in fig.axes] == ['x [m]', 'y [m]', 'theta [rad]']
    for i, ax in enumerate(fig.axes):
        np.testing.assert_array_equal(ax.lines[0].get_ydata(), first['states'][:, i])
    assert not fig.legends   # one run: nothing to tell apart


def test_an_unwound_angle_is_annotated_with_its_turns(tmp_path):
    data = run_data()
    data['states'][:, 2] = np.linspace(120.0, 0.0, 50)
    fig = state_figure(load_runs(write_run(tmp_path / 'spin.mcap', data)))
    theta = fig.axes[2]
    assert 'unwrapped' in ' '.join(t.get_text() for t in theta.texts)
    (turns,) = theta.child_axes
    assert turns.get_ylabel() == 'turns'
    calm = state_figure(load_runs(write_run(tmp_path / 'calm.mcap', run_data())))
    assert not calm.axes[2].texts and not calm.axes[2].child_axes


def test_path_figure_draws_x_against_y_and_is_skipped_without_a_path(two_runs, tmp_path):
    (a, first), _ = two_runs
    fig = path_figure(load_runs(a))
    line = line_of(fig.axes[0], 'constrained')
    np.testing.assert_array_equal(line.get_xdata(), first['states'][:, 0])
    np.testing.assert_array_equal(line.get_ydata(), first['states'][:, 1])
    with LogWriter(tmp_path / 'metrics.mcap') as writer:
        writer.add_channel('/controller/predicted_error', 'std_msgs/msg/Float64')
        writer.write('/controller/predicted_error', START, float_msg(1.0))
    assert path_figure(load_runs(tmp_path / 'metrics.mcap')) is None


def test_step_figure_shows_step_size_and_sigma_min_on_log_axes(two_runs):
    (a, first), _ = two_runs
    fig = step_figure(load_runs(a))
    assert [ax.get_yscale() for ax in fig.axes] == ['log', 'log']
    np.testing.assert_array_equal(fig.axes[0].lines[0].get_ydata(), first['step_size'])
    np.testing.assert_array_equal(fig.axes[1].lines[0].get_ydata(), first['sigma_min'])


def test_every_figure_of_a_run_spans_the_same_time_line_from_its_start(tmp_path):
    # The controller's metrics begin later than the states (it was not ticking yet): the
    # figures still share one origin, the run's start, and one end.
    data = run_data()
    path = tmp_path / 'late.mcap'
    with LogWriter(path) as writer:
        writer.add_channel('/state', 'sensor_msgs/msg/JointState')
        writer.add_channel('/controller/predicted_error', 'std_msgs/msg/Float64')
        for k in range(50):
            writer.write('/state', START + k * TICK, state_msg(data['states'][k]))
            if k >= 20:
                writer.write('/controller/predicted_error', START + k * TICK + 1,
                             float_msg(data['predicted_error'][k]))
    runs = load_runs(path)
    limits = {name: fig.axes[0].get_xlim() for name, fig in make_figures(runs).items()
              if name != 'path'}
    assert set(limits.values()) == {limits['states']} and limits['errors'][0] == 0.0


def test_overlaid_paths_have_a_legend_and_each_run_its_goal(tmp_path):
    # Runs of very different durations: own panels in the time figures (titled there), but the
    # path figure overlays them and its legend names them; the goal is the one each log holds.
    short = write_run(tmp_path / 'near.mcap', run_data(ticks=13), goal=(1.0, 0.5, 0.0))
    long = write_run(tmp_path / 'far.mcap', run_data(ticks=400), goal=(-2.0, 3.0, 0.0))
    fig = path_figure(load_runs(short) + load_runs(long))
    (ax,) = fig.axes
    for name, goal in (('near', (1.0, 0.5)), ('far', (-2.0, 3.0))):
        star = line_of(ax, f'{name}: goal')
        assert star.get_marker() == '*' and star.get_color() == line_of(ax, name).get_color()
        assert (star.get_xdata()[0], star.get_ydata()[0]) == goal
    (legend,) = fig.legends
    assert [t.get_text() for t in legend.get_texts()] == ['near', 'far', 'start', 'goal']
    (alone,) = path_figure(load_runs(short)).legends   # one run: the markers only
    assert [t.get_text() for t in alone.get_texts()] == ['start', 'goal']


def test_open_loop_ticks_are_marked_on_the_step_size_panel(tmp_path):
    data = run_data()
    data['step_size'][[5, 6, 30]] = 0.0   # h = 0: no point on the log axis
    (run,) = load_runs(write_run(tmp_path / 'held.mcap', data))
    fig = step_figure([run])
    marks = line_of(fig.axes[0], 'held: open loop (h = 0)')
    assert marks.get_marker() == 'x'
    np.testing.assert_allclose(marks.get_xdata(), [0.05, 0.06, 0.30], atol=1e-6)
    (legend,) = fig.legends
    assert [t.get_text() for t in legend.get_texts()] == ['open loop, h = 0 (3 ticks)']
    assert not fig.axes[1].lines[1:]   # sigma_min has no marks
    (plain,) = load_runs(write_run(tmp_path / 'plain.mcap', run_data()))
    assert not step_figure([plain]).legends
