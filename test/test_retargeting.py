"""
A controller's life over ROS after its first parking: pushes, new goals, a pause, a restart.

Each test runs the installed ``sim`` and ``controller`` (the shipped unicycle config: the
unconstrained unicycle, whose parked plan is exactly u_d = 0, the singular control), lets the
robot park, then changes its world, and asks for what a fresh start gives: convergence again,
with commands within the envelope of fresh starts from the same state to the same goal, in
lockstep and in real time. The envelope is the largest |u| of the offline core's fresh starts
over 200 seeds: the unconstrained unicycle's is heavy-tailed over the random initial sequence
(from (1, 1, 1): median 81, 99th percentile 1270, largest 2764), and a re-seed after a push
draws a sequence like any seed's; 1.5 times it leaves room for real-time timing.
"""

import functools
import math

from geometry_msgs.msg import PoseStamped
from gradnmpc_ros import closed_loop, get_model, GradientNMPC
import numpy as np
import pytest
from ros_harness import NodeProcess
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool
from test_controller_node import config, error_of, overrides, stop

pytestmark = pytest.mark.slow

MODEL = get_model('unicycle', ts=0.01)
TOLERANCE = 1e-3
SETTLED = 30          # consecutive states within the tolerance that count as parked
PUSH = [0.0, 1.0, 0.0]  # sideways to the parked heading: u = 0 cannot reduce the error
NEW_GOAL = [1.0, -1.0, 0.5]


ENVELOPE = 1.5
SOON = 60.0   # the deadline [s] of what follows an action (only a failing test waits it out)


@functools.lru_cache(maxsize=None)
def fresh_envelope(x0, goal, seeds=200, ticks=40):
    """
    Return the largest |u| of fresh starts of the config's controller from ``x0``.

    The largest command of these runs comes within the first 13 ticks (checked over 60).
    """
    largest = 0.0
    for seed in range(seeds):
        ctrl = GradientNMPC(MODEL, 10, goal=goal, initial_sequence='random', seed=seed)
        traj = closed_loop(MODEL, ctrl, x0, ticks)
        largest = max(largest, float(np.max(np.abs(traj.inputs))))
    return largest


class Life:
    """The sim and controller of one test, the probe's view of them, and a few actions."""

    def __init__(self, probe, lockstep):
        self.probe = probe
        self.lockstep = lockstep
        self.states = probe.collect('state', JointState, 1000)
        self.commands = probe.collect('cmd', Float64MultiArray, 1000)
        self.set_state = probe.publisher('sim/set_state', Float64MultiArray)
        self.goal_pub = probe.publisher('goal', Float64MultiArray)
        self.pose_pub = probe.publisher('goal_pose', PoseStamped)
        self.sim = None
        self.ctrl = None
        self.start_sim()
        tick = {'tick_on_state': True} if lockstep else {}
        self.ctrl = NodeProcess('controller', ros_args=['--params-file', config('unicycle')]
                                + overrides(tick)).start()

    def start_sim(self, x0=None):
        """Start (or restart) the simulator; wait until the probe follows its state."""
        params = {'lockstep': self.lockstep, 'lockstep_timeout': 30.0}
        if x0 is not None:
            params['x0'] = list(x0)
        count = len(self.states)
        self.sim = NodeProcess('sim', ros_args=['--params-file', config('unicycle')]
                               + overrides(params)).start()
        self.probe.wait_for(lambda: len(self.states) > count, 30, 'a state of the simulator',
                            alive=[self.sim])

    def procs(self):
        """Return the running children."""
        return [p for p in (self.sim, self.ctrl) if p is not None]

    def park(self, goal, what, timeout=60):
        """Wait until SETTLED consecutive states are within TOLERANCE of ``goal``."""
        def parked():
            recent = list(self.states)[-SETTLED:]
            return len(recent) == SETTLED and all(error_of(m, goal) < TOLERANCE for m in recent)
        self.probe.wait_for(parked, timeout, what, alive=self.procs())

    def push(self, x):
        """Put the simulated robot at ``x`` (the sim's ~/set_state)."""
        self.probe.wait_for_subscription(self.set_state)
        count = len(self.states)
        self.set_state.publish(Float64MultiArray(data=[float(v) for v in x]))
        self.probe.wait_for(lambda: any(list(m.position) == list(x)
                                        for m in list(self.states)[count:]), SOON,
                            'the pushed state', alive=self.procs())

    def largest_command_since(self, index):
        """Return the largest |u| the controller sent after ``commands[index]``."""
        # the probe may lag behind the lockstep flood: wait for the commands of the parking
        self.probe.wait_for(lambda: len(self.commands) >= index + SETTLED, SOON,
                            'the commands since the change', alive=self.procs())
        largest = max(float(np.max(np.abs(m.data))) for m in list(self.commands)[index:])
        print(f'largest |u| since the change: {largest:.4g}')
        return largest

    def close(self):
        """Stop both nodes."""
        stop(*self.procs())


