"""Tests of the replay node (``replay``): messages, timing, remap, /clock, bad logs, what-if."""

import itertools
import os
from pathlib import Path
import re
import sys
import time

from gradnmpc_ros import get_model, GradientNMPC
from gradnmpc_ros.logs import replay_node
from gradnmpc_ros.logs.mcap_io import LogReader, LogWriter, MAGIC, QosProfile
from mcap.reader import make_reader
import numpy as np
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_harness import NodeProcess
from rosbags.typesys import get_typestore, Stores
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types
REPO = Path(__file__).resolve().parents[1]
START = 1_700_000_000_000_000_000
SPACING = 20_000_000
_namespaces = itertools.count()


@pytest.fixture(autouse=True)
def _ament_prefix(monkeypatch):
    """Point the ament index at the venv, where the interface packages are installed."""
    prefixes = os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
    if sys.prefix not in prefixes:
        monkeypatch.setenv('AMENT_PREFIX_PATH', os.pathsep.join([sys.prefix] + prefixes))


@pytest.fixture
def ns():
    """Return a namespace of this test's own."""
    return f'/rep{next(_namespaces)}'


def _state(i, names=('x', 'y', 'theta')):
    header = T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](sec=i, nanosec=0),
                                      frame_id='')
    msg = T['sensor_msgs/msg/JointState'](
        header=header, name=list(names),
        position=np.array([5.0 - 0.01 * i, 1.0, 0.1][:len(names)]),
        velocity=np.zeros(0), effort=np.zeros(0))
    return bytes(STORE.serialize_cdr(msg, 'sensor_msgs/msg/JointState'))


def _float(value):
    return bytes(STORE.serialize_cdr(T['std_msgs/msg/Float64'](data=float(value)),
                                     'std_msgs/msg/Float64'))


def make_log(path, ns, count=50, spacing=SPACING, jitter=False):
    """Write ``count`` states and errors on ``ns`` topics, ``spacing`` ns apart (+-15 ms)."""
    rng = np.random.default_rng(0)
    times = START + np.cumsum([0] + [spacing + (int(rng.integers(-15, 16)) * 1_000_000
                                                if jitter else 0) for _ in range(count - 1)])
    with LogWriter(path) as writer:
        writer.add_parameters('/controller', {'model': 'unicycle', 'horizon': 10,
                                              'u_max': [0.3, 0.3], 'ts': 0.01}, START)
        writer.add_channel(f'{ns}/state', 'sensor_msgs/msg/JointState', [QosProfile()])
        writer.add_channel(f'{ns}/controller/predicted_error', 'std_msgs/msg/Float64',
                           [QosProfile(reliability='best_effort', depth=1)])
        writer.add_channel('/clock', 'rosgraph_msgs/msg/Clock', [QosProfile()])
        for i, stamp in enumerate(times.tolist()):
            writer.write(f'{ns}/state', stamp, _state(i))
            writer.write(f'{ns}/controller/predicted_error', stamp + 1000, _float(0.9 ** i))
    return [int(t) for t in times]


def _timed(probe, topic, msg_type, qos=10):
    """Subscribe and return a list of (receive time [s], message): the middleware's stamp."""
    got = []
    probe.node.create_subscription(
        msg_type, topic, lambda m, info: got.append((info['received_timestamp'] * 1e-9, m)),
        qos)
    return got


def test_remap_parsing_and_qos_follow_the_recording():
    assert replay_node.parse_remaps(['/a:=/b', 'c:=d']) == {'/a': '/b', 'c': 'd'}
    with pytest.raises(replay_node.ReplayError, match='from:=to'):
        replay_node.parse_remaps(['/a=/b'])
    qos = replay_node.replay_qos([QosProfile(reliability='best_effort', depth=1,
                                             durability='transient_local')])
    assert (qos.reliability.name, qos.durability.name, qos.depth) == \
        ('BEST_EFFORT', 'TRANSIENT_LOCAL', 1)
    unknown = replay_node.replay_qos([QosProfile(history='unknown', depth=0)])
    assert (unknown.reliability.name, unknown.depth) == ('RELIABLE', replay_node.REPLAY_DEPTH)
    volatile = replay_node.replay_qos([QosProfile(depth=10)])
    assert (volatile.durability.name, volatile.depth) == ('VOLATILE', replay_node.REPLAY_DEPTH)


