"""The names and QoS of the triflex graph: the one source every node, tool and test uses.

Topic names are relative (``-r __ns:=/f1`` moves a whole formation), except ``/clock``.
Everything here is plain data but the QoS profiles, which need ``rclpy.qos`` (no node, no
context).  No node module imports another node module for a constant: they all import
this one.

=========================  ===============================  ===========================
topic                      type                             frame
=========================  ===============================  ===========================
``agent<i>/range_bearing``  sensor_msgs/msg/JointState       ``agent<i>``
``agent<i>/cmd_vel``        geometry_msgs/msg/TwistStamped   ``agent<i>``
``ground_truth``            geometry_msgs/msg/PoseArray      ``world``
``metrics``                 sensor_msgs/msg/JointState       ``world``
``diagnostics``             diagnostic_msgs/msg/DiagnosticArray
``/clock``                  rosgraph_msgs/msg/Clock
=========================  ===============================  ===========================
"""

from __future__ import annotations

from typing import Iterable, List

from rclpy.qos import QoSProfile, ReliabilityPolicy

__all__ = [
    'AGENTS', 'SIMULATOR', 'MONITOR', 'WORLD_FRAME', 'GROUND_TRUTH', 'METRICS', 'DIAGNOSTICS',
    'CLOCK', 'TOPIC_TYPES', 'agent_name', 'frame_name', 'range_bearing_topic', 'cmd_vel_topic',
    'range_channel', 'bearing_channel', 'range_bearing_names', 'parse_channel',
    'LINK_QOS', 'TRUTH_QOS', 'METRICS_QOS', 'DIAGNOSTICS_QOS', 'CLOCK_QOS',
]

#: Agent ids, in the order of every per-agent list (positions, frames, poses).
AGENTS = (1, 2, 3)
#: Node names.
SIMULATOR = 'simulator'
MONITOR = 'monitor'
#: The simulator's frame: ground truth, metrics and the CSV are in it.
WORLD_FRAME = 'world'
#: Topics without an agent id (relative names but ``/clock``).
GROUND_TRUTH = 'ground_truth'
METRICS = 'metrics'
DIAGNOSTICS = 'diagnostics'
CLOCK = '/clock'

#: Channel suffixes of a range/bearing message: ``agent<j>/range_m`` (m) and
#: ``agent<j>/bearing_rad`` (rad, counter-clockwise from the frame's x axis).
RANGE_SUFFIX = 'range_m'
BEARING_SUFFIX = 'bearing_rad'


def agent_name(agent_id: int) -> str:
    """Node name of an agent, ``agent<i>``."""
    return f'agent{agent_id}'


def frame_name(agent_id: int) -> str:
    """Frame id of an agent's own frame, ``agent<i>``."""
    return f'agent{agent_id}'


def range_bearing_topic(agent_id: int) -> str:
    """Topic of agent ``i``'s measurements (relative)."""
    return f'agent{agent_id}/range_bearing'


def cmd_vel_topic(agent_id: int) -> str:
    """Topic of agent ``i``'s velocity commands (relative)."""
    return f'agent{agent_id}/cmd_vel'


def range_channel(neighbour: int) -> str:
    """Channel name of the range to a neighbour, m."""
    return f'agent{neighbour}/{RANGE_SUFFIX}'


def bearing_channel(neighbour: int) -> str:
    """Channel name of the bearing to a neighbour, rad."""
    return f'agent{neighbour}/{BEARING_SUFFIX}'


def range_bearing_names(neighbours: Iterable[int]) -> List[str]:
    """Channel names of a measurement message for these neighbours, in order."""
    return [name for j in neighbours for name in (range_channel(j), bearing_channel(j))]


def parse_channel(name: str):
    """``(neighbour, 'range_m' | 'bearing_rad')`` of a channel name, or None if it is not one.

    Only the exact names :func:`range_channel` and :func:`bearing_channel` write, for an id
    of at most nine ASCII digits: ``agent01``, agent with a superscript two (``isdigit``
    holds, ``int`` refuses it) or a 5000-digit id are not channels.  Never raises.
    """
    head, _, kind = name.partition('/')
    digits = head[5:]
    if not (head.startswith('agent') and digits.isascii() and digits.isdigit()
            and len(digits) <= 9 and digits == str(int(digits))):
        return None
    if kind not in (RANGE_SUFFIX, BEARING_SUFFIX):
        return None
    return int(digits), kind


def _topic_types():
    out = {GROUND_TRUTH: 'geometry_msgs/msg/PoseArray', METRICS: 'sensor_msgs/msg/JointState',
           DIAGNOSTICS: 'diagnostic_msgs/msg/DiagnosticArray', CLOCK: 'rosgraph_msgs/msg/Clock'}
    for i in AGENTS:
        out[range_bearing_topic(i)] = 'sensor_msgs/msg/JointState'
        out[cmd_vel_topic(i)] = 'geometry_msgs/msg/TwistStamped'
    return out


#: Every topic of one formation and its type (names relative to the formation's namespace).
TOPIC_TYPES = _topic_types()

#: Measurements and commands: reliable, so lockstep never loses a step.
LINK_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
#: Ground truth: reliable with a deep queue so the monitor's CSV is complete.
TRUTH_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
#: Metrics, diagnostics and the clock: the rclpy default (reliable, depth 10).
METRICS_QOS = QoSProfile(depth=10)
DIAGNOSTICS_QOS = QoSProfile(depth=10)
CLOCK_QOS = QoSProfile(depth=10)
