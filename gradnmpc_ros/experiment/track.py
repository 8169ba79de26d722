"""
The reference of a tracking config: the message the experiment sends, what the controller follows.

A config with a ``reference`` section (:func:`gradnmpc_ros.core.tracks.reference_from_config`)
is a tracking run: once the controller is up, and before the simulator's first state, the
experiment sends the reference on the controller's ``plan`` (the unicycle, nav_msgs/Path) or
``reference`` (any other model, trajectory_msgs/JointTrajectory) topic, unstamped, so its time
zero is the run's first state:

- the unicycle's path as its poses (x, y) without stamps, timed by the controller at
  ``path_speed`` (set to the section's ``speed``), when that gives the very reference of the
  config (a path without ``accel`` and with the default ``bound_fraction``, ``corner_angle``
  and ``resolution``: the figure-8); else the reference's points stamped at their times with
  their headings, the feedforward fitted by the controller on the model (the square);
- any other model's reference as its states at their times (no feedforward: the message has
  none).

:func:`message` reads the message back as the controller does
(:mod:`gradnmpc_ros.ros.conversions`), so the watcher measures the run against the reference
the controller follows.
"""

import math

import numpy as np

__all__ = ['message', 'Sent']


class Sent:
    """
    What an experiment sends for a tracking config.

    Attributes
    ----------
    topic : str
        ``plan`` or ``reference``.
    message : object
        The nav_msgs/Path or trajectory_msgs/JointTrajectory.
    reference : Reference
        The reference the controller reads from it (times from the first state).
    path_speed : float or None
        The controller's ``path_speed`` for an unstamped plan (None otherwise).
    how : str
        One line for the summary.

    """

    def __init__(self, topic, message, reference, path_speed, how):
        self.topic, self.message, self.reference = topic, message, reference
        self.path_speed, self.how = path_speed, how


def _same(a, b):
    """Say whether two references are equal array for array."""
    return (np.array_equal(a.times, b.times) and np.array_equal(a.states, b.states)
            and (a.inputs is None) == (b.inputs is None)
            and (a.inputs is None or np.array_equal(a.inputs, b.inputs)))


def _plan(xy, stamps_ns=None, headings=None):
    """Return a nav_msgs/Path in no frame through ``xy``, with stamps and headings if given."""
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path
    msg = Path()
    for i, (x, y) in enumerate(xy):
        pose = PoseStamped()
        pose.pose.position.x, pose.pose.position.y = float(x), float(y)
        if stamps_ns is not None:
            pose.header.stamp.sec, pose.header.stamp.nanosec = divmod(int(stamps_ns[i]), 10**9)
        if headings is not None:
            pose.pose.orientation.z = math.sin(0.5 * headings[i])
            pose.pose.orientation.w = math.cos(0.5 * headings[i])
        msg.poses.append(pose)
    return msg


def message(config, section):
    """
    Return the :class:`Sent` for a config's model and its ``reference`` section.

    ``config`` is an :class:`~gradnmpc_ros.experiment.config.Config` (model, controller
    parameters); ``config.reference`` is the reference the section describes.
    """
    from rclpy.serialization import serialize_message
    from gradnmpc_ros.core.tracks import path_poses
    from gradnmpc_ros.ros import conversions
    model, reference = config.model, config.reference
    u_max = list(config.controller['u_max']) or None
    section = section.get('ros__parameters', section)
    if model.name == 'unicycle':
        if section['kind'] in ('path', 'lemniscate'):
            speed = float(section['speed'])
            msg = _plan(path_poses(section))
            raw = serialize_message(msg)
            read = conversions.plan_to_reference(raw, model, speed, u_max).reference
            if _same(read, reference):
                return Sent('plan', msg, read, speed, f'{len(msg.poses)} poses on plan, '
                            f'unstamped, timed at path_speed {speed:g} m/s')
        stamps = np.round(reference.times * 1e9).astype(np.int64)
        msg = _plan(reference.states[:, :2], stamps, reference.states[:, 2])
        read = conversions.plan_to_reference(serialize_message(msg), model, 0.0, u_max)
        return Sent('plan', msg, read.reference, None, f'{len(msg.poses)} poses on plan, '
                    'stamped, the feedforward fitted on the model')
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    msg = JointTrajectory(joint_names=list(model.state_labels))
    for t, state in zip(reference.times, reference.states):
        point = JointTrajectoryPoint(positions=[float(v) for v in state])
        point.time_from_start.sec, point.time_from_start.nanosec = divmod(
            int(round(t * 1e9)), 10**9)
        msg.points.append(point)
    read = conversions.trajectory_to_reference(serialize_message(msg), model)
    return Sent('reference', msg, read.reference, None, f'{len(msg.points)} points on '
                'reference, states only (no feedforward)')
