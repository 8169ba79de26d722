"""Tests of gradnmpc_ros.logs.mcap_io.reader: topics, times, values and parameters of a log."""

from gradnmpc_ros.logs.mcap_io import LogReader
from mcap_samples import ament_prefix, joint_state, make_log  # noqa: F401 - ament_prefix: autouse


def test_our_reader_decodes_topics_times_values_and_parameters(tmp_path):
    path = tmp_path / 'run.mcap'
    times = make_log(path)
    reader = LogReader(path)
    assert not reader.truncated and reader.problem is None
    assert reader.message_count == 400
    assert reader.channels['/state'].type_name == 'sensor_msgs/msg/JointState'
    assert reader.channels['/state'].message_count == 200
    assert reader.parameters() == {'/controller': {'u_max': [0.3, 0.3], 'horizon': 10}}
    errors = [(t, m.data) for _topic, _type, t, m in
              reader.messages(['/controller/predicted_error'])]
    assert errors == [(stamp + 1, 0.5 ** i) for i, stamp in enumerate(times)]
    raw = list(reader.raw_messages(['/state']))
    assert [r.data for r in raw] == [joint_state(i) for i in range(200)]
