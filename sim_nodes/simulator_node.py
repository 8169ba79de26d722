"""
The simulator node `sim`: steps a model of the core and talks to the controller over topics.

Run it (after ``colcon build`` and ``source install/setup.bash``)::

    ros2 run gradnmpc_ros sim --ros-args -p model:=unicycle -p ts:=0.01 -p x0:='[0.0, 5.0, 0.0]'
    ros2 run gradnmpc_ros sim --ros-args --params-file config/unicycle.yaml -p lockstep:=true
    ros2 run gradnmpc_ros sim --ros-args -r __ns:=/robot1 -p model:=grimm -p process_noise:=0.1
    ros2 run gradnmpc_ros sim --managed --ros-args --params-file config/unicycle.yaml

With ``--managed`` it is a lifecycle node (:mod:`gradnmpc_ros.ros.lifecycle`): unconfigured at
start, it steps only while active and holds its state while inactive.

Interface (all names relative, so a namespace or a remap moves them):

* publishes ``state`` (sensor_msgs/JointState: name = state labels, position = x, stamp =
  simulated time), for the unicycle also ``odom`` (nav_msgs/Odometry, ``odom`` -> ``base_link``),
  and ``/clock`` in lockstep (or with ``publish_clock``);
* subscribes ``cmd`` (std_msgs/Float64MultiArray, u) and for the unicycle ``cmd_vel``
  (geometry_msgs/TwistStamped, or Twist when ``stamped_cmd_vel`` is false);
* services ``~/reset`` (std_srvs/Trigger) and topic ``~/set_state`` (Float64MultiArray).

Rules for input, in one place (:meth:`Simulator._input`): a malformed command (wrong length,
non-finite) is dropped with a throttled warning and never applied; the latest valid command is
held; after ``cmd_timeout`` simulated seconds without one the input is u_d (zero), 0 disables.

Time: in lockstep or with ``publish_clock`` the simulated time is ``k * ts`` from 0 (published on
/clock, stamps follow it, it keeps running through a reset); otherwise stamps are the node clock.

Modes:

* real time: a timer of period ``ts`` on the node clock steps with the current input, then
  publishes the new state;
* lockstep: state k is published, the first valid command received after it is u_k, and
  x_{k+1} = Plant.step(u_k) is published at once; so with one command per state the run is the
  core's ``closed_loop`` exactly. If no command comes within ``lockstep_timeout`` wall seconds
  the step is taken with the held input (warning); an answer arriving after that counts for the
  next state. State 0 is first published once ``state`` has ``wait_for_readers`` (at least 1)
  matched subscribers (the controller, and a recorder or monitor that must not miss the first
  steps; in real time the timer likewise waits for them before the first step);
  until the first command arrives it is offered again whenever a new reader of ``state`` or
  writer of ``cmd`` appears and every ``REPUBLISH_PERIOD`` wall seconds, so that a late
  controller gets it (the controller answers a repeated state only once). A command that comes
  before state 0 was offered is held, not stepped on. A recorder is part of the loop: while one
  is matched on ``recorder/stored`` (its report of the last state stamp and the commands it
  has written), step k is taken only once it covers state k and u_k (or ``lockstep_timeout``
  passed: stepped with a warning, the log misses part of the run), so a busy recorder slows
  the loop instead of losing messages; ``wait_for_recorder`` also holds state 0 until one is
  matched.

Parameters ``model``, ``ts``, ``integrator``, ``substeps``, ``lockstep``, ``publish_clock`` and
``stamped_cmd_vel`` are read-only (they fix the plant and the topic types); the others apply
live: ``process_noise``, ``cmd_timeout``, ``lockstep_timeout`` and the frames at the next step,
``x0`` and ``seed`` at the next reset.
"""

import time

