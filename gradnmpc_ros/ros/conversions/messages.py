"""
Conversions between numpy arrays and the ROS message objects the nodes exchange.

Every function that reads a message checks it and raises :class:`ValueError` naming what is
wrong (size, names, non-finite values), so a node can drop the message with a one-line reason.
Stamps are integer nanoseconds on the sender's clock (simulated time in lockstep).

Conventions: the unicycle state is ``(x, y, theta)`` and its input ``(v, omega)`` (Wen & Jung,
eq. (29)); on ROS, ``v`` is ``twist.linear.x`` and ``omega`` is ``twist.angular.z``, the pose lives
in the ``odom`` frame and the body is ``base_link`` (REP 105).
"""

import array
import math
from typing import Optional, Sequence

from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from geometry_msgs.msg import Quaternion
from geometry_msgs.msg import Twist
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from nav_msgs.msg import Path
import numpy as np
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_msgs.msg import MultiArrayDimension

__all__ = [
    'ns_to_stamp', 'stamp_to_ns', 'clock_message',
    'to_joint_state', 'from_joint_state',
    'to_float64_array', 'from_float64_array',
    'yaw_to_quaternion', 'quaternion_to_yaw',
    'to_odometry', 'from_odometry',
    'input_to_twist', 'input_to_twist_stamped', 'twist_to_input',
    'pose_to_goal', 'trajectory_to_path', 'finite_vector', 'stamp_parts', 'trajectory_array',
    'NS_PER_S',
]

NS_PER_S = 1_000_000_000


def ns_to_stamp(ns: int) -> Time:
    """Convert integer nanoseconds (>= 0) to ``builtin_interfaces/Time``."""
    sec, nanosec = stamp_parts(ns)
    return Time(sec=sec, nanosec=nanosec)


