# Run the controller for one example (a simulator or a robot publishes `state` or `odom`):
#   ros2 run gradnmpc_ros controller --ros-args --params-file config/unicycle.yaml
# Lockstep with the simulator (answer every state exactly once, deterministic):
#   ros2 run gradnmpc_ros controller --ros-args --params-file config/unicycle.yaml \
#       -p tick_on_state:=true
"""The controller node: one pass of Algorithm 1 (Wen & Jung) per tick, over ROS 2 topics."""

import collections
import math
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, Twist, TwistStamped
from gradnmpc_ros import get_model, GradientNMPC
from gradnmpc_ros.core.watchdog import StateWatchdog
from gradnmpc_ros.ros import conversions, OUTPUT_DEPTH
from gradnmpc_ros.ros.params import CONTROLLER_PARAMS
from gradnmpc_ros.ros.spin import run_node
from nav_msgs.msg import Odometry, Path
import numpy as np
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64, Float64MultiArray
from std_srvs.srv import SetBool, Trigger

# Applied through the core's setters at the next tick (the others are read-only or node-level).
CORE_PARAMETERS = ('horizon', 'u_max', 'goal', 'h0', 'h_min', 'error_tolerance', 'refinement')
METRICS = ('predicted_error', 'predicted_error_before', 'state_error', 'step_size', 'sigma_min',
           'compute_time')
ODOM_FRAME = 'odom'
BASE_FRAME = 'base_link'
RECENT_TICKS = 10000  # ticks kept for the compute-time percentile on /diagnostics
HOLD_LOG_PERIOD = 5.0  # [s, wall] between repeated warnings for the same reason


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
    }


class _TickStats:
    """Counters for /diagnostics: totals since start and a window since the last report."""

    def __init__(self):
        self.ticks = 0
        self.overruns = 0
        self.halvings = 0
        self.open_loop = 0
        self.held = 0
        self.last = None
        self.max_input = 0.0
        self.recent_times = collections.deque(maxlen=RECENT_TICKS)
        self.new_window()

    def new_window(self):
        """Start a new reporting window."""
        self.window_times = []
        self.window_sigma = math.inf
        self.window_overruns = 0

    def add(self, diag, tick_time, period, u):
        """
        Count one tick: core diagnostics, wall time of the whole tick [s], the command.

        The compute times kept are those of the whole tick (state checks, Algorithm 1, the
        command and every per-tick output), not only the core's step (``diag.compute_time``,
        on ``~/compute_time``): that is what must fit in ts.
        """
        self.ticks += 1
        self.last = diag
        self.max_input = max(self.max_input, float(np.max(np.abs(u))) if len(u) else 0.0)
        self.recent_times.append(float(tick_time))
        self.halvings += int(diag.halvings)
        self.open_loop += int(bool(diag.open_loop))
        self.window_times.append(float(tick_time))
        if math.isfinite(diag.sigma_min):
            self.window_sigma = min(self.window_sigma, float(diag.sigma_min))
        if tick_time > period:
            self.overruns += 1
            self.window_overruns += 1