from geometry_msgs.msg import Twist
from geometry_msgs.msg import TwistStamped
from gradnmpc_ros import get_model, ModelError
from gradnmpc_ros import PAPER_EXAMPLES
from gradnmpc_ros import Plant
from gradnmpc_ros.core.models import describe_error
from gradnmpc_ros.core.watchdog import Throttle
from gradnmpc_ros.processes import end_program
from gradnmpc_ros.ros import cli, conversions, OUTPUT_QOS, PROGRESS_QOS, PROGRESS_TOPIC
from gradnmpc_ros.ros.params import SIM_PARAMS
from gradnmpc_ros.ros.spin import run_node
from nav_msgs.msg import Odometry
import numpy as np
from rclpy.clock import Clock
from rclpy.clock import ClockType
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_msgs.msg import Int64MultiArray
from std_srvs.srv import Trigger

__all__ = ['Simulator', 'ConfigurationError', 'main', 'REPUBLISH_PERIOD']

# Wall seconds between re-publications of state 0 in lockstep until the first command arrives.
REPUBLISH_PERIOD = 1.0
# Wall seconds between repeats of the same warning.
WARN_PERIOD = 2.0
_NS = 1_000_000_000


class ConfigurationError(ValueError):
    """The start-up parameters cannot make a simulator (the message names the parameter)."""


