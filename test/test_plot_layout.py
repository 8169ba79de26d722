"""Tests of gradnmpc_ros.logs.layout: gaps, panels and the time window of the figures."""

from gradnmpc_ros.logs.figures import state_figure
from gradnmpc_ros.logs.layout import broken, windowed
from gradnmpc_ros.logs.runs import load_runs
from gradnmpc_ros.logs.timeline import action_end
import numpy as np
from plot_samples import (  # noqa: F401 - ament_prefix: autouse
    ament_prefix, run_data, write_run)
import pytest


def test_broken_inserts_nan_only_in_gaps():
    t, v = broken(np.array([0.0, 0.01, 0.02, 0.5, 0.51]), np.arange(5.0), 0.03)
    np.testing.assert_allclose(t, [0.0, 0.01, 0.02, 0.26, 0.5, 0.51])
    assert np.isnan(v[3]) and not np.isnan(np.delete(v, 3)).any()
    t2, v2 = broken(np.array([0.0, 0.01]), np.ones((2, 3)), 0.03)
    assert v2.shape == (2, 3)


def test_action_end_is_three_settling_times_and_at_least_twenty_ticks():
    t = np.arange(200) * 0.01
    # Settles at tick 10 (0.5**10 < 1e-3 of the largest error): ends at 3 x 0.1 s.
    assert action_end(t, 0.5 ** np.arange(200.0), 0.01) == pytest.approx(0.3)
    # Settles at once: the window still holds 20 ticks.
    assert action_end(t, np.r_[1.0, np.full(199, 1e-9)], 0.01) == pytest.approx(0.2)
    # Never settles (the error comes back), or settles too late to cut anything: the whole run.
    assert action_end(t, np.r_[0.5 ** np.arange(199.0), 1.0], 0.01) is None
    assert action_end(t, np.r_[np.ones(150), np.full(50, 1e-9)], 0.01) is None
    assert action_end(t, np.zeros(200), 0.01) is None


def settling_log(tmp_path, name, ticks=200):
    """Write a run whose state error halves every tick (settles at tick 10); return its runs."""
    data = run_data(ticks=ticks)
    data['states'] = np.outer(0.5 ** np.arange(float(ticks)), [5.0, 1.0, 1.0])
    return load_runs(write_run(tmp_path / f'{name}.mcap', data, with_state_error=False))


def test_the_default_window_zooms_each_panel_to_its_action(tmp_path):
    fast = settling_log(tmp_path, 'fast')
    still = run_data(ticks=1200)   # 12 s, its own panel; it stays where it is: never settles
    still['states'][:] = 1.0
    slow = load_runs(write_run(tmp_path / 'slow.mcap', still, with_state_error=False))
    (zoomed, whole) = windowed(fast + slow)
    assert zoomed.window == (0.0, pytest.approx(0.3))
    end = zoomed.window[1]
    assert zoomed.state_t[-1] == end < fast[0].state_t[-1]
    assert all(t[-1] <= end for t, _ in zoomed.metrics.values()) and len(zoomed.input_t) == 30
    assert whole is slow[0]   # the panel of a run that never settles is drawn whole
    # Two runs in one panel: they share the panel's window, the later of the two.
    later = settling_log(tmp_path, 'later', ticks=150)
    later[0].state_t = later[0].state_t * 1.5    # settles at 0.15 s: ends at 0.45 s
    assert [r.window[1] for r in windowed(fast + later)] == [pytest.approx(0.45)] * 2


def test_from_and_to_cut_every_series_and_set_the_time_axis(tmp_path):
    (run,) = windowed(settling_log(tmp_path, 'cut'), 0.5, 1.0)
    assert run.window == (0.5, 1.0)
    for t in [run.state_t, run.input_t] + [t for t, _ in run.metrics.values()]:
        assert len(t) and t[0] >= 0.5 and t[-1] <= 1.0
    (ax, *_) = state_figure([run]).axes
    assert ax.get_xlim() == pytest.approx((0.5, 1.01))
    (whole,) = windowed(settling_log(tmp_path, 'whole'), 0.0)   # --from 0: all of it
    assert whole.window == (0.0, pytest.approx(1.99)) and len(whole.state_t) == 200
