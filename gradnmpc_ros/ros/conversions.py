"""
Pure conversions between numpy arrays and the ROS messages the nodes exchange.

Every function that reads a message checks it and raises :class:`ValueError` naming what is
wrong (size, names, non-finite values), so a node can drop the message with a one-line reason.
Stamps are integer nanoseconds on the sender's clock (simulated time in lockstep).

Conventions: the unicycle state is ``(x, y, theta)`` and its input ``(v, omega)`` (Wen & Jung,
eq. (29)); on ROS, ``v`` is ``twist.linear.x`` and ``omega`` is ``twist.angular.z``, the pose lives
in the ``odom`` frame and the body is ``base_link`` (REP 105).
"""

import array
import math
import struct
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
    'pose_to_goal', 'trajectory_to_path', 'serialized_path',
]

_NS = 1_000_000_000


def ns_to_stamp(ns: int) -> Time:
    """Convert integer nanoseconds (>= 0) to ``builtin_interfaces/Time``."""
    sec, nanosec = _stamp_parts(ns)
    return Time(sec=sec, nanosec=nanosec)


def stamp_to_ns(stamp: Time) -> int:
    """Convert ``builtin_interfaces/Time`` to integer nanoseconds."""
    return int(stamp.sec) * _NS + int(stamp.nanosec)


def clock_message(ns: int) -> Clock:
    """Build a ``rosgraph_msgs/Clock`` for simulated time ``ns`` [ns]."""
    return Clock(clock=ns_to_stamp(ns))


def _finite_vector(values, what: str, size: Optional[int] = None) -> np.ndarray:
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
    return _finite_vector(position, 'state', n)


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
    data = _finite_vector(list(msg.data), what, size)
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
    comps = _finite_vector([q.x, q.y, q.z, q.w], 'orientation')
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
    pose = _finite_vector(np.asarray(x, dtype=float).reshape(-1), 'unicycle state', 3)
    msg = Odometry()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = frame_id
    msg.child_frame_id = child_frame_id
    msg.pose.pose.position.x = float(pose[0])
    msg.pose.pose.position.y = float(pose[1])
    msg.pose.pose.orientation = yaw_to_quaternion(pose[2])
    if u is not None:
        vel = _finite_vector(np.asarray(u, dtype=float).reshape(-1), 'unicycle input', 2)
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
    xy = _finite_vector([p.x, p.y], 'odom position')
    return np.array([xy[0], xy[1], quaternion_to_yaw(msg.pose.pose.orientation)])


def input_to_twist(u) -> Twist:
    """Unicycle input ``(v, omega)`` as ``geometry_msgs/Twist`` (linear.x, angular.z)."""
    vel = _finite_vector(np.asarray(u, dtype=float).reshape(-1), 'unicycle input', 2)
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
    return _finite_vector([twist.linear.x, twist.angular.z], 'cmd_vel (linear.x, angular.z)', 2)


def pose_to_goal(msg: PoseStamped) -> np.ndarray:
    """
    Read a unicycle goal ``(x, y, yaw)`` from ``geometry_msgs/PoseStamped`` (RViz 2D Goal Pose).

    Returns
    -------
    (3,) ndarray

    """
    p = msg.pose.position
    xy = _finite_vector([p.x, p.y], 'goal_pose position')
    return np.array([xy[0], xy[1], quaternion_to_yaw(msg.pose.orientation)])


def _trajectory(states) -> np.ndarray:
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
    arr = _trajectory(states)
    msg = Path()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = frame_id
    step_ns = int(round(float(ts) * _NS))
    for k, (px, py, yaw) in enumerate(arr):
        pose = PoseStamped()
        pose.header.stamp = ns_to_stamp(int(stamp_ns) + k * step_ns)
        pose.header.frame_id = frame_id
        pose.pose.position.x = float(px)
        pose.pose.position.y = float(py)
        pose.pose.orientation = yaw_to_quaternion(yaw)
        msg.poses.append(pose)
    return msg


