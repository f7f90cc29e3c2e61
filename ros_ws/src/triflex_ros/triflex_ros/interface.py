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

from typing import Dict, Iterable, List, Tuple

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from triflex_core.specs.agent import LINK_QOS_KINDS, MODE_LINK_QOS, link_qos_of

__all__ = [
    'AGENTS', 'SIMULATOR', 'MONITOR', 'WORLD_FRAME', 'GROUND_TRUTH', 'METRICS', 'DIAGNOSTICS',
    'CLOCK', 'TOPIC_TYPES', 'topic_types', 'first_step_topics', 'agent_name', 'frame_name',
    'range_bearing_topic', 'cmd_vel_topic',
    'range_channel', 'bearing_channel', 'range_bearing_names', 'parse_channel',
    'LINK_QOS', 'SENSOR_LINK_QOS', 'LINK_QOS_KINDS', 'MODE_LINK_QOS', 'link_qos',
    'link_qos_of', 'STOP_STAMP_NS', 'link_event_callbacks',
    'TRUTH_QOS', 'METRICS_QOS', 'DIAGNOSTICS_QOS', 'CLOCK_QOS',
]

#: Agent ids of the paper's three-agent formation (the default), in the order of every
#: per-agent list (positions, frames, poses); a formation of ``n`` has 1 .. n.
AGENTS = (1, 2, 3)
#: Node names.
SIMULATOR = 'simulator'
MONITOR = 'monitor'
RECORDER = 'recorder'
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


def first_step_topics(agents: Iterable[int]) -> Tuple[str, ...]:
    """Return the topics a recorder must have matched before a run's first step.

    The simulator's and the ``agents``' publications, relative to the formation's namespace
    (but ``/clock``): the ground truth, the clock, then each agent's ``range_bearing`` and
    ``cmd_vel``.  A bag then has the run from its first step (the monitor's
    ``wait_for_recorder``, ``scripts/run.sh``'s check of the recorder).
    """
    return (GROUND_TRUTH, CLOCK) + tuple(t for i in agents
                                         for t in (range_bearing_topic(i), cmd_vel_topic(i)))


def topic_types(n: int = len(AGENTS)) -> Dict[str, str]:
    """Return every topic of a formation of ``n`` agents and its type.

    The names are relative to the formation's namespace (but ``/clock``): ground truth,
    metrics, diagnostics, the clock, then ``agent<i>/range_bearing`` and
    ``agent<i>/cmd_vel`` of agents 1 .. n.

    Raises
    ------
    ValueError
        For fewer than one agent.
    """
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise ValueError(f'a formation has 1 agent or more, got {n!r}')
    out = {GROUND_TRUTH: 'geometry_msgs/msg/PoseArray', METRICS: 'sensor_msgs/msg/JointState',
           DIAGNOSTICS: 'diagnostic_msgs/msg/DiagnosticArray', CLOCK: 'rosgraph_msgs/msg/Clock'}
    for i in range(1, n + 1):
        out[range_bearing_topic(i)] = 'sensor_msgs/msg/JointState'
        out[cmd_vel_topic(i)] = 'geometry_msgs/msg/TwistStamped'
    return out


#: Every topic of the paper's three-agent formation and its type (:func:`topic_types`).
TOPIC_TYPES = topic_types(len(AGENTS))

#: Measurements and commands, ``reliable``: every sample delivered, in order, so lockstep
#: never loses a step (the default, and lockstep's).
#: Depth 1000: a reliable writer keeps its last 1000 samples for a reader that has not
#: acknowledged them, and drops the oldest beyond (keep last), so a recorder may lag a
#: lockstep run by 1000 steps (10 s simulated at dt = 0.01 s) and still have every message:
#: with depth 10 a ring of ten agents, its nodes sending raw CDR, outran the recorder and its
#: bag lacked about 70 messages of each link.  A lockstep step has one sample in flight per
#: link, so the depth changes nothing else.
LINK_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
#: Measurements and commands, ``sensor_data`` (the ROS sensor-data convention: best effort,
#: keep last 1, volatile): a sample lost is never sent again, so after a partition or a
#: loss the newest sample goes first, never a stale one queued ahead of it (free mode's).
SENSOR_LINK_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                             reliability=ReliabilityPolicy.BEST_EFFORT,
                             durability=DurabilityPolicy.VOLATILE)


