# Run the controller for one example (a simulator or a robot publishes `state` or `odom`):
#   ros2 run gradnmpc_ros controller --ros-args --params-file config/unicycle.yaml
# Lockstep with the simulator (answer every state exactly once, deterministic):
#   ros2 run gradnmpc_ros controller --ros-args --params-file config/unicycle.yaml \
#       -p tick_on_state:=true
# As a managed (lifecycle) node, unconfigured until a bringup configures and activates it:
#   ros2 run gradnmpc_ros controller --managed --ros-args --params-file config/unicycle.yaml
#   ros2 lifecycle set /controller configure && ros2 lifecycle set /controller activate
"""The controller node: one pass of Algorithm 1 (Wen & Jung) per tick, over ROS 2 topics."""

import functools
import math
import sys
import time

from geometry_msgs.msg import PoseStamped
from gradnmpc_ros import get_model, GradientNMPC
from gradnmpc_ros.core import kernels
from gradnmpc_ros.core.models import describe_error
from gradnmpc_ros.core.supervisor import Clocks, SUPERVISION_SETTINGS, Supervisor
from gradnmpc_ros.processes import end_program
from gradnmpc_ros.ros import cli, conversions, OUTPUT_DEPTH
from gradnmpc_ros.ros.controller_outputs import ControllerOutputs, ODOM_FRAME
from gradnmpc_ros.ros.params import CONTROLLER_PARAMS, SENSIBLE_MAGNITUDE
from gradnmpc_ros.ros.reference_input import ReferenceInput
from gradnmpc_ros.ros.spin import run_node
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger

# Applied through the core's setters at the next tick (the others are read-only or node-level).
CORE_PARAMETERS = ('horizon', 'u_max', 'goal', 'h0', 'h_min', 'error_tolerance', 'refinement',
                   'reseed', 'reseed_threshold', 'reseed_candidates')
CLOCK_CHECK_PERIOD = 0.25  # [s, wall] how often the node clock is looked at (clock_timeout)


def unwrap_angle(angle, previous):
    """
    Return ``angle`` shifted by a multiple of 2 pi to lie within pi of ``previous`` [rad].

    Odometry reports the yaw in (-pi, pi]; the unicycle model's theta is continuous, so a
    robot that turned past pi must not see a 2 pi jump in its state (and its error).
    """
    if previous is None:
        return angle
    return previous + math.remainder(angle - previous, 2.0 * math.pi)


def _core_settings(values):
    """Turn parameter values into GradientNMPC keyword arguments (empty arrays mean None)."""
    return {
        'horizon': int(values['horizon']),
        'u_max': list(values['u_max']) or None,
        'goal': list(values['goal']) or None,
        'h0': float(values['h0']),
        'h_min': float(values['h_min']),
        'refinement': values['refinement'],
        'error_tolerance': float(values['error_tolerance']),
        'reseed': values['reseed'],
        'reseed_threshold': float(values['reseed_threshold']),
        'reseed_candidates': int(values['reseed_candidates']),
    }


def _load_model(values):
    """Return the model the parameter values name (ValueError saying why it cannot load)."""
    try:
        return get_model(values['model'], ts=values['ts'])
    except Exception as error:  # a user import string can fail in any way
        raise ValueError(f"model: cannot load {values['model']!r}: "
                         f'{describe_error(error)}') from None


def _build(model, values):
    """Make a controller from parameter values (raises ValueError with the core's reason)."""
    return GradientNMPC(model, initial_sequence=values['initial_sequence'],
                        seed=int(values['seed']), **_core_settings(values))


def _combination_problem(model, values):
    """Cross-parameter rules (e.g. the goal in the model's domain): the core accepts all."""
    try:
        _build(model, values)
    except (ValueError, TypeError) as error:
        return str(error)
    except Exception as error:  # the model's (maybe user) code failed
        return f'model {model.name!r}: {describe_error(error)}'
    return None


