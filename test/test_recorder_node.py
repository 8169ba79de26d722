"""Tests of the recorder node (``record``): what it writes, how it ends, how it fails."""

import os
from pathlib import Path
import re
import signal
import time

from geometry_msgs.msg import TwistStamped
from gradnmpc_ros.logs import mcap_io
from gradnmpc_ros.logs import recorder_node
from gradnmpc_ros.logs.mcap_io import LogReader, LogTruncatedError
from gradnmpc_ros.ros import COMMAND_QOS, OUTPUT_QOS
from mcap.reader import make_reader
import numpy as np
import pytest
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from record_samples import message_count, own_namespace, state_msg
from ros_harness import NodeProcess
from rosbags.highlevel import AnyReader
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray

ns = pytest.fixture(name='ns')(own_namespace)


def test_recorder_writes_the_run_topics_and_parameters(probe, tmp_path, ns):
    path = tmp_path / 'run.mcap'
    controller = Node('controller', namespace=ns)
    controller.declare_parameter('u_max', [0.3, 0.3])
    controller.declare_parameter('horizon', 10)
    probe.executor.add_node(controller)
    # The publishers use the nodes' output QoS. The first half of the run is published before
    # the recorder exists, the second half as soon as its process runs (before any match):
    # a lost leading sample shows as a missing index, nothing bridges it.
    state = probe.publisher(f'{ns}/state', JointState, OUTPUT_QOS)
    cmd = probe.publisher(f'{ns}/cmd', Float64MultiArray, OUTPUT_QOS)
    error = probe.publisher(f'{ns}/controller/predicted_error', Float64, OUTPUT_QOS)
    cmd_vel = probe.publisher(f'{ns}/cmd_vel', TwistStamped, OUTPUT_QOS)

    def publish(indices):
        for i in indices:
            state.publish(state_msg(i))
            cmd.publish(Float64MultiArray(data=[0.1 * i, -0.1 * i]))
            error.publish(Float64(data=0.5 ** i))
    publish(range(20))
    cmd_vel.publish(TwistStamped())
    with NodeProcess('record', args=['--output', str(path)], namespace=ns) as rec:
        publish(range(20, 40))
        probe.wait_for(lambda: message_count(path) >= 121, 20, '121 messages in the log',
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
        assert offered.durability.name == 'TRANSIENT_LOCAL'
        values = {topic: [] for topic in conns}
        stamps = {topic: [] for topic in conns}
        for connection, stamp, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            stamps[connection.topic].append(stamp)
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
    """
    Record `state` until ``count`` states are in the file, send ``sig``.

    Returns the exit code and the wall time (monotonic) of each state sent, by index.
    """
    state = probe.publisher(f'{ns}/state', JointState, OUTPUT_QOS)
    sent = []
    with NodeProcess('record', args=['-o', str(path), '--topics', 'state'],
                     namespace=ns) as rec:
        def publish_and_count():
            state.publish(state_msg(len(sent)))
            sent.append(time.monotonic())
            return message_count(path) >= count
        probe.wait_for(publish_and_count, 20, f'{count} states in the log', alive=[rec])
        return rec.stop(sig), sent


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_signal_finalizes_the_file(probe, tmp_path, ns, sig):
    path = tmp_path / 'run.mcap'
    assert record_then_signal(probe, path, ns, 10, sig)[0] == 0
    log = LogReader(path)
    assert not log.truncated and log.channels[f'{ns}/state'].message_count >= 10
    with open(path, 'rb') as handle:
        summary = make_reader(handle).get_summary()
    assert summary.statistics.message_count == log.message_count


def test_sigkill_leaves_the_completed_chunks_readable(probe, tmp_path, ns):
    path = tmp_path / 'run.mcap'
    code, sent = record_then_signal(probe, path, ns, 30, signal.SIGKILL)
    killed = time.monotonic()
    assert code == -signal.SIGKILL
    with pytest.raises(LogTruncatedError, match='no MCAP footer'):
        LogReader(path)
    log = LogReader(path, allow_truncated=True)
    assert log.truncated
    positions = [list(m.msg.position) for m in log.messages()]
    # Nothing is lost at the start (the recorder gets the writer's history) and at the end
    # at most what was sent in the last chunk period (the open chunk dies with the process).
    assert positions == [[float(i), 2.0 * i, -0.5 * i] for i in range(len(positions))]
    lost = sent[len(positions):]
    assert not lost or lost[0] >= killed - mcap_io.DEFAULT_CHUNK_AGE - 1.0, \
        f'{len(lost)} states lost, sent up to {killed - lost[0]:.2f} s before the kill'

    # `reindex` writes a finalized copy that every MCAP reader opens in full.
    with pytest.raises(Exception):
        with open(path, 'rb') as handle:
            list(make_reader(handle).iter_messages())
    copy = tmp_path / 'fixed.mcap'
    with NodeProcess('reindex', args=[path, '-o', copy]) as tool:
        assert tool.wait(60) == 0, tool.output()
    assert 'cut off' in tool.output()
    with open(copy, 'rb') as handle:
        reader = make_reader(handle)
        assert reader.get_summary().statistics.message_count == len(positions)
        decoded = [m.data for _s, _c, m in reader.iter_messages()]
    with AnyReader([copy]) as reader:
        read = [list(reader.deserialize(raw, c.msgtype).position)
                for c, _t, raw in reader.messages()]
    assert read == positions and len(decoded) == len(positions)
    assert [(m.log_time_ns, m.publish_time_ns) for m in LogReader(copy).raw_messages()] == \
        [(m.log_time_ns, m.publish_time_ns) for m in log.raw_messages()]
    with NodeProcess('reindex', args=[path, '-o', copy]) as tool:
        assert tool.wait(60) == 2
    assert 'exists already (--overwrite replaces it)' in tool.output()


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
    if where == 'existing.mcap':
        # The hint names what a user can do (there is no overwrite option to pass).
        assert 'choose another --output, or delete it' in errors[0]
        assert 'pass overwrite' not in errors[0]


def _publish_until_recorded(probe, path, rec, pubs, what):
    """Publish on every (publisher, message) until each topic has a message in the log."""
    def recorded():
        for pub, msg in pubs:
            pub.publish(msg)
        try:
            log = LogReader(path, allow_truncated=True)
        except mcap_io.LogError:
            return False
        return all(log.channels.get(pub.topic_name) is not None and
                   log.channels[pub.topic_name].message_count for pub, _msg in pubs)
    probe.wait_for(recorded, 20, what, alive=[rec])


def test_recorder_resubscribes_to_the_qos_the_publishers_offer(probe, tmp_path, ns):
    # state and the metrics are subscribed reliable and transient local at start (the nodes'
    # output QoS); a best-effort or a volatile publisher matches neither, so the recorder must
    # resubscribe with what they offer, as rosbag2 adapts its request to the offers.
    path = tmp_path / 'run.mcap'
    best_effort = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    volatile = QoSProfile(depth=10, durability=DurabilityPolicy.VOLATILE)
    with NodeProcess('record', args=['-o', str(path)], namespace=ns) as rec:
        state = probe.publisher(f'{ns}/state', JointState, best_effort)
        error = probe.publisher(f'{ns}/controller/state_error', Float64, volatile)
        _publish_until_recorded(probe, path, rec, [(state, state_msg(1)), (error, Float64())],
                                'the best-effort state and the volatile state_error in the log')
        assert rec.stop(signal.SIGINT) == 0
    assert rec.output().count('resubscribing with the QoS its publishers offer') == 2
    channels = LogReader(path).channels
    assert [q.reliability for q in channels[f'{ns}/state'].qos] == ['best_effort']
    assert [q.durability for q in channels[f'{ns}/controller/state_error'].qos] == ['volatile']


def test_recorder_follows_the_published_type_and_refuses_a_type_conflict(probe, tmp_path, ns):
    from geometry_msgs.msg import Twist
    import rclpy
    from std_msgs.msg import String
    path = tmp_path / 'run.mcap'
    # A second participant (DDS refuses two types for one topic in one participant).
    other = rclpy.Context()
    rclpy.init(context=other)
    node = rclpy.create_node('other_talker', context=other)
    with NodeProcess('record', args=['-o', str(path)], namespace=ns) as rec:
        goal = probe.publisher(f'{ns}/goal', String)
        twist = probe.publisher(f'{ns}/cmd_vel', Twist)
        stamped = node.create_publisher(TwistStamped, f'{ns}/cmd_vel', 10)
        _publish_until_recorded(probe, path, rec, [(goal, String(data='home'))],
                                'the String goal in the log')
        probe.wait_for(lambda: 'publishers disagree' in rec.output(), 10,
                       'the type-conflict error', alive=[rec])
        for _ in range(5):
            twist.publish(Twist())
            stamped.publish(TwistStamped())
        assert rec.stop(signal.SIGINT) == 0
    node.destroy_node()
    rclpy.shutdown(context=other)
    assert f'{ns}/goal is std_msgs/msg/String, not std_msgs/msg/Float64MultiArray' \
        in rec.output()
    log = LogReader(path)
    assert log.channels[f'{ns}/goal'].type_name == 'std_msgs/msg/String'
    assert [m.msg.data for m in log.messages([f'{ns}/goal'])][0] == 'home'


def _lost(output, topic):
    """Return how many messages of ``topic`` the recorder said at its end the middleware lost."""
    found = re.findall(rf'{re.escape(topic)}: (\d+) messages? lost before the recorder', output)
    return int(found[-1]) if found else 0


def test_messages_the_middleware_loses_are_counted_and_said(probe, tmp_path, ns):
    # The recorder is stopped (SIGSTOP) while 2000 commands are sent: the writer keeps the last
    # 10 (COMMAND_QOS), so the middleware loses most of them and no recorder could store them.
    # It must say how many, and store every one it received, once and in order.
    path = tmp_path / 'run.mcap'
    cmd = probe.publisher(f'{ns}/cmd', Float64MultiArray, COMMAND_QOS)
    sent = []

    def publish():
        sent.append(len(sent))
        cmd.publish(Float64MultiArray(data=[float(sent[-1])] * 100))

    def stored():
        return [int(m.msg.data[0]) for m in LogReader(path, allow_truncated=True).messages()]
    with NodeProcess('record', args=['-o', str(path), '--topics', 'cmd'], namespace=ns) as rec:
        probe.wait_for_subscription(cmd, timeout=20)
        probe.wait_for(lambda: publish() or message_count(path) > 0, 20,
                       'a first command in the log', alive=[rec])
        os.killpg(rec.pid, signal.SIGSTOP)
        for _ in range(2000):
            publish()
        os.killpg(rec.pid, signal.SIGCONT)
        resumed = len(sent)
        probe.wait_for(lambda: publish() or stored()[-1] >= resumed, 20,
                       'a command sent after the recorder resumed in the log', alive=[rec])
        probe.wait_for(lambda: stored()[-1] == sent[-1], 20, 'the last command in the log',
                       alive=[rec])
        assert rec.stop(signal.SIGINT) == 0
    values = stored()
    lost = _lost(rec.output(), f'{ns}/cmd')
    assert values == sorted(set(values)) and lost > 0
    # Every command from the first one stored on is stored or counted lost. Those sent before
    # it went out while the recorder was still matching: never received, or (a CI run: 1 of
    # the first 28) counted lost too.
    first = values[0]
    assert len(sent) - first <= len(values) + lost <= len(sent), (first, rec.output())
    # The count is in the log too, as a metadata record any MCAP reader lists.
    with open(path, 'rb') as stream:
        records = {m.name: dict(m.metadata) for m in make_reader(stream).iter_metadata()}
    assert records[mcap_io.LOST_METADATA] == {f'{ns}/cmd': str(lost)}


def test_log_time_is_the_receive_time_whatever_the_callback_latency(probe, tmp_path, ns):
    # The recorder's executor is held for 1.5 s while a burst arrives: the middleware takes
    # the samples in at once, the callbacks run only afterwards. The log time must be the
    # middleware's receive time and the publish time the writer's send time (the message
    # info rosbag2 stores), not the moment a callback got to run.
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    path = tmp_path / 'run.mcap'
    count = 500
    cmd = probe.publisher(f'{ns}/cmd', Float64MultiArray, OUTPUT_QOS)
    node = recorder_node.Recorder(namespace=ns, parameter_overrides=[
        Parameter('output', Parameter.Type.STRING, str(path)),
        Parameter('topics', Parameter.Type.STRING_ARRAY, ['cmd'])])
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        probe.wait_for_subscription(cmd, timeout=20)
        deadline = time.monotonic() + 20
        while node.count_publishers(f'{ns}/cmd') < 1 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        sent = []
        for i in range(count):
            sent.append(time.time_ns())
            cmd.publish(Float64MultiArray(data=[float(i)]))
        time.sleep(1.5)  # the callback backlog this test is about, not a synchronisation
        resumed = time.time_ns()
        deadline = time.monotonic() + 20
        while node.sink.writer.message_count < count and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
    finally:
        assert node.close()
        executor.remove_node(node)
        node.destroy_node()
    raw = list(LogReader(path).raw_messages())
    assert len(raw) == count
    publish = np.array([m.publish_time_ns for m in raw])
    received = np.array([m.log_time_ns for m in raw])
    # the send stamp is taken inside publish(): between our clock reads around that call
    assert np.all(publish >= np.array(sent)) and np.all(publish[:-1] <= np.array(sent[1:]))
    assert np.all(received >= publish)
    assert np.all(received < resumed), \
        f'{np.sum(received >= resumed)} of {count} log times are callback times'


CONFIG = str(Path(__file__).resolve().parents[1] / 'config' / 'unicycle.yaml')


@pytest.mark.slow
@pytest.mark.parametrize('late', [False, True], ids=['recorder_first', 'recorder_5s_late'])
def test_a_recorder_keeps_the_whole_run_with_default_parameters(probe, tmp_path, ns, late):
    # A user's run: `record`, `sim` and `controller` with the config's parameters only (no
    # wait_for_readers), the recorder started before the nodes or 5 s after them. A reference
    # reader of this test follows every stream from before the start.
    path = tmp_path / 'run.mcap'
    streams = {'state': JointState, 'cmd': Float64MultiArray,
               'controller/state_error': Float64, 'controller/predicted_error': Float64}
    # Commands are volatile (COMMAND_QOS): each reader gets them from its own match on. The
    # reference keeps each one's send time (the log's publish time) and sequence number, in a
    # deep history (a depth of 10 loses commands while this thread holds the GIL).
    volatile = QoSProfile(depth=OUTPUT_QOS.depth, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
    seen = {name: probe.collect(f'{ns}/{name}', kind, volatile if name == 'cmd' else OUTPUT_QOS,
                                with_info=name == 'cmd')
            for name, kind in streams.items()}
    recorder = NodeProcess('record', args=['-o', str(path)], namespace=ns)
    nodes = [NodeProcess(exe, namespace=ns, ros_args=['--params-file', CONFIG])
             for exe in ('sim', 'controller')]
    if not late:
        recorder.start()
        probe.wait_for(lambda: probe.node.count_subscribers(f'{ns}/state') >= 2, 20,
                       'the recorder on state', alive=[recorder])
    for node in nodes:
        node.start()
    if late:
        probe.wait_for(lambda: len(seen['state']) >= 500, 60, '5 s of states', alive=nodes)
        recorder.start()
    # Every stream, not the commands alone: the reference may discover the simulator seconds
    # after the controller (a missed first announcement waits for the next one).
    probe.wait_for(lambda: len(seen['cmd']) >= (700 if late else 200)
                   and all(len(items) >= 200 for items in seen.values()), 90,
                   'a few seconds of every stream after the recorder started',
                   alive=nodes + [recorder])
    # What the reference has seen by now must reach the log while the nodes still run (what
    # a writer sends as it is destroyed may reach only one of two readers).
    expected = {name: len(items) for name, items in seen.items() if name != 'cmd'}
    commands_seen = len(seen['cmd'])

    def counts():
        try:
            log = LogReader(path, allow_truncated=True)
        except mcap_io.LogError:
            return {}
        return {t: c.message_count for t, c in log.channels.items()}
    try:
        probe.wait_for(lambda: all(counts().get(f'{ns}/{name}', 0) >= count
                                   for name, count in expected.items()),
                       30, 'every reference message in the log', alive=nodes + [recorder])
    except AssertionError as exc:
        raise AssertionError(f'{exc}: reference {expected}, log {counts()}, recorder: '
                             f'{recorder.output()}') from None
    for node in nodes:
        assert node.stop() == 0
    assert recorder.stop() == 0
    # Every node output is subscribed at start with what its node offers: a resubscription
    # would lose what the writer sent before it (a recorder started first lost the manoeuvre).
    assert 'resubscribing' not in recorder.output()
    assert 'incompatible QoS' not in recorder.output()
    log = LogReader(path)
    got = {name: [m.msg for m in log.messages([f'{ns}/{name}'])][:count]
           for name, count in expected.items()}
    want = {name: seen[name][:count] for name, count in expected.items()}
    x0 = [0.0, 5.0, 0.0]
    assert list(got['state'][0].position) == x0 == list(want['state'][0].position)
    assert [list(m.position) for m in got['state']] == [list(m.position) for m in want['state']]
    # Each reader has the commands from its own match on, less what the middleware lost for it
    # (the writer keeps 10). Compare them as (send time, values): the send time tells commands
    # apart where the values do not (every held tick and the run after the manoeuvre send
    # u_d = 0), from the later reader's first to the earlier one's last.
    logged = [(m.publish_time_ns, list(log.decode(m).data))
              for m in log.raw_messages([f'{ns}/cmd'])]
    sent = [t for t, _u in logged]
    assert sent == sorted(set(sent)), 'commands stored twice or out of order'
    reference = [(info['source_timestamp'], info['publication_sequence_number'], list(m.data))
                 for m, info in seen['cmd']]
    first, last = max(sent[0], reference[0][0]), min(sent[-1], reference[-1][0])
    assert last >= reference[commands_seen - 1][0], 'the log ends before the nodes stopped'
    window = [(t, u) for t, u in logged if first <= t <= last]
    known = [(t, n, u) for t, n, u in reference if first <= t <= last]
    values = {t: u for t, _n, u in known}
    checked = [(t, u) for t, u in window if t in values]
    assert len(known) >= 100 and checked == [(t, values[t]) for t, _u in checked]
    # A logged command the reference has not seen must be one it lost (a gap in its numbers),
    # and one the log lacks one the recorder said the middleware lost.
    assert len(window) - len(checked) <= sum(b[1] - a[1] - 1 for a, b in zip(known, known[1:]))
    assert len(known) - len(checked) <= _lost(recorder.output(), f'{ns}/cmd')
    assert got['controller/state_error'][0].data == pytest.approx(np.linalg.norm(x0))
    for name in ('controller/state_error', 'controller/predicted_error'):
        assert [m.data for m in got[name]] == [m.data for m in want[name]], name


def _max_input(log, ns):
    """Return the controller's own max |u| of the run: its final /diagnostics report."""
    found = None
    for message in log.messages(['/diagnostics']):
        for status in message.msg.status:
            if status.name.startswith(f'{ns}/controller:'):
                values = {kv.key: kv.value for kv in status.values}
                found = float(values['max |u|'])
    return found


#: The late cases: the recorder starts after 100 ticks, with the default topics or only with
#: the volatile commands (no ``controller/command``, the commands' latched history).
LATE = {'late': [], 'late_cmd_only': ['--topics', 'cmd', 'controller/state_error', '/diagnostics']}


@pytest.mark.parametrize('start', ['first', 'together', *LATE])
def test_a_recorder_keeps_every_command_from_the_first(probe, tmp_path, ns, start):
    # The documented manual path (README): `record`, then sim and controller, in real time.
    # The log holds the run's biggest command (the first ticks') in controller/command whether
    # the recorder started before, with or after the nodes, whatever discovery told the
    # controller first; with only cmd, a late recorder says how many commands it missed.
    from ros_harness import package_prefix
    config = package_prefix() / 'share' / 'gradnmpc_ros' / 'config' / 'unicycle.yaml'
    path = tmp_path / 'run.mcap'
    errors = probe.collect(f'{ns}/controller/state_error', Float64)
    rec = NodeProcess('record', args=['-o', str(path), *LATE.get(start, [])], namespace=ns)
    nodes = [NodeProcess(exe, ros_args=['--params-file', config], namespace=ns)
             for exe in ('sim', 'controller')]
    try:
        if start not in LATE:
            rec.start()
        if start == 'first':
            probe.wait_for(lambda: 'recording to' in rec.output(), 30, 'the recorder',
                           alive=[rec])
        for node in nodes:
            node.start()
        if start in LATE:
            probe.wait_for(lambda: len(errors) > 100, 60, 'the run', alive=nodes)
            rec.start()
        probe.wait_for(lambda: message_count(path) > 0, 60, 'a log', alive=nodes + [rec])
        # The run goes on 200 ticks after the recorder subscribed to the controller's topics
        # (a loaded machine can discover the plant's seconds before the controller's).
        subscribed = ['cmd [' if start == 'late_cmd_only' else 'controller/command [',
                      '/diagnostics [']
        probe.wait_for(lambda: all(f'recording {t}' in rec.output() or
                                   f'recording {ns}/{t}' in rec.output() for t in subscribed),
                       60, 'the recorder to subscribe to the controller', alive=nodes + [rec])
        begun = len(errors)
        probe.wait_for(lambda: len(errors) > begun + 200, 60, 'the run going on',
                       alive=nodes + [rec])
        for node in reversed(nodes):
            assert node.stop(signal.SIGINT) == 0
        assert rec.stop(signal.SIGINT) == 0
    finally:
        for process in nodes + [rec]:
            if process.proc is not None:
                process.stop()
    log = LogReader(path)
    with open(path, 'rb') as stream:
        records = {m.name: dict(m.metadata) for m in make_reader(stream).iter_metadata()}
    lost = int(records[mcap_io.LOST_METADATA].get(f'{ns}/cmd', 0))
    biggest = _max_input(log, ns)
    assert biggest is not None and biggest > 10.0, rec.output()
    if start == 'late_cmd_only':
        assert lost > 0 and 'before the recorder matched' in rec.output(), rec.output()
        return
    # (a late recorder taking in the histories in a burst may lose some of the volatile cmd,
    # which keeps 10: COMMAND_QOS; said and counted)
    assert start == 'late' or lost == 0, (lost, rec.output())
    assert f'{ns}/controller/command' not in records[mcap_io.LOST_METADATA], records
    history = [(m.publish_time_ns, log.decode(m).data)
               for m in log.raw_messages([f'{ns}/controller/command'])]
    ticks = [m.publish_time_ns for m in log.raw_messages([f'{ns}/controller/state_error'])]
    assert history and history[0][0] <= ticks[0], 'the command history starts after the run'
    assert max(np.abs(u).max() for _t, u in history) == pytest.approx(biggest, rel=1e-4)