class ControllerNode(Node):
    """
    Gradient-based NMPC of Wen & Jung as a ROS 2 node.

    Each tick takes the latest state, asks :class:`StateWatchdog` whether it may act on it,
    runs one pass of Algorithm 1 (:meth:`GradientNMPC.step`, eqs. (7)-(12) and the shift (9))
    and publishes the command; otherwise it publishes u_d and says why. Parameters come from
    the shared table (``gradnmpc_ros.ros.params``); ``horizon``, ``u_max``, ``goal``, ``h0``,
    ``h_min``, ``error_tolerance`` and ``refinement`` apply at the next tick, ``model``, ``ts``,
    ``interface``, ``stamped_cmd_vel`` and ``tick_on_state`` are read-only (restart the node),
    ``initial_sequence`` and ``seed`` apply at the next ``~/reset``.

    With ``tick_on_state`` (the simulator in lockstep) a tick runs when a state arrives, so
    each state is answered exactly once with the command computed from it; a state is not
    answered while the command topic has no subscriber, nor when it repeats the state
    answered last (the simulator re-publishes state 0 until its first command arrives).
    """

    def __init__(self, **kwargs):
        super().__init__('controller', **kwargs)
        values = CONTROLLER_PARAMS.declare(self)
        self._model = get_model(values['model'], ts=values['ts'])
        self._dims = {'n': self._model.state_dim, 'm': self._model.input_dim}
        problem = CONTROLLER_PARAMS.check_values(values, self._dims, self._check_combination)
        if problem is not None:
            raise ValueError(f'bad controller parameters: {problem}')
        self._ts = float(values['ts'])
        self._interface = values['interface']
        if self._interface == 'diff_drive' and self._model.name != 'unicycle':
            raise ValueError(f"interface 'diff_drive' needs the unicycle model "
                             f'(got {self._model.name!r})')
        self._ctrl = self._build(values)
        self._u_d = np.asarray(self._model.equilibrium_input, dtype=float)
        self._watchdog = StateWatchdog(self._checked_state, values['state_timeout'])
        self._tick_on_state = bool(values['tick_on_state'])
        self._wait_for_readers = int(values['wait_for_readers'])
        self._acting = False              # the outputs had their readers once: act from now
        self._sigma_warn = float(values['sigma_min_warn'])
        self._publish_predicted = bool(values['publish_predicted'])
        self._pending = {}
        self._reset_requested = False
        self._hold_reason = None
        self._hold_logged = -math.inf
        self._stats = _TickStats()
        self._is_unicycle = self._model.name == 'unicycle'
        self._last_yaw = None
        self._answered_key = None

        if self._interface == 'vector':
            self._cmd_pub = self.create_publisher(Float64MultiArray, 'cmd', OUTPUT_DEPTH)
            self.create_subscription(JointState, 'state', self._on_state, 10)
        else:
            cmd_type = TwistStamped if values['stamped_cmd_vel'] else Twist
            self._cmd_pub = self.create_publisher(cmd_type, 'cmd_vel', OUTPUT_DEPTH)
            self.create_subscription(Odometry, 'odom', self._on_odom, 10)
        self._metric_pubs = {name: self.create_publisher(Float64, '~/' + name, OUTPUT_DEPTH)
                             for name in METRICS}
        self._open_loop_pub = self.create_publisher(Bool, '~/open_loop', OUTPUT_DEPTH)
        self._states_pub = self.create_publisher(Float64MultiArray, '~/predicted_states',
                                                 OUTPUT_DEPTH)
        self._path_pub = (self.create_publisher(Path, '~/predicted_path', OUTPUT_DEPTH)
                          if self._is_unicycle else None)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_subscription(Float64MultiArray, 'goal', self._on_goal, 10)
        if self._is_unicycle:
            self.create_subscription(PoseStamped, 'goal_pose', self._on_goal_pose, 10)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_service(SetBool, '~/enable', self._on_enable)

        CONTROLLER_PARAMS.install(self, lambda: CONTROLLER_PARAMS.values(self), self._dims,
                                  self._check_combination)
        self.add_post_set_parameters_callback(self._after_set_parameters)

        if not self._tick_on_state:
            self.create_timer(self._ts, self._tick)
        if values['diagnostics_period'] > 0.0:
            self.create_timer(values['diagnostics_period'], self._publish_diagnostics)
        mode = 'on every state' if self._tick_on_state else f'every {self._ts:g} s'
        self.get_logger().info(
            f'{self._model.name}: horizon {self._ctrl.horizon}, '
            f'u_max {values["u_max"] or "none"}, '
            f'interface {self._interface}, ticking {mode}')

    # -- configuration -------------------------------------------------------------------------

    def _build(self, values):
        """Make a controller from parameter values (raises ValueError with the core's reason)."""
        return GradientNMPC(self._model, initial_sequence=values['initial_sequence'],
                            seed=int(values['seed']), **_core_settings(values))

    def _check_combination(self, values):
        """Cross-parameter rules (e.g. the goal in the model's domain): the core accepts all."""
        try:
            self._build(values)
        except (ValueError, TypeError) as error:
            return str(error)
        return None

    def _after_set_parameters(self, parameters):
        """Stage accepted changes; the core ones are applied at the start of the next tick."""
        for param in parameters:
            if param.name in CORE_PARAMETERS:
                self._pending[param.name] = CONTROLLER_PARAMS.values(self)[param.name]
            elif param.name == 'state_timeout':
                self._watchdog.timeout = param.value
            elif param.name == 'sigma_min_warn':
                self._sigma_warn = float(param.value)
            elif param.name == 'publish_predicted':
                self._publish_predicted = bool(param.value)

    def _apply_pending(self):
        """Hand staged parameter changes and a requested reset to the core."""
        if self._reset_requested:
            self._ctrl = self._build(CONTROLLER_PARAMS.values(self))
            self._pending.clear()
            self._reset_requested = False
        if not self._pending:
            return
        settings = _core_settings({**CONTROLLER_PARAMS.values(self), **self._pending})
        for name in list(self._pending):
            setattr(self._ctrl, name, settings[name])
            self.get_logger().info(f'{name} is now {self._pending.pop(name)}')

    # -- inputs --------------------------------------------------------------------------------

    def _now(self):
        """Node-clock time [s] (simulated time under use_sim_time)."""
        return self.get_clock().now().nanoseconds * 1e-9

    def _checked_state(self, x):
        """Return ``x`` as a valid state or raise ValueError naming the problem."""
        x = self._model.check_state(x)
        if not self._model.in_domain(x):
            raise ValueError(f'state {np.array2string(np.asarray(x), precision=4)} is outside '
                             f'the domain of model {self._model.name!r}')
        return x

    def _on_state(self, msg):
        """Take a sensor_msgs/JointState (position = x, names = the model's state labels)."""
        if self._tick_on_state and self._skip(msg.header.stamp, msg.position):
            return
        try:
            x = conversions.from_joint_state(msg, self._model.state_labels)
        except ValueError as error:
            self._watchdog.reject(str(error))
        else:
            self._watchdog.offer(x, self._now())
        if self._tick_on_state:
            self._tick()

    def _skip(self, stamp, values):
        """
        tick_on_state: whether not to answer this state (rules in the class docstring).

        A state is not answered while nobody subscribes to the command (the answer would be
        lost and the plan advanced for nothing; the lockstep simulator re-publishes state 0
        until its first command arrives), nor when it repeats the state answered last (same
        stamp and values): its command is already on its way, and stepping again would
        advance the plan twice for one plant step. The first state is also left unanswered
        until every per-tick output has ``wait_for_readers`` subscribers (a recorder that
        matched late would miss the first ticks).
        """
        if self._cmd_pub.get_subscription_count() == 0:
            self._hold_log('waiting for a subscriber on the command topic before answering')
            return True
        if not self._acting and not self._outputs_followed():
            self._hold_log(f'waiting for {self._wait_for_readers} subscriber(s) on '
                           'every output topic before the first answer (wait_for_readers)')
            return True
        key = (conversions.stamp_to_ns(stamp), tuple(values))
        if key == self._answered_key:
            return True
        self._answered_key = key
        return False

    def _outputs_followed(self):
        """Whether the command and every per-tick output have ``wait_for_readers`` readers."""
        readers = self._wait_for_readers
        outputs = [self._cmd_pub, self._open_loop_pub, *self._metric_pubs.values()]
        return all(pub.get_subscription_count() >= readers for pub in outputs)

    def _on_odom(self, msg):
        """Take a nav_msgs/Odometry: x, y and the yaw of the orientation (unwrapped)."""
        pose = msg.pose.pose
        raw = (pose.position.x, pose.position.y, pose.orientation.x, pose.orientation.y,
               pose.orientation.z, pose.orientation.w)
        if self._tick_on_state and self._skip(msg.header.stamp, raw):
            return
        try:
            x = conversions.from_odometry(msg)
        except ValueError as error:
            self._watchdog.reject(str(error))
        else:
            x[2] = unwrap_angle(x[2], self._last_yaw)
            if self._watchdog.offer(x, self._now()) is None:
                self._last_yaw = float(x[2])
        if self._tick_on_state:
            self._tick()

    def _request_goal(self, goal, source):
        """Set the ``goal`` parameter (so it is validated once and visible to ros2 param)."""
        goal = [float(v) for v in goal]
        if len(goal) != self._model.state_dim:
            self.get_logger().warning(
                f'{source} refused: goal must have {self._model.state_dim} values '
                f'{list(self._model.state_labels)} (got {len(goal)})')
            return
        result = self.set_parameters([Parameter('goal', Parameter.Type.DOUBLE_ARRAY, goal)])[0]
        if result.successful:
            self.get_logger().info(f'{source}: new goal {goal}')
        else:
            self.get_logger().warning(f'{source} refused: {result.reason}')

    def _on_goal(self, msg):
        """Take a goal x_d (std_msgs/Float64MultiArray of n values)."""
        try:
            goal = conversions.from_float64_array(msg, self._model.state_dim, 'goal')
        except ValueError as error:
            self.get_logger().warning(f'goal refused: {error}')
            return
        self._request_goal(goal, 'goal')

    def _on_goal_pose(self, msg):
        """Take a unicycle goal (geometry_msgs/PoseStamped, e.g. RViz's 2D Goal Pose)."""
        frame = msg.header.frame_id
        if frame not in ('', ODOM_FRAME):
            self.get_logger().warning(
                f"goal_pose refused: frame '{frame}' is not '{ODOM_FRAME}' (no tf lookup here)")
            return
        try:
            goal = conversions.pose_to_goal(msg)
        except ValueError as error:
            self.get_logger().warning(f'goal_pose refused: {error}')
            return
        self._request_goal(goal, 'goal_pose')

    def _on_reset(self, request, response):
        """Forget the plan: the next tick starts from a fresh initial sequence."""
        self._reset_requested = True
        response.success = True
        response.message = 'plan forgotten; a new initial sequence is used at the next tick'
        return response

    def _on_enable(self, request, response):
        """Enable (true) or disable (false: publish u_d) the controller."""
        self._watchdog.enabled = bool(request.data)
        response.success = True
        response.message = 'enabled' if request.data else 'disabled: publishing u_d'
        self.get_logger().info(response.message)
        return response

    # -- the tick ------------------------------------------------------------------------------

    def _tick(self):
        """One tick: the watchdog's verdict, then Algorithm 1 or u_d."""
        started = time.perf_counter()
        self._apply_pending()
        if not self._acting:
            if not self._outputs_followed():
                self._hold(f'waiting for {self._wait_for_readers} subscriber(s) on every output '
                           'topic before acting (wait_for_readers)')
                return
            self._acting = True
        state, reason = self._watchdog.decide(self._now())
        if state is None:
            self._hold(reason)
            return
        try:
            u = self._ctrl.step(state)
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as error:
            self._hold(f'the controller step failed: {error}')
            return
        self._publish_command(u)
        if self._hold_reason is not None:
            self.get_logger().info(f'acting again after: {self._hold_reason}')
            self._hold_reason = None
        self._publish_outputs()
        self._stats.add(self._ctrl.last, time.perf_counter() - started, self._ts, u)

    def _hold(self, reason):
        """Publish u_d and say why (at once when the reason changes, then throttled)."""
        self._publish_command(self._u_d)
        self._stats.held += 1
        self._hold_log(f'publishing u_d: {reason}')

    def _hold_log(self, reason):
        """Warn about ``reason`` at once when it changes, then every HOLD_LOG_PERIOD s."""
        wall = time.monotonic()
        if reason != self._hold_reason or wall - self._hold_logged >= HOLD_LOG_PERIOD:
            self.get_logger().warning(reason)
            self._hold_logged = wall
        self._hold_reason = reason

    def _publish_command(self, u):
        """Publish u on ``cmd`` (vector) or as a twist on ``cmd_vel`` (diff_drive)."""
        if self._interface == 'vector':
            self._cmd_pub.publish(conversions.to_float64_array(u))
        elif self._cmd_pub.msg_type is Twist:
            self._cmd_pub.publish(conversions.input_to_twist(u))
        else:
            self._cmd_pub.publish(conversions.input_to_twist_stamped(
                u, self.get_clock().now().nanoseconds, BASE_FRAME))

    def _publish_outputs(self):
        """
        Per-tick metrics and the predicted trajectory, each only if someone subscribes.

        An output nobody reads is not built (a fleet's controllers mostly have no readers of
        them); the predicted path goes out pre-serialized (:func:`conversions.serialized_path`)
        so that it costs little at any horizon.
        """
        diag = self._ctrl.last
        for name, pub in self._metric_pubs.items():
            if pub.get_subscription_count():
                pub.publish(Float64(data=float(getattr(diag, name))))
        if self._open_loop_pub.get_subscription_count():
            self._open_loop_pub.publish(Bool(data=bool(diag.open_loop)))
        if not self._publish_predicted:
            return
        states = None
        if self._states_pub.get_subscription_count():
            states = np.asarray(self._ctrl.predicted_states, dtype=float)
            self._states_pub.publish(conversions.to_float64_array(states))
        if self._path_pub is not None and self._path_pub.get_subscription_count():
            if states is None:
                states = np.asarray(self._ctrl.predicted_states, dtype=float)
            self._path_pub.publish(conversions.serialized_path(
                states, self.get_clock().now().nanoseconds, self._ts, ODOM_FRAME))

    # -- diagnostics ---------------------------------------------------------------------------

    def health(self):
        """
        Aggregate status: (level, message, key-values) for /diagnostics.

        ERROR while the watchdog holds for a state reason (missing, stale, malformed); WARN when
        disabled, when sigma_min(D_k) fell below ``sigma_min_warn`` or a tick overran ts in the
        last window; OK otherwise.
        """
        stats = self._stats
        state, reason = self._watchdog.decide(self._now())
        warnings = []
        level = DiagnosticStatus.OK
        if state is None and not self._watchdog.enabled:
            level = DiagnosticStatus.WARN
            warnings.append('disabled: publishing u_d')
        elif state is None:
            level = DiagnosticStatus.ERROR
            warnings.append(f'publishing u_d: {reason}')
        if self._sigma_warn > 0.0 and stats.window_sigma < self._sigma_warn:
            level = max(level, DiagnosticStatus.WARN)
            warnings.append(f'D_k near-singular: sigma_min {stats.window_sigma:.3g} < '
                            f'{self._sigma_warn:g}')
        if stats.window_overruns:
            level = max(level, DiagnosticStatus.WARN)
            warnings.append(f'{stats.window_overruns} tick(s) overran the period {self._ts:g} s')
        last = stats.last
        if not warnings:
            warnings.append('controlling' if last is None else
                            f'controlling: predicted error {last.predicted_error:.3g}')
        times = stats.window_times
        recent = list(stats.recent_times)
        age = self._watchdog.age(self._now())
        values = {
            'model': self._model.name,
            'horizon': self._ctrl.horizon,
            'predicted error': None if last is None else last.predicted_error,
            'state error': None if last is None else last.state_error,
            'sigma_min': None if last is None else last.sigma_min,
            'mean compute time [ms]': 1e3 * float(np.mean(times)) if times else None,
            'max compute time [ms]': 1e3 * float(np.max(times)) if times else None,
            f'mean compute time, last {RECENT_TICKS} ticks [ms]':
                1e3 * float(np.mean(recent)) if recent else None,
            f'p99 compute time, last {RECENT_TICKS} ticks [ms]':
                1e3 * float(np.percentile(recent, 99)) if recent else None,
            'max |u|': stats.max_input,
            'ticks': stats.ticks,
            'overruns': stats.overruns,
            'halvings': stats.halvings,
            'open-loop ticks': stats.open_loop,
            'held ticks (u_d)': stats.held,
            'state age [s]': age,
            'enabled': self._watchdog.enabled,
        }
        return level, '; '.join(warnings), values

    def _publish_diagnostics(self):
        """Publish the aggregate status and start a new statistics window."""
        level, message, values = self.health()
        status = DiagnosticStatus(level=level, name=f'{self.get_fully_qualified_name()}: NMPC',
                                  message=message, hardware_id=self._model.name)
        status.values = [KeyValue(key=key, value='n/a' if value is None else
                                  (f'{value:.6g}' if isinstance(value, float) else str(value)))
                         for key, value in values.items()]
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(array)
        self._stats.new_window()


def main(args=None):
    """Run the controller node until Ctrl-C, SIGTERM or an external shutdown."""
    return run_node(ControllerNode, args, 'controller', ValueError)


if __name__ == '__main__':
    sys.exit(main())
