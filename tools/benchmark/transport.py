"""The transport's own limit: a bare rclpy ping-pong, and the helper processes of the benchmark.

A ping is agent 2's measurement message (JointState) as the simulator fills it; the pong is a
TwistStamped carrying the ping's stamp: the message pair of the control loop.  Measured in one
process and across two, with the SingleThreadedExecutor and the EventsExecutor (both driven by
``spin_once``).

Helper processes run ``python -m tools.benchmark <role>`` (roles ``pong`` and
``skeleton agent<i>|monitor``, see :mod:`tools.benchmark.pattern`).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from typing import Callable, Dict, List

import numpy as np

from tools.benchmark.compat import percentiles, qos
from triflex_bringup.processes import stop_processes

__all__ = ['EXECUTORS', 'measurement_message', 'answering_node', 'spawn_helper', 'wait_matched',
           'ping_client', 'pingpong_one_process', 'pingpong_two_processes', 'serve', 'serve_pong']

#: The executors measured (``triflex_ros.runner.make_executor`` kinds).
EXECUTORS = ('single', 'events')
#: The ping-pong's own topics (relative).
PING, PONG = 'bench/ping', 'bench/pong'


def measurement_message():
    """Agent 2's measurement message as the simulator fills it (two neighbours, m and rad)."""
    from sensor_msgs.msg import JointState

    from triflex_ros.messages import encode_range_bearing
    msg = JointState()
    msg.header.frame_id = 'agent2'            # payload only: the size of the real message
    encode_range_bearing(msg, [(1, 30.0, 0.5), (3, 10.0, 2.0)])
    return msg


def answering_node(context, name: str, listen: str, answer_on: str, raw: bool = False):
    """A bare node answering every JointState on ``listen`` with a TwistStamped on ``answer_on``.

    The answer carries the stamp of the message it answers (a pong, or a bare agent).
    ``raw``: take the measurement as CDR bytes and answer with bytes (one serialized reply,
    its stamp overwritten in place), as the triflex nodes do (:mod:`triflex_ros.cdr`).
    """
    import rclpy
    from geometry_msgs.msg import TwistStamped
    from sensor_msgs.msg import JointState

    link_qos, _ = qos()
    node = rclpy.create_node(name, context=context)
    pub = node.create_publisher(TwistStamped, answer_on, link_qos)
    if raw:
        reply_bytes = bytearray(serialized(TwistStamped()))

        def answer_raw(data):
            reply_bytes[STAMP] = data[STAMP]
            pub.publish(bytes(reply_bytes))
        node.create_subscription(JointState, listen, answer_raw, link_qos, raw=True)
        return node
    reply = TwistStamped()

    def answer(msg):
        reply.header.stamp = msg.header.stamp
        pub.publish(reply)
    node.create_subscription(JointState, listen, answer, link_qos)
    return node


#: Where a stamped message's ``header.stamp`` (sec, nanosec) lies in its CDR bytes: after
#: the 4-byte encapsulation header.
STAMP = slice(4, 12)


def serialized(msg) -> bytes:
    """Return ``msg``'s CDR bytes (what a raw publisher sends)."""
    from rclpy.serialization import serialize_message
    return serialize_message(msg)


def _pong_node(context):
    return answering_node(context, 'bench_pong', PING, PONG)


