"""
References from messages: nav_msgs/Path and trajectory_msgs/JointTrajectory to a core Reference.

What the controller's ``plan`` and ``reference`` topics carry, read from the serialized bytes
of a raw subscription into a :class:`~gradnmpc_ros.core.reference.Reference` (times relative
to the message's time zero) and that time zero, checked cheapest first; every problem is a
:class:`ValueError` of one line, so the node keeps what it had and says why. The bytes are read
in place (:class:`_CdrReader`): rclpy's deserialization of a long trajectory builds a Python
object per point (6.6 s for 100,000 points on the shared 2-core machine, the executor and so the
ticks stopped meanwhile), and a message of too many points is refused from its count alone. The
reference goes back out as a nav_msgs/Path (:func:`serialized_reference_path`, for RViz).
"""

from dataclasses import dataclass
import struct
from typing import Optional

from geometry_msgs.msg import Quaternion
from gradnmpc_ros.core.reference import MAX_REFERENCE_POINTS, path_reference, Reference
from gradnmpc_ros.core.tracks import model_inputs
from gradnmpc_ros.ros.conversions.messages import finite_vector, NS_PER_S, quaternion_to_yaw
from gradnmpc_ros.ros.conversions.serialized import serialized_path
import numpy as np

__all__ = ['IncomingReference', 'plan_to_reference', 'serialized_reference_path',
           'trajectory_to_reference']


@dataclass(frozen=True)
class IncomingReference:
    """
    What a reference message asks for.

    Parameters
    ----------
    reference : Reference or None
        The reference, its times relative to ``start_ns``; None for an empty message (stop
        tracking, park where the robot is) and for a goal.
    start_ns : int or None
        Time zero: the header stamp [ns], None when unset (the first tick after arrival).
    goal : ndarray or None
        A plan of one pose: the goal (x, y, yaw) it names.

    """

    reference: Optional[Reference] = None
    start_ns: Optional[int] = None
    goal: Optional[np.ndarray] = None