class Simulator(Node):
    """
    Simulate one model of the core as a ROS node (see the module docstring).

    Parameters
    ----------
    **kwargs
        Passed to :class:`rclpy.node.Node` (e.g. ``parameter_overrides``, ``namespace``).

    Raises
    ------
    ConfigurationError
        A start-up parameter is invalid (unknown model, x0 of the wrong length, ...).

    """

    def __init__(self, **kwargs):
        super().__init__('sim', **kwargs)
        self._declare()
        self._bring_up()

    # -- set-up: declare, configure, activate (a managed node runs them as its transitions) -----

    def _declare(self):
        """Declare the parameters and their checks; nothing is loaded yet."""
        try:
            self._values = SIM_PARAMS.declare(self)
        except ParameterException as error:
            raise ConfigurationError(str(error)) from None
        self._model = self._dims = self._plant = None
        self._stepping = False
        SIM_PARAMS.install(self, lambda: SIM_PARAMS.values(self), lambda: self._dims,
                           self._check_combination)
        self.add_post_set_parameters_callback(self._after_set_parameters)

    def _bring_up(self):
        """Configure and activate at once (the managed node waits for its transitions)."""
        self._configure()
        self._activate()

    def _configure(self):
        """Check the parameters, load the model, make the plant, its topics and services."""
        values = SIM_PARAMS.values(self)
        try:
            model = get_model(values['model'], ts=values['ts'])
        except ModelError as error:  # names the model already
            raise ConfigurationError(str(error)) from None
        except Exception as error:  # a user import string can fail in any way
            raise ConfigurationError(f"model: cannot load {values['model']!r}: "
                                     f'{describe_error(error)}') from None
        self._model = model
        dims = {'n': model.state_dim, 'm': model.input_dim}
        reason = SIM_PARAMS.check_values(values, dims, self._check_combination)
        if reason is not None:
            self._model = None
            raise ConfigurationError(reason)
        if (values['publish_clock'] and not values['lockstep']
                and self.get_parameter('use_sim_time').value):
            self._model = None
            raise ConfigurationError(
                'use_sim_time: a real-time sim cannot follow the /clock it publishes itself '
                '(publish_clock true); use lockstep, or publish_clock false (got true)')
        self._values, self._dims = values, dims
        self._ts_ns = int(round(values['ts'] * _NS))
        self._lockstep = values['lockstep']
        self._sim_clock = self._lockstep or values['publish_clock']
        self._unicycle = model.name == 'unicycle'
        self._u_d = np.asarray(model.equilibrium_input, dtype=float)
        try:
            self._plant = Plant(model, self._initial_state(values['x0']), values['integrator'],
                                values['substeps'], values['process_noise'], values['seed'])
        except Exception as error:  # the model's (maybe user) code
            self._model = self._dims = None
            raise ConfigurationError(describe_error(error)) from None
        self._k = 0                      # steps taken; simulated time is k * ts
        self._u_applied = self._u_d.copy()
        self._u_held = None              # latest valid command
        self._u_received_ns = None       # when it arrived [ns, see _now_ns]
        self._stale = False              # the held command timed out (warned once)
        self._started = False            # lockstep: a first command has arrived
        self._offered = False            # state 0 has been published (the run has begun)
        self._published_wall = 0.0       # lockstep: wall time of the last state publication
        self._throttle = Throttle(WARN_PERIOD)

        self._state_bytes = conversions.JointStateWriter(model.state_labels)
        self._odom_bytes = None          # (frames, OdometryWriter) for the frames in use
        self._state_pub = self.create_publisher(JointState, 'state', OUTPUT_QOS)
        self._odom_pub = (self.create_publisher(Odometry, 'odom', OUTPUT_QOS)
                          if self._unicycle else None)
        self._clock_pub = (self.create_publisher(ClockMsg, '/clock', OUTPUT_QOS)
                           if self._sim_clock else None)
        self._cmd_reader = conversions.VectorReader(model.input_dim, 'cmd')
        self._cmd_subs = [
            self.create_subscription(Float64MultiArray, 'cmd', self._on_cmd, 10, raw=True)]
        if self._unicycle:
            twist = TwistStamped if values['stamped_cmd_vel'] else Twist
            self._cmd_subs.append(
                self.create_subscription(twist, 'cmd_vel', self._on_cmd_vel, 10))
        self._peers = (-1, 0)            # state readers, cmd writers last seen (start-up)
        self._pending = None             # lockstep: u_k, until the recorder stored step k
        self._progress = (-1, 0)         # a recorder's last report: state stamp, commands
        self._commands_needed = None     # commands the recorder must have stored to step
        self._progress_sub = (self.create_subscription(
            Int64MultiArray, PROGRESS_TOPIC, self._on_progress, PROGRESS_QOS)
            if self._lockstep else None)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_subscription(Float64MultiArray, '~/set_state', self._on_set_state, 10)
        mode = 'lockstep' if self._lockstep else f'real time at {1.0 / values["ts"]:g} Hz'
        self.get_logger().info(
            f'{model.name} ({values["integrator"]}), {mode}, x0 = '
            f'{np.array2string(self._plant.state, precision=6)}')

    def _activate(self):
        """Start stepping (after a :meth:`_deactivate`: from where the plant was held)."""
        self._stepping = True
        if self._lockstep:
            self._wall = Clock(clock_type=ClockType.STEADY_TIME)
            self.create_timer(0.05, self._lockstep_watch, clock=self._wall)
            if self._offered:  # resumed: the held state awaits its answer (a command held
                self._published_wall = time.monotonic()  # while inactive steps now)
                self._step_when_stored()
        else:
            self.create_timer(self._values['ts'], self._tick)

    def _deactivate(self):
        """Hold: no step until activated again (the caller removes the timers)."""
        self._stepping = False

    def _release(self):
        """Forget the model and the plant (the caller destroys the entities)."""
        self._model = self._dims = self._plant = None
        self._stepping = False

    # -- configuration -------------------------------------------------------------------------

    def _initial_state(self, x0):
        """Return the start state: ``x0``, or the paper example's, or zeros."""
        if len(x0):
            return np.asarray(x0, dtype=float)
        example = PAPER_EXAMPLES.get(self._model.name)
        if example is not None:
            return np.asarray(example.x0, dtype=float)
        return np.zeros(self._model.state_dim)

    def _check_combination(self, values):
        """Cross-parameter rules that need the model; return the refusal reason or None."""
        if self._model is None:  # not configured: checked by configure
            return None
        if values['integrator'] == 'rk4' and not self._model.has_continuous:
            return (f"integrator: 'rk4' needs a continuous-time model, {self._model.name} is "
                    "discrete (got 'rk4')")
        if len(values['x0']):
            try:
                x0 = self._model.check_state(values['x0'], what='x0')
            except ValueError as error:
                return f'x0: {error}'
            try:
                inside = self._model.in_domain(x0)
            except Exception as error:  # user code
                return f'x0: the domain check of {self._model.name} raised {describe_error(error)}'
            if not inside:
                return f'x0: outside the {self._model.name} domain (got {list(values["x0"])})'
        return None

    def _after_set_parameters(self, parameters):
        """Apply accepted live changes (validation already passed)."""
        for param in parameters:
            if param.name not in SIM_PARAMS.by_name:
                continue
            self._values = SIM_PARAMS.values(self)
            if param.name == 'process_noise' and self._plant is not None:
                self._plant.process_noise = self._values['process_noise']
        self.get_logger().info('parameters set: ' + ', '.join(
            f'{p.name}={p.value!r}' for p in parameters))

    # -- time and input ------------------------------------------------------------------------

    def _now_ns(self):
        """Return the current time [ns]: simulated (k * ts) or the node clock."""
        if self._sim_clock:
            return self._k * self._ts_ns
        return self.get_clock().now().nanoseconds

    def _warn(self, key, text):
        """Log a warning at most once per WARN_PERIOD wall seconds for each key."""
        if self._throttle.ready(key, time.monotonic()):
            self.get_logger().warning(text)

    def _input(self):
        """Return the input to apply now: the held command, or u_d if none or too old."""
        if self._u_held is None:
            return self._u_d
        timeout = self._values['cmd_timeout']
        if timeout > 0.0 and self._now_ns() - self._u_received_ns > timeout * _NS:
            if not self._stale:
                self._stale = True
                self.get_logger().warning(
                    f'no command for {timeout:g} s (cmd_timeout): applying u_d '
                    f'{self._u_d.tolist()}')
            return self._u_d
        return self._u_held

    def _accept(self, u):
        """Take a valid command: hold it and, in lockstep, step if it answers the state."""
        self._u_held = u
        self._u_received_ns = self._now_ns()
        if self._stale:
            self._stale = False
            self.get_logger().info('commands are back')
        if self._lockstep and self._offered:
            # State k was published when the previous command arrived (or at the start), so
            # this command is u_k: one step per command. Before state 0 was offered to enough
            # readers no command can answer it: it is only held.
            self._started = True
            self._pending = u
            self._step_when_stored()

    # -- the recorder in the loop (lockstep) ---------------------------------------------------

    def _on_progress(self, msg):
        """Take a recorder's report of what it has stored; step if it covers the last step."""
        if len(msg.data) >= 2:
            self._progress = (int(msg.data[0]), int(msg.data[1]))
            self._step_when_stored()

    def _recorder_has_stored(self):
        """
        Whether every matched recorder has stored state k and command u_k (none: True).

        The recorder reports the stamp of the last state it wrote and the commands written
        (:data:`gradnmpc_ros.ros.PROGRESS_TOPIC`); step k needs state k's stamp and one more
        command than step k - 1 needed.
        """
        if self._progress_sub.get_publisher_count() == 0:
            return True
        stamp, commands = self._progress
        if self._commands_needed is None:  # a recorder that joined after state 0
            self._commands_needed = commands + 1
        return stamp >= self._now_ns() and commands >= self._commands_needed

    def _step_when_stored(self, timed_out=False):
        """Step with the pending command once the recorder has stored the last step."""
        if not self._stepping or self._pending is None or not (
                timed_out or self._recorder_has_stored()):
            return
        u, self._pending = self._pending, None
        if self._commands_needed is not None:
            self._commands_needed += 1
        self._step_and_publish(u)

    def _on_cmd(self, raw):
        """
        Take u from std_msgs/Float64MultiArray (dropped with a warning if malformed).

        The subscription is raw: the controller's layout is read in place, any other is
        deserialized (:class:`~gradnmpc_ros.ros.conversions.VectorReader`).
        """
        try:
            u = self._model.check_input(self._cmd_reader(raw), what='cmd')
        except ValueError as error:
            self._warn('cmd', f'dropped a malformed command: {error}')
            return
        self._accept(u)

    def _on_cmd_vel(self, msg):
        """Take the unicycle's (v, omega) from cmd_vel (linear.x, angular.z)."""
        try:
            u = conversions.twist_to_input(msg)
        except ValueError as error:
            self._warn('cmd_vel', f'dropped a malformed cmd_vel: {error}')
            return
        self._accept(u)

    # -- stepping ------------------------------------------------------------------------------

    def _step(self, u):
        """
        Advance the plant one sampling period with input ``u``.

        A step that gives a non-finite state, or whose model code raises, leaves the plant at
        its last finite state (time still advances, so a lockstep controller is answered) and
        says why, throttled by the reason.
        """
        before = self._plant.state
        self._k += 1
        self._u_applied = np.asarray(u, dtype=float).copy()
        try:
            x = self._plant.step(u)
        except Exception as error:  # the model may be user code: any failure holds
            self._plant.set_state(before)
            self._warn('step_failed', f'the step of model {self._model.name!r} from '
                                      f'{before.tolist()} with u = {list(u)} raised '
                                      f'{describe_error(error)}: holding the last finite state')
            return
        if not np.all(np.isfinite(x)):
            self._plant.set_state(before)
            self._warn('diverged', f'the step from {before.tolist()} with u = {list(u)} gave a '
                                   'non-finite state: holding the last finite state')

    def _publish(self):
        """
        Publish the state, then /clock (if simulated) and, for the unicycle, odom.

        The state goes first: in lockstep the controller waits for it, and works on its answer
        while the rest goes out; a controller on simulated time takes the state's own stamp, so
        either order of state and /clock ticks it once. The messages go out pre-serialized
        (:class:`~gradnmpc_ros.ros.conversions.JointStateWriter`, ...).
        """
        stamp = self._now_ns()
        x = self._plant.state
        self._state_pub.publish(self._state_bytes(x, stamp))
        if self._clock_pub is not None:
            self._clock_pub.publish(conversions.serialized_clock(stamp))
        if self._odom_pub is not None:
            frames = (self._values['odom_frame'], self._values['base_frame'])
            if self._odom_bytes is None or self._odom_bytes[0] != frames:
                self._odom_bytes = (frames, conversions.OdometryWriter(*frames))
            self._odom_pub.publish(self._odom_bytes[1](x, stamp, self._u_applied))
        self._published_wall = time.monotonic()

    def _step_and_publish(self, u):
        """Lockstep: x_{k+1} = Plant.step(u_k), then publish it (it awaits its own answer)."""
        self._step(u)
        self._publish()

    def _tick(self):
        """Real-time timer: step with the current input, publish the new state."""
        if not self._offered:
            readers = self._state_pub.get_subscription_count()
            if readers < self._values['wait_for_readers']:
                if readers != self._peers[0]:
                    self.get_logger().info(
                        f'waiting for {self._values["wait_for_readers"]} subscribers of state '
                        f'before the simulation starts (have {readers})')
                self._peers = (readers, 0)
                return
            self._offered = True
            self._publish()
            return
        self._step(self._input())
        self._publish()

    def _lockstep_watch(self):
        """Lockstep, on the wall clock: offer state 0 until started, or time a step out."""
        waited = time.monotonic() - self._published_wall
        if not self._started:
            # A new reader of `state` or writer of `cmd` may be the controller: offer state 0
            # at once; otherwise repeat it slowly. Every publication restarts the period, so a
            # controller answering within REPUBLISH_PERIOD never sees state 0 twice.
            peers = (self._state_pub.get_subscription_count(),
                     sum(sub.get_publisher_count() for sub in self._cmd_subs))
            joined = any(now > before for now, before in zip(peers, self._peers))
            self._peers = peers
            readers = max(1, self._values['wait_for_readers'])
            recorder = (not self._values['wait_for_recorder']
                        or self._progress_sub.get_publisher_count() > 0)
            if peers[0] >= readers and recorder and (
                    joined or waited >= REPUBLISH_PERIOD or not self._offered):
                if not self._offered:
                    self._commands_needed = (self._progress[1] + 1 if
                                             self._progress_sub.get_publisher_count() else None)
                self._offered = True
                self._publish()
            elif not self._offered and joined:
                self.get_logger().info(
                    f'lockstep: waiting for {readers} subscribers of state'
                    f'{" and a recorder" if not recorder else ""} before publishing state 0 '
                    f'(have {peers[0]})')
            return
        timeout = self._values['lockstep_timeout']
        if timeout > 0.0 and waited >= timeout and self._pending is not None:
            self._warn('recorder', f'lockstep: the recorder has not stored step {self._k} '
                                   f'within {timeout:g} s (wall): stepping on; its log misses '
                                   'part of the run')
            self._commands_needed = None
            self._step_when_stored(timed_out=True)
        elif timeout > 0.0 and waited >= timeout:
            u = self._input()
            self._warn('lockstep', f'lockstep: no command for step {self._k} within '
                                   f'{timeout:g} s (wall): stepping with {u.tolist()}')
            self._step_and_publish(u)

    # -- services ------------------------------------------------------------------------------

    def _on_reset(self, request, response):
        """Go back to x0 (the parameter's current value), re-seed the noise, drop the command."""
        self._plant.seed = self._values['seed']
        x = self._plant.reset(self._initial_state(self._values['x0']))
        self._u_held = None
        self._u_applied = self._u_d.copy()
        self._publish()
        response.success = True
        response.message = f'reset to x0 = {x.tolist()} (seed {self._values["seed"]})'
        self.get_logger().info(response.message)
        return response

    def _on_set_state(self, msg):
        """Put the plant at the received state (validated; a bad one is refused with a log)."""
        try:
            x = conversions.from_float64_array(msg, self._model.state_dim, 'set_state')
            x = self._model.check_state(x, what='set_state')
            if not self._model.in_domain(x):
                raise ValueError(f'set_state: {x.tolist()} is outside the {self._model.name} '
                                 'domain')
        except Exception as error:  # ValueError, or the (user) model's domain check raised
            self.get_logger().warning(f'refused: {error}')
            return
        self._plant.set_state(x)
        self._publish()
        self.get_logger().info(f'state set to {x.tolist()}')


