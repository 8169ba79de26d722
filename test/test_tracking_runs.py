"""Tracking runs end to end (issue 20): `experiment` sends the reference, `record`, `plot`."""

import collections
import pathlib
import re

from gradnmpc_ros import closed_loop, GradientNMPC
from gradnmpc_ros.core.tracks import first_lap_end, tracking_error
from gradnmpc_ros.experiment import Config
from gradnmpc_ros.experiment.track import message
from gradnmpc_ros.logs.figures import make_figures
from gradnmpc_ros.logs.mcap_io import LogReader
from gradnmpc_ros.logs.runs import load_runs
import numpy as np
import pytest
from replay_samples import ament_prefix  # noqa: F401 - autouse: the venv's interfaces
from ros_harness import NodeProcess
from test_experiment import run_experiment
import yaml

TRACKING = pathlib.Path(__file__).resolve().parents[1] / 'config' / 'tracking'


def core_run(config, ticks, reference):
    """Return the core's closed loop of a config's controller following ``reference``."""
    ctrl = config.controller
    controller = GradientNMPC(config.model, ctrl['horizon'], u_max=list(ctrl['u_max']) or None,
                              initial_sequence=ctrl['initial_sequence'], seed=ctrl['seed'])
    return closed_loop(config.model, controller, config.sim['x0'], ticks, reference=reference)


def logged_states(path):
    """Return the states of a log by tick (state 0 may be offered twice: kept once)."""
    seen = {}
    for item in LogReader(path).messages(['/state']):
        stamp = item.msg.header.stamp.sec * 10**9 + item.msg.header.stamp.nanosec
        seen.setdefault(stamp, list(item.msg.position))
    return np.array([seen[k] for k in sorted(seen)])


@pytest.fixture(scope='module')
def figure8_run(ros_env, tmp_path_factory):
    """Run the shipped figure-8 for 1.5 s of lockstep, recorded; return (config, log, done)."""
    output = tmp_path_factory.mktemp('figure8') / 'run.mcap'
    path = TRACKING / 'unicycle_figure8.yaml'
    done = run_experiment([str(path), '--lockstep', '--duration', '1.5', '--output',
                           str(output)])
    return Config(path), output, done


def test_a_lockstep_figure8_run_is_the_core_closed_loop_on_the_config_reference(figure8_run):
    # The experiment sends the figure-8 on plan, unstamped, timed by the controller at
    # path_speed: the very reference of the config, so the run is closed_loop(reference=
    # reference_from_config(...)) state for state, with its tracking errors.
    config, output, done = figure8_run
    assert done.returncode == 1, done.stdout + done.stderr        # the time limit came first
    assert 'NOT CONVERGED (time limit 1.5 s reached)' in done.stdout, done.stdout
    assert ('reference        4001 points over 25.61 s: 4001 poses on plan, unstamped, timed '
            'at path_speed 0.5 m/s') in done.stdout.replace('\n', ' '), done.stdout
    assert 'tracking error   - (no state after the first lap)' in done.stdout, done.stdout
    states = logged_states(output)
    assert len(states) > 140, done.stdout
    run = core_run(config, len(states), config.reference)
    np.testing.assert_array_equal(states, run.states[:len(states)])
    log = LogReader(output)
    plans = [m.msg for m in log.messages(['/plan'])]
    assert len(plans) >= 1 and len(plans[0].poses) == 4001
    errors = [m.msg.data for m in log.messages(['/controller/tracking_error'])]
    assert len(errors) >= len(states) - 2
    np.testing.assert_array_equal(errors, run.state_error[:len(errors)])


def test_plot_draws_the_figure8_reference_beside_the_path_and_its_tracking_error(figure8_run):
    config, output, _ = figure8_run
    run, = load_runs(output)
    figures = make_figures([run])
    path = figures['path'].axes[0]
    reference = [line for line in path.lines if line.get_label() == 'reference']
    assert len(reference) == 1
    np.testing.assert_array_equal(reference[0].get_xydata(), _plan_xy(output))
    tracking = figures['tracking'].axes[0]
    t, values = tracking.lines[0].get_data()
    assert len(values) >= len(run.state_t) - 2
    np.testing.assert_array_equal(values, run.metrics['tracking_error'][1])


def _plan_xy(output):
    plan, = [m.msg for m in LogReader(output).messages(['/plan'])][:1]
    return np.array([[p.pose.position.x, p.pose.position.y] for p in plan.poses])


