"""The wire form of the messages on the lockstep path, written and read with ``struct``.

A ROS 2 message crosses DDS as CDR (little-endian XCDR1 from rmw_fastrtps: a 4-byte
encapsulation header, then each field aligned to its own size, at most 8, counted from the
end of that header; a string is its length with the terminating NUL, then its bytes; a
sequence its count, then its elements).  rclpy turns every message it takes into a Python
object through the generated constructors (a ``TwistStamped`` builds a dozen objects) and
converts every message it publishes field by field; the profile of a lockstep step put
about half of triflex's own time there.  The nodes publish and take the messages of a step
as bytes instead (``publish(bytes)``, ``create_subscription(..., raw=True)``, both plain
rclpy): this module writes and reads those bytes for the five types of the step,

* ``sensor_msgs/JointState`` (the measurements, the metrics),
* ``geometry_msgs/TwistStamped`` (the commands),
* ``geometry_msgs/PoseArray`` (the ground truth),
* ``rosgraph_msgs/Clock``,

byte for byte as ``rclpy.serialization.serialize_message`` writes them (tests/test_cdr.py
holds them equal on random messages, and reads whatever rclpy writes).  A reader accepts
either byte order (the encapsulation header says which) and raises :class:`CdrError` on
bytes that are no such message: too short, a length beyond the end, a string without its
NUL.  Pure Python, no rclpy.
"""

from __future__ import annotations

import struct
from typing import Sequence, Tuple

__all__ = ['CdrError', 'ENCAPSULATION', 'joint_state_bytes', 'JointStateWriter',
           'read_joint_state', 'JointStateReader', 'TwistWriter', 'TwistReader',
           'read_twist_stamped', 'pose_array_bytes', 'read_pose_array', 'clock_bytes']

#: The encapsulation header of little-endian plain CDR (what rmw_fastrtps writes).
ENCAPSULATION = b'\x00\x01\x00\x00'
_HEADER = 4

_STAMP = struct.Struct('<iI')
_SIX = struct.Struct('<6d')


class CdrError(ValueError):
    """Bytes that are not the message they were read as."""


def _pad(offset: int, size: int) -> int:
    """Return the padding that aligns payload ``offset`` to ``size``."""
    return (-offset) % size


def _string(text: bytes, offset: int) -> Tuple[bytes, int]:
    """Return ``(bytes of the string at payload offset, offset after it)``."""
    data = _pad(offset, 4) * b'\x00' + struct.pack('<I', len(text) + 1) + text + b'\x00'
    return data, offset + len(data)


def _seq_header(count: int, offset: int, element: int) -> Tuple[bytes, int]:
    """Return the count of a sequence at ``offset``, padded for its elements of ``element``."""
    data = _pad(offset, 4) * b'\x00' + struct.pack('<I', count)
    offset += len(data)
    if count:
        data += _pad(offset, element) * b'\x00'
        offset += _pad(offset, element)
    return data, offset


# -- writing ---------------------------------------------------------------------------------

class JointStateWriter:
    """The ``JointState`` of one frame and one list of names: its fixed part written once.

    ``write(sec, nanosec, positions)`` returns the serialized message with those positions
    (as many as names) and empty velocities and efforts, about ten times faster than rclpy's
    conversion of a message object.
    """

    def __init__(self, frame_id: str, names: Sequence[str], count: int):
        frame, offset = _string(frame_id.encode(), 8)
        middle = frame
        head, offset = _seq_header(len(names), offset, 4)
        middle += head
        for name in names:
            data, offset = _string(name.encode(), offset)
            middle += data
        head, offset = _seq_header(count, offset, 8)
        middle += head
        self._prefix = ENCAPSULATION
        self._middle = middle
        self._values = struct.Struct(f'<{count}d')
        offset += 8 * count
        tail, offset = _seq_header(0, offset, 8)
        tail2, _ = _seq_header(0, offset, 8)
        self._tail = tail + tail2
        self.count = count

    def write(self, sec: int, nanosec: int, positions: Sequence[float]) -> bytes:
        """Return the message's bytes (stamp ``sec``, ``nanosec``; ``positions``)."""
        return b''.join((self._prefix, _STAMP.pack(sec, nanosec), self._middle,
                         self._values.pack(*positions), self._tail))


def joint_state_bytes(sec: int, nanosec: int, frame_id: str, names: Sequence[str],
                      position: Sequence[float], velocity: Sequence[float] = (),
                      effort: Sequence[float] = ()) -> bytes:
    """Return a ``JointState`` as CDR bytes (any lengths; slower than the writer)."""
    out = [ENCAPSULATION, _STAMP.pack(sec, nanosec)]
    data, offset = _string(frame_id.encode(), 8)
    out.append(data)
    data, offset = _seq_header(len(names), offset, 4)
    out.append(data)
    for name in names:
        data, offset = _string(name.encode(), offset)
        out.append(data)
    for values in (position, velocity, effort):
        data, offset = _seq_header(len(values), offset, 8)
        out.append(data + struct.pack(f'<{len(values)}d', *values))
        offset += 8 * len(values)
    return b''.join(out)


class TwistWriter:
    """The ``TwistStamped`` of one frame: ``write(sec, nanosec, lx, ly, lz, ax, ay, az)``."""

    def __init__(self, frame_id: str):
        frame, offset = _string(frame_id.encode(), 8)
        self._middle = ENCAPSULATION, frame + _pad(offset, 8) * b'\x00'

    def write(self, sec: int, nanosec: int, *twist: float) -> bytes:
        """Return the message's bytes: stamp, then linear x y z and angular x y z, m/s, rad/s."""
        head, middle = self._middle
        return b''.join((head, _STAMP.pack(sec, nanosec), middle, _SIX.pack(*twist)))