def build_parser():
    """Return the command line of `sim` (its ``--help``: usage, parameters, examples)."""
    return cli.node_parser(
        'sim', 'Simulate a model of gradnmpc_ros (the Wen & Jung examples or your own) and '
        'publish its state; the controller closes the loop over cmd (or cmd_vel).', SIM_PARAMS,
        ['ros2 run gradnmpc_ros sim --ros-args --params-file {config}/unicycle.yaml',
         'ros2 run gradnmpc_ros sim --ros-args -p model:=grimm -p process_noise:=0.01 '
         '-r __ns:=/robot1',
         "ros2 run gradnmpc_ros sim --ros-args -p model:=mypkg.models:bicycle -p x0:='[0, 1, 0]'"],
        topics='  pub state (sensor_msgs/JointState), odom (nav_msgs/Odometry, unicycle), '
        '/clock (lockstep)\n  sub cmd (std_msgs/Float64MultiArray), cmd_vel '
        '(geometry_msgs/TwistStamped, unicycle), ~/set_state\n  srv ~/reset (std_srvs/Trigger)',
        managed=True)


def main(args=None):
    """Run the `sim` node until interrupted; exit 2 on a bad configuration."""
    return end_program(run_node(Simulator, args, 'sim', ConfigurationError, build_parser()),
                       args is None)