def _pose_goal(msg):
    """Return the unicycle goal of a geometry_msgs/PoseStamped in the odometry frame."""
    frame = msg.header.frame_id
    if frame not in ('', ODOM_FRAME):
        raise ValueError(f"frame '{frame}' is not '{ODOM_FRAME}' (no tf lookup here)")
    return conversions.pose_to_goal(msg)


class ControllerNode(Node):
    """
    Gradient-based NMPC of Wen & Jung as a ROS 2 node.

    Each tick asks the :class:`~gradnmpc_ros.core.supervisor.Supervisor` whether it may act
    on the latest state, runs one pass of Algorithm 1 (:meth:`GradientNMPC.step`, eqs.
    (7)-(12) and the shift (9)) and publishes the command; otherwise it publishes u_d and says
    why. Parameters come from the shared table (``gradnmpc_ros.ros.params``); ``horizon``,
    ``u_max``, ``goal``, ``h0``, ``h_min``, ``error_tolerance`` and ``refinement`` apply at the
    next tick, ``model``, ``ts``, ``interface``, ``stamped_cmd_vel`` and ``tick_on_state`` are
    read-only (restart the node), ``initial_sequence`` and ``seed`` apply at the next
    ``~/reset``. With ``tick_on_state`` (the simulator in lockstep) a tick runs when a state
    arrives, so each state is answered exactly once (:meth:`Supervisor.answers`).
    """

    def __init__(self, **kwargs):
        super().__init__('controller', **kwargs)
        self._declare()
        self._bring_up()

    # -- set-up: declare, configure, activate (a managed node runs them as its transitions) -----

    def _declare(self):
        """Declare the parameters and their checks; nothing is loaded yet."""
        CONTROLLER_PARAMS.declare(self)
        self._model = self._dims = self._supervisor = self._outputs = None
        self._check_combination = None
        self._ticking = False
        CONTROLLER_PARAMS.install(self, lambda: CONTROLLER_PARAMS.values(self),
                                  lambda: self._dims, self._combination_hook)
        self.add_post_set_parameters_callback(self._after_set_parameters)

    def _bring_up(self):
        """Configure and activate at once (the managed node waits for its transitions)."""
        self._configure()
        self._activate()

    def _combination_hook(self, values):
        """Check the cross-parameter rules once a model is loaded (none before)."""
        return None if self._check_combination is None else self._check_combination(values)

    def _configure(self):
        """Check the parameters, load the model, warm the kernels, make topics and services."""
        values = CONTROLLER_PARAMS.values(self)
        model = _load_model(values)
        dims = {'n': model.state_dim, 'm': model.input_dim}
        check = functools.partial(_combination_problem, model)
        problem = CONTROLLER_PARAMS.check_values(values, dims, check)
        if problem is not None:
            raise ValueError(f'bad controller parameters: {problem}')
        if values['interface'] == 'diff_drive' and model.name != 'unicycle':
            raise ValueError(f"interface 'diff_drive' needs the unicycle model "
                             f'(got {model.name!r})')
        self._model, self._dims, self._check_combination = model, dims, check
        self._ts, self._interface = float(values['ts']), values['interface']
        controller = _build(self._model, values)
        # Compile (or load) the numba kernels now, before any tick: never in the control loop.
        self.get_logger().info(kernels.warm_up(self._model))
        self._tick_on_state = bool(values['tick_on_state'])
        wanted = int(values['wait_for_readers'])
        self._publish_predicted = bool(values['publish_predicted'])
        self._pending, self._reset_requested = {}, False
        self._last_yaw = self._unanswered = None
        clocks = Clocks(now=lambda: self._now(), wall=lambda: time.monotonic(),
                        stopwatch=lambda: time.perf_counter(),
                        simulated=lambda: self.get_parameter('use_sim_time').value)
        self._supervisor = Supervisor(
            controller, clocks, self.get_logger(), self._ts, lockstep=self._tick_on_state,
            readers=lambda: self._outputs.missing_readers(wanted), magnitude=SENSIBLE_MAGNITUDE,
            **{name: values[name] for name in SUPERVISION_SETTINGS})

        # tick_on_state answers every state, so a burst (a replayed lockstep log, slow first
        # ticks) must queue, not drop; on a timer only the latest state matters.
        state_depth = OUTPUT_DEPTH if values['tick_on_state'] else 10
        self._outputs = ControllerOutputs(self, self._model, self._interface,
                                          values['stamped_cmd_vel'])
        if self._interface == 'vector':
            self._state_reader = conversions.JointStateReader(self._model.state_labels)
            self.create_subscription(JointState, 'state', self._on_state, state_depth, raw=True)
        else:
            self.create_subscription(Odometry, 'odom', self._on_odom, state_depth)
        self.create_subscription(Float64MultiArray, 'goal', self._on_goal, 10)
        if self._model.name == 'unicycle':
            self.create_subscription(PoseStamped, 'goal_pose', self._on_goal_pose, 10)
        self._references = ReferenceInput(
            self, self._model, self._ts, self._tick_on_state,
            lambda source, goal: self._request_goal(source, list, goal), ODOM_FRAME)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_service(SetBool, '~/enable', self._on_enable)
        mode = 'on every state' if self._tick_on_state else f'every {self._ts:g} s'
        self.get_logger().info(f'{self._model.name}: horizon {controller.horizon}, u_max '
                               f'{values["u_max"] or "none"}, interface {self._interface}, '
                               f'ticking {mode}')

    def _activate(self):
        """Start ticking; after a :meth:`_deactivate`, act again as ``~/enable`` true does."""
        if not self._supervisor.watchdog.enabled:
            self._supervisor.enable(True)
        self._ticking = True
        unanswered, self._unanswered = self._unanswered, None
        if unanswered is not None:  # the state that came while inactive (tick_on_state)
            unanswered()
        if not self._tick_on_state:
            self.create_timer(self._ts, self._on_timer)
            self.create_timer(CLOCK_CHECK_PERIOD, self._watch_clock,
                              clock=Clock(clock_type=ClockType.STEADY_TIME))
        period = self.get_parameter('diagnostics_period').value
        if period > 0.0:
            self.create_timer(period, self._publish_diagnostics)

    def _deactivate(self):
        """Publish u_d once and stop ticking (the caller removes the timers); keep the plan."""
        self._ticking = False
        self._supervisor.enable(False)
        self._publish_command(self._supervisor.u_d)

    def _release(self):
        """Forget the model, the plan and the outputs (the caller destroys the entities)."""
        self._model = self._dims = self._supervisor = self._outputs = None
        self._check_combination = self._unanswered = self._references = None
        self._ticking = False

    # -- configuration -------------------------------------------------------------------------

    def _after_set_parameters(self, parameters):
        """Stage accepted changes; the core ones are applied at the start of the next tick."""
        if self._supervisor is None:  # not configured: configure reads the values
            return
        for param in parameters:
            if param.name in CORE_PARAMETERS:
                self._pending[param.name] = CONTROLLER_PARAMS.values(self)[param.name]
            elif param.name in SUPERVISION_SETTINGS:
                self._supervisor.apply(param.name, param.value)
            elif param.name == 'publish_predicted':
                self._publish_predicted = bool(param.value)
            if param.name == 'goal':
                self._references.cancel()  # a new goal ends the tracking

    def _apply_pending(self):
        """Hand staged parameter changes and a requested reset to the core."""
        if self._reset_requested:
            self._supervisor.restart(_build(self._model, CONTROLLER_PARAMS.values(self)))
            self._pending.clear()
            self._reset_requested = False
        if not self._pending:
            return
        settings = _core_settings({**CONTROLLER_PARAMS.values(self), **self._pending})
        self._supervisor.configure({name: settings[name] for name in self._pending})
        for name in list(self._pending):
            self.get_logger().info(f'{name} is now {self._pending.pop(name)}')

    # -- inputs --------------------------------------------------------------------------------

    def _now(self):
        """Node-clock time [s] (simulated time under use_sim_time)."""
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_state(self, raw):
        """Take a sensor_msgs/JointState, raw (position = x, names = the model's labels)."""
        if self._held_back(self._on_state, raw):
            return
        try:
            stamp_ns, position, msg = self._state_reader.read(raw)
        except Exception as error:  # bytes that do not deserialize: the reader's ValueError
            self._supervisor.reject(str(error) if isinstance(error, ValueError) else  # names them
                                    f'state: cannot read the message: {describe_error(error)}')
            return
        if self._tick_on_state and self._skip(stamp_ns, position):
            return
        try:
            x = self._state_reader.state(position, msg)
        except ValueError as error:
            self._supervisor.reject(str(error))
        else:
            self._supervisor.offer(x, stamp_ns)
        self._after_state(stamp_ns)

    def _skip(self, stamp_ns, values):
        """tick_on_state: whether not to answer this state (:meth:`Supervisor.answers`)."""
        readers = self._outputs.command.get_subscription_count()
        return not self._supervisor.answers(stamp_ns, values, readers)

    def _on_odom(self, msg):
        """Take a nav_msgs/Odometry: x, y and the yaw of the orientation (unwrapped)."""
        if self._held_back(self._on_odom, msg):
            return
        pose = msg.pose.pose
        raw = (pose.position.x, pose.position.y, pose.orientation.x, pose.orientation.y,
               pose.orientation.z, pose.orientation.w)
        stamp_ns = conversions.stamp_to_ns(msg.header.stamp)
        if self._tick_on_state and self._skip(stamp_ns, raw):
            return
        try:
            x = conversions.from_odometry(msg)
        except ValueError as error:
            self._supervisor.reject(str(error))
        else:
            x[2] = unwrap_angle(x[2], self._last_yaw)
            if self._supervisor.offer(x, stamp_ns):
                self._last_yaw = float(x[2])
        self._after_state(stamp_ns)

    def _held_back(self, take, message):
        """
        Inactive with tick_on_state: keep the latest state for activate, which answers it.

        The lockstep simulator publishes its next state once it has the answer to the last:
        answered on activate, the loop goes on at once (not after the sim's lockstep_timeout).
        """
        if self._ticking or not self._tick_on_state:
            return False
        self._unanswered = functools.partial(take, message)
        return True

    def _after_state(self, stamp_ns):
        """Tick now if this state is awaited: tick_on_state, or a sim-time tick waiting."""
        if self._ticking and self._supervisor.state_ticks(stamp_ns):
            self._tick()

    def _pending_inputs(self, sent):
        """List the commands already sent that the plant applies before this tick's."""
        return self._supervisor.pending_inputs(sent)

    def _on_goal(self, msg):
        """Take a goal x_d (std_msgs/Float64MultiArray of n values)."""
        self._request_goal('goal', conversions.from_float64_array, msg, self._model.state_dim,
                           'goal')

    def _on_goal_pose(self, msg):
        """Take a unicycle goal (geometry_msgs/PoseStamped, e.g. RViz's 2D Goal Pose)."""
        self._request_goal('goal_pose', _pose_goal, msg)

    def _request_goal(self, source, read, *message):
        """Set the ``goal`` parameter read from a message (validated once, seen by ros2 param)."""
        n = self._model.state_dim
        try:
            goal = [float(v) for v in read(*message)]
            if len(goal) != n:
                raise ValueError(f'goal must have {n} values {list(self._model.state_labels)} '
                                 f'(got {len(goal)})')
        except ValueError as error:
            self.get_logger().warning(f'{source} refused: {error}')
            return
        result = self.set_parameters([Parameter('goal', Parameter.Type.DOUBLE_ARRAY, goal)])[0]
        if result.successful:
            self.get_logger().info(f'{source}: new goal {goal}')
        else:
            self.get_logger().warning(f'{source} refused: {result.reason}')

    def _on_reset(self, request, response):
        """Forget the plan: the next tick starts from a fresh initial sequence."""
        self._reset_requested = response.success = True
        response.message = 'plan forgotten; a new initial sequence is used at the next tick'
        return response

    def _on_enable(self, request, response):
        """Enable (true) or disable (false: publish u_d) the controller."""
        response.success, response.message = True, self._supervisor.enable(request.data)
        return response

    # -- the tick ------------------------------------------------------------------------------

    def _on_timer(self):
        """Run a timer tick; on simulated time, tick on the states instead while they come."""
        if self._supervisor.timer_ticks():
            self._tick()

    def _watch_clock(self):
        """Wall-clock timer: a node clock that stopped gives u_d, a log line and ERROR."""
        verdict = self._supervisor.watch_clock(self.get_clock().now().nanoseconds)
        if verdict is None:
            return
        self._send(verdict)
        if self._supervisor.diagnostics_due(self.get_parameter('diagnostics_period').value):
            self._publish_diagnostics()

    def _tick(self):
        """One tick: the supervisor's verdict, then Algorithm 1's command or u_d."""
        supervisor = self._supervisor
        supervisor.begin_tick()
        self._apply_pending()
        verdict = supervisor.decide()
        if verdict.acts:
            t = self._references.tick_time(supervisor.controller, supervisor.state_time())
            verdict = supervisor.step(verdict, self._pending_inputs(verdict.sent), t)
        self._send(verdict)
        if verdict.acts:
            self._outputs.tick(supervisor.controller, self._publish_predicted, self._ts)
            self._references.ticked(supervisor.controller, verdict.state)
            supervisor.end_tick(verdict)

    def _send(self, verdict):
        """Publish the verdict's command (if any), then let the supervisor say it."""
        if verdict.command is not None:
            self._publish_command(verdict.command, verdict.sent)
        self._supervisor.announce(verdict)

    def _publish_command(self, u, sent=None):
        """Publish the command ``u`` of time ``sent`` [s] (None: now)."""
        self._supervisor.record(u, sent)
        self._outputs.send(u)

    # -- diagnostics ---------------------------------------------------------------------------

    def _publish_diagnostics(self):
        """Publish the aggregate status and start a new statistics window."""
        self._outputs.diagnostics(*self._references.annotate(*self._supervisor.report()))

    def final_report(self):
        """
        On stopping: publish /diagnostics once more, the whole run's totals up to the last tick.

        Its readers (an experiment, a recorder stopped after the node) take it while the node
        flushes its publishers (:func:`gradnmpc_ros.ros.spin.run_nodes`); not if disabled.
        """
        if self._outputs is not None and self.get_parameter('diagnostics_period').value > 0.0:
            self._publish_diagnostics()


