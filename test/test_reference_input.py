"""The controller follows a reference from `plan` and `reference`, through real DDS (issue 20)."""

import math
import pathlib

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from gradnmpc_ros import closed_loop, get_model
from gradnmpc_ros.core.tracks import lemniscate, reference_from_config
from gradnmpc_ros.experiment import Config
from nav_msgs.msg import Path
import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from ros_harness import NodeProcess
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from test_controller_node import (config, core_closed_loop, core_controller, overrides, stamp_s,
                                  stop)
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
import yaml

REPO = pathlib.Path(__file__).resolve().parents[1]
TRACKING = REPO / 'config' / 'tracking'
TS = 0.01
LATCHED = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def trajectory(names, times, states, frame=''):
    """Return a trajectory_msgs/JointTrajectory of ``states`` at ``times`` [s] after its stamp."""
    msg = JointTrajectory(joint_names=list(names))
    msg.header.frame_id = frame
    for t, state in zip(times, states):
        point = JointTrajectoryPoint(positions=[float(v) for v in state])
        point.time_from_start.sec, point.time_from_start.nanosec = divmod(round(t * 1e9), 10**9)
        msg.points.append(point)
    return msg


def plan(xy, frame='', stamps=None):
    """Return a nav_msgs/Path through ``xy`` (identity orientations; stamps [ns] or 0)."""
    msg = Path()
    msg.header.frame_id = frame
    for i, (x, y) in enumerate(xy):
        pose = PoseStamped()
        pose.pose.position.x, pose.pose.position.y = float(x), float(y)
        if stamps is not None:
            pose.header.stamp.sec, pose.header.stamp.nanosec = divmod(int(stamps[i]), 10**9)
        msg.poses.append(pose)
    return msg


def said(proc, text, count=1):
    """Return whether ``text`` occurs ``count`` times in the output of ``proc``."""
    return proc.output().count(text) >= count


#: The probe's history of states for a test that checks every state of a lockstep run: a probe
#: that falls behind the flood on a loaded machine must not lose them (1000 deep, it did).
WHOLE_RUN = 20000


def start_following(probe, cfg, topic, msg, ctrl_params=None, sim_params=None, states=None):
    """
    Start the controller (tick_on_state), hand it ``msg`` on ``topic``, then the lockstep sim.

    The reference is taken before state 0: the run starts on it at t = 0, as ``closed_loop``.
    A test that reacts to the latest state passes its own ``states`` (the default history,
    which drops what a lagging probe has not taken: its latest state stays recent).
    """
    states = probe.collect('state', JointState, WHOLE_RUN) if states is None else states
    ctrl = NodeProcess('controller', ros_args=['--params-file', cfg] + overrides(
        {'tick_on_state': True, **(ctrl_params or {})})).start()
    publisher = probe.publisher(topic, type(msg))
    probe.wait_for(lambda: publisher.get_subscription_count() >= 1, 30,
                   f'the controller subscribing {topic}', alive=[ctrl])
    publisher.publish(msg)
    probe.wait_for(lambda: said(ctrl, f'{topic}: tracking '), 30, f'{topic} taken',
                   alive=[ctrl])
    sim = NodeProcess('sim', ros_args=['--params-file', cfg] + overrides(
        {'lockstep': True, 'lockstep_timeout': 30.0, 'wait_for_readers': 2,  # and the probe
         **(sim_params or {})})).start()
    return sim, ctrl, states


def lockstep_states(probe, states, ticks, procs):
    """Wait for states 0..ticks of a lockstep run; return them by tick, (ticks + 1, n)."""
    probe.wait_for(lambda: states and stamp_s(states[-1]) >= ticks * TS - 1e-9, 120,
                   f'{ticks} lockstep steps', alive=procs)
    seen = {}
    for msg in list(states):
        seen.setdefault(int(round(stamp_s(msg) / TS)), np.asarray(msg.position))
    missing = sorted(set(range(ticks + 1)) - set(seen))
    assert not missing, f'states {missing[:10]}... of 0..{ticks} never arrived'
    return np.array([seen[k] for k in range(ticks + 1)])


def follow_in_lockstep(probe, cfg, topic, msg, ticks):
    """Run ``ticks`` lockstep steps following ``msg``; return the states and the controller."""
    sim, ctrl, states = start_following(probe, cfg, topic, msg)
    try:
        return lockstep_states(probe, states, ticks, [sim, ctrl]), ctrl
    finally:
        stop(ctrl, sim)


