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
from gradnmpc_ros import CommandHistory, get_model, GradientNMPC
from gradnmpc_ros.core import kernels
from gradnmpc_ros.core.models import describe_error
from gradnmpc_ros.core.watchdog import ClockMonitor, DivergenceMonitor, StateWatchdog, Throttle
from gradnmpc_ros.processes import end_program
from gradnmpc_ros.ros import cli, COMMAND_QOS, conversions, OUTPUT_DEPTH, OUTPUT_QOS
from gradnmpc_ros.ros import PREDICTED_QOS
from gradnmpc_ros.ros.params import CONTROLLER_PARAMS, SENSIBLE_MAGNITUDE
from gradnmpc_ros.ros.spin import run_node
from nav_msgs.msg import Odometry, Path
import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64, Float64MultiArray
from std_srvs.srv import SetBool, Trigger

# Applied through the core's setters at the next tick (the others are read-only or node-level).
CORE_PARAMETERS = ('horizon', 'u_max', 'goal', 'h0', 'h_min', 'error_tolerance', 'refinement',
                   'reseed', 'reseed_threshold', 'reseed_candidates')
METRICS = ('predicted_error', 'predicted_error_before', 'state_error', 'step_size', 'sigma_min',
           'compute_time')
ODOM_FRAME = 'odom'
BASE_FRAME = 'base_link'
RECENT_TICKS = 10000  # ticks kept for the compute-time percentile on /diagnostics
HOLD_LOG_PERIOD = 5.0  # [s, wall] between repeated warnings for the same reason
READER_WAIT = 5.0  # [s, wall] longest wait for the discovered readers before the first act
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


