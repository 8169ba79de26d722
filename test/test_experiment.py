"""Tests of the experiment tool (cli, run): exit status, output naming, end-to-end runs."""

import collections
import datetime
import os
import pathlib
import re
import signal
import subprocess
import time

from gradnmpc_ros import closed_loop, get_model, GradientNMPC
from gradnmpc_ros.experiment import Config, default_output, main
from gradnmpc_ros.logs.mcap_io import LogReader
from gradnmpc_ros.logs.plot import convergence_table
import numpy as np
import pytest
import ros_harness
from std_msgs.msg import Float64

REPO = pathlib.Path(__file__).resolve().parents[1]


def test_a_bad_option_value_exits_2(tmp_path, capsys):
    assert main([str(REPO / 'config' / 'unicycle.yaml'), '--tolerance', '0']) == 2
    assert '--tolerance must be a number > 0' in capsys.readouterr().err


def test_the_recording_goes_to_runs_or_the_output_option():
    when = datetime.datetime(2026, 1, 2, 3, 4, 5)
    assert default_output('config/unicycle.yaml', None, when) == pathlib.Path(
        'runs/unicycle-20260102-030405.mcap')
    assert default_output('c/x.yaml', 'out', when) == pathlib.Path('out/x-20260102-030405.mcap')
    assert default_output('c/x.yaml', 'out/y.mcap', when) == pathlib.Path('out/y.mcap')


def run_experiment(args, timeout=240, cwd=None, env=None):
    """Run the installed experiment executable in the isolated environment (plus ``env``)."""
    env = {**os.environ, **ros_harness.isolated_environ(), **(env or {})}
    return subprocess.run([str(ros_harness.executable('experiment'))] + args, env=env,
                          capture_output=True, text=True, timeout=timeout, check=False, cwd=cwd)


def test_experiment_end_to_end_converges_records_and_prints_its_summary(ros_env, tmp_path):
    config = ros_harness.package_prefix() / 'share' / 'gradnmpc_ros' / 'config' / 'unicycle.yaml'
    output = tmp_path / 'run.mcap'
    done = run_experiment([str(config), '--lockstep', '--output', str(output)])
    assert done.returncode == 0, done.stdout + done.stderr
    text = done.stdout
    for words in ('CONVERGED', 'unicycle', 'lockstep', 'horizon M        10', 'unconstrained',
                  'convergence      tick', 'final error', 'max |u|', 'p99', str(output)):
        assert words in text, f'{words!r} not in the summary:\n{text}'
    assert output.is_file() and output.stat().st_size > 0
    # Which backend computed the run: the controller's word, in the summary and in the log.
    backend = ros_harness.expected_backend()
    assert f'  backend          {backend}\n' in text, text
    assert LogReader(output).backends().get('/controller') == backend
    # The recorder missed no step: every per-tick topic holds one message per state, and the
    # logged run is the core's closed loop from the first tick on.
    counts = collections.Counter(topic for topic, *_ in LogReader(output).messages())
    ticks = counts['/state']
    assert ticks > 13
    for topic in ('/cmd', '/controller/state_error', '/controller/predicted_error'):
        assert counts[topic] in (ticks - 1, ticks), (topic, counts)
    model = get_model('unicycle')
    reference = closed_loop(model, GradientNMPC(model, 10, initial_sequence='random', seed=0),
                            (0.0, 5.0, 0.0), 50)
    assert convergence_table(output, 1e-3)[0].converged_tick == reference.converged_tick(1e-3)


def test_one_process_runs_the_same_lockstep_run(ros_env, tmp_path):
    # sim and controller in one fleet process, with their own names and topics: the run is
    # still the core's closed loop (convergence tick and final error of the summary).
    # GRADNMPC_BACKEND=numpy reaches the fleet's controller, which says so in the summary.
    done = run_experiment([str(_config('satellite')), '--lockstep', '--one-process',
                           '--no-record'], env={'GRADNMPC_BACKEND': 'numpy'})
    assert done.returncode == 0, done.stdout + done.stderr
    assert '  backend          numpy (GRADNMPC_BACKEND=numpy)\n' in done.stdout, done.stdout
    config = Config(_config('satellite'))
    ctrl = config.controller
    model = get_model('satellite', ts=ctrl['ts'])
    match = re.search(r'final error +(\S+) at t = \S+ s \((\d+) states seen\)', done.stdout)
    assert match, done.stdout
    reference = closed_loop(model, GradientNMPC(model, ctrl['horizon'], seed=ctrl['seed'],
                                                initial_sequence=ctrl['initial_sequence']),
                            config.sim['x0'], int(match.group(2)) - 1)
    assert _summary_convergence(done.stdout)[0] == reference.converged_tick(
        config.experiment['tolerance'])
    final = np.linalg.norm(reference.states[-1] - model.default_goal)
    assert float(match.group(1)) == pytest.approx(final, rel=1e-2)
    # The tick statistics are the whole run's: the controller's final report, taken after it
    # stopped (the run is over long before a periodic report would come).
    ticks = re.search(r'over (\d+) ticks', done.stdout)
    assert ticks and int(ticks.group(1)) in (int(match.group(2)) - 1, int(match.group(2))), \
        done.stdout