def assert_same_run(got, expected, what):
    """Assert that the lockstep states equal the core's bit for bit (same code, same numbers)."""
    for k, (a, b) in enumerate(zip(got, expected)):
        assert np.array_equal(a, b), (f'{what}: lockstep state {k} differs from closed_loop by '
                                      f'{float(np.max(np.abs(a - b)))}: {a.tolist()} vs '
                                      f'{b.tolist()}')


def test_a_constant_joint_trajectory_gives_the_set_point_commands(probe):
    # The double chain (any model, not only the unicycle) follows a reference that stays at
    # c: tick for tick the run with the set-point goal c, bit for bit.
    goal = [0.5, 0.0, 0.2, 0.0, -0.1]
    labels = get_model('double_chain').state_labels
    msg = trajectory(list(labels)[::-1], [0.0, 0.5, 1.0], [goal[::-1]] * 3)  # names reordered
    ticks = 150
    got, _ctrl = follow_in_lockstep(probe, config('double_chain'), 'reference', msg, ticks)
    expected = core_closed_loop('double_chain', {'goal': goal}, ticks).states
    assert_same_run(got, expected, 'constant reference')
    assert np.linalg.norm(expected[ticks] - goal) < 1e-3 < np.linalg.norm(expected[0] - goal)


def figure8():
    """Return the figure-8 config: its file, sections, model and the core's reference."""
    path = TRACKING / 'unicycle_figure8.yaml'
    cfg = Config(path)
    section = yaml.safe_load(path.read_text())['reference']['ros__parameters']
    model = get_model('unicycle', ts=TS)
    return path, cfg, section, model, reference_from_config(model, section,
                                                            cfg.controller['u_max'])


def test_a_lockstep_run_following_the_figure8_plan_is_the_core_closed_loop(probe):
    # The figure-8 config's path as a nav_msgs/Path (unstamped poses: timed at path_speed
    # within u_max): every state of the lockstep run to the end of the second lap and after
    # is closed_loop(reference=...)'s, each ~/tracking_error is the core's |x_k - r(t_k)|,
    # and the end is said in the log and on /diagnostics.
    path, cfg, section, model, reference = figure8()
    poses = lemniscate(section['width'], section['height'], section['points'])
    poses = np.vstack([poses, poses[1:]])                              # laps: 2
    ticks = int(round(reference.end_time / TS)) + 20
    errors = probe.collect('/controller/tracking_error', Float64, LATCHED)
    diagnostics = probe.collect('/diagnostics', DiagnosticArray)
    sim, ctrl, states = start_following(probe, path, 'plan', plan(poses),
                                        {'path_speed': section['speed']})
    try:
        got = lockstep_states(probe, states, ticks, [sim, ctrl])
        probe.wait_for(lambda: said(ctrl, 'reached the end of the reference'), 30,
                       'the end said', alive=[sim, ctrl])
        probe.wait_for(lambda: any('reached end of the' in m.status[0].message
                                   for m in diagnostics), 30, '/diagnostics at the end',
                       alive=[sim, ctrl])
        probe.wait_for(lambda: len(errors) >= ticks, 30, 'the tracking errors', alive=[ctrl])
    finally:
        stop(ctrl, sim)
    controller = core_controller(cfg, {})
    # (run on past the end: the loop went on while the probe took the errors)
    run = closed_loop(model, controller, cfg.sim['x0'], 2 * ticks, reference=reference)
    assert_same_run(got, run.states[:ticks + 1], 'figure-8')
    # Each error the probe took is the core's, in order; a writer 2000 deep drops the oldest
    # for a probe that lags behind the lockstep flood by more, so a few may be missing.
    received = [m.data for m in errors[:ticks]]
    expected = iter(run.state_error)
    assert all(any(value == e for e in expected) for value in received), "not the core's"
    assert len(received) == ticks and received[0] == run.state_error[0]
    assert len(reference) > 2000 and run.tracking_errors()[-1] < 1e-2
    progress = [m.status[0].message for m in diagnostics]
    assert any(f'of {len(reference)} points, error' in text for text in progress), progress
    assert not any('diverging' in text for text in progress), progress