def stamp_to_ns(stamp: Time) -> int:
    """Convert ``builtin_interfaces/Time`` to integer nanoseconds."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def clock_message(ns: int) -> Clock:
    """Build a ``rosgraph_msgs/Clock`` for simulated time ``ns`` [ns]."""
    return Clock(clock=ns_to_stamp(ns))


def stamp_parts(stamp_ns):
    """Return (sec, nanosec) of integer nanoseconds >= 0 (ValueError otherwise)."""
    ns = int(stamp_ns)
    if ns < 0:
        raise ValueError(f'stamp must be >= 0 ns (got {ns})')
    return divmod(ns, NS_PER_S)


def finite_vector(values, what: str, size: Optional[int] = None) -> np.ndarray:
    """Return ``values`` as a float vector, checked for size and finiteness."""
    try:
        vec = np.asarray(values, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f'{what}: not numeric ({exc})') from None
    if vec.ndim != 1:
        raise ValueError(f'{what}: expected a vector, got shape {vec.shape}')
    if size is not None and vec.shape[0] != size:
        raise ValueError(f'{what}: expected {size} values, got {vec.shape[0]}')
    finite = np.isfinite(vec)
    if not finite.all():
        bad = int(np.flatnonzero(~finite)[0])
        raise ValueError(f'{what}: non-finite value {vec[bad]} at index {bad}')
    return vec


def to_joint_state(x, labels: Sequence[str], stamp_ns: int, frame_id: str = '') -> JointState:
    """
    Pack a state vector into ``sensor_msgs/JointState``.

    Parameters
    ----------
    x : (n,) array_like
        State values, written to ``position``.
    labels : sequence of str, length n
        State labels, written to ``name``.
    stamp_ns : int
        Header stamp [ns] (simulated time).
    frame_id : str
        Header frame id.

    """
    vec = np.asarray(x, dtype=float).reshape(-1)
    if len(labels) != vec.shape[0]:
        raise ValueError(f'state has {vec.shape[0]} values but {len(labels)} labels')
    msg = JointState()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = frame_id
    msg.name = list(labels)
    msg.position = vec.tolist()
    return msg


def from_joint_state(msg: JointState, labels: Sequence[str]) -> np.ndarray:
    """
    Read a state vector from ``sensor_msgs/JointState``.

    Names, when given, must be the state labels (in any order; the result follows ``labels``).
    Without names, ``position`` is taken in label order.

    Returns
    -------
    (n,) ndarray

    Raises
    ------
    ValueError
        Wrong number of positions, unknown or missing names, non-finite values.

    """
    n = len(labels)
    position = list(msg.position)
    if len(position) != n:
        raise ValueError(f'state: expected {n} positions ({", ".join(labels)}), '
                         f'got {len(position)}')
    names = list(msg.name)
    if names:
        if len(names) != n or sorted(names) != sorted(labels):
            raise ValueError(f'state: names {names} are not the state labels {list(labels)}')
        index = {name: i for i, name in enumerate(names)}
        position = [position[index[label]] for label in labels]
    return finite_vector(position, 'state', n)


def to_float64_array(values) -> Float64MultiArray:
    """
    Pack a vector or a 2-D array into ``std_msgs/Float64MultiArray``.

    A 2-D array ``(rows, cols)`` gets a row-major layout with dims ``rows`` and ``cols``
    (size, stride); a vector gets no layout (the ros2_control command convention).
    """
    arr = np.asarray(values, dtype=float)
    msg = Float64MultiArray()
    if arr.ndim == 2:
        rows, cols = arr.shape
        msg.layout.dim = [
            MultiArrayDimension(label='rows', size=rows, stride=rows * cols),
            MultiArrayDimension(label='cols', size=cols, stride=cols),
        ]
    elif arr.ndim != 1:
        raise ValueError(f'expected a vector or a 2-D array, got shape {arr.shape}')
    # An array.array('d') is taken as it is (a list is checked value by value, in Python).
    msg.data = array.array('d', np.ascontiguousarray(arr, dtype=float).tobytes())
    return msg


def from_float64_array(msg: Float64MultiArray, size: Optional[int] = None,
                       what: str = 'array') -> np.ndarray:
    """
    Read ``std_msgs/Float64MultiArray`` into an array.

    Parameters
    ----------
    msg : Float64MultiArray
        The message; ``data`` holds the values (row-major for a 2-D layout).
    size : int, optional
        Required number of values (a command of m inputs, a state of n values).
    what : str
        Name used in error messages (``'cmd'``, ``'set_state'``, ...).

    Returns
    -------
    ndarray
        ``(size,)`` for a vector; ``(rows, cols)`` when the layout has two dims.

    Raises
    ------
    ValueError
        Wrong size, a layout that does not match the data, non-finite values.

    """
    data = finite_vector(list(msg.data), what, size)
    dims = list(msg.layout.dim)
    if len(dims) == 2:
        rows, cols = int(dims[0].size), int(dims[1].size)
        if rows * cols != data.shape[0] or int(msg.layout.data_offset) != 0:
            raise ValueError(f'{what}: layout {rows}x{cols} (offset {msg.layout.data_offset}) '
                             f'does not match {data.shape[0]} values')
        return data.reshape(rows, cols)
    if len(dims) > 2:
        raise ValueError(f'{what}: layouts of {len(dims)} dims are not supported')
    return data


def yaw_to_quaternion(yaw: float) -> Quaternion:
    """Rotation about z by ``yaw`` [rad] as a unit quaternion."""
    half = 0.5 * float(yaw)
    return Quaternion(x=0.0, y=0.0, z=math.sin(half), w=math.cos(half))


def quaternion_to_yaw(q: Quaternion) -> float:
    """
    Yaw [rad] in (-pi, pi] of a quaternion (normalized first; roll and pitch are ignored).

    Raises
    ------
    ValueError
        Non-finite components or a zero quaternion.

    """
    comps = finite_vector([q.x, q.y, q.z, q.w], 'orientation')
    scale = float(np.abs(comps).max())
    # scaled to a largest component of 1 first: |q| of components near 1e308 overflows
    unit = comps / scale if scale > 0.0 else comps
    norm = float(np.linalg.norm(unit))
    if scale * norm < 1e-12:
        raise ValueError('orientation: zero quaternion')
    x, y, z, w = unit / norm
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def to_odometry(x, stamp_ns: int, u=None, frame_id: str = 'odom',
                child_frame_id: str = 'base_link') -> Odometry:
    """
    Pack a unicycle state (and input) into ``nav_msgs/Odometry`` (REP 105).

    Parameters
    ----------
    x : (3,) array_like
        ``(x, y, theta)``: position in ``frame_id``, heading [rad].
    stamp_ns : int
        Header stamp [ns].
    u : (2,) array_like, optional
        ``(v, omega)`` applied, written to the twist (in ``child_frame_id``); zero if omitted.
    frame_id, child_frame_id : str
        Odometry frame and body frame.

    """
    pose = finite_vector(np.asarray(x, dtype=float).reshape(-1), 'unicycle state', 3)
    msg = Odometry()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = frame_id
    msg.child_frame_id = child_frame_id
    msg.pose.pose.position.x = float(pose[0])
    msg.pose.pose.position.y = float(pose[1])
    msg.pose.pose.orientation = yaw_to_quaternion(pose[2])
    if u is not None:
        vel = finite_vector(np.asarray(u, dtype=float).reshape(-1), 'unicycle input', 2)
        msg.twist.twist.linear.x = float(vel[0])
        msg.twist.twist.angular.z = float(vel[1])
    return msg


def from_odometry(msg: Odometry) -> np.ndarray:
    """
    Read the unicycle state ``(x, y, yaw)`` from ``nav_msgs/Odometry``.

    The yaw is in (-pi, pi]; a controller that needs a continuous heading unwraps it.

    Returns
    -------
    (3,) ndarray

    """
    p = msg.pose.pose.position
    xy = finite_vector([p.x, p.y], 'odom position')
    return np.array([xy[0], xy[1], quaternion_to_yaw(msg.pose.pose.orientation)])


def input_to_twist(u) -> Twist:
    """Unicycle input ``(v, omega)`` as ``geometry_msgs/Twist`` (linear.x, angular.z)."""
    vel = finite_vector(np.asarray(u, dtype=float).reshape(-1), 'unicycle input', 2)
    msg = Twist()
    msg.linear.x = float(vel[0])
    msg.angular.z = float(vel[1])
    return msg


def input_to_twist_stamped(u, stamp_ns: int, frame_id: str = 'base_link') -> TwistStamped:
    """Unicycle input ``(v, omega)`` as ``geometry_msgs/TwistStamped``."""
    msg = TwistStamped()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = frame_id
    msg.twist = input_to_twist(u)
    return msg


def twist_to_input(msg) -> np.ndarray:
    """
    Read ``(v, omega)`` from ``geometry_msgs/Twist`` or ``TwistStamped``.

    Components a unicycle cannot follow (linear.y/z, angular.x/y) are ignored, as
    diff_drive_controller does.

    Returns
    -------
    (2,) ndarray

    Raises
    ------
    ValueError
        Non-finite linear.x or angular.z.

    """
    twist = msg.twist if isinstance(msg, TwistStamped) else msg
    return finite_vector([twist.linear.x, twist.angular.z], 'cmd_vel (linear.x, angular.z)', 2)


def pose_to_goal(msg: PoseStamped) -> np.ndarray:
    """
    Read a unicycle goal ``(x, y, yaw)`` from ``geometry_msgs/PoseStamped`` (RViz 2D Goal Pose).

    Returns
    -------
    (3,) ndarray

    """
    p = msg.pose.position
    xy = finite_vector([p.x, p.y], 'goal_pose position')
    return np.array([xy[0], xy[1], quaternion_to_yaw(msg.pose.orientation)])


def trajectory_array(states) -> np.ndarray:
    """Return ``states`` as an (M+1, 3) float array (ValueError otherwise)."""
    arr = np.asarray(states, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f'trajectory: expected shape (M+1, 3), got {arr.shape}')
    return arr


def trajectory_to_path(states, stamp_ns: int, ts: float, frame_id: str = 'odom') -> Path:
    """
    Pack a predicted unicycle trajectory into ``nav_msgs/Path``.

    Parameters
    ----------
    states : (M+1, 3) array_like
        Predicted ``(x, y, theta)`` for steps 0..M.
    stamp_ns : int
        Stamp [ns] of step 0; pose k is stamped ``stamp_ns + k * ts``.
    ts : float
        Sampling period [s].
    frame_id : str
        Frame of the path and of every pose.

    """
    arr = trajectory_array(states)
    msg = Path()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = frame_id
    step_ns = int(round(float(ts) * NS_PER_S))
    for k, (px, py, yaw) in enumerate(arr):
        pose = PoseStamped()
        pose.header.stamp = ns_to_stamp(int(stamp_ns) + k * step_ns)
        pose.header.frame_id = frame_id
        pose.pose.position.x = float(px)
        pose.pose.position.y = float(py)
        pose.pose.orientation = yaw_to_quaternion(yaw)
        msg.poses.append(pose)
    return msg
