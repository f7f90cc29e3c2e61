"""The bare step pattern ("skeleton"): one lockstep step's messages with no triflex logic.

A bare "simulator" publishes one JointState measurement per agent (the real messages,
reused) and a PoseArray of as many poses; the bare "agents" (three by default) each answer
with a TwistStamped carrying the stamp; a bare "monitor" takes the PoseArray; the next step
starts when every answer is in.  Same QoS and executor as the real nodes.  With ``raw`` every node
sends and takes CDR bytes instead of message objects (a stamp written into serialized
bytes), as the triflex nodes do since they send raw CDR (:mod:`triflex_ros.cdr`): that is
the floor of the step's message pattern as the nodes carry it; without, the floor with rclpy
message objects, which the nodes undercut in one process (docs/performance.md).

The agents and the monitor also run as helper processes
(``python -m tools.benchmark skeleton agent<i>|monitor``).
"""

from __future__ import annotations

import time
from typing import Dict

from tools.benchmark.transport import (STAMP, answering_node, measurement_message, serve,
                                       serialized, spawn_helper, wait_matched)
from triflex_bringup.processes import stop_processes

__all__ = ['skeleton', 'skeleton_one_process', 'serve_skeleton']


def _skeleton_agent(context, i: int, raw: bool = False):
    """A bare agent ``i``: answers each measurement with a command carrying its stamp."""
    from triflex_ros.interface import cmd_vel_topic, range_bearing_topic
    return answering_node(context, f'skel_agent{i}', range_bearing_topic(i), cmd_vel_topic(i),
                          raw)


def _skeleton_monitor(context, state=None, raw: bool = False):
    """A bare monitor: takes the ground truth (as bytes with ``raw``), counts it in ``state``."""
    import rclpy
    from geometry_msgs.msg import PoseArray

    from triflex_ros.interface import GROUND_TRUTH, TRUTH_QOS
    mon = rclpy.create_node('skel_monitor', context=context)
    state = {} if state is None else state
    state.setdefault('seen', 0)

    def seen(_msg):
        state['seen'] += 1
    mon.create_subscription(PoseArray, GROUND_TRUTH, seen, TRUTH_QOS, raw=raw)
    return mon


def serve_skeleton(role: str, raw: bool = False) -> int:
    """Body of a bare agent or monitor process.

    ``python -m tools.benchmark skeleton agent<i>|monitor [raw]``.
    """
    if role == 'monitor':
        return serve(lambda: _skeleton_monitor(None, raw=raw))
    return serve(lambda: _skeleton_agent(None, int(role[len('agent'):]), raw))


def skeleton(steps: int, kind: str = 'events', processes: bool = False,
             timeout: float = 120.0, agents: int = 3, raw: bool = False) -> Dict:
    """Run ``steps`` steps of the bare pattern; steps per second and cost per step.

    Its steps are helpers of their own (the helper processes, the simulator, the agents, the
    monitor, the drive); what is left here is one context's set-up and teardown around
    them, 36 lines under this docstring.

    Parameters
    ----------
    steps : int
        Steps to run.
    kind : str
        Executor, ``single`` or ``events``.
    processes : bool
        All nodes in this process (False), or the agents and the monitor as processes of
        their own beside the simulator's, as ``scripts/run.sh`` runs the real ones.
    timeout : float
        Wall seconds for discovery and the run together.
    agents : int
        How many bare agents (each one measurement and one answer a step); the ground
        truth has as many poses.
    raw : bool
        Every message sent and taken as CDR bytes (the nodes' way), not as message objects.

    Returns
    -------
    dict
        ``executor``, ``processes``, ``steps``, ``wall_s`` (s), ``steps_per_s`` (1/s),
        ``us_per_step`` (us), ``raw``.
    """
    import rclpy
    from rclpy.context import Context

    from triflex_ros.domain import free_domain_id
    from triflex_ros.runner import make_executor
    ids = tuple(range(1, agents + 1))
    domain = free_domain_id()
    children = _skeleton_processes(domain, kind, ids, raw) if processes else []
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    nodes = []
    try:
        ex = make_executor(ctx, kind)
        sim = rclpy.create_node('skel_sim', context=ctx)
        nodes.append(sim)
        state, publish_step, matched = _skeleton_simulator(sim, steps, processes, ids, raw)
        if not processes:
            nodes += [_skeleton_agent(ctx, i, raw) for i in ids] + [
                _skeleton_monitor(ctx, state, raw)]
        for n in nodes:
            ex.add_node(n)
        deadline = time.monotonic() + timeout
        wait_matched(ex, matched, deadline)
        wall = _drive(ex, state, publish_step, len(ids), steps, deadline)
        ex.shutdown(timeout_sec=1.0)
        done = state['k']
        rss = [_rss_kib(p.pid) for p in children]
        return {'executor': kind, 'processes': len(ids) + 2 if processes else 1, 'steps': done,
                'wall_s': wall, 'steps_per_s': done / wall, 'us_per_step': wall / done * 1e6,
                'raw': raw,
                'helper_rss_kib': [r for r in rss if r is not None]}
    finally:
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)
        stop_processes(children)


