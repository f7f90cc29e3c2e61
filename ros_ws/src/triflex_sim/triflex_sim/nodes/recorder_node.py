"""The recorder: every topic of the formation, unchanged, into a rosbag2 bag (MCAP storage).

At start it subscribes to the formation's topics (:func:`triflex_ros.interface.
topic_types` of its ``agents`` agents, in this node's namespace, and ``/clock``), so that a
recorder started before the simulator has the run from its first step; then every
``discovery_period`` it looks at the graph (``get_topic_names_and_types``) and subscribes
to any other topic that appears in its namespace, or ``/rosout``, as ``ros2 bag record``
does for new topics.  Subscriptions take the
serialized messages (``raw=True``): what goes into the bag is what came off the wire.  The
subscription QoS follows the publishers' offers (reliable when every publisher is, as rosbag2
adapts it) with a deep queue (``depth``), so a busy moment does not lose messages; the links'
readers, made before their publishers exist, take the run's ``link_qos`` (``scripts/run.sh``
sets it), so that no agent or simulator ever sees an incompatible reader.

Each message is written with its **receive time** (ns since the epoch, wall clock): the
moment this node's callback took it from its reader's queue (``time.time_ns()`` there).
That is the rmw's arrival time plus the time it waited in the queue, a few microseconds
while the recorder keeps up, more during a burst it absorbs (Jazzy's ``ros2 bag record``
takes the rmw's ``received_timestamp`` instead; the EventsExecutor of the Jazzy wheels
cannot give a callback the message info).  Per message the callback only appends
``(topic, time, bytes)`` to a list; the main loop writes the list into the bag whenever no
message is waiting, or when it holds ``buffer`` messages.  The node spins rclpy's
EventsExecutor: the SingleThreadedExecutor rebuilds its wait set for every callback and
was measured to take about half the messages of a burst it took whole
(docs/recording.md).  A topic's reader is deep (``depth``) so that a burst waits in the
queue instead of being overwritten; a writer's own history (keep last 10 on the links)
still bounds how long the recorder may fall behind.  What each topic received is in the
log when the bag is closed; ``triflex_bringup/run.py`` then looks for steps missing in the bag
(:func:`triflex_sim.io.bag.holes`) and names any topic that lacks some.

The bag is closed (the MCAP summary and ``metadata.yaml`` written) when the node is destroyed:
on SIGINT or SIGTERM, once the messages already received have been written (``drain_time``,
:func:`main`).  A bag folder that cannot be created is refused at start-up (exit status 2).
"""

from __future__ import annotations

import os
import time
from typing import Dict, List, Tuple

from rclpy._rclpy_pybind11 import InvalidHandle
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from triflex_ros.interface import (CLOCK, LATCHED_QOS, RECORDER, RECORDER_MATCHED,
                                   cmd_vel_topic, link_qos, range_bearing_topic, topic_types)
from triflex_ros.messages import message_class
from triflex_ros.params import CheckedNode, StartupError, declare
from triflex_sim.io.bag import BagWriter, bag_folder, qos_profile
from triflex_core.specs.recorder import RECORDER_SPECS

__all__ = ['RecorderNode', 'main']

#: Topics outside the namespace that are recorded too.
GLOBAL_TOPICS = (CLOCK, '/rosout')


def _ns(duration) -> int:
    return int(duration.nanoseconds)


def _profile(q) -> dict:
    """Return a publisher's offered QoS (rclpy QoSProfile) as a bag profile.

    The profile is as :func:`triflex_sim.io.bag.qos_profile` makes it.
    """
    return qos_profile(int(q.history), q.depth, int(q.reliability), int(q.durability),
                       _ns(q.deadline), _ns(q.lifespan), int(q.liveliness),
                       _ns(q.liveliness_lease_duration), q.avoid_ros_namespace_conventions)


def _compatible(qos: QoSProfile, offers) -> bool:
    """Tell whether a reader with ``qos`` matches every offer.

    A reliable reader matches no best-effort writer, a transient-local reader no volatile one.
    """
    return all(not (qos.reliability == ReliabilityPolicy.RELIABLE
                    and o.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT)
               and not (qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
                        and o.qos_profile.durability == DurabilityPolicy.VOLATILE)
               for o in offers)