def pose_array_bytes(sec: int, nanosec: int, frame_id: str,
                     poses: Sequence[Sequence[float]]) -> bytes:
    """Return a ``PoseArray`` as CDR bytes; each pose ``(x, y, z, qx, qy, qz, qw)``."""
    frame, offset = _string(frame_id.encode(), 8)
    head, offset = _seq_header(len(poses), offset, 8)
    flat = [v for pose in poses for v in pose]
    return b''.join((ENCAPSULATION, _STAMP.pack(sec, nanosec), frame, head,
                     struct.pack(f'<{len(flat)}d', *flat)))


def clock_bytes(sec: int, nanosec: int) -> bytes:
    """Return a ``rosgraph_msgs/Clock`` as CDR bytes."""
    return ENCAPSULATION + _STAMP.pack(sec, nanosec)


# -- reading ---------------------------------------------------------------------------------

class _Reader:
    """A cursor over one message's payload."""

    __slots__ = ('data', 'end', 'order', 'pos')

    def __init__(self, data: bytes):
        if len(data) < _HEADER + 8 or data[0] != 0 or data[1] not in (0, 1):
            raise CdrError(f'not a CDR message ({len(data)} bytes, header {data[:4]!r})')
        self.data, self.end = data, len(data)
        self.order = '<' if data[1] == 1 else '>'
        self.pos = _HEADER

    def _take(self, size: int, align: int) -> int:
        start = self.pos + _pad(self.pos - _HEADER, align)
        if start + size > self.end:
            raise CdrError(f'message ends at byte {self.end}, a field needs {start + size}')
        self.pos = start + size
        return start

    def stamp(self) -> Tuple[int, int]:
        return struct.unpack_from(self.order + 'iI', self.data, self._take(8, 4))

    def count(self) -> int:
        return struct.unpack_from(self.order + 'I', self.data, self._take(4, 4))[0]

    def string(self) -> str:
        n = self.count()
        if n == 0:
            raise CdrError('a string without its NUL')
        start = self._take(n, 1)
        if self.data[start + n - 1] != 0:
            raise CdrError('a string without its NUL')
        return self.data[start:start + n - 1].decode('utf-8', 'replace')

    def doubles(self, n: int) -> Tuple[float, ...]:
        if n == 0:
            return ()
        return struct.unpack_from(f'{self.order}{n}d', self.data, self._take(8 * n, 8))

    def double_seq(self) -> Tuple[float, ...]:
        return self.doubles(self.count())


def read_joint_state(data: bytes):
    """Return ``((sec, nanosec), frame_id, names, position, velocity, effort)``.

    Raises
    ------
    CdrError
        For bytes that are no ``JointState``.
    """
    r = _Reader(data)
    stamp = r.stamp()
    frame = r.string()
    n = r.count()
    if n > r.end:
        raise CdrError(f'{n} names in {r.end} bytes')
    names = [r.string() for _ in range(n)]
    return stamp, frame, names, r.double_seq(), r.double_seq(), r.double_seq()


def read_twist_stamped(data: bytes):
    """Return ``((sec, nanosec), frame_id, (lx, ly, lz, ax, ay, az))``."""
    r = _Reader(data)
    stamp = r.stamp()
    frame = r.string()
    return stamp, frame, r.doubles(6)


def read_pose_array(data: bytes):
    """Return ``((sec, nanosec), frame_id, poses)``, each pose ``(x, y, z, qx, qy, qz, qw)``."""
    r = _Reader(data)
    stamp = r.stamp()
    frame = r.string()
    n = r.count()
    if 56 * n > r.end:
        raise CdrError(f'{n} poses in {r.end} bytes')
    flat = r.doubles(7 * n)
    return stamp, frame, [flat[7 * k:7 * k + 7] for k in range(n)]


class TwistReader:
    """A fast reader of the ``TwistStamped`` of one frame, for the simulator's commands.

    ``read(data)`` returns ``(sec, nanosec, lx, ly, lz, ax, ay, az)``; bytes of another frame
    or byte order go through :func:`read_twist_stamped`.
    """

    def __init__(self, frame_id: str):
        frame, offset = _string(frame_id.encode(), 8)
        self._frame = frame
        self._start = _HEADER + offset + _pad(offset, 8)
        self._size = self._start + 48

    def read(self, data: bytes) -> Tuple:
        if len(data) == self._size and data[:4] == ENCAPSULATION and \
                data[12:12 + len(self._frame)] == self._frame:
            return _STAMP.unpack_from(data, 4) + _SIX.unpack_from(data, self._start)
        (sec, nanosec), _, twist = read_twist_stamped(data)
        return (sec, nanosec) + tuple(twist)


class JointStateReader:
    """A fast reader of the ``JointState`` of one frame and names (an agent's measurements).

    ``read(data)`` returns ``(sec, nanosec, position)`` when ``data`` is exactly what
    :class:`JointStateWriter` writes for them (the simulator's every message), else None: the
    caller then reads it with :func:`read_joint_state`.
    """

    def __init__(self, frame_id: str, names: Sequence[str], count: int):
        writer = JointStateWriter(frame_id, names, count)
        self._middle, self._tail = writer._middle, writer._tail
        self._values = writer._values
        self._start = 12 + len(self._middle)
        self._end = self._start + self._values.size
        self._size = self._end + len(self._tail)

    def read(self, data: bytes):
        """Return ``(sec, nanosec, position)``, or None for other bytes."""
        if len(data) != self._size or data[:4] != ENCAPSULATION or \
                data[12:self._start] != self._middle or data[self._end:] != self._tail:
            return None
        sec, nanosec = _STAMP.unpack_from(data, 4)
        return sec, nanosec, self._values.unpack_from(data, self._start)
