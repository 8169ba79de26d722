"""Tests of gradnmpc_ros.logs.mcap_io.qos: offered QoS profiles as rosbag2 writes them."""

from gradnmpc_ros.logs import mcap_io
from gradnmpc_ros.logs.mcap_io import QosProfile


def test_qos_yaml_has_the_rosbag2_shape_and_round_trips():
    profile = QosProfile(depth=1, reliability='best_effort', durability='transient_local',
                         deadline_ns=1_500_000_000)
    text = mcap_io.qos_to_yaml([profile])
    assert text.startswith('- history: keep_last\n  depth: 1\n  reliability: best_effort\n')
    assert '  deadline:\n    sec: 1\n    nsec: 500000000\n' in text
    assert '  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n' in text
    assert text.endswith('avoid_ros_namespace_conventions: false')
    assert mcap_io.qos_from_yaml(text) == [profile]


def test_qos_reader_understands_legacy_integer_policies_and_foxy_infinity():
    legacy = ('- history: 3\n  depth: 0\n  reliability: 1\n  durability: 1\n  deadline:\n'
              '    sec: 2147483647\n    nsec: 4294967295\n  liveliness: 1\n')
    (profile,) = mcap_io.qos_from_yaml(legacy)
    assert (profile.reliability, profile.durability, profile.liveliness) == \
        ('reliable', 'transient_local', 'automatic')
    assert profile.deadline_ns == mcap_io.INFINITE_NS