class RecorderNode(CheckedNode):
    """The recorder; see the module docstring.

    Attributes
    ----------
    bag : triflex_sim.io.bag.BagWriter
        The bag being written.
    received : dict
        Messages received per topic (written or, for a topic whose type is unknown, not).
    """

    def __init__(self, node_name: str = RECORDER, **kwargs):
        super().__init__(node_name, **kwargs)
        v = declare(self, RECORDER_SPECS)
        self.params = v
        folder = v['output_dir'] or os.getcwd()
        path = next(bag_folder(folder, n) for n in range(10000)
                    if not os.path.lexists(bag_folder(folder, n)))
        try:
            self.bag = BagWriter(path)
        except Exception as exc:
            raise StartupError(f'cannot create the bag {path}: {exc}') from None
        self.received: Dict[str, int] = {}
        self._subs = {}
        self._qos_of: Dict[str, QoSProfile] = {}
        self._types: Dict[str, str] = {}
        self._matched: Dict[str, int] = {}
        self._seen_publishers: Dict[str, tuple] = {}     # topic -> what _discover last saw
        #: ``(topic, receive time ns, serialized message)`` not yet written.
        self.pending: List[Tuple[str, int, bytes]] = []
        ns = self.get_namespace().rstrip('/')
        self._prefix = ns + '/'
        #: The measurement and command topics (the links).
        agents = range(1, v['agents'] + 1)
        self._links = {f'{ns}/{t(i)}' for i in agents for t in (range_bearing_topic,
                                                                cmd_vel_topic)}
        for name, msgtype in topic_types(v['agents']).items():
            self._subscribe(name if name.startswith('/') else f'{ns}/{name}', msgtype)
        # What its readers have matched (they drop data from a writer they have not matched,
        # even one that has matched them): the monitor waits for its metrics to be listed.
        from std_msgs.msg import String
        self._matched_msg = String()
        self._matched_pub = self.create_publisher(String, RECORDER_MATCHED, LATCHED_QOS)
        self._discover()
        self._timer = self.create_timer(v['discovery_period'], self._discover)
        self.get_logger().info(f'recording to {path}')

    def _in_scope(self, topic: str) -> bool:
        return topic.startswith(self._prefix) or topic in GLOBAL_TOPICS

    def _qos(self, topic: str) -> QoSProfile:
        """Choose the subscription's QoS for ``topic``.

        Reliable unless a publisher offers best effort, transient local when every publisher
        offers it, volatile otherwise; ``depth`` deep.  A link topic no publisher offers yet
        takes the reliability of the ``link_qos`` parameter when it is set.
        """
        offers = self.get_publishers_info_by_topic(topic)
        if offers or topic not in self._links or not self.params['link_qos']:
            reliable = all(o.qos_profile.reliability != ReliabilityPolicy.BEST_EFFORT
                           for o in offers)
        else:                           # a link before its publisher: the run's link QoS
            reliable = link_qos(self.params['link_qos']).reliability == \
                ReliabilityPolicy.RELIABLE
        latched = bool(offers) and all(
            o.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for o in offers)
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self.params['depth'],
                          reliability=(ReliabilityPolicy.RELIABLE if reliable
                                       else ReliabilityPolicy.BEST_EFFORT),
                          durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                                      else DurabilityPolicy.VOLATILE))

    def _subscribe(self, topic: str, msgtype: str) -> None:
        try:
            cls = message_class(msgtype)
        except (AttributeError, ModuleNotFoundError, ValueError) as exc:
            self.get_logger().warning(f'not recording {topic}: type {msgtype} unknown here '
                                      f'({exc})')
            self._subs[topic] = None
            return
        self.received.setdefault(topic, 0)
        self._types[topic] = msgtype
        append, now = self.pending.append, time.time_ns

        def callback(data, topic=topic):
            append((topic, now(), data))
        qos = self._qos(topic)
        old = self._subs.get(topic)
        self._subs[topic] = self.create_subscription(cls, topic, callback, qos, raw=True)
        self._qos_of[topic] = qos
        if old is not None:             # replaced by one that matches the offers
            self.destroy_subscription(old)

    def flush(self) -> int:
        """Write the :attr:`pending` messages into the bag; how many were taken."""
        batch, self.pending[:] = list(self.pending), []
        received, types, write = self.received, self._types, self.bag.write
        opened = self.bag.counts
        for topic, t_ns, data in batch:
            received[topic] += 1
            if topic not in opened and topic not in self.bag.skipped:   # its QoS: offers now
                self._note_offers(topic)
            try:
                if not write(topic, types[topic], t_ns, data) and received[topic] == 1:
                    self.get_logger().warning(f'not recording {topic}: '
                                              f'{self.bag.skipped[topic]}')
            except Exception as exc:  # a full device...: say so, go on
                self.get_logger().error(f'message on {topic} not recorded: {exc!r}',
                                        throttle_duration_sec=5.0)
        return len(batch)

    def _discover(self) -> None:
        try:
            for topic, types in self.get_topic_names_and_types():
                if not self._in_scope(topic):
                    continue
                if topic not in self._subs and len(types) == 1:
                    self._subscribe(topic, types[0])
                sub = self._subs.get(topic)
                if sub is not None:
                    self._look_at(topic, sub)
        except Exception as exc:  # never raise out of a timer
            self.get_logger().error(f'topic discovery failed: {exc!r}', throttle_duration_sec=5.0)

    def _look_at(self, topic: str, sub) -> None:
        """Follow the publishers of ``topic`` (read by ``sub``): their QoS, the matches, offers.

        Only when their number or the reader's matches changed: asking for their details on
        every topic each period was about 8 % of the recorder's time (py-spy, Fig. 4).
        """
        seen = (self.count_publishers(topic), sub, sub.get_publisher_count())
        if self._seen_publishers.get(topic) == seen:
            return
        self._seen_publishers[topic] = seen
        infos = self.get_publishers_info_by_topic(topic)
        if infos and not _compatible(self._qos_of[topic], infos):
            # e.g. free mode's best-effort links, subscribed at start as reliable (which
            # never matches a best-effort writer): follow them
            self.get_logger().info(f'{topic}: following the offered QoS')
            self._subscribe(topic, self._types[topic])
            sub = self._subs[topic]
        matched = min(sub.get_publisher_count(), len(infos))
        if matched > self._matched.get(topic, 0):
            self._matched[topic] = matched
            self.get_logger().info(f'matched {topic}: {matched} publishers')
            self._matched_msg.data = '\n'.join(sorted(self._matched))
            self._matched_pub.publish(self._matched_msg)
        self._note_offers(topic, infos)

    def _note_offers(self, topic: str, infos=None) -> None:
        if infos is None:
            infos = self.get_publishers_info_by_topic(topic)
        self.bag.offer(topic, {bytes(i.endpoint_gid): _profile(i.qos_profile) for i in infos},
                       str(infos[0].topic_type_hash) if infos else '')

    def writers_left(self) -> bool:
        """Whether another node still writes a topic this one records (its own aside)."""
        own = {'/rosout', '/parameter_events'}
        return any(sub is not None and topic not in own and not topic.startswith(
            self.get_fully_qualified_name() + '/') and sub.get_publisher_count() > 0
            for topic, sub in self._subs.items())

    def destroy_node(self):
        self._discover()
        self.flush()
        try:
            info = self.bag.close()
        except Exception as exc:    # a full or read-only device: say so, end as a node does
            self.get_logger().error(f'could not write the bag {self.bag.path}: {exc}')
        else:
            self.get_logger().info(
                f"bag {self.bag.path}: {info['messages']} messages on {len(info['topics'])} "
                f"topics, {info['bytes'] / 1024:.0f} KiB")
            self.get_logger().info('received ' + ', '.join(
                f'{t} {n}' for t, n in sorted(self.received.items())))
        return super().destroy_node()