class _TickStats:
    """Counters for /diagnostics: totals since start and a window since the last report."""

    def __init__(self):
        self.ticks = 0
        self.overruns = 0
        self.halvings = 0
        self.open_loop = 0
        self.held = 0
        self.failed = 0
        self.failure = None               # the last failed step's reason, while failing
        self.reseeds = 0
        self.last_reseed = None           # the reason of the last re-seed of the plan
        self.last = None
        self.max_input = 0.0
        self.recent_times = collections.deque(maxlen=RECENT_TICKS)
        self.new_window()

    def new_window(self):
        """Start a new reporting window."""
        self.window_times = []
        self.window_sigma = math.inf
        self.window_overruns = 0
        self.window_failed = 0
        self.window_reseeds = 0

    def fail(self, reason):
        """Count a tick whose step raised."""
        self.failed += 1
        self.window_failed += 1
        self.failure = reason

    def add(self, diag, tick_time, period, u):
        """
        Count one tick: core diagnostics, wall time of the whole tick [s], the command.

        The compute times kept are those of the whole tick (state checks, Algorithm 1, the
        command and every per-tick output), not only the core's step (``diag.compute_time``,
        on ``~/compute_time``): that is what must fit in ts.
        """
        self.ticks += 1
        self.failure = None
        self.last = diag
        self.max_input = max(self.max_input, float(np.max(np.abs(u))) if len(u) else 0.0)
        self.recent_times.append(float(tick_time))
        self.halvings += int(diag.halvings)
        self.open_loop += int(bool(diag.open_loop))
        if diag.reseeded:
            self.reseeds += 1
            self.window_reseeds += 1
            self.last_reseed = diag.reseeded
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
        try:
            self._model = get_model(values['model'], ts=values['ts'])
        except Exception as error:  # a user import string can fail in any way
            raise ValueError(f"model: cannot load {values['model']!r}: "
                             f'{describe_error(error)}') from None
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
        # Compile (or load) the numba kernels now, before any tick: never in the control loop.
        self.get_logger().info(kernels.warm_up(self._model))
        self._u_d = np.asarray(self._model.equilibrium_input, dtype=float)
        self._watchdog = StateWatchdog(self._checked_state, values['state_timeout'])
        self._tick_on_state = bool(values['tick_on_state'])
        self._wait_for_readers = int(values['wait_for_readers'])
        self._acting = False              # the outputs had their readers once: act from now
        self._reader_wait_since = None  # when a discovered reader was first waited for
        self._sigma_warn = float(values['sigma_min_warn'])
        self._publish_predicted = bool(values['publish_predicted'])
        self._pending = {}
        self._reset_requested = False
        self._hold_reason = None          # (rule, text) of the hold in force, None when acting
        self._throttle = Throttle(HOLD_LOG_PERIOD)
        self._divergence = DivergenceMonitor(values['divergence_time'])
        self._clock_watch = ClockMonitor(values['clock_timeout'])
        self._clock_stopped = 0.0         # wall seconds the node clock has stood still
        self._diagnostics_wall = -math.inf  # when the clock watch last published /diagnostics
        self._next_due = -math.inf        # sim time: the time base of the next state tick
        self._last_tick = -math.inf       # sim time: node-clock time of the last tick
        self._stats = _TickStats()
        self._is_unicycle = self._model.name == 'unicycle'
        self._last_yaw = None
        self._answered_key = None
        self._history = CommandHistory(self._u_d)
        self._delay_compensation = bool(values['delay_compensation'])
        self._actuation_delay = float(values['actuation_delay'])
        self._measured_at = None          # when the plant measured the latest state [s]

        # tick_on_state answers every state, so a burst (a replayed lockstep log, slow first
        # ticks) must queue, not drop; on a timer only the latest state matters.
        state_depth = OUTPUT_DEPTH if values['tick_on_state'] else 10
        if self._interface == 'vector':
            self._cmd_pub = self.create_publisher(Float64MultiArray, 'cmd', COMMAND_QOS)
            self._state_reader = conversions.JointStateReader(self._model.state_labels)
            self.create_subscription(JointState, 'state', self._on_state, state_depth, raw=True)
        else:
            cmd_type = TwistStamped if values['stamped_cmd_vel'] else Twist
            self._cmd_pub = self.create_publisher(cmd_type, 'cmd_vel', COMMAND_QOS)
            self.create_subscription(Odometry, 'odom', self._on_odom, state_depth)
        self._metric_pubs = {name: self.create_publisher(Float64, '~/' + name, OUTPUT_QOS)
                             for name in METRICS}
        self._open_loop_pub = self.create_publisher(Bool, '~/open_loop', OUTPUT_QOS)
        # The commands' latched history (cmd is volatile: COMMAND_QOS), for late recorders.
        self._command_bytes = conversions.VectorWriter(self._model.input_dim)
        self._command_pub = self.create_publisher(Float64MultiArray, '~/command', OUTPUT_QOS)
        self._states_pub = self.create_publisher(Float64MultiArray, '~/predicted_states',
                                                 PREDICTED_QOS)
        self._path_pub = (self.create_publisher(Path, '~/predicted_path', PREDICTED_QOS)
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
            self.create_timer(self._ts, self._on_timer)
            self.create_timer(CLOCK_CHECK_PERIOD, self._watch_clock,
                              clock=Clock(clock_type=ClockType.STEADY_TIME))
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
        except Exception as error:  # the model's (maybe user) code failed
            return f'model {self._model.name!r}: {describe_error(error)}'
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
            elif param.name == 'divergence_time':
                self._divergence.window = param.value
            elif param.name == 'clock_timeout':
                self._clock_watch.timeout = param.value
            elif param.name == 'publish_predicted':
                self._publish_predicted = bool(param.value)
            elif param.name == 'delay_compensation':
                self._delay_compensation = bool(param.value)
            elif param.name == 'actuation_delay':
                self._actuation_delay = float(param.value)

    def _apply_pending(self):
        """Hand staged parameter changes and a requested reset to the core."""
        if self._reset_requested:
            self._ctrl = self._build(CONTROLLER_PARAMS.values(self))
            self._pending.clear()
            self._reset_requested = False
            self._divergence.clear()
        if not self._pending:
            return
        settings = _core_settings({**CONTROLLER_PARAMS.values(self), **self._pending})
        if 'goal' in self._pending:
            self._divergence.clear()      # the state error jumps with the goal, by design
        self._ctrl.configure(**{name: settings[name] for name in self._pending})
        for name in list(self._pending):
            self.get_logger().info(f'{name} is now {self._pending.pop(name)}')

    # -- inputs --------------------------------------------------------------------------------

    def _now(self):
        """Node-clock time [s] (simulated time under use_sim_time)."""
        return self.get_clock().now().nanoseconds * 1e-9

    def _checked_state(self, x):
        """Return ``x`` as a valid state or raise ValueError naming the problem."""
        x = self._model.check_state(x)
        if np.max(np.abs(x)) > SENSIBLE_MAGNITUDE:
            raise ValueError(f'state {np.array2string(np.asarray(x), precision=4)} has a '
                             f'component beyond +-{SENSIBLE_MAGNITUDE:g}')
        if not self._model.in_domain(x):
            raise ValueError(f'state {np.array2string(np.asarray(x), precision=4)} is outside '
                             f'the domain of model {self._model.name!r}')
        return x

    def _on_state(self, raw):
        """
        Take a sensor_msgs/JointState (position = x, names = the model's state labels).

        The subscription is raw: the simulator's layout is read in place, any other is
        deserialized (:class:`~gradnmpc_ros.ros.conversions.JointStateReader`).
        """
        try:
            stamp_ns, position, msg = self._state_reader.read(raw)
        except Exception as error:  # bytes that do not deserialize: the reader's ValueError
            self._watchdog.reject(str(error) if isinstance(error, ValueError) else  # names them
                                  f'state: cannot read the message: {describe_error(error)}')
            return
        if self._tick_on_state and self._skip(stamp_ns, position):
            return
        try:
            x = self._state_reader.state(position, msg)
        except ValueError as error:
            self._watchdog.reject(str(error))
        else:
            self._accept_state(x, stamp_ns)
        self._after_state(stamp_ns)

    def _skip(self, stamp_ns, values):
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
            self._hold_log('no_reader', 'waiting for a subscriber on the command topic before '
                           'answering')
            return True
        waiting = None if self._acting else self._not_followed()
        if waiting is not None:
            self._hold_log('readers', f'{waiting} before the first answer')
            return True
        key = (stamp_ns, tuple(values))
        if key == self._answered_key:
            return True
        self._answered_key = key
        return False

    def _not_followed(self):
        """
        Return what the first tick waits for (None: it may act): its announced readers.

        The command and every per-tick output need ``wait_for_readers`` matched readers, and
        the command every reader the graph shows (discovered, so its match is moments away).
        Readers that have not matched within ``READER_WAIT`` s (a reader of an incompatible
        QoS never matches) are not waited for any longer (with a warning). A recorder needs no
        wait: the commands are latched (``COMMAND_QOS``), it is sent them from the first.
        """
        readers = self._wait_for_readers
        outputs = [self._cmd_pub, self._open_loop_pub, *self._metric_pubs.values()]
        if not all(pub.get_subscription_count() >= readers for pub in outputs):
            return (f'waiting for {readers} subscriber(s) on every output topic '
                    '(wait_for_readers)')
        topic = self._cmd_pub.topic_name
        infos = self.get_subscriptions_info_by_topic(topic)
        if self._cmd_pub.get_subscription_count() >= len(infos):
            return None
        waiting = f'waiting for the {len(infos)} subscriber(s) of {topic} to match'
        if self._reader_wait_since is None:
            self._reader_wait_since = time.monotonic()
        if time.monotonic() - self._reader_wait_since < READER_WAIT:
            return waiting
        if self._reader_wait_since > 0.0:
            self._reader_wait_since = -math.inf  # said once
            self.get_logger().warning(f'{waiting}: given up after {READER_WAIT:g} s, '
                                      'acting without it')
        return None

    def _on_odom(self, msg):
        """Take a nav_msgs/Odometry: x, y and the yaw of the orientation (unwrapped)."""
        pose = msg.pose.pose
        raw = (pose.position.x, pose.position.y, pose.orientation.x, pose.orientation.y,
               pose.orientation.z, pose.orientation.w)
        stamp_ns = conversions.stamp_to_ns(msg.header.stamp)
        if self._tick_on_state and self._skip(stamp_ns, raw):
            return
        try:
            x = conversions.from_odometry(msg)
        except ValueError as error:
            self._watchdog.reject(str(error))
        else:
            x[2] = unwrap_angle(x[2], self._last_yaw)
            if self._accept_state(x, stamp_ns):
                self._last_yaw = float(x[2])
        self._after_state(stamp_ns)

    def _after_state(self, stamp_ns):
        """Tick now if this state is awaited: tick_on_state, or a sim-time tick waiting."""
        if self._tick_on_state:
            self._tick()
            return
        if not self.get_parameter('use_sim_time').value:
            return
        now = self._now()
        state_time = max(stamp_ns * 1e-9, now)
        if state_time >= self._next_due - 0.5 * self._ts:
            self._next_due = state_time + self._ts
            self._last_tick = now
            self._tick()

    def _accept_state(self, x, stamp_ns):
        """
        Offer a state to the watchdog; keep when the plant measured it (for the delay).

        The header stamp is taken when it is plausible on this node's clock (not ahead of now,
        not older than a second; on simulated time up to a tick ahead, as when the simulator's
        /clock for it is still on its way); otherwise the receipt time stands in for it.
        """
        now = self._now()
        if self._watchdog.offer(x, now) is not None:
            return False
        measured = stamp_ns * 1e-9
        ahead = 1e-3 + (self._ts if self.get_parameter('use_sim_time').value else 0.0)
        self._measured_at = measured if now - 1.0 <= measured <= now + ahead else now
        return True

    def _tick_time(self, now):
        """
        Return the time of this tick's command: now, on simulated time no earlier than the state.

        A sim-time tick runs on the state's arrival, which can come before the /clock of its
        time (the simulator sends the state first): the command answers that time.
        """
        if self._measured_at is not None and self.get_parameter('use_sim_time').value:
            return max(now, self._measured_at)
        return now

    def _pending_inputs(self, now):
        """
        List the commands already sent that the plant applies before this tick's (sent ``now``).

        The command goes out after this tick's computation: the last tick's whole time (as
        /diagnostics counts it) stands in for it, plus ``actuation_delay``.
        """
        if self._tick_on_state or not self._delay_compensation or self._measured_at is None:
            return None
        recent = self._stats.recent_times
        # On simulated time the clock waits for the plant: wall compute time does not count.
        sim_time = self.get_parameter('use_sim_time').value
        compute = recent[-1] if recent and not sim_time else 0.0
        return self._history.pending(self._measured_at, now, self._ts,
                                     compute + self._actuation_delay)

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
        self._divergence.clear()
        response.success = True
        response.message = 'enabled' if request.data else 'disabled: publishing u_d'
        self.get_logger().info(response.message)
        return response

    # -- the tick ------------------------------------------------------------------------------

    def _on_timer(self):
        """
        Run a timer tick; on simulated time, tick on the states instead while they come.

        With ``use_sim_time`` a tick runs when a state arrives whose time (the later of its
        stamp and its receipt on the node clock) has reached the next tick time, ts after
        the time of the state ticked last (within half a period; the first state at once).
        Against the lockstep simulator, which publishes /clock k ts and then state k, each
        state is thus answered once with the command computed from it, whichever of the two
        messages is taken first, and as fast as the pair can go: a timer on simulated time
        only wakes on the wall clock. The timer still ticks when no state has ticked for one
        and a half periods of simulated time (the watchdog then holds on a stale state).
        """
        if not self.get_parameter('use_sim_time').value:
            self._tick()
            return
        now = self._now()
        if now - self._last_tick >= 1.5 * self._ts:
            self._last_tick = now
            self._tick()

    def _watch_clock(self):
        """Wall-clock timer: a node clock that stopped gives u_d, a log line and ERROR."""
        wall = time.monotonic()
        self._clock_stopped = self._clock_watch.stopped_for(
            self.get_clock().now().nanoseconds, wall)
        if not self._clock_stopped:
            return
        reason = (f'the node clock has stood at {self._now():.3f} s for '
                  f'{self._clock_stopped:.1f} s of wall time (clock_timeout '
                  f'{self._clock_watch.timeout:g} s; use_sim_time '
                  f"{str(self.get_parameter('use_sim_time').value).lower()}: is /clock "
                  'published?)')
        if self._stats.ticks or self._stats.held:
            self._hold('clock', reason)   # it ticked before: the clock was lost
        else:
            self._hold_log('clock', reason)
        if self._diagnostics_due(wall):
            self._publish_diagnostics()

    def _diagnostics_due(self, wall):
        """Whether the clock watch publishes /diagnostics now (the node-clock timer is dead)."""
        period = float(self.get_parameter('diagnostics_period').value)
        if period <= 0.0 or wall - self._diagnostics_wall < period:
            return False
        self._diagnostics_wall = wall
        return True

    def _tick(self):
        """One tick: the watchdog's verdict, then Algorithm 1 or u_d."""
        started = time.perf_counter()
        self._apply_pending()
        if not self._acting:
            waiting = self._not_followed()
            if waiting is not None:
                self._hold('readers', f'{waiting} before acting')
                return
            self._acting = True
        now = self._now()
        state, reason = self._watchdog.decide(now)
        if state is None:
            self._hold(self._watchdog.held_by, reason)
            return
        sent = self._tick_time(now)
        try:
            u = self._ctrl.step(state, self._pending_inputs(sent))
        except Exception as error:  # the model may be user code: any failure holds u_d
            reason = (f'the controller step failed (model {self._model.name!r}): '
                      f'{describe_error(error)}; the plan is reset')
            self._ctrl.reset()        # a plan that made the step fail must not be kept
            self._stats.fail(reason)
            self._hold('step_failed', reason)
            return
        self._publish_command(u, sent)
        if self._hold_reason is not None:
            self.get_logger().info(f'acting again after: {self._hold_reason[1]}')
            self._hold_reason = None
        self._publish_outputs()
        if self._ctrl.last.reseeded and self._throttle.ready('reseeded', time.monotonic()):
            self.get_logger().info(
                f're-seeded the plan ({self._ctrl.last.reseeded}): state error '
                f'{self._ctrl.last.state_error:.3g}, a fresh random sequence (reseed: auto)')
        self._stats.add(self._ctrl.last, time.perf_counter() - started, self._ts, u)
        self._divergence.add(now, self._ctrl.last.state_error)

    def _hold(self, rule, reason):
        """Publish u_d and say why (at once when the rule changes, then throttled)."""
        self._publish_command(self._u_d)
        self._stats.held += 1
        self._hold_log(rule, f'publishing u_d: {reason}')

    def _hold_log(self, rule, reason):
        """Warn about ``reason`` at once when its ``rule`` changes, then each HOLD_LOG_PERIOD s."""
        changed = self._hold_reason is None or self._hold_reason[0] != rule
        if self._throttle.ready(rule, time.monotonic(), changed):
            self.get_logger().warning(reason)
        self._hold_reason = (rule, reason)

    def _publish_command(self, u, sent=None):
        """Publish u on ``cmd`` (vector) or as a twist on ``cmd_vel``, and on ``~/command``."""
        self._history.record(self._now() if sent is None else sent, u)
        command = self._command_bytes(u)
        self._command_pub.publish(command)
        if self._interface == 'vector':
            self._cmd_pub.publish(command)
        elif self._cmd_pub.msg_type is Twist:
            self._cmd_pub.publish(conversions.input_to_twist(u))
        else:
            self._cmd_pub.publish(conversions.input_to_twist_stamped(
                u, self.get_clock().now().nanoseconds, BASE_FRAME))

    def _publish_outputs(self):
        """
        Per-tick metrics, and the predicted trajectory only if someone subscribes to it.

        The metrics always go out: their transient-local history gives a recorder that starts
        late the run from its first tick. The predicted trajectories (M+1 states a tick) are
        built only for a reader, with a short volatile history (``PREDICTED_QOS``: 2000 kept
        paths of M = 2000 would be 320 MB), and the path goes out pre-serialized
        (:func:`conversions.serialized_path`) so that it costs little at any horizon.
        """
        diag = self._ctrl.last
        for name, pub in self._metric_pubs.items():
            pub.publish(conversions.serialized_float64(getattr(diag, name)))
        self._open_loop_pub.publish(conversions.serialized_bool(diag.open_loop))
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

        ERROR while the watchdog holds for a state reason (missing, stale, malformed), while
        the steps fail (every tick of the last window failed; WARN if some did), while the node
        clock stands still (``clock_timeout``) and when the state error grew ten-fold over
        ``divergence_time``; WARN when disabled, when the state error grew two-fold over
        ``divergence_time``, when sigma_min(D_k) fell below ``sigma_min_warn`` or a tick
        overran ts in the last window; OK otherwise.
        """
        stats = self._stats
        now = self._now()
        state, reason = self._watchdog.decide(now)
        warnings = []
        level = DiagnosticStatus.OK
        if state is None and not self._watchdog.enabled:
            level = DiagnosticStatus.WARN
            warnings.append('disabled: publishing u_d')
        elif state is None:
            level = DiagnosticStatus.ERROR
            warnings.append(f'publishing u_d: {reason}')
        if self._clock_stopped:
            level = DiagnosticStatus.ERROR
            warnings.append(f'node clock stopped for {self._clock_stopped:.1f} s (wall): '
                            'publishing u_d')
        if stats.window_failed or stats.failure:
            every = stats.failure is not None and not stats.window_times
            level = max(level, DiagnosticStatus.ERROR if every else DiagnosticStatus.WARN)
            text = f'{stats.window_failed} step(s) failed' + (', none succeeded' if every else '')
            warnings.append(text + (f'; last: {stats.failure}' if stats.failure else ''))
        growth = self._divergence.growth(now) if state is not None else None
        if growth is not None:
            ratio, first, last = growth
            error = ratio >= DivergenceMonitor.ERROR_GROWTH
            level = max(level, DiagnosticStatus.ERROR if error else DiagnosticStatus.WARN)
            text = (f'diverging: the state error grew from {first:.3g} to {last:.3g} over '
                    f'{self._divergence.window:g} s (divergence_time)')
            warnings.append(text)
            if self._throttle.ready('diverging', time.monotonic()):
                self.get_logger().warning(text)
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
        if stats.window_reseeds:          # a note, not a fault (the remark after Theorem 1)
            warnings.append(f're-seeded the plan {stats.window_reseeds} time(s): '
                            f'{stats.last_reseed}')
        times = stats.window_times
        recent = list(stats.recent_times)
        age = self._watchdog.age(self._now())
        values = {
            'model': self._model.name,
            'backend': kernels.backend_label(self._ctrl.backend, self._model),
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
            're-seeds': stats.reseeds,
            'last re-seed': stats.last_reseed,
            'failed steps': stats.failed,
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

    def final_report(self):
        """
        On stopping: publish /diagnostics once more, the whole run's totals up to the last tick.

        Its readers (an experiment, a recorder stopped after the node) take it while the node
        flushes its publishers (:func:`gradnmpc_ros.ros.spin.run_nodes`); nothing is published
        with ``diagnostics_period`` 0.
        """
        if self.get_parameter('diagnostics_period').value > 0.0:
            self._publish_diagnostics()


def build_parser():
    """Return the command line of `controller` (its ``--help``: usage, parameters, examples)."""
    return cli.node_parser(
        'controller', 'Run one pass of Algorithm 1 of Wen & Jung (gradient-based NMPC on the '
        'predicted state error) on every tick and publish the command.', CONTROLLER_PARAMS,
        ['ros2 run gradnmpc_ros controller --ros-args --params-file {config}/unicycle.yaml',
         'ros2 run gradnmpc_ros controller --ros-args -p model:=double_chain -p horizon:=20 '
         "-p u_max:='[1.0, 1.0, 1.0]'",
         'ros2 param set /controller horizon 50     # on the running node, at the next tick'],
        topics='  sub state (sensor_msgs/JointState) or odom (interface diff_drive), goal, '
        'goal_pose\n  pub cmd (std_msgs/Float64MultiArray) or cmd_vel, ~/predicted_error, '
        '~/state_error, ~/step_size,\n      ~/sigma_min, ~/compute_time, ~/open_loop, '
        '~/predicted_states, ~/predicted_path, /diagnostics\n  srv ~/reset '
        '(std_srvs/Trigger), ~/enable (std_srvs/SetBool)')


def main(args=None):
    """Run the controller node until Ctrl-C, SIGTERM or an external shutdown."""
    return end_program(run_node(ControllerNode, args, 'controller', ValueError, build_parser()),
                       args is None)


if __name__ == '__main__':
    sys.exit(main())
