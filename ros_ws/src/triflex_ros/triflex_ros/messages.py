"""Encoding of triflex data in standard ROS message types.

Every triflex topic uses a type from common_interfaces, so a stock Jazzy
``ros2 topic echo`` prints it without this workspace.  Named float64 channels
travel in ``sensor_msgs/JointState``: ``name[i]`` labels ``position[i]``
(``velocity`` and ``effort`` stay empty).  It is the standard message with a
stamp, a frame id and float64 values that reads as name/value pairs when
echoed.

* Range/bearing measurements: ``header.frame_id`` is the measuring agent's
  frame (``agent2``), and for each neighbour ``j`` two channels
  ``agent<j>/range_m`` (m) and ``agent<j>/bearing_rad`` (rad,
  counter-clockwise from the frame's x axis).
* Formation metrics: one channel per metric (see triflex_core.metrics).
"""

from __future__ import annotations

import importlib
import math
from array import array
from typing import Dict, Iterable, Mapping, Tuple

from sensor_msgs.msg import JointState

from triflex_core.control import MeasurementError
from triflex_ros.interface import RANGE_SUFFIX, parse_channel, range_bearing_names

__all__ = [
    'diagnostics_message',
    'encode_range_bearing', 'decode_range_bearing', 'named_values', 'RawJointState',
    'stamp_to_ns', 'ns_to_stamp', 'message_class',
]


def stamp_to_ns(stamp) -> int:
    """Return a builtin_interfaces/Time as integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns: int, stamp) -> None:
    """Write integer nanoseconds into a builtin_interfaces/Time."""
    stamp.sec, stamp.nanosec = divmod(int(ns), 1_000_000_000)


def named_values(msg: JointState) -> Dict[str, float]:
    """Return the channels of a JointState as a dict; MeasurementError if malformed."""
    if len(msg.name) != len(msg.position):
        raise MeasurementError(
            f'{len(msg.name)} names for {len(msg.position)} values')
    out = dict(zip(msg.name, msg.position))
    if len(out) != len(msg.name):
        raise MeasurementError(f'repeated channel names: {list(msg.name)}')
    return out


class RawJointState:
    """The fields of a ``JointState`` read from its bytes (:mod:`triflex_ros.cdr`).

    What :func:`named_values` and :func:`decode_range_bearing` read of a message:
    ``name``, ``position``, ``velocity``, ``effort``.
    """

    __slots__ = ('name', 'position', 'velocity', 'effort')

    def __init__(self, name, position, velocity=(), effort=()):
        self.name, self.position, self.velocity, self.effort = name, position, velocity, effort


_NAMES = {}


def _names_cache(neighbours: Tuple[int, ...]):
    """Return :func:`range_bearing_names`, built once per tuple of neighbours.

    The list is shared: encode puts the same list into every message, decode compares
    with it.
    """
    names = _NAMES.get(neighbours)
    if names is None:
        names = _NAMES[neighbours] = range_bearing_names(neighbours)
    return names


def encode_range_bearing(msg: JointState,
                         measurements: Iterable[Tuple[int, float, float]]) -> JointState:
    """Fill ``msg`` with ``[(neighbour, range_m, bearing_rad), ...]``.

    The names are only rebuilt when the neighbours change, so a message
    object reused every step costs one array of four floats.
    """
    measurements = list(measurements)
    names = _names_cache(tuple(m[0] for m in measurements))
    if msg.name is not names:
        msg.name = names
    msg.position = array('d', [v for m in measurements for v in m[1:]])
    return msg


def decode_range_bearing(msg: JointState, expected=None) -> Mapping[int, Tuple[float, float]]:
    """``{neighbour: (range_m, bearing_rad)}`` from a measurement message.

    ``expected`` (a list of neighbour ids) enables a fast path for the usual
    message: names exactly ``range_bearing_names(expected)``.

    Raises
    ------
    MeasurementError
        If channels are unpaired, unknown, repeated or not finite, or a
        range is negative.
    """
    if expected is not None:
        names = msg.name
        pos = msg.position
        if len(pos) == 2 * len(expected) and names == _names_cache(tuple(expected)):
            out = {}
            for k, j in enumerate(expected):
                rng, bearing = pos[2 * k], pos[2 * k + 1]
                if not (math.isfinite(rng) and math.isfinite(bearing)):
                    raise MeasurementError(
                        f'non-finite value in the measurement of agent{j}: {rng!r}, {bearing!r}',
                        'non-finite')
                if rng < 0.0:
                    raise MeasurementError(f'negative range {rng!r} m to agent{j}',
                                           'negative range')
                out[j] = (rng, bearing)
            return out
    channels = named_values(msg)
    out: Dict[int, list] = {}
    for name, value in channels.items():
        channel = parse_channel(name)
        if channel is None:
            raise MeasurementError(f'unknown channel {name!r}')
        if not math.isfinite(value):
            raise MeasurementError(f'non-finite value {value!r} in {name!r}', 'non-finite')
        j, kind = channel
        out.setdefault(j, [None, None])[0 if kind == RANGE_SUFFIX else 1] = value
    result = {}
    for j, (rng, bearing) in out.items():
        if rng is None or bearing is None:
            raise MeasurementError(f'agent{j} needs both range_m and bearing_rad')
        if rng < 0.0:
            raise MeasurementError(f'negative range {rng!r} m to agent{j}', 'negative range')
        result[j] = (rng, bearing)
    return result


def message_class(type_name: str):
    """Return the Python class of a message type named ``pkg/msg/Name``.

    What ``rosidl_runtime_py.utilities.get_message`` does, without that package: the
    PyPI Jazzy wheels do not bring it (only the ros2 CLI does), and a run must not need it.

    Raises
    ------
    ValueError
        If ``type_name`` is not of the form ``pkg/msg/Name``.
    ModuleNotFoundError, AttributeError
        If the package or the message is not installed here.
    """
    parts = type_name.split('/')
    if len(parts) != 3 or parts[1] != 'msg' or not all(parts):
        raise ValueError(f'not a message type name (pkg/msg/Name): {type_name!r}')
    return getattr(importlib.import_module(f'{parts[0]}.msg'), parts[2])


def diagnostics_message(node, warn: bool, hardware_id: str, message: str,
                        values: Mapping[str, object]):
    """Return one node's ``diagnostic_msgs/DiagnosticArray``, stamped with its clock's now.

    One status: level WARN if ``warn`` else OK, named by the node's fully qualified name,
    with ``hardware_id``, ``message`` and the ``values`` (counters by name) as strings.
    """
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    status = DiagnosticStatus(
        level=DiagnosticStatus.WARN if warn else DiagnosticStatus.OK,
        name=node.get_fully_qualified_name(), hardware_id=hardware_id, message=message,
        values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
    arr = DiagnosticArray(status=[status])
    arr.header.stamp = node.get_clock().now().to_msg()
    return arr
