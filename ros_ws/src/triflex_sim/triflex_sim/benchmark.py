"""Benchmarks of the distributed loop against the transport's own limit.

``scripts/benchmark.sh`` (``python -m triflex_sim.benchmark``) measures, in
one run on this machine:

* the transport limit: a bare rclpy ping-pong (JointState out, TwistStamped
  back: the message pair of the control loop) in one process and across two,
  with the SingleThreadedExecutor and the EventsExecutor (driven by
  ``spin_once``);
* lockstep throughput of the full system (simulator, three agents, monitor),
  all in one process and as five processes, as a multiple of the fastest
  round trip of the same kind;
* the free-running loop at 100 Hz and 1 kHz: achieved rate, period jitter,
  command age;
* the centralised reference and the batch integrator against a per-sample
  loop over scipy's ``solve_ivp``;
* the cost per step with 1, 4 and 16 formations in one graph;
* resident memory of each node process over a long lockstep run.

Every timing is printed with its baseline and ratio and written to
``<out>/benchmark.json`` and ``<out>/benchmark.md``.  A benchmark measures;
it asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from typing import Dict, List

import numpy as np

from triflex_sim.timing import percentiles

ROOT = os.environ.get('TRIFLEX_ROOT') or os.path.abspath(
    os.path.join(os.path.dirname(__file__), '..', '..', '..', '..'))
INSTALL = os.path.join(ROOT, 'ros_ws', 'install')
SCENARIOS = os.path.join(ROOT, 'ros_ws', 'src', 'triflex_sim', 'scenarios')
BIN = {
    'simulator': os.path.join(INSTALL, 'triflex_sim', 'lib', 'triflex_sim', 'simulator'),
    'monitor': os.path.join(INSTALL, 'triflex_sim', 'lib', 'triflex_sim', 'monitor'),
    'agent': os.path.join(INSTALL, 'triflex_agents', 'lib', 'triflex_agents', 'agent'),
}
EXECUTORS = ('single', 'events')


def log(text: str) -> None:
    print(text, flush=True)


# -- transport limit -------------------------------------------------------------

def _measurement_message():
    """agent 2's measurement message, as the simulator fills it."""
    from sensor_msgs.msg import JointState

    from triflex_agents.messages import encode_range_bearing
    msg = JointState()
    msg.header.frame_id = 'agent2'
    encode_range_bearing(msg, [(1, 30.0, 0.5), (3, 10.0, 2.0)])
    return msg


def _answering_node(context, name: str, listen: str, answer_on: str):
    """A bare node that answers every JointState on ``listen`` with a
    TwistStamped on ``answer_on`` carrying its stamp (a pong, or a bare agent)."""
    import rclpy
    from geometry_msgs.msg import TwistStamped
    from sensor_msgs.msg import JointState

    from triflex_agents.interface import LINK_QOS
    node = rclpy.create_node(name, context=context)
    pub = node.create_publisher(TwistStamped, answer_on, LINK_QOS)
    reply = TwistStamped()

    def answer(msg):
        reply.header.stamp = msg.header.stamp
        pub.publish(reply)
    node.create_subscription(JointState, listen, answer, LINK_QOS)
    return node


def _pong_node(context):
    return _answering_node(context, 'bench_pong', 'bench/ping', 'bench/pong')


