"""Tests of gradnmpc_ros.logs.runs: what a log holds for plot, on the run's time line."""

from gradnmpc_ros.logs.figures import make_figures
from gradnmpc_ros.logs.mcap_io import LogWriter
from gradnmpc_ros.logs.runs import distinct, load_runs
import numpy as np
from plot_samples import (  # noqa: F401 - ament_prefix: autouse
    ament_prefix, run_data, START, two_run_logs, write_run)
import pytest

two_runs = pytest.fixture(name='two_runs')(two_run_logs)


def test_load_run_reads_what_was_recorded(two_runs):
    (path, data), _ = two_runs
    (run,) = load_runs(path)
    assert run.name == 'constrained' and run.state_names == ('x', 'y', 'theta')
    np.testing.assert_array_equal(run.states, data['states'])
    np.testing.assert_array_equal(run.inputs, data['inputs'])
    np.testing.assert_allclose(run.state_t, np.arange(50) * 0.01)
    np.testing.assert_array_equal(run.metrics['predicted_error'][1], data['predicted_error'])
    np.testing.assert_array_equal(run.u_max, [0.3, 0.3])


def test_a_lockstep_log_is_drawn_on_the_simulated_time_line(tmp_path):
    data = run_data()
    (run,) = load_runs(write_run(tmp_path / 'fast.mcap', data, lockstep=True))
    np.testing.assert_allclose(run.state_t, np.arange(50) * 0.01)
    np.testing.assert_allclose(run.input_t, run.state_t)
    np.testing.assert_allclose(run.metrics['predicted_error'][0], run.state_t)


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
    runs = load_runs(merged)
    assert [r.name for r in runs] == ['merged', 'merged (what-if)']
    np.testing.assert_array_equal(runs[1].states, 3.0 * data['states'])
    # The original log next to its what-if log: the original run is drawn once, not twice.
    overlay = load_runs(path) + runs
    assert [r.name for r in distinct(overlay)] == ['whatif', 'merged (what-if)']
    figures = make_figures(overlay)
    assert sorted(x.get_label() for x in figures['errors'].axes[0].lines) == [
        'merged (what-if): actual', 'merged (what-if): predicted', 'whatif: actual',
        'whatif: predicted']
    assert len(figures['states'].axes[0].lines) == 2
