"""Tests of the recorder node (``record``): what it writes, how it ends, how it fails."""

import itertools
import signal

from geometry_msgs.msg import TwistStamped
from gradnmpc_ros.logs import recorder_node
from gradnmpc_ros.logs.mcap_io import LogReader, LogTruncatedError
from mcap.reader import make_reader
import numpy as np
import pytest
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from ros_harness import executable, NodeProcess
from rosbags.highlevel import AnyReader
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray

_namespaces = itertools.count()


@pytest.fixture
def ns():
    """Return a namespace of this test's own, so tests never see each other's topics."""
    return f'/rec{next(_namespaces)}'


def _count(path):
    """Return how many messages the log holds so far (0 if it has no complete chunk yet)."""
    try:
        return LogReader(path, allow_truncated=True).message_count
    except LogTruncatedError:
        return 0


def _state(i):
    msg = JointState()
    msg.header.stamp.sec = i
    msg.name = ['x', 'y', 'theta']
    msg.position = [float(i), 2.0 * i, -0.5 * i]
    return msg


def test_cli_sets_the_node_parameters():
    args = recorder_node.build_parser().parse_args(
        ['--output', 'a.mcap', '--topics', 'state', '/clock', '--compression', 'lz4'])
    found = {p.name: p.value for p in recorder_node.overrides(args)}
    assert found == {'output': 'a.mcap', 'topics': ['state', '/clock'], 'compression': 'lz4'}


def test_cli_help_exits_zero(capsys):
    with pytest.raises(SystemExit) as info:
        recorder_node.build_parser().parse_args(['--help'])
    assert info.value.code == 0
    assert '--topics' in capsys.readouterr().out


def test_subscription_qos_matches_every_publisher():
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    volatile = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    both = recorder_node.subscription_qos([latched, volatile])
    assert both.reliability == ReliabilityPolicy.BEST_EFFORT
    assert both.durability == DurabilityPolicy.VOLATILE
    only = recorder_node.subscription_qos([latched])
    assert only.reliability == ReliabilityPolicy.RELIABLE
    assert only.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert only.depth >= 100


def test_default_output_is_a_fresh_timestamped_file(tmp_path):
    first = recorder_node.default_output(tmp_path)
    first.write_bytes(b'')
    second = recorder_node.default_output(tmp_path)
    assert first.name.startswith('run-') and first.suffix == '.mcap' and second != first
    assert recorder_node.resolve_output(str(tmp_path)).parent == tmp_path


def test_output_rule_is_experiments_a_path_ending_in_mcap_is_the_file_else_a_directory(tmp_path):
    file = tmp_path / 'a' / 'x.mcap'
    assert recorder_node.resolve_output(str(file)) == file
    into = recorder_node.resolve_output(str(tmp_path / 'new'))
    assert into.parent == tmp_path / 'new' and into.name.startswith('run-')
    assert recorder_node.resolve_output('').parent == recorder_node.Path('runs')


def _warm_up(probe, path, rec, pubs):
    """
    Publish marker messages until the recorder stored one per topic.

    A publisher sees its subscription matched before the subscriber has matched the publisher;
    samples sent in between are lost to a volatile reader. The markers bridge that gap.
    """
    def stored():
        for pub, msg in pubs:
            pub.publish(msg)
        try:
            log = LogReader(path, allow_truncated=True)
        except LogTruncatedError:
            return False
        return all(pub.topic_name in log.channels for pub, _msg in pubs)
    probe.wait_for(stored, 20, 'the warm-up messages in the log', alive=[rec])


def _is_marker(msg):
    return getattr(msg, 'name', None) == ['warmup'] or getattr(msg, 'data', None) is not None \
        and list(np.atleast_1d(msg.data)) == [-1.0] or \
        getattr(getattr(msg, 'header', None), 'frame_id', None) == 'warmup'