@pytest.fixture(scope='module')
def envelopes():
    """
    Compute the fresh envelopes the tests compare with before any node starts.

    A lockstep pair steps as fast as the CPU lets it for as long as its test runs: 200 offline
    runs computed beside it would share the CPU with it for seconds (minutes under load).
    """
    fresh_envelope(tuple(PUSH), None)
    fresh_envelope((0.0, 0.0, 0.0), tuple(NEW_GOAL))


@pytest.fixture(params=[True, False], ids=['lockstep', 'real_time'])
def life(request, probe, envelopes):
    """Return a parked robot: sim and controller from the unicycle config, at the origin."""
    world = Life(probe, request.param)
    try:
        world.park([0.0, 0.0, 0.0], 'the first parking')
        yield world
    finally:
        world.close()


def test_a_push_after_parking_converges_again_within_the_fresh_envelope(life):
    index = len(life.commands)
    life.push(PUSH)
    life.park([0.0, 0.0, 0.0], 'parking again after the push')
    assert life.largest_command_since(index) <= ENVELOPE * fresh_envelope(tuple(PUSH), None)
    if life.lockstep:  # the parked plan decayed to exactly u_d: the singular control
        assert 're-seeded the plan' in life.ctrl.output()


@pytest.mark.parametrize('topic', ['goal', 'goal_pose'])
def test_a_new_goal_after_parking_converges_within_the_fresh_envelope(life, topic):
    index = len(life.commands)
    if topic == 'goal':
        life.probe.wait_for_subscription(life.goal_pub)
        life.goal_pub.publish(Float64MultiArray(data=NEW_GOAL))
    else:
        pose = PoseStamped()
        pose.header.frame_id = 'odom'
        pose.pose.position.x, pose.pose.position.y = NEW_GOAL[0], NEW_GOAL[1]
        pose.pose.orientation.z = math.sin(NEW_GOAL[2] / 2)
        pose.pose.orientation.w = math.cos(NEW_GOAL[2] / 2)
        life.probe.wait_for_subscription(life.pose_pub)
        life.pose_pub.publish(pose)
    life.park(NEW_GOAL, f'parking at the goal from {topic}')
    assert life.largest_command_since(index) <= ENVELOPE * fresh_envelope((0.0, 0.0, 0.0),
                                                                          tuple(NEW_GOAL))
    # a second and a third new goal converge too
    for goal in ([0.0, 0.0, 0.0], [-1.0, 2.0, -0.5]):
        life.goal_pub.publish(Float64MultiArray(data=goal))
        life.park(goal, f'parking at the next goal {goal}')


def test_enable_after_a_pause_in_which_the_robot_moved_converges_again(life):
    probe = life.probe
    assert probe.call(SetBool, '/controller/enable', SetBool.Request(data=False)).success
    life.push(PUSH)
    count = len(life.commands)
    probe.wait_for(lambda: len(life.commands) >= count + 20, SOON,
                   'commands while disabled',
                   alive=life.procs())
    assert all(not np.any(m.data) for m in list(life.commands)[count + 5:]), 'not u_d'
    index = len(life.commands)
    assert probe.call(SetBool, '/controller/enable', SetBool.Request(data=True)).success
    life.park([0.0, 0.0, 0.0], 'parking again after enable')
    assert life.largest_command_since(index) <= ENVELOPE * fresh_envelope(tuple(PUSH), None)


def test_a_simulator_restart_elsewhere_converges_again(life):
    life.sim.stop()
    index = len(life.commands)
    life.start_sim(x0=PUSH)
    life.park([0.0, 0.0, 0.0], 'parking after the simulator restarted at the push')
    assert life.largest_command_since(index) <= ENVELOPE * fresh_envelope(tuple(PUSH), None)