def _align(offset: int, size: int) -> int:
    """Round ``offset`` up to a multiple of ``size`` (CDR aligns a primitive to its size)."""
    return -(-offset // size) * size


def _pose_stamped_dtype(start: int, frame_size: int) -> np.dtype:
    """
    Return the CDR layout of one PoseStamped whose first byte is at body offset ``start``.

    stamp.sec (int32), stamp.nanosec (uint32), frame_id (uint32 length incl. NUL, the bytes),
    then the 7 float64 of the pose aligned to 8 (alignment counts from the body's start).
    """
    pose = _align(start + 12 + frame_size, 8) - start
    return np.dtype({'names': ['sec', 'nanosec', 'length', 'frame', 'pose'],
                     'formats': ['<i4', '<u4', '<u4', ('u1', frame_size), ('<f8', 7)],
                     'offsets': [0, 4, 8, 12, pose], 'itemsize': pose + 56})


def serialized_path(states, stamp_ns: int, ts: float, frame_id: str = 'odom') -> bytes:
    """
    Return :func:`trajectory_to_path` already serialized (CDR, little endian), for publishing.

    ``Publisher.publish`` takes these bytes as the message; building them with numpy costs
    well under a microsecond per pose where building the Python message costs about 15, so
    the predicted path stays cheap at any horizon M. Same arguments and values as
    :func:`trajectory_to_path`.
    """
    arr = _trajectory(states)
    count = arr.shape[0]
    frame = frame_id.encode() + b'\0'
    stamp = ns_to_stamp(stamp_ns)
    stamps = int(stamp_ns) + int(round(float(ts) * _NS)) * np.arange(count, dtype=np.int64)
    # The 4-byte encapsulation header (CDR_LE), then the body; offsets count from the body.
    head = bytearray(struct.pack('<iII', stamp.sec, stamp.nanosec, len(frame)))
    head += frame
    head += bytes(_align(len(head), 4) - len(head))
    head += struct.pack('<I', count)
    first = _pose_stamped_dtype(len(head), len(frame))
    rest = _pose_stamped_dtype(0, len(frame))  # every later pose starts 8-aligned
    size = len(head) + (first.itemsize + (count - 1) * rest.itemsize if count else 0)
    body = np.zeros(size, dtype=np.uint8)
    body[:len(head)] = np.frombuffer(bytes(head), dtype=np.uint8)
    if count:
        pose = np.zeros((count, 7))
        pose[:, :2] = arr[:, :2]
        pose[:, 5] = np.sin(0.5 * arr[:, 2])
        pose[:, 6] = np.cos(0.5 * arr[:, 2])
        for records, rows in (
                (np.ndarray(1, first, body, len(head)), slice(0, 1)),
                (np.ndarray(count - 1, rest, body, len(head) + first.itemsize), slice(1, None))):
            records['sec'] = stamps[rows] // _NS
            records['nanosec'] = stamps[rows] % _NS
            records['length'] = len(frame)
            records['frame'] = np.frombuffer(frame, dtype=np.uint8)
            records['pose'] = pose[rows]
    return b'\x00\x01\x00\x00' + body.tobytes()


# -- pre-serialized per-step messages ------------------------------------------------------------
#
# Publisher.publish takes the CDR bytes of a message as the message. The messages the nodes send
# on every step have a fixed layout once their names and frames are known, so each is built once
# as a template and only its numbers are written per step: a few microseconds, where building the
# Python message and converting it in rclpy costs 10-60 (the lockstep loop's critical path). The
# bytes deserialize to the message that the functions above build (the tests check it with
# rclpy's deserialize_message); alignment counts from the body, after the 4-byte CDR_LE header,
# and padding is zeros.

_CDR_LE = b'\x00\x01\x00\x00'


class _Body:
    """A CDR body under construction: each field aligned to its size from the body's start."""

    def __init__(self):
        self.data = bytearray()

    def _pad(self, size):
        self.data += bytes(_align(len(self.data), size) - len(self.data))

    def u32(self, value=0):
        """Append a uint32 (or int32) and return its offset in the message (header included)."""
        self._pad(4)
        self.data += struct.pack('<I', value)
        return len(_CDR_LE) + len(self.data) - 4

    def string(self, text):
        """Append a string: its length with the NUL, the bytes, the NUL."""
        encoded = text.encode() + b'\0'
        self.u32(len(encoded))
        self.data += encoded

    def f64(self, count):
        """Append ``count`` float64 zeros; return the offset of the first in the message."""
        self._pad(8)
        self.data += bytes(8 * count)
        return len(_CDR_LE) + len(self.data) - 8 * count

    def message(self):
        """Return the whole message: the CDR_LE header and the body padded to 4 bytes."""
        self._pad(4)
        return _CDR_LE + bytes(self.data)


def _stamp_parts(stamp_ns):
    """Return (sec, nanosec) of integer nanoseconds >= 0 (ValueError otherwise)."""
    ns = int(stamp_ns)
    if ns < 0:
        raise ValueError(f'stamp must be >= 0 ns (got {ns})')
    return divmod(ns, _NS)


class JointStateWriter:
    """
    :func:`to_joint_state` for fixed labels and frame, as bytes: ``writer(x, stamp_ns)``.

    Its layout is public for :class:`JointStateReader`: ``template`` (the message with zeros),
    ``position`` (the offset of the first position) and ``values`` (their struct).
    """

    def __init__(self, labels: Sequence[str], frame_id: str = ''):
        body = _Body()
        self._stamp = body.u32()
        body.u32()
        body.string(frame_id)
        body.u32(len(labels))
        for label in labels:
            body.string(label)
        body.u32(len(labels))
        self.position = body.f64(len(labels))
        body.u32()                        # velocity: empty
        body.u32()                        # effort: empty
        self.template = body.message()
        self.values = struct.Struct(f'<{len(labels)}d')

    def __call__(self, x, stamp_ns: int) -> bytes:
        """Return the serialized JointState of state ``x`` at ``stamp_ns``."""
        data = bytearray(self.template)
        struct.pack_into('<iI', data, self._stamp, *_stamp_parts(stamp_ns))
        try:
            self.values.pack_into(data, self.position, *x)
        except struct.error:
            raise ValueError(f'state has {len(x)} values but {self.values.size // 8} '
                             'labels') from None
        return bytes(data)


class OdometryWriter:
    """:func:`to_odometry` for fixed frames, as bytes: ``writer(x, stamp_ns, u)``."""

    def __init__(self, frame_id: str = 'odom', child_frame_id: str = 'base_link'):
        body = _Body()
        self._stamp = body.u32()
        body.u32()
        body.string(frame_id)
        body.string(child_frame_id)
        self._pose = body.f64(7 + 36)     # position, orientation, covariance
        self._twist = body.f64(6 + 36)    # linear, angular, covariance
        self._template = body.message()

    def __call__(self, x, stamp_ns: int, u=None) -> bytes:
        """Return the serialized Odometry of unicycle state ``x`` (and input ``u``)."""
        pose = _finite_vector(np.asarray(x, dtype=float).reshape(-1), 'unicycle state', 3)
        data = bytearray(self._template)
        struct.pack_into('<iI', data, self._stamp, *_stamp_parts(stamp_ns))
        half = 0.5 * float(pose[2])
        struct.pack_into('<7d', data, self._pose, float(pose[0]), float(pose[1]), 0.0,
                         0.0, 0.0, math.sin(half), math.cos(half))
        if u is not None:
            vel = _finite_vector(np.asarray(u, dtype=float).reshape(-1), 'unicycle input', 2)
            struct.pack_into('<6d', data, self._twist, float(vel[0]), 0.0, 0.0,
                             0.0, 0.0, float(vel[1]))
        return bytes(data)


class VectorWriter:
    """:func:`to_float64_array` of a vector of fixed size, as bytes: ``writer(values)``."""

    def __init__(self, size: int):
        body = _Body()
        body.u32()                        # layout.dim: empty
        body.u32()                        # layout.data_offset
        body.u32(size)
        self.data = body.f64(size)
        self.template = body.message()
        self.values = struct.Struct(f'<{size}d')

    def __call__(self, values) -> bytes:
        """Return the serialized Float64MultiArray of ``values``."""
        data = bytearray(self.template)
        self.values.pack_into(data, self.data, *values)
        return bytes(data)


class VectorReader:
    """
    Read a vector of ``size`` values from ``std_msgs/Float64MultiArray`` bytes (raw subscription).

    Bytes in :class:`VectorWriter`'s layout (the controller's commands: no layout dims, the
    values) are read in place; any other (a 2-D layout, another size or encoding) is
    deserialized and read by :func:`from_float64_array`, with its errors: ``reader(raw)``
    returns what ``from_float64_array(msg, size, what)`` does for the message the bytes hold.
    """

    def __init__(self, size: int, what: str):
        writer = VectorWriter(size)
        self._head = writer.template[:writer.data]
        self._length = len(writer.template)
        self._start = writer.data
        self._values = writer.values
        self._size, self._what = size, what

    def __call__(self, raw: bytes) -> np.ndarray:
        """Return the checked vector of the serialized message ``raw`` (ValueError if bad)."""
        if len(raw) == self._length and raw[:self._start] == self._head:
            return _finite_vector(self._values.unpack_from(raw, self._start), self._what,
                                  self._size)
        return from_float64_array(_deserialize(raw, Float64MultiArray, self._what), self._size,
                                  self._what)


def _deserialize(raw: bytes, msg_type, what: str):
    """Deserialize ``raw`` as ``msg_type``; ValueError naming ``what`` if it is not one."""
    from rclpy.serialization import deserialize_message
    try:
        return deserialize_message(raw, msg_type)
    except Exception as error:  # noqa: BLE001 - rclpy raises its own RMWError (and TypeError)
        text = ' '.join(str(error).split()).split(', at ')[0]
        raise ValueError(f'{what}: cannot read the message ({text})') from None


def serialized_clock(stamp_ns: int) -> bytes:
    """:func:`clock_message` as bytes."""
    return _CDR_LE + struct.pack('<iI', *_stamp_parts(stamp_ns))


def serialized_float64(value: float) -> bytes:
    """``std_msgs/Float64`` as bytes."""
    return _CDR_LE + struct.pack('<d', value)


def serialized_bool(value: bool) -> bytes:
    """``std_msgs/Bool`` as bytes."""
    return _CDR_LE + struct.pack('<?3x', bool(value))


def header_stamp_ns(raw: bytes) -> Optional[int]:
    """
    Return the stamp [ns] of serialized bytes of a message that starts with a std_msgs/Header.

    Read in place (``JointState``, ``Odometry``, ...: CDR little or big endian); None if the
    bytes are too short or of another encoding.
    """
    if len(raw) < 12 or raw[0] != 0 or raw[1] not in (0, 1):
        return None
    sec, nanosec = struct.unpack_from('<iI' if raw[1] == 1 else '>iI', raw, 4)
    return sec * _NS + nanosec


class JointStateReader:
    """
    Read states from ``sensor_msgs/JointState`` bytes (a raw subscription), for fixed labels.

    Bytes in the layout :class:`JointStateWriter` gives for these labels (the simulator's: names
    in label order, empty frame, velocity and effort) are read in place; any other layout (other
    names or order, a frame, velocities, another encoding) is deserialized and read by
    :func:`from_joint_state`. Either way the state and its errors are those of
    :func:`from_joint_state` for the message the bytes hold.
    """

    def __init__(self, labels: Sequence[str]):
        writer = JointStateWriter(labels)
        self._labels = tuple(labels)
        self._start = writer.position
        self._values = writer.values
        self._end = self._start + self._values.size
        self._middle = writer.template[12:self._start]  # frame, names, count
        self._tail = writer.template[self._end:self._end + 8]  # velocity and effort: empty

    def read(self, raw: bytes):
        """
        Return ``(stamp_ns, position, msg)`` of the serialized message ``raw``.

        ``position`` is the tuple of positions as sent; ``msg`` is the deserialized message, or
        None when the bytes were read in place. Pass both to :meth:`state`. Bytes that are no
        JointState raise ValueError.
        """
        if (raw[:4] == _CDR_LE and raw[12:self._start] == self._middle
                and raw[self._end:self._end + 8] == self._tail):
            sec, nanosec = struct.unpack_from('<iI', raw, 4)
            return sec * _NS + nanosec, self._values.unpack_from(raw, self._start), None
        msg = _deserialize(raw, JointState, 'state')
        return stamp_to_ns(msg.header.stamp), tuple(msg.position), msg

    def state(self, position, msg=None) -> np.ndarray:
        """Return the state of what :meth:`read` returned (ValueError as from_joint_state)."""
        if msg is None:
            return _finite_vector(position, 'state', len(self._labels))
        return from_joint_state(msg, self._labels)