def test_recorder_writes_the_run_topics_and_parameters(probe, tmp_path, ns):
    path = tmp_path / 'run.mcap'
    controller = Node('controller', namespace=ns)
    controller.declare_parameter('u_max', [0.3, 0.3])
    controller.declare_parameter('horizon', 10)
    probe.executor.add_node(controller)
    state = probe.publisher(f'{ns}/state', JointState)
    cmd = probe.publisher(f'{ns}/cmd', Float64MultiArray)
    error = probe.publisher(f'{ns}/controller/predicted_error', Float64)
    with NodeProcess('record', args=['--output', str(path)], namespace=ns) as rec:
        for pub in (state, cmd, error):
            probe.wait_for_subscription(pub, timeout=20)
        # cmd_vel has no fixed type: it is found by polling the graph once it is published.
        cmd_vel = probe.publisher(f'{ns}/cmd_vel', TwistStamped)
        probe.wait_for_subscription(cmd_vel, timeout=20)
        marker = TwistStamped()
        marker.header.frame_id = 'warmup'
        _warm_up(probe, path, rec, [(state, JointState(name=['warmup'])),
                                    (cmd, Float64MultiArray(data=[-1.0])),
                                    (error, Float64(data=-1.0)), (cmd_vel, marker)])
        for i in range(40):
            state.publish(_state(i))
            cmd.publish(Float64MultiArray(data=[0.1 * i, -0.1 * i]))
            error.publish(Float64(data=0.5 ** i))
        cmd_vel.publish(TwistStamped())
        base = _count(path)
        probe.wait_for(lambda: _count(path) >= base + 121, 15, '121 more messages in the log',
                       alive=[rec])
        probe.set_parameters(f'{ns}/controller', {'horizon': 20})
        probe.wait_for(lambda: len(LogReader(path, allow_truncated=True).parameter_history())
                       >= 2, 15, 'the changed parameters in the log', alive=[rec])
        assert rec.stop(signal.SIGINT) == 0
    probe.executor.remove_node(controller)
    controller.destroy_node()

    with AnyReader([path]) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert {f'{ns}/state', f'{ns}/cmd', f'{ns}/controller/predicted_error',
                f'{ns}/cmd_vel', '/parameter_events'} <= set(conns)
        assert conns[f'{ns}/state'].msgtype == 'sensor_msgs/msg/JointState'
        assert conns[f'{ns}/cmd'].msgtype == 'std_msgs/msg/Float64MultiArray'
        assert conns[f'{ns}/cmd_vel'].msgtype == 'geometry_msgs/msg/TwistStamped'
        (offered,) = conns[f'{ns}/state'].ext.offered_qos_profiles
        assert offered.reliability.name == 'RELIABLE'
        values = {topic: [] for topic in conns}
        stamps = {topic: [] for topic in conns}
        for connection, stamp, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            stamps[connection.topic].append(stamp)
            if not _is_marker(msg):
                values[connection.topic].append(msg)
    assert [m.position.tolist() for m in values[f'{ns}/state']] == \
        [[float(i), 2.0 * i, -0.5 * i] for i in range(40)]
    assert [m.name for m in values[f'{ns}/state']] == [['x', 'y', 'theta']] * 40
    assert [m.data.tolist() for m in values[f'{ns}/cmd']] == \
        [[0.1 * i, -0.1 * i] for i in range(40)]
    assert [m.data for m in values[f'{ns}/controller/predicted_error']] == \
        [0.5 ** i for i in range(40)]
    assert len(values[f'{ns}/cmd_vel']) == 1
    for topic in stamps:
        assert stamps[topic] == sorted(stamps[topic]), topic
    log = LogReader(path)
    history = [p for _t, node, p in log.parameter_history() if node == f'{ns}/controller']
    assert history[0]['u_max'] == [0.3, 0.3] and history[0]['horizon'] == 10
    assert history[-1]['horizon'] == 20
    with open(path, 'rb') as handle:
        summary = make_reader(handle).get_summary()
    assert summary.statistics.message_count == log.message_count
    assert {c.compression for c in summary.chunk_indexes} == {'zstd'}


def record_then_signal(probe, path, ns, count, sig):
    """Record `state` until ``count`` states are in the file, send ``sig``, return the code."""
    state = probe.publisher(f'{ns}/state', JointState)
    with NodeProcess('record', args=['-o', str(path), '--topics', 'state'],
                     namespace=ns) as rec:
        probe.wait_for_subscription(state, timeout=20)
        sent = itertools.count()

        def publish_and_count():
            state.publish(_state(next(sent)))
            return _count(path) >= count
        probe.wait_for(publish_and_count, 20, f'{count} states in the log', alive=[rec])
        return rec.stop(sig)


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_signal_finalizes_the_file(probe, tmp_path, ns, sig):
    path = tmp_path / 'run.mcap'
    assert record_then_signal(probe, path, ns, 10, sig) == 0
    log = LogReader(path)
    assert not log.truncated and log.channels[f'{ns}/state'].message_count >= 10
    with open(path, 'rb') as handle:
        summary = make_reader(handle).get_summary()
    assert summary.statistics.message_count == log.message_count


def test_sigkill_leaves_the_completed_chunks_readable(probe, tmp_path, ns):
    path = tmp_path / 'run.mcap'
    assert record_then_signal(probe, path, ns, 30, signal.SIGKILL) == -signal.SIGKILL
    with pytest.raises(LogTruncatedError, match='no MCAP footer'):
        LogReader(path)
    log = LogReader(path, allow_truncated=True)
    assert log.truncated
    positions = [m.msg.position for m in log.messages()]
    assert len(positions) >= 30
    # The recorder subscribes before any publisher exists, so DDS may drop the very first
    # sample while the match completes on its side; after that nothing is lost.
    first = int(positions[0][0])
    assert positions == [[float(i), 2.0 * i, -0.5 * i]
                         for i in range(first, first + len(positions))]


@pytest.mark.parametrize('where', ['file.txt/run.mcap', 'existing.mcap'])
def test_unwritable_output_is_one_error_line_and_exit_1(ros_env, tmp_path, where):
    (tmp_path / 'file.txt').write_text('not a directory')
    (tmp_path / 'existing.mcap').write_bytes(b'keep me')
    with NodeProcess('record', args=['--output', str(tmp_path / where)]) as rec:
        assert rec.wait(30) == 1
    errors = [line for line in rec.output().splitlines() if 'error' in line.lower()]
    assert len(errors) == 1 and errors[0].startswith('record: error: ')
    assert str(tmp_path) in errors[0] and 'Traceback' not in rec.output()
    assert (tmp_path / 'existing.mcap').read_bytes() == b'keep me'


def test_full_disk_during_the_run_is_logged_and_exits_1(probe, tmp_path, ns):
    path = tmp_path / 'run.mcap'
    cmd = probe.publisher(f'{ns}/cmd', Float64MultiArray)
    # 'ulimit -f' makes writes past 64 KiB fail with EFBIG, as a full disk fails with ENOSPC.
    limited = ['bash', '-c', 'ulimit -f 64 && exec "$0" "$@"', str(executable('record'))]
    with NodeProcess(limited, args=['-o', str(path), '--topics', 'cmd',
                                    '--compression', 'none'], namespace=ns) as rec:
        probe.wait_for_subscription(cmd, timeout=20)

        def publish_until_exit():
            cmd.publish(Float64MultiArray(data=[float(i) for i in range(1000)]))
            return not rec.alive()
        probe.wait_for(publish_until_exit, 30, 'the recorder to stop on the write failure')
    assert rec.returncode == 1
    assert 'recording failed' in rec.output() and 'File too large' in rec.output()
