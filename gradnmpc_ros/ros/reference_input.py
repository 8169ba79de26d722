"""
The controller's references to follow: the ``plan`` and ``reference`` topics and their outputs.

rclpy glue beside :class:`~gradnmpc_ros.controller_node.ControllerNode`: the messages are read
into a core Reference by :mod:`~gradnmpc_ros.ros.conversions` (``plan_to_reference``,
``trajectory_to_reference``), followed by a :class:`~gradnmpc_ros.core.tracking.Tracking`
(time zero, the tick times, progress), and the tracking is reported on ``~/tracking_error``,
``~/reference_path`` (unicycle, while read; both made at the first reference, so a run that
follows none has neither) and in the /diagnostics message.

A new message replaces the reference at once; one without poses or points stops the tracking
and parks the robot where it is (the ``goal`` parameter is set to the last state acted on); a
plan of one pose is a goal. A message that cannot be followed is refused with one warning and
the previous reference (or goal) is kept. A new goal (``goal``, ``goal_pose``, the parameter)
stops the tracking too.
"""

from gradnmpc_ros.core.models import describe_error
from gradnmpc_ros.core.tracking import Tracking
from gradnmpc_ros.ros import conversions, OUTPUT_QOS
from nav_msgs.msg import Path
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64
from trajectory_msgs.msg import JointTrajectory

__all__ = ['REFERENCE_PATH_QOS', 'ReferenceInput']

#: QoS of ``~/reference_path``: latched like the other outputs, but only the latest (a path
#: can hold 100,000 poses).
REFERENCE_PATH_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                                reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.TRANSIENT_LOCAL)


class ReferenceInput:
    """
    The subscriptions, the tracking and the outputs of the references a controller follows.

    Parameters
    ----------
    node : rclpy.node.Node
        The controller node (its ``path_speed`` and ``u_max`` parameters are read when a plan
        arrives).
    model : Model
        The controlled model; only the unicycle takes ``plan`` and has ``~/reference_path``.
    ts : float
        The tick period [s].
    counted : bool
        Ticks answer states (``tick_on_state``): the reference's clock counts them.
    set_goal : callable
        ``set_goal(source, values)``: set the ``goal`` parameter (a plan of one pose, parking).
    frame_id : str
        The controller's frame: plans and trajectories in another one are refused.

    """

    def __init__(self, node, model, ts, counted, set_goal, frame_id):
        self._node = node
        self._model = model
        self._set_goal = set_goal
        self._frame = frame_id
        self.tracking = Tracking(ts, counted)
        self._last_state = None            # the state of the last acting tick (parking)
        self._shown = None                 # what ~/reference_path shows: (reference,) or None
        self._error = self._path = None    # the outputs, made at the first reference
        node.create_subscription(JointTrajectory, 'reference', self._on_reference, 10,
                                 raw=True)
        if model.name == 'unicycle':
            node.create_subscription(Path, 'plan', self._on_plan, 10, raw=True)

    # -- messages ------------------------------------------------------------------------------

    def _on_plan(self, raw):
        """Take a nav_msgs/Path, raw (unicycle): follow it, stop (empty), go to its one pose."""
        values = self._node.get_parameters(['path_speed', 'u_max'])
        self._take('plan', conversions.plan_to_reference, raw, self._model,
                   values[0].value, list(values[1].value) or None, self._frame)

    def _on_reference(self, raw):
        """Take a trajectory_msgs/JointTrajectory of states, raw: follow it, or stop (empty)."""
        self._take('reference', conversions.trajectory_to_reference, raw, self._model,
                   self._frame)

    def _take(self, source, read, *args):
        """Read a message with ``read``; refuse it in one line or act on what it asks."""
        logger = self._node.get_logger()
        try:
            incoming = read(*args)
        except Exception as error:  # a ValueError names the problem; anything else is a bug
            text = str(error) if isinstance(error, ValueError) else describe_error(error)
            for prefix in ('reference refused: ', 'path refused: '):
                text = text[len(prefix):] if text.startswith(prefix) else text
            kept = (f'still tracking the previous {self.tracking.source}'
                    if self.tracking.active else 'the goal is unchanged')
            logger.warning(f'{source} refused: {text}; {kept}')
            return
        if incoming.goal is not None:
            logger.warning(f'{source} has one pose: taken as a goal, not a path to follow')
            self.cancel()
            self._set_goal(source, incoming.goal)
        elif incoming.reference is None:
            self.cancel()
            if self._last_state is None:
                logger.info(f'{source} is empty: not tracking (no state yet to park at)')
            else:
                logger.info(f'{source} is empty: tracking stopped, parking where the robot is')
                self._set_goal(source, self._last_state)
        else:
            start = None if incoming.start_ns is None else incoming.start_ns * 1e-9
            logger.info(self.tracking.follow(incoming.reference, source, start))
            self._make_outputs()

    def _make_outputs(self):
        """Create ``~/tracking_error`` and ``~/reference_path`` once something is followed."""
        if self._error is not None:
            return
        node = self._node
        self._error = node.create_publisher(Float64, '~/tracking_error', OUTPUT_QOS)
        if self._model.name == 'unicycle':
            self._path = node.create_publisher(Path, '~/reference_path', REFERENCE_PATH_QOS)

    def cancel(self):
        """Stop tracking (a new goal, an empty message); say so if it was tracking."""
        if self.tracking.cancel():
            self._node.get_logger().info('tracking stopped')

    # -- ticks ---------------------------------------------------------------------------------

    def tick_time(self, controller, state_time):
        """
        Return t_k for the core's ``step`` (None when not tracking), the reference handed over.

        ``state_time`` [s] is the time of the state the tick acts on; the controller (a fresh
        one after ``~/reset``) gets the active reference when it does not have it yet.
        """
        reference = self.tracking.reference
        if controller.reference is not reference:
            controller.reference = reference
        return self.tracking.tick_time(state_time)

    def ticked(self, controller, state):
        """After an acting tick: note the state, publish the error and the path if read."""
        self._last_state = [float(v) for v in state]
        tracking = self.tracking
        if tracking.active and controller.last is not None:
            error = controller.last.state_error  # |x_k - r(t_k)|, angles wrapped (the core)
            line = tracking.ticked(controller.last.reference_time, error)
            self._error.publish(conversions.serialized_float64(error))
            if line:
                self._node.get_logger().info(line)
        self._show_path()

    def _show_path(self):
        """
        Publish ``~/reference_path`` when it has readers and shows another reference.

        Built once per reference (from its first tick, when its time zero is known) and once,
        empty, after the tracking stopped; nothing while nobody reads it.
        """
        if self._path is None or self._path.get_subscription_count() == 0:
            return
        tracking = self.tracking
        shown = (tracking.reference,) if tracking.active else None
        if shown == self._shown or (tracking.active and tracking.start is None):
            return
        start_ns = (int(round(tracking.start * 1e9)) if tracking.active else
                    self._node.get_clock().now().nanoseconds)
        self._path.publish(conversions.serialized_reference_path(
            tracking.reference, max(start_ns, 0), self._frame))
        self._shown = shown

    def annotate(self, level, message, values):
        """Return /diagnostics (level, message, values) with the tracking's progress added."""
        progress = self.tracking.progress()
        if progress is None:
            return level, message, values
        values = {**values, 'tracking': progress}
        if self.tracking.error is not None:
            values['tracking_error'] = self.tracking.error
        return level, f'{message}; {progress}', values