SQUARE = TRACKING / 'unicycle_square.yaml'     # x0 = 0, u_max = (1, 2)
LINE = [[0.0, 0.0], [40.0, 0.0]]               # 80 s at 0.5 m/s: never over within a test
LABELS = ['x', 'y', 'theta']
NAN = math.nan


def line_reference():
    """Return the core's reference of the plan LINE on the square config (path_speed 0.5)."""
    from gradnmpc_ros.core.reference import path_reference
    return path_reference(get_model('unicycle', ts=TS), LINE, 0.5, u_max=[1.0, 2.0])


def many_points(count):
    """Return a JointTrajectory of ``count`` points (more than a reference may have)."""
    msg = JointTrajectory(joint_names=LABELS)
    msg.points = [JointTrajectoryPoint(positions=[0.0, 0.0, 0.0]) for _ in range(count)]
    for i, point in enumerate(msg.points):
        point.time_from_start.nanosec = i
    return msg


def stamped_in_part():
    """Return a plan whose pose stamps increase, then stand still."""
    return plan([[0, 0], [1, 0], [2, 0]], stamps=[10**9, 2 * 10**9, 2 * 10**9])


# topic, message, the line the controller says (after "<topic> refused: ")
REFUSED = [
    ('reference', lambda: trajectory(LABELS, [0, 1], [[NAN, 0, 0], [1, 0, 0]]),
     'states contain NaN or infinite values'),
    ('reference', lambda: trajectory(LABELS, [0, 1], [[0, 0, 0], [2e9, 0, 0]]),
     'states have values beyond +-1e+09'),
    ('reference', lambda: trajectory(['x', 'y', 'phi'], [0, 1], [[0, 0, 0]] * 2),
     "joint_names ['x', 'y', 'phi'] are not the state labels ['x', 'y', 'theta']"),
    ('reference', lambda: trajectory(LABELS, [0, 1], [[0, 0, 0], [1, 0]]),
     'point 1 has 2 positions, expected 3'),
    ('reference', lambda: trajectory(LABELS, [0, 1, 1], [[0, 0, 0]] * 3),
     'times must increase, but times[2] = 1 follows times[1] = 1'),
    ('reference', lambda: trajectory(LABELS, [0, 1], [[0, 0, 0]] * 2, frame='map'),
     "the trajectory is in frame 'map', the controller's is 'odom'"),
    ('reference', lambda: many_points(100_001), '100001 points, at most 100000 are accepted'),
    ('plan', lambda: plan([[0, 0], [NAN, 1]]), 'plan positions: non-finite value nan'),
    ('plan', lambda: plan([[0, 0], [1, 3e9]]), 'poses have values beyond +-1e+09'),
    ('plan', lambda: plan([[0, 0], [1, 0]], frame='map'),
     "the plan is in frame 'map', the controller's is 'odom'"),
    ('plan', stamped_in_part, 'pose stamps must all increase or all be equal, but pose 2 '
     '(2 s) follows pose 1 (2 s)'),
]


@pytest.mark.parametrize('topic, make, text', REFUSED)
def test_each_bad_reference_message_is_refused_with_a_line_naming_the_problem(topic, make, text):
    # the bytes a raw subscription hands over, read without ROS
    from gradnmpc_ros.ros import conversions
    from rclpy.serialization import serialize_message
    model = get_model('unicycle', ts=TS)
    raw = serialize_message(make())
    with pytest.raises(ValueError) as refused:
        if topic == 'plan':
            conversions.plan_to_reference(raw, model, 0.5, [1.0, 2.0])
        else:
            conversions.trajectory_to_reference(raw, model)
    assert text in str(refused.value) and '\n' not in str(refused.value)


def test_too_many_points_are_refused_from_their_count_before_any_is_read():
    from gradnmpc_ros.ros import conversions
    from rclpy.serialization import serialize_message
    model = get_model('unicycle', ts=TS)
    count = (100_001).to_bytes(4, 'little')      # an empty message claiming 100,001 points
    head = serialize_message(JointTrajectory(joint_names=LABELS))[:-4] + count
    with pytest.raises(ValueError, match='^100001 points, at most 100000 are accepted$'):
        conversions.trajectory_to_reference(head, model)
    head = serialize_message(Path())[:-4] + count
    with pytest.raises(ValueError, match='^100001 poses, at most 100000 are accepted$'):
        conversions.plan_to_reference(head, model, 0.5)
    with pytest.raises(ValueError, match=r'^plan: cannot read the message \(it ends at byte'):
        conversions.plan_to_reference(serialize_message(plan([[0.0, 0.0]] * 3))[:60], model, 0.5)
    with pytest.raises(ValueError, match=r'^reference: cannot read the message \(not CDR\)'):
        conversions.trajectory_to_reference(b'not cdr', model)