def spawn_helper(role, domain: int, kind: str) -> subprocess.Popen:
    """A helper process ``python -m tools.benchmark <role...>`` on ROS domain ``domain``.

    ``kind`` is its executor.  The repository root goes on its PYTHONPATH, so it finds
    :mod:`tools` from any working directory.
    """
    from tools.paths import ROOT
    path = os.environ.get('PYTHONPATH', '')
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), TRIFLEX_EXECUTOR=kind,
               PYTHONPATH=str(ROOT) + (os.pathsep + path if path else ''))
    return subprocess.Popen([sys.executable, '-m', 'tools.benchmark', *role], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def wait_matched(executor, matched: Callable[[], bool], deadline: float) -> None:
    """Spin until ``matched()`` (every endpoint discovered) or ``deadline`` (monotonic s).

    Then half a second more, so both sides finish matching.
    """
    while not matched() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    settle = time.monotonic() + 0.5
    while time.monotonic() < settle:
        executor.spin_once(timeout_sec=0.05)


def ping_client(context, executor, n: int, warmup: int = 200, timeout: float = 60.0) -> Dict:
    """Send ``n`` pings one after another (after ``warmup`` more); round-trip statistics.

    Returns
    -------
    dict
        ``round_trips``, ``rt_per_s`` (1/s) and ``latency_us`` (percentiles, us).
    """
    import rclpy
    from geometry_msgs.msg import TwistStamped
    from sensor_msgs.msg import JointState

    link_qos, _ = qos()
    node = rclpy.create_node('bench_ping', context=context)
    pub = node.create_publisher(JointState, PING, link_qos)
    ping = measurement_message()
    rts: List[float] = []
    state = {'k': 0, 'sent': 0.0}

    def send():
        state['k'] += 1
        ping.header.stamp.sec = state['k']
        state['sent'] = time.perf_counter()
        pub.publish(ping)

    def on_pong(msg):
        if msg.header.stamp.sec != state['k']:
            return
        rts.append(time.perf_counter() - state['sent'])
        if len(rts) < n + warmup:
            send()
    node.create_subscription(TwistStamped, PONG, on_pong, link_qos)
    executor.add_node(node)
    deadline = time.monotonic() + timeout
    wait_matched(executor,
                 lambda: pub.get_subscription_count() > 0 and node.count_publishers(PONG) > 0,
                 deadline)
    send()
    t0 = time.perf_counter()
    while len(rts) < n + warmup and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.5)
        if len(rts) == warmup:
            t0 = time.perf_counter()
    wall = time.perf_counter() - t0
    executor.remove_node(node)
    node.destroy_node()
    v = np.array(rts[warmup:])
    return {'round_trips': int(v.size), 'rt_per_s': float(v.size / wall) if wall > 0 else math.nan,
            'latency_us': percentiles(v, 1e6)}


def pingpong_one_process(kind: str, n: int) -> Dict:
    """``n`` round trips with ping and pong in this process, executor ``kind``."""
    import rclpy
    from rclpy.context import Context

    from triflex_ros.domain import free_domain_id
    from triflex_ros.runner import make_executor
    ctx = Context()
    rclpy.init(context=ctx, domain_id=free_domain_id())
    try:
        ex = make_executor(ctx, kind)
        pong = _pong_node(ctx)
        ex.add_node(pong)
        out = ping_client(ctx, ex, n)
        ex.shutdown(timeout_sec=1.0)
        pong.destroy_node()
        return out
    finally:
        rclpy.try_shutdown(context=ctx)


def pingpong_two_processes(kind: str, n: int) -> Dict:
    """``n`` round trips to a pong in a helper process, both with executor ``kind``."""
    import rclpy
    from rclpy.context import Context

    from triflex_ros.domain import free_domain_id
    from triflex_ros.runner import make_executor
    domain = free_domain_id()
    server = spawn_helper(['pong'], domain, kind)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    try:
        ex = make_executor(ctx, kind)
        out = ping_client(ctx, ex, n)
        ex.shutdown(timeout_sec=1.0)
        return out
    finally:
        rclpy.try_shutdown(context=ctx)
        stop_processes([server])


def serve(make_node) -> int:
    """Body of a helper process: one bare node, spun until the process is terminated."""
    import rclpy

    from triflex_ros.runner import make_executor, spin
    rclpy.init()
    ex = make_executor()
    ex.add_node(make_node())
    try:
        spin(ex)
    except Exception:                # SIGTERM ends it: nothing to report
        pass
    finally:
        rclpy.try_shutdown()
    return 0


def serve_pong() -> int:
    """Body of the pong process (``python -m tools.benchmark pong``)."""
    return serve(lambda: _pong_node(None))
