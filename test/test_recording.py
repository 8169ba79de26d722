"""Tests of gradnmpc_ros.logs.recording: the command line, subscription QoS, output names."""

from pathlib import Path

from gradnmpc_ros.logs.recording import (
    build_parser, default_output, overrides, resolve_output, subscription_qos)
import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy


def test_cli_sets_the_node_parameters():
    args = build_parser().parse_args(
        ['--output', 'a.mcap', '--topics', 'state', '/clock', '--compression', 'lz4'])
    found = {p.name: p.value for p in overrides(args)}
    assert found == {'output': 'a.mcap', 'topics': ['state', '/clock'], 'compression': 'lz4'}


def test_cli_help_exits_zero(capsys):
    with pytest.raises(SystemExit) as info:
        build_parser().parse_args(['--help'])
    assert info.value.code == 0
    assert '--topics' in capsys.readouterr().out


def test_subscription_qos_matches_every_publisher():
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    volatile = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    both = subscription_qos([latched, volatile])
    assert both.reliability == ReliabilityPolicy.BEST_EFFORT
    assert both.durability == DurabilityPolicy.VOLATILE
    only = subscription_qos([latched])
    assert only.reliability == ReliabilityPolicy.RELIABLE
    assert only.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert only.depth >= 100


def test_default_output_is_a_fresh_timestamped_file(tmp_path):
    first = default_output(tmp_path)
    first.write_bytes(b'')
    second = default_output(tmp_path)
    assert first.name.startswith('run-') and first.suffix == '.mcap' and second != first
    assert resolve_output(str(tmp_path)).parent == tmp_path


def test_output_rule_is_experiments_a_path_ending_in_mcap_is_the_file_else_a_directory(tmp_path):
    file = tmp_path / 'a' / 'x.mcap'
    assert resolve_output(str(file)) == file
    into = resolve_output(str(tmp_path / 'new'))
    assert into.parent == tmp_path / 'new' and into.name.startswith('run-')
    assert resolve_output('').parent == Path('runs')
