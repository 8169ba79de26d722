"""Tests of gradnmpc_ros.logs.whatif: a new controller on the recorded states, beside them."""

import os
import re
import time

from gradnmpc_ros import get_model, GradientNMPC
from gradnmpc_ros.logs.mcap_io import LogReader
import numpy as np
import pytest
from replay_samples import (  # noqa: F401 - ament_prefix: autouse
    ament_prefix, log_with_changes, START, whatif_log)
from ros_harness import NodeProcess


def test_whatif_answers_every_recorded_state_once_on_the_original_time_line(ros_env, tmp_path):
    # States 2 ms apart, as a lockstep run records them: faster than the what-if controller's
    # first ticks, so its input must queue them, not drop them.
    path = tmp_path / 'run.mcap'
    whatif_log(path, spacing=2_000_000)
    out = tmp_path / 'whatif.mcap'
    started = time.monotonic()
    with NodeProcess('replay', args=[path, '--what-if', '-o', out, '--set', 'horizon:=5',
                                     'u_max:=[0.1, 0.1]']) as rep:
        assert rep.wait(90) == 0, rep.output()
    took = time.monotonic() - started
    assert 'not matched' not in rep.output()
    assert '150 states of /state replayed, 150 what-if commands' in rep.output()
    log = LogReader(out)
    assert log.channels['/state'].message_count == 150
    assert log.channels['/odom'].message_count == 150
    assert log.channels['/cmd'].message_count == 150
    states = list(log.messages(['/state']))
    commands = list(log.messages(['/whatif/cmd']))
    # One answer per state: a controller that never got a state (input remapped to nowhere)
    # would publish nothing in tick_on_state mode.
    assert len(commands) == 150
    # The answers act on the states: saturated by the new u_max and not u_d = 0.
    assert all(abs(u) <= 0.1 + 1e-12 for m in commands for u in m.msg.data)
    assert max(abs(u) for m in commands for u in m.msg.data) > 0.05
    errors = [m.msg.data for m in log.messages(['/whatif/controller/state_error'])]
    assert errors[0] == pytest.approx(np.linalg.norm([5.0, 1.0, 0.1]))
    # Each answer is dated on the original time line, after its state and within a second
    # (wall-clock stamps would be decades off).
    for state, command in zip(states, commands):
        assert 0 <= command.log_time_ns - state.log_time_ns < 1_000_000_000, \
            (state.log_time_ns, command.log_time_ns)
    params = log.parameters()['/whatif/controller']
    assert params['horizon'] == 5 and params['u_max'] == [0.1, 0.1]
    # Each answer is the core's: the recorded parameters with the --set overrides (the rest
    # the defaults), stepped on the recorded states in their order; a state dropped or
    # answered twice, or an override not applied, changes every later command.
    core = GradientNMPC(get_model('unicycle', ts=0.01), 5, u_max=[0.1, 0.1],
                        initial_sequence='zeros', seed=0, reseed='auto')
    for k, (state, command) in enumerate(zip(states, commands)):
        np.testing.assert_allclose(command.msg.data, core.step(state.msg.position), rtol=0,
                                   atol=1e-9, err_msg=f'what-if command {k}')
    assert took < 25, f'{took:.1f} s (the old what-if waited 30 s for /odom)'