@pytest.mark.parametrize('rate', [1.0, 2.0])
def test_replay_reproduces_the_messages_and_their_spacing(probe, tmp_path, ns, rate):
    path = tmp_path / 'run.mcap'
    times = make_log(path, ns, jitter=True)
    states = _timed(probe, f'{ns}/state', JointState, 1000)
    # Recorded as offered best effort: a reliable subscriber would not match the replay.
    errors = _timed(probe, f'{ns}/controller/predicted_error', Float64,
                    QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT))
    # The subscribers run before the replay starts: it reaches them with no option.
    probe.wait_for(lambda: probe.node.count_subscribers(f'{ns}/state') >= 1, 10, 'the probe')
    with NodeProcess('replay', args=[path, '--rate', rate, '--topics', f'{ns}/state',
                                     f'{ns}/controller/predicted_error']) as rep:
        assert rep.wait(60) == 0
        try:
            probe.wait_for(lambda: len(states) == 50 and len(errors) >= 45, 10,
                           '50 replayed states')
        except AssertionError as exc:
            stamps = [m.header.stamp.sec for _t, m in states]
            raise AssertionError(f'{exc} (got {stamps}): {rep.output()}') from None
    assert [list(m.position) for _t, m in states] == \
        [[5.0 - 0.01 * i, 1.0, 0.1] for i in range(50)]
    assert [m.header.stamp.sec for _t, m in states] == list(range(50))
    assert [m.data for _t, m in errors] == [0.9 ** i for i in range(50)][:len(errors)]
    got = np.diff([t for t, _m in states])
    want = np.diff(times) * 1e-9 / rate
    # The recorded spacing (5-35 ms) is reproduced interval by interval, not only on average:
    # a replay at the mean rate would be uncorrelated with it (and off by 7.5 ms / rate in
    # the median).
    assert np.corrcoef(got, want)[0, 1] > 0.6, (got, want)
    assert np.median(np.abs(got - want)) < 0.004, (got, want)
    assert abs(got.sum() - want.sum()) < 0.1 * want.sum() + 0.02


def test_replay_remaps_and_publishes_the_log_time_on_clock(probe, tmp_path, ns):
    path = tmp_path / 'run.mcap'
    times = make_log(path, ns, count=20)
    moved = probe.collect(f'{ns}/old/state', JointState)
    clock = probe.collect('/clock', Clock)
    with NodeProcess('replay', args=[path, '--topics', f'{ns}/state', '/clock', '--clock',
                                     '--remap', f'{ns}/state:={ns}/old/state',
                                     '--wait-for-subscribers', 20, '--rate', 4]) as rep:
        assert rep.wait(60) == 0
        probe.wait_for(lambda: len(moved) == 20 and len(clock) == 40, 10, 'remapped states')
    stamps = [c.clock.sec * 1_000_000_000 + c.clock.nanosec for c in clock]
    # /clock follows the log time of every message (the recorded /clock is not replayed).
    assert stamps == sorted(times + [t + 1000 for t in times])


def test_start_offset_skips_the_beginning(probe, tmp_path, ns):
    path = tmp_path / 'run.mcap'
    make_log(path, ns, count=50)
    states = probe.collect(f'{ns}/state', JointState)
    with NodeProcess('replay', args=[path, '--topics', f'{ns}/state', '--start-offset', 0.5,
                                     '--wait-for-subscribers', 20, '--rate', 4]) as rep:
        assert rep.wait(30) == 0
        probe.wait_for(lambda: len(states) == 25, 10, 'the last 25 states')
    assert [m.header.stamp.sec for m in states] == list(range(25, 50))


def _file(tmp_path, data):
    path = tmp_path / 'given.mcap'
    path.write_bytes(data)
    return path