def _lower_priority(niceness: int) -> None:
    """Give every thread of this process (DDS's own included) at least ``niceness``."""
    if not niceness:
        return
    for tid in os.listdir('/proc/self/task'):   # Linux: a niceness is per thread
        try:
            tid = int(tid)
            os.setpriority(os.PRIO_PROCESS, tid,
                           max(niceness, os.getpriority(os.PRIO_PROCESS, tid)))
        except (OSError, ValueError):
            pass                                # a thread that ended meanwhile


def _spin_once(executor, timeout: float) -> None:
    """One ``spin_once``, riding out an event of a subscription replaced meanwhile.

    Following the offered QoS destroys a subscription; an event the EventsExecutor had
    already queued for it then raises InvalidHandle ("destruction was requested"), which
    once ended the recorder (status 1) in CI.  Nothing is lost with it: a subscription is
    replaced only when its QoS cannot match the writers, so it held nothing.

    (Not ``spin_until_future_complete`` with a timeout, to take many messages per return
    to Python: the EventsExecutor of the Jazzy wheels does not return from it while
    events keep coming, whatever the timeout.)
    """
    try:
        executor.spin_once(timeout_sec=timeout)
    except InvalidHandle:
        pass


def record_once(node: RecorderNode, executor, timeout: float = 0.1) -> None:
    """Spin ``executor`` once; write the pending messages when nothing came or they are full.

    The recorder's own loop (:func:`main`), and the one-process runner's when the recorder
    shares its executor (:mod:`triflex_bringup.one_process`).
    """
    before = len(node.pending)
    _spin_once(executor, timeout)
    if len(node.pending) == before or len(node.pending) >= node.params['buffer']:
        node.flush()