def test_one_process_with_a_recorder_is_refused(ros_env, tmp_path):
    done = run_experiment([str(_config()), '--lockstep', '--one-process',
                           '--output', str(tmp_path / 'run.mcap')])
    assert done.returncode == 2 and done.stdout == '' and done.stderr.count('\n') == 1
    assert '--no-record' in done.stderr and not (tmp_path / 'run.mcap').exists()


def test_experiment_exits_1_when_the_time_limit_comes_first(ros_env, tmp_path):
    # A shipped config by name, from a directory without config/ (as launch's config:=).
    done = run_experiment(['unicycle.yaml', '--lockstep', '--no-record', '--duration', '0.05'],
                          cwd=tmp_path)
    assert done.returncode == 1, done.stdout + done.stderr
    assert 'experiment unicycle.yaml: NOT CONVERGED (time limit 0.05 s reached)' in done.stdout


def test_a_config_name_that_is_neither_a_file_nor_shipped_lists_the_shipped_ones(
        ros_env, tmp_path):
    done = run_experiment(['unicyle.yaml', '--no-record'], cwd=tmp_path)
    assert done.returncode == 2 and done.stdout == ''
    assert done.stderr.count('\n') == 1 and 'Traceback' not in done.stderr
    assert done.stderr.startswith('experiment: unicyle.yaml: no such file, and no shipped '
                                  "config of that name; did you mean 'unicycle.yaml'?")
    for name in ('double_chain.yaml', 'grimm_disturbed.yaml', 'unicycle_constrained.yaml'):
        assert name in done.stderr


def _config(stem='unicycle'):
    return ros_harness.package_prefix() / 'share' / 'gradnmpc_ros' / 'config' / f'{stem}.yaml'


def _summary_convergence(text):
    match = re.search(r'convergence +tick (\d+), t = ([0-9.]+) s', text)
    assert match, text
    return int(match.group(1)), float(match.group(2))


@pytest.mark.slow
def test_experiment_in_real_time_logs_the_run_from_x0_on_the_summary_time_line(
        ros_env, tmp_path):
    output = tmp_path / 'run.mcap'
    done = run_experiment([str(_config()), '--realtime', '--output', str(output)])
    assert done.returncode == 0, done.stdout + done.stderr
    assert 'real time' in done.stdout
    tick, seconds = _summary_convergence(done.stdout)
    log = LogReader(output)
    states = [m.msg for m in log.messages(['/state'])]
    # The log starts at the run's start: state 0 is x0 (no reset inside the log) ...
    assert list(states[0].position) == [0.0, 5.0, 0.0]
    errors = [m.msg.data for m in log.messages(['/controller/state_error'])]
    assert errors[0] == pytest.approx(5.0), (errors[:5], len(errors), len(states), done.stdout)
    # ... and plot's convergence table names the tick and time the summary named.
    (row,) = convergence_table(output, 0.01)
    assert (row.converged_tick, round(row.converged_time, 2)) == (tick, seconds), done.stdout


def test_lockstep_summary_and_plot_agree_on_tick_and_time(ros_env, tmp_path):
    output = tmp_path / 'run.mcap'
    done = run_experiment([str(_config()), '--lockstep', '--output', str(output),
                           '--tolerance', '1e-3'])
    assert done.returncode == 0, done.stdout + done.stderr
    (row,) = convergence_table(output, 1e-3)
    assert (row.converged_tick, round(row.converged_time, 2)) == \
        _summary_convergence(done.stdout)


def _children(pid):
    """Return the pids whose parent is ``pid``."""
    found = []
    for entry in pathlib.Path('/proc').iterdir():
        try:
            fields = (entry / 'stat').read_text().rsplit(')', 1)[1].split()
        except (OSError, IndexError):
            continue
        if int(fields[1]) == pid:
            found.append(int(entry.name))
    return found


@pytest.mark.slow
def test_ctrl_c_stops_every_child_within_2_s_and_exits_130(probe, tmp_path):
    env = dict(os.environ)
    env.update(ros_harness.isolated_environ())
    output = tmp_path / 'run.mcap'
    proc = subprocess.Popen([str(ros_harness.executable('experiment')), str(_config()),
                             '--realtime', '--duration', '60', '--tolerance', '1e-30',
                             '--output', str(output), '--domain', env['ROS_DOMAIN_ID']],
                            env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)

    # The run has begun once the controller has a state error: the simulator publishes its first
    # state only when its three readers (controller, watcher, recorder) match, so from then on
    # the log cannot stay empty. (A reader of `state` here could stand in for the recorder.)
    errors = probe.collect('/controller/state_error', Float64)

    def running():
        # an experiment that ended early fails the wait at once, with what it printed
        assert proc.poll() is None, proc.communicate()[0]
        return len(errors) > 0 and probe.node.count_publishers('/cmd') >= 1

    try:
        probe.wait_for(running, 60, 'the run')
        children = _children(proc.pid)
        assert len(children) == 3, children
        started = time.monotonic()
        os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in the terminal does
        text, _ = proc.communicate(timeout=30)
        took = time.monotonic() - started
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, text
    assert 'INTERRUPTED' in text and 'NOT CONVERGED' not in text, text
    assert took < 2.5, f'{took:.2f} s to stop'
    assert all(ros_harness.process_gone(pid) for pid in children)
    assert LogReader(output, allow_truncated=True).message_count > 0