def _drive(ex, state, publish_step, agents: int, steps: int, deadline: float) -> float:
    """Start the first step and spin until ``steps`` are done (or ``deadline``); wall s."""
    t0 = time.perf_counter()
    publish_step()
    while ((state['got'] < agents or state['k'] < steps or state['seen'] < steps)
           and time.monotonic() < deadline):
        ex.spin_once(timeout_sec=0.5)
    return time.perf_counter() - t0


def _rss_kib(pid: int):
    """Return a process's resident memory, KiB, from /proc (None if it is gone)."""
    try:
        with open(f'/proc/{pid}/status') as fh:
            return next(int(line.split()[1]) for line in fh if line.startswith('VmRSS:'))
    except (OSError, StopIteration, ValueError):
        return None


def _skeleton_processes(domain: int, kind: str, ids=(1, 2, 3), raw: bool = False) -> list:
    """Start the bare agents ``ids`` and monitor as helper processes on ``domain``."""
    from triflex_ros.interface import agent_name
    return [spawn_helper(['skeleton', role] + (['raw'] if raw else []), domain, kind)
            for role in [agent_name(i) for i in ids] + ['monitor']]


def _skeleton_simulator(sim, steps: int, processes: bool, ids=(1, 2, 3), raw: bool = False):
    """Give the node ``sim`` the bare simulator's publishers and subscriptions.

    ``raw``: it sends serialized messages whose stamps it overwrites, and takes the
    commands as bytes.

    Returns
    -------
    state : dict
        ``k`` (the step), ``got`` (its answers so far) and ``seen`` (ground truths the monitor
        took; ``steps`` from the start when the monitor is another process).
    publish_step : callable
        Starts the next step: its three measurements and its ground truth.
    matched : callable
        Whether every publisher and subscription of ``sim`` has its peer.
    """
    from geometry_msgs.msg import Pose, PoseArray, TwistStamped
    from sensor_msgs.msg import JointState

    from triflex_ros.interface import (GROUND_TRUTH, LINK_QOS, TRUTH_QOS, cmd_vel_topic,
                                       range_bearing_topic)
    meas = [(sim.create_publisher(JointState, range_bearing_topic(i), LINK_QOS),
             measurement_message()) for i in ids]
    truth_pub = sim.create_publisher(PoseArray, GROUND_TRUTH, TRUTH_QOS)
    truth = PoseArray(poses=[Pose() for _ in ids])
    state = {'k': 0, 'got': 0, 'seen': steps if processes else 0}
    send, stamp_of = (_raw_codec if raw else _object_codec)(meas, truth_pub, truth)

    def publish_step():
        state['k'] += 1
        state['got'] = 0
        send(state['k'])

    def on_cmd(msg):
        if stamp_of(msg) == state['k']:
            state['got'] += 1
            if state['got'] == len(ids) and state['k'] < steps:
                publish_step()
    for i in ids:
        sim.create_subscription(TwistStamped, cmd_vel_topic(i), on_cmd, LINK_QOS, raw=raw)

    def matched():
        return (truth_pub.get_subscription_count() > 0
                and all(p.get_subscription_count() > 0 for p, _ in meas)
                and all(sim.count_publishers(cmd_vel_topic(i)) > 0 for i in ids))
    return state, publish_step, matched


def _object_codec(meas, truth_pub, truth):
    """``send(k)``: the step's messages as message objects stamped ``k``; ``stamp_of(msg)``."""
    def send(k):
        for pub, msg in meas:
            msg.header.stamp.sec = k
            pub.publish(msg)
        truth.header.stamp.sec = k
        truth_pub.publish(truth)
    return send, lambda msg: msg.header.stamp.sec


def _raw_codec(meas, truth_pub, truth):
    """:func:`_object_codec` with CDR bytes: serialized once, the stamp written in place."""
    import struct
    frames = [(pub, bytearray(serialized(msg))) for pub, msg in meas]
    truth_frame = bytearray(serialized(truth))
    stamp = struct.Struct('<i')

    def send(k):
        for pub, frame in frames:
            stamp.pack_into(frame, STAMP.start, k)
            pub.publish(bytes(frame))
        stamp.pack_into(truth_frame, STAMP.start, k)
        truth_pub.publish(bytes(truth_frame))
    return send, lambda data: stamp.unpack_from(data, STAMP.start)[0]


def skeleton_one_process(steps: int, kind: str = 'events', raw: bool = False) -> Dict:
    """:func:`skeleton` with every node in this process."""
    return skeleton(steps, kind, processes=False, raw=raw)