def build_parser():
    """Return the command line of `controller` (its ``--help``: usage, parameters, examples)."""
    return cli.node_parser(
        'controller', 'Run one pass of Algorithm 1 of Wen & Jung (gradient-based NMPC on the '
        'predicted state error) on every tick and publish the command.', CONTROLLER_PARAMS,
        ['ros2 run gradnmpc_ros controller --ros-args --params-file {config}/unicycle.yaml',
         'ros2 run gradnmpc_ros controller --ros-args -p model:=double_chain -p horizon:=20 '
         "-p u_max:='[1.0, 1.0, 1.0]'",
         'ros2 param set /controller horizon 50     # on the running node, at the next tick',
         'ros2 run gradnmpc_ros controller --managed --ros-args --params-file '
         '{config}/unicycle.yaml   # then: ros2 lifecycle set /controller configure, activate'],
        topics='  sub state (sensor_msgs/JointState) or odom (interface diff_drive), goal, '
        'goal_pose,\n      plan (nav_msgs/Path), reference (trajectory_msgs/JointTrajectory)\n'
        '  pub cmd (std_msgs/Float64MultiArray) or cmd_vel, ~/predicted_error, '
        '~/state_error, ~/step_size,\n      ~/sigma_min, ~/compute_time, ~/open_loop, '
        '~/predicted_states, ~/predicted_path,\n      ~/tracking_error, ~/reference_path, '
        '/diagnostics\n  srv ~/reset '
        '(std_srvs/Trigger), ~/enable (std_srvs/SetBool)', managed=True)


def main(args=None):
    """Run the controller node until Ctrl-C, SIGTERM or an external shutdown."""
    return end_program(run_node(ControllerNode, args, 'controller', ValueError, build_parser()),
                       args is None)


if __name__ == '__main__':
    sys.exit(main())