def test_a_plan_stamped_in_increasing_time_is_timed_by_its_stamps_and_headings():
    from gradnmpc_ros.core.tracks import model_inputs
    from gradnmpc_ros.ros import conversions
    from rclpy.serialization import serialize_message
    model = get_model('unicycle', ts=TS)
    msg = plan([[0.0, 0.0], [0.5, 0.0], [0.5, 0.5]], stamps=[3 * 10**9, 4 * 10**9, 6 * 10**9])
    msg.poses[2].pose.orientation.z, msg.poses[2].pose.orientation.w = math.sin(0.5), \
        math.cos(0.5)                                           # yaw 1 at the last pose
    msg.header.stamp.sec = 2
    got = conversions.plan_to_reference(serialize_message(msg), model, 0.5)
    assert got.start_ns == 2 * 10**9 and got.goal is None
    np.testing.assert_array_equal(got.reference.times, [1.0, 2.0, 4.0])   # after the header
    np.testing.assert_allclose(got.reference.states[:, 2], [0.0, 0.0, 1.0], atol=1e-15)
    np.testing.assert_array_equal(got.reference.inputs, model_inputs(
        model, got.reference.times, got.reference.states))
    # unstamped, the same poses are timed at the speed, ending with a turn to yaw 1
    msg.header.stamp.sec = 0
    for pose in msg.poses:
        pose.header.stamp.sec = 0
    untimed = conversions.plan_to_reference(serialize_message(msg), model, 0.5).reference
    assert untimed.start_time == 0.0 and untimed.states[-1, 2] == pytest.approx(1.0)
    assert untimed.states[-2, 2] == pytest.approx(math.pi / 2)


def test_each_bad_reference_is_refused_in_one_line_and_the_old_one_kept(probe):
    # While the robot follows LINE, every bad message is refused with its line (a warning)
    # and nothing else: the run stays, state for state, closed_loop on LINE alone.
    sim, ctrl, states = start_following(probe, SQUARE, 'plan', plan(LINE))
    publishers = {topic: probe.publisher(topic, kind, 10)
                  for topic, kind in (('plan', Path), ('reference', JointTrajectory))}
    try:
        probe.wait_for(lambda: sim_time(states) >= 0.5, 60, '0.5 s along LINE',
                       alive=[sim, ctrl])
        for topic, make, text in REFUSED:
            probe.wait_for(lambda: publishers[topic].get_subscription_count() >= 1, 30,
                           f'{topic} subscribed', alive=[sim, ctrl])
            publishers[topic].publish(make())
            line = f'{topic} refused: {text}'
            probe.wait_for(lambda: said(ctrl, line), 30, line, alive=[sim, ctrl])
        ticks = int(round(sim_time(states) / TS)) + 20
        got = lockstep_states(probe, states, ticks, [sim, ctrl])
    finally:
        stop(ctrl, sim)
    output = ctrl.output()
    warned = [line for line in output.splitlines() if line.startswith('[WARN]')]
    for topic, _, text in REFUSED:
        assert sum(f'{topic} refused: {text}' in line for line in warned) == 1, text
    assert output.count('still tracking the previous plan') == len(REFUSED)
    assert output.count(': tracking ') == 1 and 'Traceback' not in output, output
    model = get_model('unicycle', ts=TS)
    run = closed_loop(model, core_controller(Config(SQUARE), {}), [0.0, 0.0, 0.0], ticks,
                      reference=line_reference())
    assert_same_run(got, run.states, 'LINE with refusals')


def parameter(probe, name):
    """Return the controller's parameter ``name``."""
    return probe.get_parameters('controller', [name])[name]


def sim_time(states):
    """Return the stamp of the latest state [s] (-1 before the first)."""
    return stamp_s(states[-1]) if states else -1.0


def near(states, target, tolerance):
    """Return whether the latest state is within ``tolerance`` of ``target`` (and still)."""
    if len(states) < 2:
        return False
    last, before = np.asarray(states[-1].position), np.asarray(states[-2].position)
    return (np.linalg.norm(last - target) < tolerance and
            np.linalg.norm(last - before) < 1e-9)