class _CdrReader:
    """
    Read the fields of serialized ROS message bytes (CDR, either byte order) in order.

    Alignment counts from the body, after the 4-byte encapsulation header. Bytes that end
    early or are of another encoding raise ValueError naming ``what``.
    """

    def __init__(self, raw, what):
        raw = bytes(raw)
        if len(raw) < 4 or raw[0] != 0 or raw[1] not in (0, 1):
            raise ValueError(f'{what}: cannot read the message (not CDR)')
        self.raw, self.what, self.pos = raw, what, 4
        self.order = '<' if raw[1] == 1 else '>'

    def _take(self, fmt, size, align):
        start = 4 + -(-(self.pos - 4) // align) * align
        if start + size > len(self.raw):
            raise ValueError(f'{self.what}: cannot read the message (it ends at byte '
                             f'{len(self.raw)})')
        self.pos = start + size
        return struct.unpack_from(self.order + fmt, self.raw, start)

    def u32(self):
        """Read a uint32 (a sequence length)."""
        return self._take('I', 4, 4)[0]

    def stamp_ns(self):
        """Read a builtin_interfaces Time or Duration (int32 sec, uint32 nanosec) as ns."""
        sec, nanosec = self._take('iI', 8, 4)
        return sec * NS_PER_S + nanosec

    def string(self):
        """Read a text field: its length (counting the NUL), then its bytes."""
        size = self.u32()
        data = self._take(f'{size}s', size, 1)[0]
        return data.rstrip(b'\0').decode(errors='replace')

    def doubles(self, count=None):
        """Read ``count`` float64, or a sequence of them (its length first)."""
        count = self.u32() if count is None else count
        return self._take(f'{count}d', 8 * count, 8) if count else ()

    def header(self):
        """Read a std_msgs/Header: (stamp [ns], frame_id)."""
        return self.stamp_ns(), self.string()

    def count(self, what):
        """Read a sequence length, refused above MAX_REFERENCE_POINTS before any element."""
        count = self.u32()
        if count > MAX_REFERENCE_POINTS:
            raise ValueError(f'{count} {what}, at most {MAX_REFERENCE_POINTS} are accepted')
        return count


def _check_frame(frame, frame_id, what):
    if frame not in ('', frame_id):
        raise ValueError(f"{what} is in frame '{frame}', the controller's is '{frame_id}' "
                         '(no tf lookup here)')


def _yaw(quaternion):
    """Return the yaw of (x, y, z, w) (ValueError for a zero or non-finite one)."""
    x, y, z, w = quaternion
    return quaternion_to_yaw(Quaternion(x=x, y=y, z=z, w=w))


def plan_to_reference(raw, model, speed, u_max=None, frame_id='odom'):
    """
    Read a unicycle reference from the bytes of a nav_msgs/Path.

    Pose stamps that increase give the times (relative to the header stamp, or to the first
    pose's stamp when the header has none) and each pose's yaw the heading, with feedforward
    inputs by least squares on the model (:func:`~gradnmpc_ros.core.tracks.model_inputs`).
    Stamps that are all equal (zero, or one stamp for the whole plan, as planners send) leave
    the timing to :func:`~gradnmpc_ros.core.reference.path_reference` at ``speed`` within
    ``u_max``, the heading along the path; the last pose's yaw is then its final heading unless
    its orientation is the default (identity) one.

    Parameters
    ----------
    raw : bytes
        The serialized plan, in ``frame_id`` (or no frame), every pose too.
    model : Model
        The unicycle.
    speed : float
        Cruise speed [m/s] of an untimed plan (``path_speed``).
    u_max : None or sequence of float
        The controller's input bounds.
    frame_id : str
        The controller's frame.

    Returns
    -------
    IncomingReference
        Empty plan: no reference; one pose: its goal.

    Raises
    ------
    ValueError
        Bytes that are no Path, a wrong frame, too many poses, non-finite or out-of-range
        values, stamps that increase only in part, a reference the core refuses.

    """
    reader = _CdrReader(raw, 'plan')
    start, frame = reader.header()
    _check_frame(frame, frame_id, 'the plan')
    count = reader.count('poses')
    stamps = np.empty(count, dtype=np.int64)
    poses = np.empty((count, 7))
    for i in range(count):
        stamps[i], pose_frame = reader.header()
        _check_frame(pose_frame, frame_id, f'pose {i}')
        poses[i] = reader.doubles(7)
    start = start or None
    if count == 0:
        return IncomingReference(start_ns=start)
    xy = finite_vector(poses[:, :2].ravel(), 'plan positions').reshape(-1, 2)
    if count == 1:
        return IncomingReference(start_ns=start, goal=np.append(xy[0], _yaw(poses[0, 3:])))
    steps = np.diff(stamps)
    if np.all(steps > 0):
        zero = stamps[0] if start is None else start
        times = (stamps - zero) / NS_PER_S
        states = np.column_stack([xy, [_yaw(q) for q in poses[:, 3:]]])
        checked = Reference(model, times, states)  # unwraps the yaw before the inputs
        inputs = model_inputs(model, checked.times, checked.states)
        return IncomingReference(Reference(model, times, states, inputs), start)
    if np.any(steps != 0):
        i = int(np.flatnonzero(steps <= 0)[0]) if np.any(steps > 0) else \
            int(np.flatnonzero(steps != 0)[0])
        raise ValueError(f'pose stamps must all increase or all be equal, but pose {i + 1} '
                         f'({stamps[i + 1] / NS_PER_S:.9g} s) follows pose {i} '
                         f'({stamps[i] / NS_PER_S:.9g} s)')
    if tuple(poses[-1, 3:]) != (0.0, 0.0, 0.0, 1.0):
        xy = np.column_stack([xy, np.zeros(count)])
        xy[-1, 2] = _yaw(poses[-1, 3:])
    return IncomingReference(path_reference(model, xy, speed, u_max=u_max), start)


def trajectory_to_reference(raw, model, frame_id='odom'):
    """
    Read a reference of any model from the bytes of a trajectory_msgs/JointTrajectory.

    ``joint_names`` are the model's state labels (in any order), each point's ``positions``
    a state in that order, ``time_from_start`` its time after the header stamp (after the
    first tick following arrival when the header has none); velocities, accelerations and
    efforts are not used (no feedforward input).

    Returns
    -------
    IncomingReference
        No reference for a message without points.

    Raises
    ------
    ValueError
        Bytes that are no JointTrajectory, a wrong frame, too many points, names that are not
        the state labels, points of the wrong size, times that do not increase, values the
        core refuses.

    """
    reader = _CdrReader(raw, 'reference')
    start, frame = reader.header()
    _check_frame(frame, frame_id, 'the trajectory')
    names = [reader.string() for _ in range(reader.count('joint names'))]
    count = reader.count('points')
    start = start or None
    if count == 0:
        return IncomingReference(start_ns=start)
    labels = list(model.state_labels)
    if sorted(names) != sorted(labels):
        raise ValueError(f'joint_names {names} are not the state labels {labels}')
    order = [names.index(label) for label in labels]
    n = len(labels)
    rows = np.empty((count, n))
    times = np.empty(count, dtype=np.int64)
    for i in range(count):
        positions = reader.doubles()
        if len(positions) != n:
            raise ValueError(f'point {i} has {len(positions)} positions, expected {n} '
                             f'({", ".join(names)})')
        rows[i] = positions
        for _ in range(3):          # velocities, accelerations, effort
            reader.doubles()
        times[i] = reader.stamp_ns()
    return IncomingReference(Reference(model, times / NS_PER_S, rows[:, order]), start)


def serialized_reference_path(reference, start_ns, frame_id='odom'):
    """
    Return the unicycle ``reference`` as a serialized nav_msgs/Path, for publishing.

    Pose k is r at its time ``times[k]``, stamped ``start_ns`` + that time (the header:
    ``start_ns``, stamps before 0 clipped to 0); None gives an empty path (tracking stopped).
    """
    if reference is None:
        return serialized_path(np.zeros((0, 3)), start_ns, 0.0, frame_id)
    offsets = np.round(np.asarray(reference.times) * NS_PER_S).astype(np.int64)
    offsets = np.maximum(offsets, -int(start_ns))
    return serialized_path(reference.states[:, :3], start_ns, 0.0, frame_id, offsets)