@pytest.mark.parametrize('option, message', [
    (['horizn:=5'], r'--set horizn: not a controller parameter \(parameters: .*horizon'),
    (['horizon:=0'], r'horizon'),
    (['u_max:=[0.1]'], r'u_max'),
    (['u_max:=0.3'], r'--set u_max: must be of type double_array: .*\(got double 0\.3\)$'),
])
def test_whatif_refuses_a_bad_set_in_one_line_and_leaves_no_file(
        ros_env, tmp_path, option, message):
    path = tmp_path / 'run.mcap'
    whatif_log(path, count=5)
    out = tmp_path / 'whatif.mcap'
    with NodeProcess('replay', args=[path, '--what-if', '-o', out, '--set', *option]) as rep:
        assert rep.wait(30) == 2
    lines = [line for line in rep.output().splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith('replay: error: '), rep.output()
    assert re.search(message, lines[0]), lines[0]
    assert not out.exists()


@pytest.mark.parametrize('item, value', [
    ('u_max:=0.3', 0.3), ('goal:=1', 1), ('horizon:=[5]', [5]), ('h0:=true', True),
    ('refinement:=[newton]', ['newton']),
])
def test_a_set_of_the_wrong_kind_is_refused_in_the_words_the_nodes_use(item, value):
    # the controller refuses `-p u_max:=0.3` (a scalar for an array) with this line, exit 2;
    # --set is not more lenient: no scalar is wrapped into a list
    from gradnmpc_ros.logs import whatif
    from gradnmpc_ros.ros.params import CONTROLLER_PARAMS
    name = item.partition(':=')[0]
    with pytest.raises(whatif.ReplayError) as refused:
        whatif.set_overrides([item])
    assert str(refused.value) == f'--set {CONTROLLER_PARAMS[name].refusal(value)}'
    assert 'must be of type' in str(refused.value)


def test_a_set_of_the_right_kind_is_taken_as_the_tables_type():
    from gradnmpc_ros.logs import whatif
    assert whatif.set_overrides(['u_max:=[0.3, 1]', 'ts:=1', 'goal:=[]']) == {
        'u_max': [0.3, 1.0], 'ts': 1.0, 'goal': []}


def test_a_log_naming_an_import_string_is_not_imported(ros_env, tmp_path, monkeypatch):
    # A crafted log names a module of its choosing as the model: it must never be imported.
    marker = tmp_path / 'imported'
    (tmp_path / 'evil_model.py').write_text(
        f'import pathlib\npathlib.Path({str(marker)!r}).write_text("ran")\n'
        'def make(**kw):\n    raise SystemExit(3)\n')
    path = tmp_path / 'run.mcap'
    whatif_log(path, model='evil_model:make', count=5)
    out = tmp_path / 'whatif.mcap'
    with NodeProcess('replay', args=[path, '--what-if', '-o', out],
                     env={'PYTHONPATH': f'{tmp_path}:{os.environ.get("PYTHONPATH", "")}'}) \
            as rep:
        assert rep.wait(30) == 2
    assert "the log names model 'evil_model:make', which is not built in" in rep.output()
    assert '--set model:=evil_model:make' in rep.output()
    assert not marker.exists() and not out.exists()
    # plot reads the same log (its goal falls back to 0) without importing the module either
    from gradnmpc_ros.logs import plot
    monkeypatch.syspath_prepend(str(tmp_path))
    (run,) = plot.load_runs(path)
    assert run.goal is None and not marker.exists()


def test_whatif_applies_each_recorded_parameter_change_at_its_log_time(ros_env, tmp_path):
    path = tmp_path / 'run.mcap'
    changes = log_with_changes(path)
    out = tmp_path / 'whatif.mcap'
    with NodeProcess('replay', args=[path, '--what-if', '-o', out]) as rep:
        assert rep.wait(90) == 0, rep.output()
    assert '150 what-if commands, 2 recorded parameter change(s) applied' in rep.output()
    log = LogReader(out)
    states = list(log.messages(['/state']))
    commands = list(log.messages(['/whatif/cmd']))
    assert len(commands) == 150
    # Each answer is the core's, reconfigured at the tick of each recorded change: horizon 10
    # up to state 49 and 5 from state 50 on, unconstrained up to state 99 and within 0.3 after.
    # Applied at the start (the last recorded parameters for the whole run), every command
    # from the first differs.
    core = GradientNMPC(get_model('unicycle', ts=0.01), 10, u_max=None,
                        initial_sequence='zeros', seed=0, reseed='auto')
    for k, (state, command) in enumerate(zip(states, commands)):
        if k in changes and k > 0:
            u_max = changes[k]['u_max']
            core.configure(horizon=changes[k]['horizon'], u_max=np.array(u_max) if u_max else None)
        np.testing.assert_allclose(command.msg.data, core.step(state.msg.position), rtol=0,
                                   atol=1e-9, err_msg=f'what-if command {k}')
    assert max(abs(u) for m in commands[:100] for u in m.msg.data) > 1.0
    # What the controller published says the same: M + 1 predicted states of 3 each, M = 10
    # for at most the first 50 answers, then 5 (the recorder may miss the first few).
    horizons = [len(m.msg.data) // 3 - 1 for m in sorted(
        log.messages(['/whatif/controller/predicted_states']), key=lambda m: m.log_time_ns)]
    tens = horizons.count(10)
    assert 0 < tens <= 50 and horizons == [10] * tens + [5] * (len(horizons) - tens), horizons
    assert len(horizons) - tens >= 100, horizons
    change = START + 50 * 10_000_000 - 5_000_000
    # The new log's parameter records: the what-if controller's at the start and at each change.
    history = [(stamp, p['horizon'], p['u_max']) for stamp, node, p in log.parameter_history()
               if node == '/whatif/controller']
    assert history == [(START, 10, []), (change, 5, []),
                       (START + 100 * 10_000_000 - 5_000_000, 5, [0.3, 0.3])]


def test_a_set_parameter_holds_over_the_recorded_changes(ros_env, tmp_path):
    path = tmp_path / 'run.mcap'
    log_with_changes(path, count=60)
    out = tmp_path / 'whatif.mcap'
    with NodeProcess('replay', args=[path, '--what-if', '-o', out, '--set', 'horizon:=20']) \
            as rep:
        assert rep.wait(90) == 0, rep.output()
    # the horizon changes are the user's --set; the u_max change (after state 60) never comes
    assert '60 what-if commands' in rep.output() and 'applied' not in rep.output()
    predicted = {len(m.msg.data) // 3 - 1
                 for m in LogReader(out).messages(['/whatif/controller/predicted_states'])}
    assert predicted == {20}