def short_sinusoid(tmp_path):
    """Write the double chain's sinusoid config cut to one period of 1 s; return its path."""
    data = yaml.safe_load((TRACKING / 'double_chain_sinusoid.yaml').read_text())
    data['reference']['ros__parameters'].update(duration=1.0, frequency=1.0)
    data['experiment']['ros__parameters']['max_time'] = 4.0
    path = tmp_path / 'sinusoid.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.fixture(scope='module')
def sinusoid_run(ros_env, tmp_path_factory):
    """Run the double chain's short sinusoid in lockstep, recorded; return (path, log, done)."""
    folder = tmp_path_factory.mktemp('sinusoid')
    path = short_sinusoid(folder)
    output = folder / 'run.mcap'
    return path, output, run_experiment([str(path), '--lockstep', '--output', str(output)])


def printed(value):
    """Return the ways the summary can print ``value`` (3 digits, to its last bits' rounding)."""
    return {f'{v:.3g}' for v in (value * (1 - 1e-12), value, value * (1 + 1e-12))}


def test_a_lockstep_trajectory_run_is_the_core_closed_loop_and_its_summary_says_how_well(
        sinusoid_run):
    # Any model but the unicycle: the reference's states on `reference` (no feedforward), so
    # the run is closed_loop on those states; it stops at the end plus settle_time, and the
    # summary's RMS and max after the first period are the core run's.
    path, output, done = sinusoid_run
    assert done.returncode == 0, done.stdout + done.stderr
    config = Config(path)
    sent = message(config, config.reference_section)
    assert sent.topic == 'reference' and sent.reference.inputs is None
    states = logged_states(output)
    run = core_run(config, len(states) - 1, sent.reference)
    np.testing.assert_array_equal(states, run.states)
    stop = float(re.search(r'final error +\S+ at t = (\S+) s', done.stdout).group(1))
    assert stop >= sent.reference.end_time + config.experiment['settle_time'] - 1e-9
    errors = tracking_error(config.model, run.states, run.reference)
    window = errors[run.times >= first_lap_end(sent.reference, config.reference_section) - 1e-9]
    match = re.search(r'tracking error   RMS (\S+), max (\S+) after the first lap '
                      r'\(\|x - r\(t\)\| from t = 1.00 s, (\d+) states\)', done.stdout)
    assert match, done.stdout
    assert int(match.group(3)) == len(window)
    # as the summary prints them (3 digits), the core's figures computed here in any order
    assert match.group(1) in printed(np.sqrt(np.mean(window ** 2))), match.group(1)
    assert match.group(2) in printed(window.max()), match.group(2)
    # recorded by default: the trajectory and the tracking error; plot draws each state
    # against time beside its reference
    counts = collections.Counter(topic for topic, *_ in LogReader(output).messages())
    assert counts['/reference'] >= 1 and counts['/controller/tracking_error'] >= len(states) - 2
    run_log, = load_runs(output)
    states_fig = make_figures([run_log])['states']
    for i, ax in enumerate(states_fig.axes[:config.model.state_dim]):
        reference = [line for line in ax.lines if line.get_label() == 'reference']
        assert len(reference) == 1, i
        t, v = reference[0].get_data()
        np.testing.assert_allclose(v, sent.reference.states[:, i], rtol=0, atol=1e-12)
        np.testing.assert_allclose(t, sent.reference.times, rtol=0, atol=1e-6)


def test_whatif_of_a_tracking_log_replays_its_reference_and_answers_as_the_run_did(
        sinusoid_run, tmp_path):
    # The what-if controller is sent the recorded reference before the first state, as the
    # run's was: with the recorded parameters it answers each state with the run's command.
    _, output, done = sinusoid_run
    assert done.returncode == 0, done.stdout
    out = tmp_path / 'whatif.mcap'
    with NodeProcess('replay', args=[output, '--what-if', '-o', out]) as rep:
        assert rep.wait(90) == 0, rep.output()
    log = LogReader(out)
    assert log.channels['/whatif/controller/tracking_error'].message_count > 100
    original = [list(m.msg.data) for m in log.messages(['/cmd'])]
    answers = [list(m.msg.data) for m in log.messages(['/whatif/cmd'])]
    assert len(answers) >= len(original) - 1 > 100
    assert answers[:len(original)] == original[:len(answers)]