def _spawn_helper(role, domain: int, kind: str):
    """A helper process (``python -m triflex_sim.benchmark <role...>``) on ``domain``."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), TRIFLEX_EXECUTOR=kind)
    return subprocess.Popen([sys.executable, '-m', 'triflex_sim.benchmark', *role], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _wait_matched(executor, matched, deadline: float) -> None:
    """Spin until ``matched()`` (every endpoint discovered) or the deadline,
    then half a second more so both sides finish matching."""
    while not matched() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    settle = time.monotonic() + 0.5
    while time.monotonic() < settle:
        executor.spin_once(timeout_sec=0.05)


def _ping_client(context, executor, n: int, warmup: int = 200, timeout: float = 60.0) -> Dict:
    """Send n pings one after another; round-trip statistics."""
    import rclpy
    from geometry_msgs.msg import TwistStamped
    from sensor_msgs.msg import JointState

    from triflex_agents.interface import LINK_QOS
    node = rclpy.create_node('bench_ping', context=context)
    pub = node.create_publisher(JointState, 'bench/ping', LINK_QOS)
    ping = _measurement_message()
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
    node.create_subscription(TwistStamped, 'bench/pong', on_pong, LINK_QOS)
    executor.add_node(node)
    deadline = time.monotonic() + timeout
    _wait_matched(executor, lambda: pub.get_subscription_count() > 0 and node.count_publishers('bench/pong') > 0,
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
    import rclpy
    from rclpy.context import Context

    from triflex_agents.domain import free_domain_id
    from triflex_agents.runner import make_executor
    ctx = Context()
    rclpy.init(context=ctx, domain_id=free_domain_id())
    try:
        ex = make_executor(ctx, kind)
        pong = _pong_node(ctx)
        ex.add_node(pong)
        out = _ping_client(ctx, ex, n)
        ex.shutdown(timeout_sec=1.0)
        pong.destroy_node()
        return out
    finally:
        rclpy.try_shutdown(context=ctx)


def pingpong_two_processes(kind: str, n: int) -> Dict:
    import rclpy
    from rclpy.context import Context

    from triflex_agents.domain import free_domain_id
    from triflex_agents.runner import make_executor
    domain = free_domain_id()
    server = _spawn_helper(['pong'], domain, kind)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    try:
        ex = make_executor(ctx, kind)
        out = _ping_client(ctx, ex, n)
        ex.shutdown(timeout_sec=1.0)
        return out
    finally:
        rclpy.try_shutdown(context=ctx)
        stop_processes([server])


def _serve(make_node) -> int:
    """Body of a helper process: one bare node, spun until it is terminated."""
    import rclpy

    from triflex_agents.runner import make_executor, spin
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
    """Body of the pong process (``python -m triflex_sim.benchmark pong``)."""
    return _serve(lambda: _pong_node(None))


def stop_processes(procs) -> None:
    """Terminate the still running ``procs``, then kill any that outlive 10 s."""
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


# -- the full system ---------------------------------------------------------------

def _skeleton_agent(context, i: int):
    """A bare agent i: answers each measurement with a command carrying its stamp."""
    return _answering_node(context, f'skel_agent{i}', f'agent{i}/range_bearing', f'agent{i}/cmd_vel')


def _skeleton_monitor(context, state=None):
    """A bare monitor: takes the ground truth and counts it."""
    import rclpy
    from geometry_msgs.msg import PoseArray

    from triflex_agents.interface import TRUTH_QOS
    mon = rclpy.create_node('skel_monitor', context=context)
    state = {} if state is None else state
    state.setdefault('seen', 0)

    def seen(_msg):
        state['seen'] += 1
    mon.create_subscription(PoseArray, 'ground_truth', seen, TRUTH_QOS)
    return mon


def serve_skeleton(role: str) -> int:
    """Body of a bare agent or monitor process
    (``python -m triflex_sim.benchmark skeleton agent<i>|monitor``)."""
    if role == 'monitor':
        return _serve(lambda: _skeleton_monitor(None))
    return _serve(lambda: _skeleton_agent(None, int(role[-1])))


def skeleton(steps: int, kind: str = 'events', processes: bool = False, timeout: float = 120.0) -> Dict:
    """The message pattern of one lockstep step with no triflex logic.

    A bare "simulator" publishes three JointState measurements (the real
    messages, reused) and a PoseArray of three poses; three bare "agents"
    each answer with a TwistStamped carrying the stamp; a bare "monitor"
    takes the PoseArray; the next step starts when all three answers are
    in.  Same QoS and executor as the real nodes; all in one process, or
    (``processes``) the agents and the monitor as four processes of their
    own beside the simulator's, as the shell script runs the real ones.
    Its cost per step is the floor of the step's message pattern with
    rclpy; what the full system costs above it is triflex's own Python.
    """
    import rclpy
    from geometry_msgs.msg import Pose, PoseArray, TwistStamped
    from rclpy.context import Context
    from sensor_msgs.msg import JointState

    from triflex_agents.interface import LINK_QOS
    from triflex_agents.domain import free_domain_id
    from triflex_agents.runner import make_executor
    from triflex_agents.interface import TRUTH_QOS
    domain = free_domain_id()
    children = []
    if processes:
        children = [_spawn_helper(['skeleton', role], domain, kind)
                    for role in ('agent1', 'agent2', 'agent3', 'monitor')]
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    nodes = []
    try:
        ex = make_executor(ctx, kind)
        sim = rclpy.create_node('skel_sim', context=ctx)
        nodes.append(sim)
        meas = []
        for i in (1, 2, 3):
            meas.append((sim.create_publisher(JointState, f'agent{i}/range_bearing', LINK_QOS),
                         _measurement_message()))
        truth_pub = sim.create_publisher(PoseArray, 'ground_truth', TRUTH_QOS)
        truth = PoseArray(poses=[Pose(), Pose(), Pose()])
        state = {'k': 0, 'got': 0, 'seen': steps if processes else 0}

        def publish_step():
            state['k'] += 1
            state['got'] = 0
            for pub, msg in meas:
                msg.header.stamp.sec = state['k']
                pub.publish(msg)
            truth.header.stamp.sec = state['k']
            truth_pub.publish(truth)

        def on_cmd(msg):
            if msg.header.stamp.sec == state['k']:
                state['got'] += 1
                if state['got'] == 3 and state['k'] < steps:
                    publish_step()
        for i in (1, 2, 3):
            sim.create_subscription(TwistStamped, f'agent{i}/cmd_vel', on_cmd, LINK_QOS)
        if not processes:
            nodes += [_skeleton_agent(ctx, i) for i in (1, 2, 3)] + [_skeleton_monitor(ctx, state)]
        for n in nodes:
            ex.add_node(n)
        deadline = time.monotonic() + timeout
        _wait_matched(ex, lambda: (truth_pub.get_subscription_count() > 0
                                   and all(p.get_subscription_count() > 0 for p, _ in meas)
                                   and all(sim.count_publishers(f'agent{i}/cmd_vel') > 0 for i in (1, 2, 3))),
                      deadline)
        t0 = time.perf_counter()
        publish_step()
        while (state['got'] < 3 or state['k'] < steps or state['seen'] < steps) and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.5)
        wall = time.perf_counter() - t0
        ex.shutdown(timeout_sec=1.0)
        done = state['k']
        return {'executor': kind, 'processes': 5 if processes else 1, 'steps': done, 'wall_s': wall,
                'steps_per_s': done / wall, 'us_per_step': wall / done * 1e6}
    finally:
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)
        stop_processes(children)


def skeleton_one_process(steps: int, kind: str = 'events') -> Dict:
    """:func:`skeleton` with every node in this process."""
    return skeleton(steps, kind, processes=False)


def _bench_scenario(tmp: str, steps: int, mode: str = 'lockstep', rate: float = 100.0,
                    stats: bool = True) -> str:
    """A fig4 copy that runs a fixed number of steps (the monitor ends it);
    with ``stats`` the simulator records step timing."""
    path = os.path.join(tmp, f'bench_{mode}_{rate:g}.yaml')
    with open(os.path.join(SCENARIOS, 'fig4_triangle.yaml'), encoding='utf-8') as fh:
        text = fh.read()
    stats_line = f'    stats_file: {os.path.join(tmp, f"stats_{mode}_{rate:g}.json")}\n' if stats else ''
    text = text.replace('    mode: lockstep\n', f'    mode: {mode}\n    rate_hz: {rate}\n' + stats_line)
    text = text.replace('    max_time: 300.0\n', f'    max_time: {steps * 0.01 - 1e-9}\n    hold_time: 1.0e6\n'
                        '    log_period: 0.0\n')
    with open(path, 'w', encoding='utf-8') as fh:
        fh.write(text)
    return path


def lockstep_one_process(steps: int, formations: int = 1, kind: str = 'events') -> Dict:
    """Steps per second of ``formations`` complete formations in one process
    (each in its own namespace, one executor); ``steps`` and the cost per
    step count the steps of every formation, so they are per formation-step."""
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from triflex_agents.agent_node import AgentNode
    from triflex_agents.domain import free_domain_id
    from triflex_agents.runner import make_executor
    from triflex_sim.monitor_node import MonitorNode
    from triflex_sim.sim_node import SimulatorNode
    ctx = Context()
    rclpy.init(context=ctx, domain_id=free_domain_id())
    yaml = os.path.join(SCENARIOS, 'fig4_triangle.yaml')
    nodes = []
    try:
        ex = make_executor(ctx, kind)
        sims, mons = [], []
        for f in range(formations):
            kw = dict(context=ctx, cli_args=['--ros-args', '--params-file', yaml, '--log-level', 'warn'],
                      namespace=f'/f{f}' if formations > 1 else '')
            sims.append(SimulatorNode(parameter_overrides=[
                Parameter('publish_clock', value=(f == 0))], **kw))
            for i in (1, 2, 3):
                nodes.append(AgentNode(f'agent{i}', parameter_overrides=[
                    Parameter('agent_id', value=i), Parameter('use_sim_time', value=True)], **kw))
            mons.append(MonitorNode(parameter_overrides=[
                Parameter('max_time', value=steps * 0.01 - 1e-9), Parameter('hold_time', value=1e6),
                Parameter('log_period', value=0.0), Parameter('use_sim_time', value=True)], **kw))
        nodes += sims + mons
        for n in nodes:
            ex.add_node(n)
        while not all(s.started for s in sims):
            ex.spin_once(timeout_sec=0.05)
        t0 = time.perf_counter()
        s0 = sum(s.step for s in sims)
        pending = [m.done for m in mons]
        while pending:                          # the driver loop costs one call a callback
            ex.spin_once(timeout_sec=0.5)
            if pending[0].done():
                pending = [f for f in pending if not f.done()]
        wall = time.perf_counter() - t0
        total = sum(s.step for s in sims) - s0
        ex.shutdown(timeout_sec=1.0)
        return {'formations': formations, 'executor': kind, 'steps': total, 'wall_s': wall,
                'steps_per_s': total / wall, 'us_per_step': wall / total * 1e6}
    finally:
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)


class Processes:
    """The five nodes as separate processes (as scripts/run.sh starts them)."""

    def __init__(self, yaml: str, tmp: str):
        from triflex_agents.domain import free_domain_id
        self.env = dict(os.environ, ROS_DOMAIN_ID=str(free_domain_id()), ROS_LOG_DIR=os.path.join(tmp, 'log'))
        self.tmp = tmp
        self.out = os.path.join(tmp, 'run')
        self.procs = {}
        common = ['--params-file', yaml]
        spec = [('simulator', BIN['simulator'], []),
                ('agent1', BIN['agent'], ['-p', 'agent_id:=1', '-p', 'use_sim_time:=true']),
                ('agent2', BIN['agent'], ['-p', 'agent_id:=2', '-p', 'use_sim_time:=true']),
                ('agent3', BIN['agent'], ['-p', 'agent_id:=3', '-p', 'use_sim_time:=true']),
                ('monitor', BIN['monitor'], ['-p', 'use_sim_time:=true', '-p', f'output_dir:={self.out}'])]
        for name, binary, extra in spec:
            logf = open(os.path.join(tmp, f'{name}.log'), 'w')
            self.procs[name] = subprocess.Popen(
                [binary, '--ros-args', '-r', f'__node:={name}'] + common + extra,
                env=self.env, stdout=logf, stderr=subprocess.STDOUT)

    def rss_kib(self) -> Dict[str, Dict[str, int]]:
        out = {}
        for name, p in self.procs.items():
            try:
                with open(f'/proc/{p.pid}/status', encoding='ascii') as fh:
                    fields = dict(line.split(':', 1) for line in fh if ':' in line)
                out[name] = {'rss': int(fields['VmRSS'].split()[0]), 'hwm': int(fields['VmHWM'].split()[0])}
            except (OSError, KeyError):
                pass
        return out

    def wait_monitor(self, timeout: float) -> dict:
        self.procs['monitor'].wait(timeout=timeout)
        with open(os.path.join(self.out, 'summary.json'), encoding='utf-8') as fh:
            return json.load(fh)

    def close(self):
        stop_processes(self.procs.values())


def lockstep_processes(steps: int) -> Dict:
    tmp = tempfile.mkdtemp(prefix='triflex-bench-')
    try:
        procs = Processes(_bench_scenario(tmp, steps), tmp)
        try:
            s = procs.wait_monitor(timeout=steps / 50.0 + 120)
        finally:
            procs.close()
        return {'steps': s['samples'], 'wall_s': s['wall_s'], 'steps_per_s': s['samples'] / s['wall_s'],
                'us_per_step': s['wall_s'] / s['samples'] * 1e6}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def free_running(rate: float, seconds: float) -> Dict:
    tmp = tempfile.mkdtemp(prefix='triflex-bench-')
    try:
        steps = int(rate * seconds)
        yaml = _bench_scenario(tmp, steps, mode='free', rate=rate)
        procs = Processes(yaml, tmp)
        try:
            procs.wait_monitor(timeout=seconds * 3 + 120)
        finally:
            procs.close()
        with open(os.path.join(tmp, f'stats_free_{rate:g}.json'), encoding='utf-8') as fh:
            return dict(json.load(fh), requested_hz=rate)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def memory(steps: int, samples: int = 10) -> Dict:
    """RSS of each node process through a long lockstep run (no timing
    records, so nothing is kept per step by design)."""
    tmp = tempfile.mkdtemp(prefix='triflex-bench-')
    try:
        procs = Processes(_bench_scenario(tmp, steps, stats=False), tmp)
        csv_path = os.path.join(procs.out, 'metrics.csv')
        trace = []
        try:
            deadline = time.monotonic() + steps / 50.0 + 300
            # the CSV grows by about the same number of bytes a row: its size
            # says how far the run is; the first sample once 2 % is done
            # (imports and discovery over), then every 1/samples of the run
            row_bytes = None
            while time.monotonic() < deadline and procs.procs['monitor'].poll() is None:
                size = os.path.getsize(csv_path) if os.path.exists(csv_path) else 0
                if row_bytes is None and size > 64 * 1024:
                    with open(csv_path, encoding='utf-8') as fh:
                        lines = fh.read(64 * 1024).splitlines()[1:-1]
                    row_bytes = sum(len(x) + 1 for x in lines) / len(lines)
                done = size / row_bytes if row_bytes else 0.0
                if (not trace and done > 0.02 * steps) or (trace and done > len(trace) * steps / samples):
                    trace.append({'rows': int(done), 'rss_kib': procs.rss_kib()})
                time.sleep(0.2)
            s = procs.wait_monitor(timeout=60)
        finally:
            procs.close()
        return {'steps': s['samples'], 'trace': trace}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


# -- pure NumPy ---------------------------------------------------------------------

def reference_and_batch(n_batch: int = 10000, horizon: float = 100.0, n_ivp: int = 20) -> Dict:
    from scipy.integrate import solve_ivp

    from triflex_agents.control import FormationGains, formation_velocity
    from triflex_sim.analysis import random_initial_positions
    from triflex_sim.reference import integrate_batch, simulate
    g = FormationGains(law='triangle', c=1.0, theta=math.radians(60.0))
    dt = 0.01
    steps = int(round(horizon / dt))
    t0 = time.perf_counter()
    simulate([-20, 10, 0, 0, 5, 12], g, dt, steps)
    ref_wall = time.perf_counter() - t0
    p0 = random_initial_positions(n_batch, 50.0, seed=0)
    t0 = time.perf_counter()
    integrate_batch(p0, g, dt, steps)
    batch_wall = time.perf_counter() - t0

    def rhs(_t, y):
        return formation_velocity(y.reshape(3, 2), g).ravel()

    ivp = {}
    for name, tol in ((('default', {}), ('tight', {'rtol': 1e-6, 'atol': 1e-9})) if n_ivp else ()):
        t0 = time.perf_counter()
        nfev = 0
        for i in range(n_ivp):
            nfev += solve_ivp(rhs, (0.0, horizon), p0[i].ravel(), **tol).nfev
        wall = time.perf_counter() - t0
        ivp[name] = {'tolerances': tol or 'scipy defaults (RK45, rtol 1e-3, atol 1e-6)',
                     's_per_formation': wall / n_ivp, 'rhs_evaluations': nfev / n_ivp,
                     'batch_speedup': (wall / n_ivp) / (batch_wall / n_batch)}
    return {
        'horizon_s': horizon, 'dt': dt,
        'reference_steps_per_s': steps / ref_wall,
        'batch_n': n_batch, 'batch_formation_steps_per_s': n_batch * steps / batch_wall,
        'batch_s_per_formation': batch_wall / n_batch,
        'ivp_n': n_ivp, 'ivp': ivp,
        'batch_speedup_vs_ivp': ivp['default']['batch_speedup'] if ivp else math.nan,
    }


# -- before and after ---------------------------------------------------------------

def _core_sections(steps: int, round_trips: int, batch_n: int) -> Dict:
    """The one-process figures that a code change moves: the round trip,
    lockstep with the EventsExecutor, and the batch integrator."""
    rt = pingpong_one_process('events', round_trips)
    lock = lockstep_one_process(steps, 1, 'events')
    num = reference_and_batch(batch_n, 100.0, 0)
    return {'round_trip_us': rt['latency_us']['mean'], 'lockstep_us_per_step': lock['us_per_step'],
            'lockstep_round_trips': lock['us_per_step'] / rt['latency_us']['mean'],
            'reference_steps_per_s': num['reference_steps_per_s'],
            'batch_ms_per_formation': num['batch_s_per_formation'] * 1e3}


def before_and_after(rev: str, steps: int, round_trips: int, batch_n: int) -> Dict:
    """The core figures of the code at git revision ``rev`` and of this code,
    measured alternately in the same run.

    The old revision is checked out into a temporary git worktree; its
    ``triflex_agents`` and ``triflex_sim`` sources are imported directly
    (with this module and ``timing`` copied in), so no build is needed.
    """
    tmp = tempfile.mkdtemp(prefix='triflex-before-')
    tree = os.path.join(tmp, 'tree')
    subprocess.run(['git', '-C', ROOT, 'worktree', 'add', '--detach', tree, rev], check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        old_sim = os.path.join(tree, 'ros_ws', 'src', 'triflex_sim', 'triflex_sim')
        for name in ('benchmark.py', 'timing.py'):
            shutil.copy(os.path.join(os.path.dirname(__file__), name), old_sim)
        old_path = os.pathsep.join([os.path.join(tree, 'ros_ws', 'src', 'triflex_agents'),
                                    os.path.join(tree, 'ros_ws', 'src', 'triflex_sim')])
        code = ('import json, sys; from triflex_sim.benchmark import _core_sections; '
                f'print("RESULT " + json.dumps(_core_sections({steps}, {round_trips}, {batch_n})))')
        out = {'rev': rev, 'before': [], 'after': []}
        for _ in range(2):                      # alternate, to even out drifts of the machine
            for key, extra in (('before', old_path), ('after', None)):
                env = dict(os.environ)
                if extra:
                    env['PYTHONPATH'] = extra + os.pathsep + env.get('PYTHONPATH', '')
                    env['TRIFLEX_ROOT'] = tree
                p = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True,
                                   timeout=900)
                line = [x for x in p.stdout.splitlines() if x.startswith('RESULT ')]
                if p.returncode != 0 or not line:
                    raise RuntimeError(f'{key} run failed: {p.stderr[-2000:]}')
                out[key].append(json.loads(line[0][7:]))
        for key in ('before', 'after'):
            runs = out[key]
            best = dict(min(runs, key=lambda r: r['lockstep_us_per_step']))   # with its own round trip
            best['reference_steps_per_s'] = max(r['reference_steps_per_s'] for r in runs)
            best['batch_ms_per_formation'] = min(r['batch_ms_per_formation'] for r in runs)
            out[key] = best
        return out
    finally:
        subprocess.run(['git', '-C', ROOT, 'worktree', 'remove', '--force', tree],
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        shutil.rmtree(tmp, ignore_errors=True)


# -- report -------------------------------------------------------------------------

def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open('/proc/cpuinfo', encoding='ascii', errors='replace') as fh:
            for line in fh:
                if line.startswith('model name'):
                    cpu = line.split(':', 1)[1].strip()
                    break
    except OSError:
        pass
    return f'{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, {platform.system()} {platform.release()}'


def run_all(args) -> Dict:
    res: Dict = {'date': time.strftime('%Y-%m-%d %H:%M'), 'machine': machine(),
                 'rmw': os.environ.get('RMW_IMPLEMENTATION', '')}
    log(f'[bench] {res["machine"]}')
    want = set(args.only.split(',')) if args.only else None

    def on(section):
        return want is None or section in want

    res['pingpong'] = {}
    for where, fn in (('one_process', pingpong_one_process), ('two_processes', pingpong_two_processes)):
        for kind in EXECUTORS:
            r = fn(kind, args.round_trips)
            res['pingpong'][f'{where}/{kind}'] = r
            log(f'[bench] ping-pong {where:13s} {kind:6s}: {r["rt_per_s"]:8.0f} round trips/s, '
                f'p50 {r["latency_us"]["p50"]:7.1f} us, p99 {r["latency_us"]["p99"]:7.1f} us')
    one = min(res['pingpong'][f'one_process/{k}']['latency_us']['mean'] for k in EXECUTORS)
    two = min(res['pingpong'][f'two_processes/{k}']['latency_us']['mean'] for k in EXECUTORS)
    res['baseline_us'] = {'one_process': one, 'two_processes': two}
    log(f'[bench] baselines: one-process round trip {one:.1f} us, two-process {two:.1f} us')

    # Each measurement below runs ``repeats`` times, each time right after a
    # fresh round trip of the same kind (EventsExecutor, the fastest above);
    # the round with the median ratio is reported, with the spread.
    def rounds(label, measure, base_fn):
        got = []
        for _ in range(args.repeats):
            base = base_fn('events', args.round_trips)['latency_us']['mean']
            r = measure()
            got.append((r['us_per_step'] / base, base, r))
        got.sort(key=lambda g: g[0])
        ratio, base, r = got[len(got) // 2]
        r.update(round_trips_per_step=ratio, baseline_us=base,
                 ratios=[g[0] for g in got], us_all=[g[2]['us_per_step'] for g in got])
        log(f'[bench] {label}: {r["us_per_step"]:7.1f} us = {ratio:.2f} x a {base:.1f} us round trip '
            f'(median of {len(got)}; ratios {min(r["ratios"]):.2f} to {max(r["ratios"]):.2f})')
        return r

    res['lockstep'] = {}
    res['skeleton'] = {}
    for kind in (EXECUTORS if on('lockstep') else ()):
        res['skeleton'][f'one_process/{kind}'] = rounds(
            f'message pattern of a step alone, one process, {kind}',
            lambda: skeleton_one_process(args.steps, kind), pingpong_one_process)
        res['lockstep'][f'one_process/{kind}'] = rounds(
            f'lockstep step, one process, {kind}', lambda: lockstep_one_process(args.steps, 1, kind),
            pingpong_one_process)
    if on('processes'):
        res['skeleton']['processes'] = rounds(
            'message pattern of a step alone, five processes', lambda: skeleton(args.steps, 'events', True),
            pingpong_two_processes)
        res['lockstep']['processes'] = rounds('lockstep step, five processes', lambda: lockstep_processes(args.steps),
                                              pingpong_two_processes)

    res['free'] = {}
    for rate in ((100.0, 1000.0) if on('free') else ()):
        r = free_running(rate, args.free_seconds)
        res['free'][f'{rate:g}'] = r
        log(f'[bench] free-running {rate:6g} Hz: achieved {r["rate_hz"]:7.1f} Hz; period p50 '
            f'{r["period_ms"]["p50"]:.3f} ms p99 {r["period_ms"]["p99"]:.3f} ms max {r["period_ms"]["max"]:.3f} ms; '
            f'jitter p50 {r["jitter_ms"]["p50"]:.3f} ms p99 {r["jitter_ms"]["p99"]:.3f} ms max '
            f'{r["jitter_ms"]["max"]:.3f} ms; command age p50 '
            f'{r["command_age_ms"]["p50"]:.3f} ms p99 {r["command_age_ms"]["p99"]:.3f} ms')

    r = None
    if on('numpy'):
        runs = sorted((reference_and_batch(args.batch_n) for _ in range(args.repeats)),
                      key=lambda x: x['batch_speedup_vs_ivp'])
        r = runs[len(runs) // 2]                 # the median speed-up, with the spread
        r['speedups_default'] = [x['batch_speedup_vs_ivp'] for x in runs]
    res['numpy'] = r
    if r:
        log(f'[bench] reference model: {r["reference_steps_per_s"]:.0f} steps/s; batch of {r["batch_n"]}: '
            f'{r["batch_formation_steps_per_s"]:.3g} formation-steps/s = {r["batch_s_per_formation"] * 1e3:.3f} '
            f'ms per formation over {r["horizon_s"]:g} s')
        for name, v in r['ivp'].items():
            log(f'[bench] solve_ivp loop, {name} tolerances: {v["s_per_formation"] * 1e3:.1f} ms per formation '
                f'({v["rhs_evaluations"]:.0f} evaluations); batch speed-up {v["batch_speedup"]:.0f} x')

    res['scale'] = {}
    for n in ((1, 4, 16) if on('scale') else ()):
        res['scale'][str(n)] = rounds(f'{n:2d} formations in one graph, per formation-step',
                                      lambda: lockstep_one_process(max(args.steps // n, 500), n, 'events'),
                                      pingpong_one_process)

    if args.before:
        r = before_and_after(args.before, args.steps, args.round_trips, args.batch_n)
        res['before_after'] = r
        for k in r['before']:
            log(f'[bench] {k:24s}: before ({args.before}) {r["before"][k]:10.3f}, after {r["after"][k]:10.3f}')

    if args.memory_steps and on('memory'):
        r = memory(args.memory_steps)
        res['memory'] = r
        first, last = r['trace'][0], r['trace'][-1]
        for name in first['rss_kib']:
            log(f'[bench] memory {name:9s}: RSS {first["rss_kib"][name]["rss"] / 1024:.1f} MiB at step '
                f'{first["rows"]} -> {last["rss_kib"][name]["rss"] / 1024:.1f} MiB at step {last["rows"]} '
                f'(peak {last["rss_kib"][name]["hwm"] / 1024:.1f} MiB; {len(r["trace"])} samples)')
    return res


def markdown(res: Dict) -> str:
    one, two = res['baseline_us']['one_process'], res['baseline_us']['two_processes']
    lines = [f'Benchmark of {res["date"]} on {res["machine"]} ({res["rmw"]}); '
             '`scripts/benchmark.sh` regenerates it.', '',
             '| measurement | figure | baseline | ratio |', '|---|---|---|---|']
    for key, r in res['pingpong'].items():
        base = one if key.startswith('one') else two
        lines.append(f'| ping-pong {key} | {r["rt_per_s"]:.0f} round trips/s, p50 {r["latency_us"]["p50"]:.0f} us, '
                     f'p99 {r["latency_us"]["p99"]:.0f} us | {base:.0f} us | {r["latency_us"]["mean"] / base:.2f} |')
    def spread(r):
        return f' (median of {len(r["ratios"])}: {min(r["ratios"]):.2f} to {max(r["ratios"]):.2f})'
    for key, r in res.get('skeleton', {}).items():
        lines.append(f'| message pattern of a step alone (bare rclpy), {key} | {r["steps_per_s"]:.0f} steps/s = '
                     f'{r["us_per_step"]:.0f} us | {r["baseline_us"]:.0f} us round trip | '
                     f'{r["round_trips_per_step"]:.2f} round trips{spread(r)} |')
    for key, r in res['lockstep'].items():
        kind = 'two-process' if key == 'processes' else 'one-process'
        lines.append(f'| lockstep step, {key} | {r["steps_per_s"]:.0f} steps/s = {r["us_per_step"]:.0f} us | '
                     f'{r["baseline_us"]:.0f} us {kind} round trip | {r["round_trips_per_step"]:.2f} round trips'
                     f'{spread(r)} |')
    for rate, r in res['free'].items():
        lines.append(f'| free-running {rate} Hz | achieved {r["rate_hz"]:.1f} Hz; period p50 {r["period_ms"]["p50"]:.2f}'
                     f' / p99 {r["period_ms"]["p99"]:.2f} / max {r["period_ms"]["max"]:.2f} ms; command age p50 '
                     f'{r["command_age_ms"]["p50"]:.2f} / p99 {r["command_age_ms"]["p99"]:.2f} ms | '
                     f'{1e3 / float(rate):.2f} ms period | jitter p50 {r["jitter_ms"]["p50"]:.2f} / p99 '
                     f'{r["jitter_ms"]["p99"]:.2f} / max {r["jitter_ms"]["max"]:.2f} ms |')
    r = res['numpy'] or {}
    r and lines.append(f'| reference model, one formation | {r["reference_steps_per_s"]:.0f} steps/s | — | — |')
    for name, v in (r.get('ivp') or {}).items():
        lines.append(f'| batch integrator, {r["batch_n"]} formations, {r["horizon_s"]:g} s at dt {r["dt"]:g} s | '
                     f'{r["batch_formation_steps_per_s"]:.3g} formation-steps/s, {r["batch_s_per_formation"] * 1e3:.3f}'
                     f' ms per formation | solve_ivp loop ({name} tolerances, {v["rhs_evaluations"]:.0f} evaluations)'
                     f' {v["s_per_formation"] * 1e3:.1f} ms per formation | {v["batch_speedup"]:.0f} x faster |')
    for n, r in res['scale'].items():
        lines.append(f'| {n} formations in one graph | {r["us_per_step"]:.0f} us per formation-step | '
                     f'{r["baseline_us"]:.0f} us round trip | {r["round_trips_per_step"]:.2f} round trips'
                     f'{spread(r)} |')
    if 'memory' in res:
        m = res['memory']
        first, last = m['trace'][0], m['trace'][-1]
        for name in first['rss_kib']:
            lines.append(f'| memory of {name}, {m["steps"]} lockstep steps | RSS {first["rss_kib"][name]["rss"] / 1024:.1f}'
                         f' MiB at step {first["rows"]} -> {last["rss_kib"][name]["rss"] / 1024:.1f} MiB at step '
                         f'{last["rows"]} | — | {last["rss_kib"][name]["rss"] / first["rss_kib"][name]["rss"]:.3f} |')
    if 'before_after' in res:
        b = res['before_after']
        lines += ['', f'Before and after (one process, EventsExecutor; before = git revision `{b["rev"]}`, '
                  'the faster of two alternating runs each):', '',
                  '| figure | before | after |', '|---|---|---|']
        names = {'round_trip_us': 'bare round trip, us (the baseline: unchanged code)',
                 'lockstep_us_per_step': 'lockstep step, us', 'lockstep_round_trips': 'lockstep step, round trips',
                 'reference_steps_per_s': 'reference model, steps/s',
                 'batch_ms_per_formation': 'batch integrator, ms per formation (100 s at dt 0.01 s)'}
        for k, label in names.items():
            lines.append(f'| {label} | {b["before"][k]:.3f} | {b["after"][k]:.3f} |')
    lines += ['', 'Targets (ratios from this run):', '', '| target | measured | met |', '|---|---|---|']
    for text, value, ok in targets(res):
        lines.append(f'| {text} | {value} | {"—" if ok is None else "yes" if ok else "no"} |')
    return '\n'.join(lines) + '\n'


def targets(res: Dict):
    """(target, measured, met) for the targets of the performance issue."""
    out = []
    lock = res['lockstep']
    for key, where, limit, unit in (('one_process/events', 'one process', 4.0, 'round trips'),
                                    ('processes', 'five processes', 2.0, 'two-process round trips')):
        if key not in lock:
            continue
        v = lock[key]['round_trips_per_step']
        out.append((f'lockstep step, {where}: at most {limit:g} {unit}', f'{v:.2f}', v <= limit))
        sk = res.get('skeleton', {}).get(key)
        if sk:
            out.append((f'(for reference: the bare message pattern of a step, {where})',
                        f'{sk["round_trips_per_step"]:.2f}', None))
    if '100' in res['free']:
        f = res['free']['100']
        out.append(('free-running 100 Hz: p99 period jitter under 2 ms', f'{f["jitter_ms"]["p99"]:.2f} ms',
                    f['jitter_ms']['p99'] < 2.0))
        out.append(('free-running 100 Hz: p99 command age under 5 ms', f'{f["command_age_ms"]["p99"]:.2f} ms',
                    f['command_age_ms']['p99'] < 5.0))
    if res.get('numpy') and res['numpy'].get('ivp'):
        v = res['numpy']['ivp']['default']['batch_speedup']
        sp = res['numpy'].get('speedups_default') or [v]
        out.append(('batch integrator at least 100 x faster per formation than a solve_ivp loop '
                    '(scipy default tolerances)', f'{v:.0f} x (median of {len(sp)}: {min(sp):.0f} to {max(sp):.0f})',
                    v >= 100.0))
    if 'memory' in res:
        m = res['memory']
        growth = max(m['trace'][-1]['rss_kib'][n]['rss'] - m['trace'][0]['rss_kib'][n]['rss']
                     for n in m['trace'][0]['rss_kib'])
        out.append((f'resident memory of every node flat over {m["steps"]} lockstep steps (growth under 1 MiB)',
                    f'largest growth {growth / 1024:.2f} MiB', growth < 1024))
    return out


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ['pong']:
        return serve_pong()
    if argv[:1] == ['skeleton'] and len(argv) == 2:
        return serve_skeleton(argv[1])
    parser = argparse.ArgumentParser(prog='triflex-benchmark', description=__doc__.split('\n\n')[0])
    parser.add_argument('--round-trips', type=int, default=5000)
    parser.add_argument('--steps', type=int, default=5000, help='lockstep steps per measurement')
    parser.add_argument('--free-seconds', type=float, default=10.0, help='wall seconds per free-running rate')
    parser.add_argument('--batch-n', type=int, default=10000)
    parser.add_argument('--repeats', type=int, default=3,
                        help='rounds of each ratio measurement (each with its own baseline); the median is reported')
    parser.add_argument('--memory-steps', type=int, default=100000, help='0 skips the memory run')
    parser.add_argument('--before', default='', metavar='REV',
                        help='also measure the code at this git revision (one process), alternating with this code')
    parser.add_argument('--out', default=os.path.join(ROOT, 'docs'))
    parser.add_argument('--only', default='', help='comma-separated sections: lockstep, processes, free, '
                        'numpy, scale, memory (the ping-pong baselines always run)')
    args = parser.parse_args(argv)
    res = run_all(args)
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, 'benchmark.json'), 'w', encoding='utf-8') as fh:
        json.dump(res, fh, indent=2)
    with open(os.path.join(args.out, 'benchmark.md'), 'w', encoding='utf-8') as fh:
        fh.write(markdown(res))
    log(f'[bench] wrote {os.path.join(args.out, "benchmark.md")} and benchmark.json')
    return 0


if __name__ == '__main__':
    sys.exit(main())
