"""
The controller node's outputs: the command, the per-tick metrics, the predicted trajectories.

rclpy glue beside :class:`~gradnmpc_ros.controller_node.ControllerNode`: the publishers (their
QoS in :mod:`gradnmpc_ros.ros`), each message written from plain values
(:mod:`~gradnmpc_ros.ros.conversions`), /diagnostics from the supervisor's status
(:meth:`~gradnmpc_ros.core.supervisor.Supervisor.health`).
"""

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Twist, TwistStamped
from gradnmpc_ros.core.diagnostics import diagnostic_text
from gradnmpc_ros.ros import COMMAND_QOS, conversions, OUTPUT_QOS, PREDICTED_QOS
from nav_msgs.msg import Path
import numpy as np
from std_msgs.msg import Bool, Float64, Float64MultiArray

__all__ = ['BASE_FRAME', 'ControllerOutputs', 'METRICS', 'ODOM_FRAME']

#: The per-tick metrics, each on ``~/<name>`` (a field of TickDiagnostics).
METRICS = ('predicted_error', 'predicted_error_before', 'state_error', 'step_size', 'sigma_min',
           'compute_time')
ODOM_FRAME = 'odom'
BASE_FRAME = 'base_link'


class ControllerOutputs:
    """
    The publishers of a controller node and how each output is written.

    Parameters
    ----------
    node : rclpy.node.Node
        The controller node.
    model : Model
        The controlled model (the command's size; a unicycle also gets ``~/predicted_path``).
    interface : str
        ``'vector'`` (``cmd``, std_msgs/Float64MultiArray) or ``'diff_drive'`` (``cmd_vel``).
    stamped_cmd_vel : bool
        diff_drive: geometry_msgs/TwistStamped rather than Twist.

    """

    def __init__(self, node, model, interface, stamped_cmd_vel):
        self._node = node
        self._model = model
        self._vector = conversions.VectorWriter(model.input_dim)
        if interface == 'vector':
            self.command = node.create_publisher(Float64MultiArray, 'cmd', COMMAND_QOS)
        else:
            cmd_type = TwistStamped if stamped_cmd_vel else Twist
            self.command = node.create_publisher(cmd_type, 'cmd_vel', COMMAND_QOS)
        self.metrics = {name: node.create_publisher(Float64, '~/' + name, OUTPUT_QOS)
                        for name in METRICS}
        self.open_loop = node.create_publisher(Bool, '~/open_loop', OUTPUT_QOS)
        # The commands' latched history (cmd is volatile: COMMAND_QOS), for late recorders.
        self._history = node.create_publisher(Float64MultiArray, '~/command', OUTPUT_QOS)
        self._states = node.create_publisher(Float64MultiArray, '~/predicted_states',
                                             PREDICTED_QOS)
        self._path = (node.create_publisher(Path, '~/predicted_path', PREDICTED_QOS)
                      if model.name == 'unicycle' else None)
        self._diagnostics = node.create_publisher(DiagnosticArray, '/diagnostics', 10)

    def send(self, u):
        """Publish u on ``cmd`` (vector) or as a twist on ``cmd_vel``, and on ``~/command``."""
        command = self._vector(u)
        self._history.publish(command)
        if self.command.msg_type is Float64MultiArray:
            self.command.publish(command)
        elif self.command.msg_type is Twist:
            self.command.publish(conversions.input_to_twist(u))
        else:
            self.command.publish(conversions.input_to_twist_stamped(
                u, self._node.get_clock().now().nanoseconds, BASE_FRAME))

    def tick(self, controller, predicted, ts):
        """
        Per-tick metrics, and (``predicted``) the predicted trajectory if someone reads it.

        The metrics always go out: their transient-local history gives a recorder that starts
        late the run from its first tick. The predicted trajectories (M+1 states a tick) are
        built only for a reader, with a short volatile history (``PREDICTED_QOS``: 2000 kept
        paths of M = 2000 would be 320 MB), and the path goes out pre-serialized
        (:func:`conversions.serialized_path`, a pose every ``ts``) so that it costs little at
        any horizon.
        """
        diag = controller.last
        for name, pub in self.metrics.items():
            pub.publish(conversions.serialized_float64(getattr(diag, name)))
        self.open_loop.publish(conversions.serialized_bool(diag.open_loop))
        if not predicted:
            return
        states = None
        if self._states.get_subscription_count():
            states = np.asarray(controller.predicted_states, dtype=float)
            self._states.publish(conversions.to_float64_array(states))
        if self._path is not None and self._path.get_subscription_count():
            if states is None:
                states = np.asarray(controller.predicted_states, dtype=float)
            self._path.publish(conversions.serialized_path(
                states, self._node.get_clock().now().nanoseconds, ts, ODOM_FRAME))

    def missing_readers(self, wanted):
        """
        Return what the first act waits for: (required, discovered), each a text or None.

        Required: ``wanted`` (``wait_for_readers``) matched readers on the command and every
        per-tick output. Discovered: every reader of the command the graph shows (so its match
        is moments away); the supervisor stops waiting for those after a while (a reader of an
        incompatible QoS never matches). A recorder needs no wait: it reads the latched
        ``~/command``.
        """
        outputs = [self.command, self.open_loop, *self.metrics.values()]
        if not all(pub.get_subscription_count() >= wanted for pub in outputs):
            return (f'waiting for {wanted} subscriber(s) on every output topic '
                    '(wait_for_readers)'), None
        topic = self.command.topic_name
        infos = self._node.get_subscriptions_info_by_topic(topic)
        if self.command.get_subscription_count() >= len(infos):
            return None, None
        return None, f'waiting for the {len(infos)} subscriber(s) of {topic} to match'

    def diagnostics(self, level, message, values):
        """Publish /diagnostics: the status (level 0 OK, 1 WARN, 2 ERROR) and its key-values."""
        status = DiagnosticStatus(level=bytes([level]), message=message,
                                  name=f'{self._node.get_fully_qualified_name()}: NMPC',
                                  hardware_id=self._model.name)
        status.values = [KeyValue(key=key, value=diagnostic_text(value))
                         for key, value in values.items()]
        array = DiagnosticArray(status=[status])
        array.header.stamp = self._node.get_clock().now().to_msg()
        self._diagnostics.publish(array)