def test_a_plan_of_one_pose_is_a_goal_a_new_plan_replaces_and_an_empty_one_parks(probe):
    sim, ctrl, states = start_following(probe, SQUARE, 'plan', plan(LINE),
                                        states=probe.collect('state', JointState))
    plans = probe.publisher('plan', Path)
    references = probe.publisher('reference', JointTrajectory)
    procs = [sim, ctrl]
    try:
        probe.wait_for(lambda: sim_time(states) >= 1.0, 60, '1 s along LINE', alive=procs)
        plans.publish(plan([[2.0, 1.0]]))
        probe.wait_for(lambda: said(ctrl, 'plan has one pose: taken as a goal'), 30,
                       'the one-pose plan taken as a goal', alive=procs)
        probe.wait_for(lambda: parameter(probe, 'goal') == [2.0, 1.0, 0.0], 30,
                       'goal [2, 1, 0]', alive=procs)
        probe.wait_for(lambda: near(states, [2.0, 1.0, 0.0], 1e-3), 60, 'parked at the pose',
                       alive=procs)
        # path_speed is live (and checked): the next plan is timed at 0.25 m/s, 4 m in 16 s
        assert not probe.set_parameters('controller', {'path_speed': 0.0})[0].successful
        assert probe.set_parameters('controller', {'path_speed': 0.25})[0].successful
        probe.wait_for(lambda: references.get_subscription_count() >= 1, 30, 'reference sub')
        plans.publish(plan([[2.0, 1.0], [2.0, 5.0]]))
        probe.wait_for(lambda: said(ctrl, 'plan: tracking 401 points over 16 s'), 30,
                       'the new plan at 0.25 m/s', alive=procs)
        probe.wait_for(lambda: states[-1].position[1] > 2.0, 60, 'y > 2 along the new plan',
                       alive=procs)
        references.publish(JointTrajectory())
        probe.wait_for(lambda: said(ctrl, 'reference is empty: tracking stopped, parking '
                                    'where the robot is'), 30, 'parking', alive=procs)
        goal = probe.wait_for(lambda: (lambda g: g if g[1] > 2.0 else None)(
            parameter(probe, 'goal')), 30, 'the goal where the robot was', alive=procs)
        probe.wait_for(lambda: near(states, goal, 1e-3), 60, 'parked there', alive=procs)
        # a new goal (the parameter, as goal and goal_pose set it) stops following too
        plans.publish(plan([goal[:2], [goal[0] + 4.0, goal[1]]]))
        probe.wait_for(lambda: said(ctrl, 'plan: tracking ', 3), 30, 'a third plan',
                       alive=procs)
        probe.wait_for(lambda: states[-1].position[0] > goal[0] + 0.5, 60, 'on the way',
                       alive=procs)
        assert probe.set_parameters('controller', {'goal': [1.0, 1.0, 0.0]})[0].successful
        probe.wait_for(lambda: said(ctrl, ': tracking stopped\n', 3), 30, 'stopped by the goal',
                       alive=procs)
        probe.wait_for(lambda: near(states, [1.0, 1.0, 0.0], 1e-3), 60, 'at the new goal',
                       alive=procs)
    finally:
        stop(ctrl, sim)
    # where the robot was when the empty reference came: a state on the new plan's segment
    # (how far along depends on how soon the probe reacted to y > 2, at lockstep speed)
    assert 2.0 < goal[1] <= 5.0 and abs(goal[0] - 2.0) < 0.05, goal
    assert any(list(m.position) == goal for m in states), 'the goal is no state of the run'
    assert 'Traceback' not in ctrl.output()


