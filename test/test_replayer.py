"""Tests of gradnmpc_ros.logs.replayer: the messages again, their spacing, remaps, /clock."""

from gradnmpc_ros.logs.mcap_io import QosProfile
from gradnmpc_ros.logs.replayer import parse_remaps, REPLAY_DEPTH, replay_qos, ReplayError
import numpy as np
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from replay_samples import ament_prefix, make_log, own_namespace, timed  # noqa: F401 - autouse
from ros_harness import NodeProcess
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

ns = pytest.fixture(name='ns')(own_namespace)


def test_remap_parsing_and_qos_follow_the_recording():
    assert parse_remaps(['/a:=/b', 'c:=d']) == {'/a': '/b', 'c': 'd'}
    with pytest.raises(ReplayError, match='from:=to'):
        parse_remaps(['/a=/b'])
    qos = replay_qos([QosProfile(reliability='best_effort', depth=1,
                                             durability='transient_local')])
    assert (qos.reliability.name, qos.durability.name, qos.depth) == \
        ('BEST_EFFORT', 'TRANSIENT_LOCAL', 1)
    unknown = replay_qos([QosProfile(history='unknown', depth=0)])
    assert (unknown.reliability.name, unknown.depth) == ('RELIABLE', REPLAY_DEPTH)
    volatile = replay_qos([QosProfile(depth=10)])
    assert (volatile.durability.name, volatile.depth) == ('VOLATILE', REPLAY_DEPTH)


@pytest.mark.parametrize('rate', [1.0, 2.0])
def test_replay_reproduces_the_messages_and_their_spacing(probe, tmp_path, ns, rate):
    path = tmp_path / 'run.mcap'
    times = make_log(path, ns, jitter=True)
    states = timed(probe, f'{ns}/state', JointState, 1000)
    # Recorded as offered best effort: a reliable subscriber would not match the replay.
    errors = timed(probe, f'{ns}/controller/predicted_error', Float64,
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