#: Wall seconds of quiet after which the recorder closes its bag once no writer of what it
#: records is left: each ended writer waited, as it ended, until its readers (the
#: recorder's among them) had acknowledged what it sent (triflex_ros.runner), so what is
#: still to take is queued already.
QUIET_WHEN_ALONE = 0.05


def drain(node: RecorderNode, executor) -> None:
    """Take what is still queued for the recorder until it has been quiet long enough.

    Long enough is ``drain_time``, or :data:`QUIET_WHEN_ALONE` once no other node writes
    any topic it records (``scripts/run.sh`` stops it last; a Ctrl-C to every node at once
    leaves it the others' last messages to wait for).  At most 10 s; a batch is written
    whenever the pending messages fill ``buffer`` (the rest when the node is destroyed,
    which closes the bag).
    """
    import rclpy
    cap, pending, quiet = node.params['buffer'], node.pending, node.params['drain_time']
    deadline = time.monotonic() + 10.0
    quiet_since = time.monotonic()
    while rclpy.ok() and time.monotonic() < deadline:
        before = len(pending)
        _spin_once(executor, min(0.05, quiet) or 0.01)
        now = time.monotonic()
        if len(pending) != before:
            quiet_since = now
            if len(pending) >= cap:
                node.flush()
        elif now - quiet_since >= quiet or (
                now - quiet_since >= QUIET_WHEN_ALONE and not node.writers_left()):
            break


def _record(node: RecorderNode, executor, stop) -> None:
    """Spin, writing the pending messages in batches, until ``stop``; then drain (:func:`main`)."""
    import rclpy
    while not stop.is_set() and rclpy.ok():
        record_once(node, executor)
    drain(node, executor)


def main(args=None):
    """Run the recorder until SIGINT or SIGTERM, then drain and close the bag.

    After the signal it goes on taking messages until none has come for ``drain_time``
    (at most 10 s), so what the DDS queues hold at that moment is in the bag too; then the
    node is destroyed, which closes the bag.  Exit status 2 when refused at start-up.
    """
    from triflex_ros.runner import run_node

    def build() -> RecorderNode:
        node = RecorderNode()
        _lower_priority(node.params['niceness'])
        return node
    return run_node(build, args=args, loop=_record, executor_kind='events')


if __name__ == '__main__':
    raise SystemExit(main())