def _full_log(tmp_path):
    """Write 100 states in small chunks; return the path."""
    source = tmp_path / 'full.mcap'
    with LogWriter(source, chunk_size=1024) as writer:
        writer.add_channel('/state', 'sensor_msgs/msg/JointState')
        for i in range(100):
            writer.write('/state', START + i * SPACING, _state(i))
    return source


def _cut(tmp_path):
    data = _full_log(tmp_path).read_bytes()
    return _file(tmp_path, data[:len(data) // 2])


def _corrupt(tmp_path):
    source = _full_log(tmp_path)
    data = bytearray(source.read_bytes())
    with open(source, 'rb') as handle:
        chunk = make_reader(handle).get_summary().chunk_indexes[2]
    data[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= 0x55
    return _file(tmp_path, bytes(data))


BAD = [
    ('missing', lambda p: p / 'missing.mcap', 'no such file'),
    ('empty', lambda p: _file(p, b''), 'empty'),
    ('not mcap', lambda p: _file(p, b'#!/bin/sh\necho hi\n'), 'not an MCAP'),
    ('magic only', lambda p: _file(p, MAGIC), 'header'),
    ('truncated', _cut, 'no MCAP footer.*--allow-truncated'),
    ('corrupt', _corrupt, 'corrupt record'),
]


@pytest.mark.parametrize('case, make, message', BAD, ids=[b[0] for b in BAD])
def test_bad_log_is_one_error_line_and_exit_2(ros_env, tmp_path, case, make, message):
    path = make(tmp_path)
    with NodeProcess('replay', args=[path]) as rep:
        assert rep.wait(30) == 2
    lines = [line for line in rep.output().splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith('replay: error: '), lines
    assert str(path) in lines[0] and re.search(message, lines[0]), lines[0]


def test_truncated_log_replays_its_complete_chunks_when_allowed(probe, tmp_path):
    path = _cut(tmp_path)
    expected = LogReader(path, allow_truncated=True).message_count
    assert 0 < expected < 100
    states = probe.collect('/state', JointState)
    # Looping, so that a first pass whose start the subscriber's side of the DDS match missed
    # is completed by the next one: every readable state arrives, and no other.
    with NodeProcess('replay', args=[path, '--allow-truncated', '--rate', 4, '--loop',
                                     '--wait-for-subscribers', 20]) as rep:
        probe.wait_for(lambda: len({m.header.stamp.sec for m in list(states)}) >= expected,
                       30, 'the readable states', alive=[rep])
        assert rep.stop() == 0
    assert {m.header.stamp.sec for m in states} == set(range(expected))
    assert 'warning' in rep.output() and 'truncated' in rep.output()


def test_help_and_bad_options_exit_cleanly(ros_env, tmp_path):
    with NodeProcess('replay', args=['--help']) as rep:
        assert rep.wait(30) == 0
    assert '--what-if' in rep.output() and '--rate' in rep.output()
    with NodeProcess('replay', args=[tmp_path / 'x.mcap', '--rate', 0]) as rep:
        assert rep.wait(30) == 2
    assert '--rate must be > 0' in rep.output() and 'Traceback' not in rep.output()


def _whatif_log(path, model='unicycle', count=150, odom=True, spacing=10_000_000):
    """Write a unicycle run: states (and odom) ``spacing`` ns apart, the recorded commands."""
    with LogWriter(path) as writer:
        writer.add_parameters('/controller', {'model': model, 'ts': 0.01, 'horizon': 10,
                                              'u_max': [0.3, 0.3]}, START)
        writer.add_channel('/state', 'sensor_msgs/msg/JointState', [QosProfile()])
        writer.add_channel('/cmd', 'std_msgs/msg/Float64MultiArray', [QosProfile()])
        if odom:
            writer.add_channel('/odom', 'nav_msgs/msg/Odometry', [QosProfile()])
        cmd = bytes(STORE.serialize_cdr(T['std_msgs/msg/Float64MultiArray'](
            layout=T['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0),
            data=np.array([0.1, 0.2])), 'std_msgs/msg/Float64MultiArray'))
        odom_msg = bytes(STORE.serialize_cdr(T['nav_msgs/msg/Odometry'](
            header=T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](
                sec=0, nanosec=0), frame_id='odom'), child_frame_id='base_link',
            pose=T['geometry_msgs/msg/PoseWithCovariance'](
                pose=T['geometry_msgs/msg/Pose'](
                    position=T['geometry_msgs/msg/Point'](x=0.0, y=0.0, z=0.0),
                    orientation=T['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0,
                                                                  w=1.0)),
                covariance=np.zeros(36)),
            twist=T['geometry_msgs/msg/TwistWithCovariance'](
                twist=T['geometry_msgs/msg/Twist'](
                    linear=T['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0),
                    angular=T['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0)),
                covariance=np.zeros(36))), 'nav_msgs/msg/Odometry'))
        for i in range(count):
            writer.write('/state', START + i * spacing, _state(i))
            if odom:
                writer.write('/odom', START + i * spacing + 500, odom_msg)
            writer.write('/cmd', START + i * spacing + 1000, cmd)


def test_whatif_answers_every_recorded_state_once_on_the_original_time_line(ros_env, tmp_path):
    # States 2 ms apart, as a lockstep run records them: faster than the what-if controller's
    # first ticks, so its input must queue them, not drop them.
    path = tmp_path / 'run.mcap'
    _whatif_log(path, spacing=2_000_000)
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
    _whatif_log(path, count=5)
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
    from gradnmpc_ros.ros.params import CONTROLLER_PARAMS
    name = item.partition(':=')[0]
    with pytest.raises(replay_node.ReplayError) as refused:
        replay_node.set_overrides([item])
    assert str(refused.value) == f'--set {CONTROLLER_PARAMS[name].refusal(value)}'
    assert 'must be of type' in str(refused.value)


def test_a_set_of_the_right_kind_is_taken_as_the_tables_type():
    assert replay_node.set_overrides(['u_max:=[0.3, 1]', 'ts:=1', 'goal:=[]']) == {
        'u_max': [0.3, 1.0], 'ts': 1.0, 'goal': []}


def test_a_log_naming_an_import_string_is_not_imported(ros_env, tmp_path, monkeypatch):
    # A crafted log names a module of its choosing as the model: it must never be imported.
    marker = tmp_path / 'imported'
    (tmp_path / 'evil_model.py').write_text(
        f'import pathlib\npathlib.Path({str(marker)!r}).write_text("ran")\n'
        'def make(**kw):\n    raise SystemExit(3)\n')
    path = tmp_path / 'run.mcap'
    _whatif_log(path, model='evil_model:make', count=5)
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


def _log_with_changes(path, count=150, spacing=10_000_000):
    """Write states of a run whose horizon went 10 -> 5 at state 50 and u_max was set at 100."""
    changes = {0: {'horizon': 10, 'u_max': []}, 50: {'horizon': 5, 'u_max': []},
               100: {'horizon': 5, 'u_max': [0.3, 0.3]}}
    with LogWriter(path) as writer:
        # the recorder stores the controller's parameters at its start and as each change
        # lands: here half a tick before the first state the changed controller answered
        for tick, values in changes.items():
            writer.add_parameters('/controller', {'model': 'unicycle', 'ts': 0.01, **values},
                                  START + tick * spacing - (tick > 0) * spacing // 2)
        writer.add_channel('/state', 'sensor_msgs/msg/JointState', [QosProfile()])
        for i in range(count):
            writer.write('/state', START + i * spacing, _state(i))
    return changes


def test_whatif_applies_each_recorded_parameter_change_at_its_log_time(ros_env, tmp_path):
    path = tmp_path / 'run.mcap'
    changes = _log_with_changes(path)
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
    _log_with_changes(path, count=60)
    out = tmp_path / 'whatif.mcap'
    with NodeProcess('replay', args=[path, '--what-if', '-o', out, '--set', 'horizon:=20']) \
            as rep:
        assert rep.wait(90) == 0, rep.output()
    # the horizon changes are the user's --set; the u_max change (after state 60) never comes
    assert '60 what-if commands' in rep.output() and 'applied' not in rep.output()
    predicted = {len(m.msg.data) // 3 - 1
                 for m in LogReader(out).messages(['/whatif/controller/predicted_states'])}
    assert predicted == {20}
