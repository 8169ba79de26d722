"""
The per-step messages as CDR bytes: built from a template, read in place.

``Publisher.publish`` takes the serialized bytes of a message as the message, and a raw
subscription hands them over undecoded. The messages the nodes send on every step have a fixed
layout once their names and frames are known, so each is built once as a template and only its
numbers are written per step: a few microseconds, where building the Python message and
converting it in rclpy costs 10-60 (the lockstep loop's critical path). The bytes deserialize to
the message that the functions of :mod:`~gradnmpc_ros.ros.conversions.messages` build (the tests
check it with rclpy's deserialize_message); alignment counts from the body, after the 4-byte
CDR_LE header, and padding is zeros. A reader takes bytes of another layout too: it
deserializes them and reads the message as those functions do, with their errors.
"""

import math
import struct
from typing import Optional, Sequence

from gradnmpc_ros.ros.conversions.messages import (
    finite_vector, from_float64_array, from_joint_state, NS_PER_S, ns_to_stamp, stamp_parts,
    stamp_to_ns, trajectory_array)
import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

__all__ = [
    'serialized_path', 'serialized_clock', 'serialized_float64', 'serialized_bool',
    'header_stamp_ns', 'JointStateWriter', 'JointStateReader', 'OdometryWriter',
    'VectorWriter', 'VectorReader',
]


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


def serialized_path(states, stamp_ns: int, ts: float, frame_id: str = 'odom',
                    offsets_ns=None) -> bytes:
    """
    Return :func:`trajectory_to_path` already serialized (CDR, little endian), for publishing.

    ``Publisher.publish`` takes these bytes as the message; building them with numpy costs
    well under a microsecond per pose where building the Python message costs about 15, so
    the predicted path stays cheap at any horizon M. Same arguments and values as
    :func:`trajectory_to_path`; ``offsets_ns`` (int64, one per pose), when given, stamps pose k
    at ``stamp_ns + offsets_ns[k]`` instead of ``stamp_ns + k ts`` (a reference's own times).
    """
    arr = trajectory_array(states)
    count = arr.shape[0]
    frame = frame_id.encode() + b'\0'
    stamp = ns_to_stamp(stamp_ns)
    if offsets_ns is None:
        offsets_ns = int(round(float(ts) * NS_PER_S)) * np.arange(count, dtype=np.int64)
    stamps = int(stamp_ns) + np.asarray(offsets_ns, dtype=np.int64)
    if count and stamps.min() < 0:
        stamp_parts(int(stamps.min()))  # the ValueError of a negative stamp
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
            records['sec'] = stamps[rows] // NS_PER_S
            records['nanosec'] = stamps[rows] % NS_PER_S
            records['length'] = len(frame)
            records['frame'] = np.frombuffer(frame, dtype=np.uint8)
            records['pose'] = pose[rows]
    return b'\x00\x01\x00\x00' + body.tobytes()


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
        struct.pack_into('<iI', data, self._stamp, *stamp_parts(stamp_ns))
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
        pose = finite_vector(np.asarray(x, dtype=float).reshape(-1), 'unicycle state', 3)
        data = bytearray(self._template)
        struct.pack_into('<iI', data, self._stamp, *stamp_parts(stamp_ns))
        half = 0.5 * float(pose[2])
        struct.pack_into('<7d', data, self._pose, float(pose[0]), float(pose[1]), 0.0,
                         0.0, 0.0, math.sin(half), math.cos(half))
        if u is not None:
            vel = finite_vector(np.asarray(u, dtype=float).reshape(-1), 'unicycle input', 2)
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
            return finite_vector(self._values.unpack_from(raw, self._start), self._what,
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
    return _CDR_LE + struct.pack('<iI', *stamp_parts(stamp_ns))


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
    return sec * NS_PER_S + nanosec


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
            return sec * NS_PER_S + nanosec, self._values.unpack_from(raw, self._start), None
        msg = _deserialize(raw, JointState, 'state')
        return stamp_to_ns(msg.header.stamp), tuple(msg.position), msg

    def state(self, position, msg=None) -> np.ndarray:
        """Return the state of what :meth:`read` returned (ValueError as from_joint_state)."""
        if msg is None:
            return finite_vector(position, 'state', len(self._labels))
        return from_joint_state(msg, self._labels)
