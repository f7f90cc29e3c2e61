"""What the live view forwards, and how it describes it (no rclpy).

The live node (:mod:`triflex_sim.nodes.live_node`) forwards the formation's topics, as they are
(CDR, the bytes DDS carried), to a Foxglove WebSocket server; Foxglove decodes them with
the ``ros2msg`` schema each channel advertises, as it does for a rosbag2 MCAP file.  This
module holds the plain parts: the topics and their types (:func:`live_topics`), the
schema of a type (:func:`ros2msg_definition`: the type's ``.msg`` text followed by that
of every type it uses, each after a line of 80 ``=`` and ``MSG: <package>/<Type>``, the
concatenated form rosbag2 and Foxglove use) and the per-topic rate limit
(:class:`Throttle`).
"""

from __future__ import annotations

import json
import os
from typing import Callable, Dict, Optional

from triflex_ros.interface import AGENTS, topic_types
from triflex_sim.viz.markers import MARKERS_TOPIC, MARKERS_TYPE

__all__ = ['SEPARATOR', 'live_topics', 'share_of',
           'ros2msg_definition', 'Throttle']

#: The line between two definitions of a concatenated ros2msg schema.
SEPARATOR = '=' * 80


def live_topics(n: int = len(AGENTS)) -> Dict[str, str]:
    """Return ``{topic: type}`` of every topic of a formation of ``n`` agents and the markers.

    Names are relative, but ``/clock`` (:func:`triflex_ros.interface.topic_types`).
    """
    return {**topic_types(n), MARKERS_TOPIC: MARKERS_TYPE}


def share_of(package: str) -> str:
    """Return the share folder of an installed ROS package (ament index)."""
    from ament_index_python.packages import get_package_share_directory
    return get_package_share_directory(package)


def _split(type_name: str):
    parts = type_name.split('/')
    if len(parts) != 3 or parts[1] != 'msg' or not all(parts):
        raise ValueError(f'a message type is <package>/msg/<Type>, got {type_name!r}')
    return parts[0], parts[2]


def ros2msg_definition(type_name: str, share: Callable[[str], str] = share_of) -> str:
    """Return the concatenated ``ros2msg`` definition of ``type_name`` (``pkg/msg/Type``).

    The type's ``.msg`` file, then each type it refers to (listed, in the order rosidl
    sorts them, in the type description ``<Type>.json`` beside it) as a line of 80 ``=``,
    ``MSG: <pkg>/<Type>`` and that type's ``.msg``.

    Raises
    ------
    ValueError
        If the name is not ``pkg/msg/Type``.
    OSError
        If a ``.msg`` or ``.json`` file is not installed.
    """
    pkg, name = _split(type_name)
    folder = os.path.join(share(pkg), 'msg')
    with open(os.path.join(folder, f'{name}.msg'), encoding='utf-8') as fh:
        parts = [fh.read().rstrip('\n')]
    with open(os.path.join(folder, f'{name}.json'), encoding='utf-8') as fh:
        described = json.load(fh)['type_description_msg']['referenced_type_descriptions']
    for ref in described:
        rpkg, rname = _split(ref['type_name'])
        with open(os.path.join(share(rpkg), 'msg', f'{rname}.msg'), encoding='utf-8') as fh:
            parts.append(f'{SEPARATOR}\nMSG: {rpkg}/{rname}\n' + fh.read().rstrip('\n'))
    return '\n'.join(parts) + '\n'


class Throttle:
    """At most ``rate_hz`` messages per second: :meth:`due` says whether one may go now.

    Parameters
    ----------
    rate_hz : float
        Messages per second, > 0; 0 lets every message through.
    """

    def __init__(self, rate_hz: float):
        if not rate_hz >= 0.0:
            raise ValueError(f'rate_hz must be >= 0, got {rate_hz!r}')
        self.period = 1.0 / rate_hz if rate_hz > 0 else 0.0
        self._next: Optional[float] = None

    def due(self, now: float) -> bool:
        """Whether a message may go at ``now`` (s, a monotonic clock); if so it counts."""
        if self._next is not None and now < self._next:
            return False
        # The next slot follows this one, or now when it lags: no burst after a pause.
        self._next = max(now, self._next or now) + self.period
        return True