def test_an_existing_output_is_refused_before_anything_starts(ros_env, tmp_path):
    output = tmp_path / 'run.mcap'
    output.write_bytes(b'keep me')
    started = time.monotonic()
    done = run_experiment([str(_config()), '--output', str(output)])
    assert done.returncode == 2, done.stdout + done.stderr
    assert f'{output} exists already (--overwrite replaces it)' in done.stderr
    assert output.read_bytes() == b'keep me' and done.stdout == ''
    assert time.monotonic() - started < 20
    done = run_experiment([str(_config()), '--lockstep', '--output', str(output),
                           '--overwrite'])
    assert done.returncode == 0, done.stdout + done.stderr
    assert LogReader(output).message_count > 0


def _domain(text):
    """Return the ROS_DOMAIN_ID an experiment said it runs on."""
    match = re.search(r'^experiment: running on ROS_DOMAIN_ID (\d+) \(private', text, re.M)
    assert match, text
    return int(match.group(1))


def _is_the_core_run(output, stem, text):
    """Assert that the log at ``output`` is the config's own closed loop, whole, and say so."""
    config = Config(_config(stem))
    ctrl = config.controller
    model = get_model(stem, ts=ctrl['ts'])
    counts = collections.Counter(topic for topic, *_ in LogReader(output).messages())
    states = [list(m.msg.position) for m in LogReader(output).messages(['/state'])]
    assert states[0] == list(config.sim['x0']), text
    assert all(len(x) == model.state_dim for x in states), text
    assert counts['/cmd'] in (len(states) - 1, len(states)), (counts, text)
    reference = closed_loop(model, GradientNMPC(model, ctrl['horizon'], seed=ctrl['seed'],
                                                initial_sequence=ctrl['initial_sequence']),
                            config.sim['x0'], len(states) + 5)
    tolerance = config.experiment['tolerance']
    assert convergence_table(output, tolerance)[0].converged_tick == reference.converged_tick(
        tolerance), text


def _start_experiment(args):
    env = dict(os.environ)
    env.update(ros_harness.isolated_environ())
    return subprocess.Popen([str(ros_harness.executable('experiment'))] + args, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)


def test_two_experiments_at_once_on_one_domain_both_finish_correctly(ros_env, tmp_path):
    # Each holds a private domain of its own: neither watches, records or drives the other's
    # nodes (they used to: one crashed on the other's 5-value states, the other diverged).
    stems = ('unicycle', 'satellite')
    runs = [_start_experiment([str(_config(stem)), '--lockstep',
                               '--output', str(tmp_path / f'{stem}.mcap')]) for stem in stems]
    try:
        texts = [proc.communicate(timeout=300)[0] for proc in runs]
    finally:
        for proc in runs:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
    for proc, text in zip(runs, texts):
        assert proc.returncode == 0 and 'CONVERGED' in text, text
    assert _domain(texts[0]) != _domain(texts[1]), texts
    for stem, text in zip(stems, texts):
        _is_the_core_run(tmp_path / f'{stem}.mcap', stem, text)


def test_an_experiment_beside_a_stray_sim_and_controller(ros_env, tmp_path):
    # A double chain left running on the user's domain, in real time: the experiment runs on
    # a private domain and records its own unicycle; asked to share the domain, it refuses.
    chain = str(_config('double_chain'))
    with ros_harness.NodeProcess('sim', ros_args=['--params-file', chain]) as sim, \
            ros_harness.NodeProcess('controller', ros_args=['--params-file', chain]):
        probe_text = ''
        deadline = time.monotonic() + 60
        while 'double_chain' not in probe_text and time.monotonic() < deadline:
            time.sleep(0.2)
            probe_text = sim.output()
        assert 'double_chain' in probe_text, probe_text
        output = tmp_path / 'run.mcap'
        done = run_experiment([str(_config()), '--lockstep', '--output', str(output)])
        assert done.returncode == 0, done.stdout + done.stderr
        _is_the_core_run(output, 'unicycle', done.stdout)
        shared = run_experiment([str(_config()), '--lockstep', '--no-record', '--domain',
                                 ros_harness.isolated_environ()['ROS_DOMAIN_ID']])
    assert shared.returncode == 2, shared.stdout + shared.stderr
    assert re.search(r'REFUSED \(another node publishes /(state|cmd) on this domain',
                     shared.stdout), shared.stdout
    assert 'CONVERGED' not in shared.stdout.replace('NOT CONVERGED', '')
