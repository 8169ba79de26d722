"""Tests of gradnmpc_ros.experiment.verdict: a log that lost part of the run is named."""

import pathlib

from gradnmpc_ros.experiment.config import Config
from gradnmpc_ros.experiment.verdict import incomplete, log_losses, summary
from gradnmpc_ros.experiment.watch import Watch

REPO = pathlib.Path(__file__).resolve().parents[1]


def _lockstep_log(path, ticks, lost=None, skip=(), history=False):
    """
    Write a lockstep log of ``ticks`` unicycle states (and commands) but those in ``skip``.

    ``history`` adds the controller's latched history of the commands (``controller/command``).
    """
    from gradnmpc_ros.logs.mcap_io import LOST_METADATA, LogWriter
    from gradnmpc_ros.ros import conversions
    from rclpy.serialization import serialize_message
    writer = LogWriter(path)
    writer.add_channel('/state', 'sensor_msgs/msg/JointState')
    writer.add_channel('/cmd', 'std_msgs/msg/Float64MultiArray')
    if history:
        writer.add_channel('/controller/command', 'std_msgs/msg/Float64MultiArray')
    for k in range(ticks):
        if k in skip:
            continue
        x = [0.0, 5.0 * 0.5 ** k, 0.0]
        state = conversions.to_joint_state(x, ('x', 'y', 'theta'), k * 10_000_000)
        writer.write('/state', k * 10_000_000 + 1, serialize_message(state))
        for topic in ('/cmd', '/controller/command')[:1 + history]:
            if k < ticks - 1:
                writer.write(topic, k * 10_000_000 + 2,
                             serialize_message(conversions.to_float64_array([0.0, 0.0])))
    if lost is not None:
        writer.add_metadata(LOST_METADATA, lost)
    writer.close()
    return path


def test_commands_the_middleware_dropped_are_kept_by_the_controllers_history(tmp_path):
    # The volatile /cmd lost some, but the log holds every command in /controller/command: the
    # summary says what was dropped, the run is complete. Lost from the history too, it is not.
    watch = Watch([0.0, 0.0, 0.0], 0.01, tolerance=0.01, settle_time=0.02)
    for k in range(20):
        watch.on_state(k * 0.01, [0.0, 5.0 * 0.5 ** k, 0.0])
    config = Config(REPO / 'config' / 'unicycle.yaml')
    kept = log_losses(_lockstep_log(tmp_path / 'kept.mcap', 20, {'/cmd': '7'}, history=True),
                      False, 0.01, watch)
    assert kept == ['/cmd: 7 lost (kept in /controller/command)'] and not incomplete(kept)
    text = summary(config, 'real time', watch, True, tmp_path / 'kept.mcap', '', kept)
    assert text.splitlines()[0] == 'experiment unicycle.yaml: CONVERGED', text
    assert '  log lost         /cmd: 7 lost (kept in /controller/command)' in text, text
    for name, lost, history in (('both', {'/cmd': '7', '/controller/command': '3'}, True),
                                ('no_history', {'/cmd': '7'}, False)):
        found = log_losses(_lockstep_log(tmp_path / f'{name}.mcap', 20, lost, history=history),
                           False, 0.01, watch)
        assert incomplete(found) and not any('kept' in item for item in found), found


def test_an_incomplete_log_is_named_and_never_called_converged(tmp_path):
    watch = Watch([0.0, 0.0, 0.0], 0.01, tolerance=0.01, settle_time=0.02)
    for k in range(20):
        watch.on_state(k * 0.01, [0.0, 5.0 * 0.5 ** k, 0.0])
    assert watch.converged
    whole = _lockstep_log(tmp_path / 'whole.mcap', 20, lost={})
    assert log_losses(whole, True, 0.01, watch) == []
    cases = [
        ('gap', {'lost': {}, 'skip': {5, 6}}, '/state: 2 of 20 states missing'),
        ('lost', {'lost': {'/cmd': '269', '/state': '0'}}, '/cmd: 269 lost'),
        ('no record', {}, 'no lost_messages record'),
        ('cut short', {'lost': {}, 'skip': set(range(9, 20))}, 'does not show the convergence'),
    ]
    config = Config(REPO / 'config' / 'unicycle.yaml')
    for name, kwargs, words in cases:
        lost = log_losses(_lockstep_log(tmp_path / f'{name}.mcap', 20, **kwargs), True, 0.01,
                          watch)
        assert any(words in item for item in lost), (name, lost)
        text = summary(config, 'lockstep', watch, True, tmp_path / f'{name}.mcap', '', lost)
        first = text.splitlines()[0]
        assert first.startswith('experiment unicycle.yaml: INCOMPLETE LOG (') and \
            words in first, text
        assert 'CONVERGED' not in text, text