def test_the_reference_path_is_built_only_while_read_and_cleared_when_tracking_stops(probe):
    from gradnmpc_ros.core.reference import path_reference
    sim, ctrl, states = start_following(probe, SQUARE, 'plan', plan(LINE),
                                        states=probe.collect('state', JointState))
    plans = probe.publisher('plan', Path)
    procs = [sim, ctrl]
    try:
        for count, end in enumerate((10.0, 20.0), start=2):   # nobody reads ~/reference_path
            since = sim_time(states)
            probe.wait_for(lambda: sim_time(states) > since + 0.1, 30, 'ticks on the last',
                           alive=procs)
            plans.publish(plan([[0.0, 0.0], [end, 0.0]]))
            probe.wait_for(lambda: said(ctrl, 'plan: tracking ', count), 30, f'plan to {end}',
                           alive=procs)
        since = sim_time(states)
        probe.wait_for(lambda: sim_time(states) > since + 0.1, 30, 'ticks on it', alive=procs)
        paths = probe.collect('/controller/reference_path', Path, LATCHED, with_info=True)
        probe.wait_for(lambda: paths, 30, 'the reference path', alive=procs)
        references = probe.publisher('reference', JointTrajectory)
        probe.wait_for(lambda: references.get_subscription_count() >= 1, 30, 'reference sub')
        references.publish(JointTrajectory())
        probe.wait_for(lambda: len(paths) >= 2, 30, 'the cleared path', alive=procs)
    finally:
        stop(ctrl, sim)
    (shown, info), (cleared, _) = paths[:2]
    assert info['publication_sequence_number'] == 1, 'built before anyone read it'
    expected = path_reference(get_model('unicycle', ts=TS), [[0.0, 0.0], [20.0, 0.0]], 0.5,
                              u_max=[1.0, 2.0])
    assert shown.header.frame_id == 'odom' and len(shown.poses) == len(expected)
    xy = np.array([[p.pose.position.x, p.pose.position.y] for p in shown.poses])
    np.testing.assert_array_equal(xy, expected.states[:, :2])
    start = stamp_s(shown)
    offsets = np.array([stamp_s(p) - start for p in shown.poses])
    np.testing.assert_allclose(offsets, expected.times, rtol=0, atol=2e-9)
    assert cleared.poses == []


def test_a_stamped_trajectory_starts_at_its_stamp_on_the_clock_of_the_states(probe):
    # Stamped at 0.5 s of the lockstep simulator's time: the double chain holds the first
    # point until then, then follows a to b in 1 s; closed_loop of that reference starting
    # at 0 agrees (to rounding: the node takes t - 0.5 on the message's times).
    a, b = [0.5, 0.0, 0.2, 0.0, -0.1], [1.0, 0.0, 0.0, 0.0, 0.0]
    labels = get_model('double_chain').state_labels
    msg = trajectory(labels, [0.0, 1.0], [a, b])
    msg.header.stamp.nanosec = 500_000_000
    ticks = 200
    got, ctrl = follow_in_lockstep(probe, config('double_chain'), 'reference', msg, ticks)
    assert said(ctrl, 'from t = 0.5 s')
    cfg = Config(config('double_chain'))
    model = get_model('double_chain', ts=TS)
    from gradnmpc_ros.core.reference import Reference
    shifted = Reference(model, [0.0, 0.5, 1.5], [a, a, b])
    run = closed_loop(model, core_controller(cfg, {}), cfg.sim['x0'], ticks, reference=shifted)
    np.testing.assert_allclose(got, run.states, rtol=0, atol=1e-9)
    unstamped = closed_loop(model, core_controller(cfg, {}), cfg.sim['x0'], ticks,
                            reference=Reference(model, [0.0, 1.0], [a, b]))
    assert np.max(np.abs(unstamped.states - got)) > 0.1     # the stamp made the difference
    assert np.linalg.norm(got[-1] - b) < 1e-6


def test_a_timer_controller_on_simulated_time_follows_the_figure8_as_the_core_does(probe):
    # use_sim_time: the ticks are timed by the states' stamps on the simulator's clock
    # (k * 10 ms read as k * 1e7 * 1e-9 s, within rounding of closed_loop's k * 0.01)
    path, cfg, section, model, reference = figure8()
    poses = lemniscate(section['width'], section['height'], section['points'])
    ticks = 600
    sim, ctrl, states = start_following(
        probe, path, 'plan', plan(np.vstack([poses, poses[1:]])),
        {'path_speed': section['speed'], 'tick_on_state': False, 'use_sim_time': True,
         'clock_timeout': 0.0})  # /clock stands still until the simulator starts, later
    try:
        got = lockstep_states(probe, states, ticks, [sim, ctrl])
    finally:
        stop(ctrl, sim)
    run = closed_loop(model, core_controller(cfg, {}), cfg.sim['x0'], ticks, reference=reference)
    np.testing.assert_allclose(got, run.states, rtol=0, atol=1e-9)
    assert np.max(np.linalg.norm(run.states[:, :2], axis=1)) > 0.5      # along a lobe