def link_qos(kind: str) -> QoSProfile:
    """Return the profile of ``agent<i>/range_bearing`` and ``agent<i>/cmd_vel``.

    ``kind`` is one of :data:`LINK_QOS_KINDS` (ValueError for any other).  Which kind a run
    uses is chosen per simulator mode in :data:`MODE_LINK_QOS` (plain data, in
    :mod:`triflex_core.specs.agent` so that the scenario checks need no rclpy).
    """
    if kind not in LINK_QOS_KINDS:
        raise ValueError(f"link_qos must be one of {', '.join(LINK_QOS_KINDS)}, got {kind!r}")
    return LINK_QOS if kind == 'reliable' else SENSOR_LINK_QOS


#: Stamp of the agents' watchdog stop (a zero ``cmd_vel``), ns: -1 s, before every
#: measurement's stamp (simulated time starts at 0, wall time at 1970), so a simulator
#: can never take it for the answer to a measurement; a driver executes it at once.
STOP_STAMP_NS = -1_000_000_000


def link_event_callbacks(logger, topic: str, kind: str, publisher: bool):
    """Return event callbacks that log an error when the other end cannot match this QoS.

    A ``reliable`` reader and a ``best effort`` writer never connect in DDS: not one sample
    would pass, so a link QoS that differs from the simulator's is logged at both ends.

    Parameters
    ----------
    logger : rclpy logger
    topic : str
        The topic, for the message.
    kind : str
        This end's link QoS kind.
    publisher : bool
        Whether this end publishes (PublisherEventCallbacks) or subscribes.
    """
    from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
    from rclpy.qos import QoSPolicyKind

    def incompatible(event):
        try:
            policy = QoSPolicyKind(event.last_policy_kind).name
        except (AttributeError, ValueError):
            policy = 'a policy'
        logger.error(
            f'{topic}: a {"subscriber" if publisher else "publisher"} with an incompatible '
            f'QoS ({policy}) will never connect: this node uses '
            f"link_qos {kind!r}; every node of a formation needs the same link QoS (an "
            "agent's link_qos must be the simulator's: 'reliable' in lockstep, "
            "'sensor_data' in free mode unless the simulator sets link_qos)")

    if publisher:
        return PublisherEventCallbacks(incompatible_qos=incompatible)
    return SubscriptionEventCallbacks(incompatible_qos=incompatible)


#: Ground truth: reliable with a deep queue so the monitor's CSV is complete.  The depth
#: must hold a cut-off monitor's hole plus what arrives while the repair waits: reliable
#: delivery is in order, so the samples that arrive after a heal wait behind the hole in
#: the reader's history until the writer's next heartbeat (Fast DDS: every 3 s; 50 ms on
#: one machine, scripts/lib/fastdds_localhost.xml) has the
#: hole sent again, and when hole and waiting samples exceed the depth the oldest are lost,
#: silently (docs/hosts.md: a 5 s cut at 100 Hz held 500 + about 300 samples, depth 1000
#: left 2 s of margin).  5000: a cut of 44 s at 100 Hz, repaired within 6 s, loses nothing;
#: a longer one loses its oldest samples, which the monitor records as a gap.
TRUTH_QOS = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
#: Metrics, diagnostics and the clock: the rclpy default (reliable, depth 10).
METRICS_QOS = QoSProfile(depth=1000)          # for a recorder that lags, as LINK_QOS
DIAGNOSTICS_QOS = QoSProfile(depth=10)
CLOCK_QOS = QoSProfile(depth=10)
#: The recorder's ``recorder/matched`` (std_msgs/String, the topics whose publishers its
#: readers have matched, one per line): latched, so a node that comes later reads the newest.
RECORDER_MATCHED = 'recorder/matched'
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
