"""Play a recorded run again: every message of a rosbag2 bag, republished on a ROS domain.

``scripts/replay.sh BAG [--rate R | --fast] [--no-wait]`` (``ros2 run triflex_bringup replay``).
``BAG`` is a bag folder (``runs/<run>/bag``, as ``scripts/run.sh`` records it) or its
``.mcap`` file.  The messages go out unchanged (serialized, as recorded) on their recorded
topics, with their recorded types and QoS (reliability, durability), on ``ROS_DOMAIN_ID``
(this environment's, else a free one, printed), so that ``ros2 topic echo``, RViz2 or
Foxglove on that domain can watch an old run; ``/clock`` is in the bag too, so nodes on
``use_sim_time`` follow the replay's simulated time.

Timing: the recorded receive times, scaled by ``--rate`` (2: twice as fast), or ``--fast``:
as fast as the subscribers take them (every reliable publisher waits for its subscribers'
acknowledgements every half queue, so nothing is lost).  Unless ``--no-wait``, it waits for a
first subscriber on one of the bag's topics before it starts.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import time
from typing import List, Optional, Sequence, Tuple

from triflex_bringup.cli import Parser, say

__all__ = ['replay', 'main']

#: Queue depth of each replay publisher (messages).
DEPTH = 1000
#: Wall seconds the subscribers get to match every publisher once the first one is seen.
SETTLE = 0.5


def _qos(profiles: List[dict]):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    first = profiles[0] if profiles else {}
    best_effort = first.get('reliability') in ('best_effort', 2)
    latched = first.get('durability') in ('transient_local', 1)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=DEPTH,
                      reliability=(ReliabilityPolicy.BEST_EFFORT if best_effort
                                   else ReliabilityPolicy.RELIABLE),
                      durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                                  else DurabilityPolicy.VOLATILE))


def _bag_and_classes(bag: str) -> Optional[Tuple[dict, dict]]:
    """Return the bag's info and each topic's message class; None (said why) if it cannot."""
    from triflex_ros.messages import message_class
    from triflex_sim.io.bag import bag_info
    try:
        info = bag_info(bag)
    except (OSError, KeyError, TypeError, ValueError) as exc:
        say(f'[triflex] error: {bag} is not a readable rosbag2 bag ({exc})', err=True)
        return None
    classes = {}
    for topic, t in info['topics'].items():
        try:
            classes[topic] = message_class(t['type'])
        except (AttributeError, ModuleNotFoundError, ValueError):
            say(f"[triflex] error: {topic}: message type {t['type']} is not installed here",
                err=True)
            return None
    return info, classes


def _domain(domain_id: Optional[int]) -> int:
    """Return ``domain_id``, else this environment's ``ROS_DOMAIN_ID``, else a free domain."""
    from triflex_ros.domain import free_domain_id
    if domain_id is None:
        env = os.environ.get('ROS_DOMAIN_ID', '')
        domain_id = int(env) if env.isdigit() else free_domain_id()
    return domain_id


def _announce(bag: str, info: dict, rate: Optional[float], domain_id: int) -> None:
    """Say what is replayed, how fast, and on which domain."""
    say(f"[triflex] replaying {bag}: {info['messages']} messages on {len(info['topics'])} "
        f"topics, {info['duration_s']:.1f} s recorded, "
        + ('as fast as possible' if rate is None else f'at {rate:g} x'))
    say(f'[triflex] ROS_DOMAIN_ID={domain_id} ROS_AUTOMATIC_DISCOVERY_RANGE='
        + os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE', ''))


def _wait_for_subscribers(pubs: dict, stop: List[int], domain_id: int) -> None:
    """Wait for a first subscriber on any of ``pubs``, then :data:`SETTLE` for the rest."""
    say('[triflex] waiting for a subscriber on one of its topics (for example: '
        f'ROS_DOMAIN_ID={domain_id} ros2 topic echo /metrics); --no-wait starts at once')
    while not stop and not any(p.get_subscription_count() for p in pubs.values()):
        time.sleep(0.05)
    deadline = time.monotonic() + SETTLE
    while not stop and time.monotonic() < deadline:
        time.sleep(0.05)


def _publish_all(bag: str, pubs: dict, rate: Optional[float], stop: List[int]) -> int:
    """Publish the bag's messages (until ``stop``), timed by ``rate``; return how many.

    As fast as possible (``rate`` None), each publisher waits for its subscribers'
    acknowledgements every half queue; every one waits for them at the end.
    """
    from rclpy.duration import Duration

    from triflex_sim.io.bag import read_messages
    sent = 0
    unacked = dict.fromkeys(pubs, 0)
    t0 = wall0 = None
    for topic, _type, t_ns, data in read_messages(bag):
        if stop:
            break
        if rate is not None:
            if t0 is None:
                t0, wall0 = t_ns, time.monotonic()
            ahead = wall0 + (t_ns - t0) * 1e-9 / rate - time.monotonic()
            if ahead > 0:
                time.sleep(ahead)
        pub = pubs[topic]
        pub.publish(data)
        sent += 1
        unacked[topic] += 1
        if rate is None and unacked[topic] >= DEPTH // 2:
            pub.wait_for_all_acked(Duration(seconds=5.0))
            unacked[topic] = 0
    for pub in pubs.values():       # the last messages reach the subscribers
        pub.wait_for_all_acked(Duration(seconds=5.0))
    return sent


def replay(bag: str, rate: Optional[float] = 1.0, wait: bool = True,
           domain_id: Optional[int] = None) -> int:
    """Replay ``bag`` (``rate`` None: as fast as possible); the exit status.

    Returns
    -------
    int
        0 when every message went out, 2 when the bag cannot be read or a type is not
        known here (nothing published), 130 when interrupted.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    found = _bag_and_classes(bag)
    if found is None:
        return 2
    info, classes = found
    domain_id = _domain(domain_id)
    _announce(bag, info, rate, domain_id)
    stop: List[int] = []
    previous = {s: signal.signal(s, lambda signum, _f: stop.append(signum))
                for s in (signal.SIGINT, signal.SIGTERM)}
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
    sent = 0
    try:
        node = rclpy.create_node('triflex_replay', context=ctx, enable_rosout=False,
                                 start_parameter_services=False)
        pubs = {topic: node.create_publisher(classes[topic], topic, _qos(t['qos']))
                for topic, t in info['topics'].items()}
        if wait:
            _wait_for_subscribers(pubs, stop, domain_id)
        sent = _publish_all(bag, pubs, rate, stop)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
        for s, h in previous.items():
            signal.signal(s, h)
    say(f'[triflex] replayed {sent} of {info["messages"]} messages'
        + (' (interrupted)' if stop else ''))
    return 130 if stop else 0


def _rate(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f'takes a positive factor, got {text!r}')
    return value


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``ros2 run triflex_bringup replay BAG [--rate R | --fast] [--no-wait]``."""
    p = Parser(prog='scripts/replay.sh', description=__doc__.split('\n\n')[0])
    p.add_argument('bag', help='a bag folder (runs/<run>/bag) or its .mcap file')
    speed = p.add_mutually_exclusive_group()
    speed.add_argument('--rate', type=_rate, default=1.0,
                       help='factor on the recorded timing (default 1: as recorded)')
    speed.add_argument('--fast', action='store_true', help='as fast as possible')
    p.add_argument('--no-wait', action='store_true',
                   help='start at once, not at the first subscriber')
    args = p.parse_args(argv)
    return replay(args.bag, None if args.fast else args.rate, wait=not args.no_wait)


if __name__ == '__main__':
    sys.exit(main())
