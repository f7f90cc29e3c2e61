"""Across hosts: the round trip between two namespace hosts and the lockstep step across five.

The hosts are those of :mod:`tools.netns` (root only): one Linux network namespace per host,
each with its own address on a veth to a bridge of the run's own, so every sample crosses a
veth and the bridge.  Every process there runs with the LAN set-up of ``scripts/node.sh
--network lan`` (``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``, ``scripts/lib/fastdds_lan.xml``:
UDPv4 only, no shared memory).

Each round measures, one after another:

* the same-machine round trip: the two-process ping-pong of
  :func:`tools.benchmark.transport.pingpong_two_processes` (EventsExecutor, the machine's
  own namespace and set-up: shared memory and loopback), the reference;
* the round trip between two namespace hosts: the same ping-pong, ping on host 1 and pong on
  host 2 (``python -m tools.benchmark ping N`` and ``... pong`` under ``ip netns exec``);
* the lockstep step across five namespace hosts: the five nodes as a user starts them on five
  machines, ``scripts/node.sh ROLE SCENARIO --network lan``, one per host, on the scenario of
  :func:`tools.benchmark.system.bench_scenario`; the cost of a step is the monitor's wall
  time over its samples, as for the five processes of one machine.

The ratios are the host round trip over the same-machine one and the step over the host round
trip of its own round; the round with the median step ratio is reported, with the spread.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from typing import Dict, List, Optional

from tools.paths import ROOT

__all__ = ['ROLES', 'available', 'host_env', 'serve_ping', 'pingpong_hosts', 'lockstep_hosts',
           'cross_host']

#: One node per host: host n runs ``ROLES[n - 1]`` (``scripts/node.sh`` arguments, name).
ROLES = ((('simulator',), 'simulator'), (('agent', '1'), 'agent1'),
         (('agent', '2'), 'agent2'), (('agent', '3'), 'agent3'), (('monitor',), 'monitor'))
NODE_SH = ROOT / 'scripts' / 'node.sh'
#: The discovery variables a run's environment must not inherit (the set-up is the LAN one).
_DISCOVERY = ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'FASTRTPS_DEFAULT_PROFILES_FILE',
              'ROS_STATIC_PEERS', 'TRIFLEX_NETWORK', 'ROS_DOMAIN_ID')


def available() -> Optional[str]:
    """None if namespace hosts can be made here, else why not (root, ``ip netns``)."""
    from tools.netns import available as netns_available
    return netns_available()


def host_env(domain: Optional[int] = None, lan: bool = True) -> Dict[str, str]:
    """This process's environment without its discovery set-up.

    With ``lan`` (for a process started directly, not through ``scripts/node.sh``, which makes
    its own) the LAN set-up of ``scripts/node.sh --network lan`` is added; ``domain`` sets
    ``ROS_DOMAIN_ID``.  The repository root goes on ``PYTHONPATH`` (``tools`` is not
    installed).
    """
    env = {k: v for k, v in os.environ.items() if k not in _DISCOVERY}
    if lan:
        env.update(ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET', TRIFLEX_NETWORK='lan',
                   FASTRTPS_DEFAULT_PROFILES_FILE=str(ROOT / 'scripts' / 'lib' /
                                                      'fastdds_lan.xml'))
    if domain is not None:
        env['ROS_DOMAIN_ID'] = str(int(domain))
    path = env.get('PYTHONPATH', '')
    env['PYTHONPATH'] = str(ROOT) + (os.pathsep + path if path else '')
    return env


def serve_ping(n: int) -> int:
    """Body of ``python -m tools.benchmark ping N``: ``n`` round trips to a pong on the domain.

    Prints the statistics (as :func:`tools.benchmark.transport.pingpong_one_process` returns
    them) as one line of JSON on stdout.
    """
    import rclpy
    from rclpy.context import Context

    from tools.benchmark.transport import ping_client
    from triflex_ros.runner import make_executor
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        ex = make_executor(ctx)
        out = ping_client(ctx, ex, n)
        ex.shutdown(timeout_sec=1.0)
    finally:
        rclpy.try_shutdown(context=ctx)
    print(json.dumps(out), flush=True)
    return 0


def pingpong_hosts(hosts, n: int, kind: str = 'events', timeout: float = 60.0) -> Dict:
    """``n`` round trips from a ping on host 1 to a pong on host 2, both with executor ``kind``.

    Returns
    -------
    dict
        ``round_trips``, ``rt_per_s`` (1/s), ``latency_us`` (percentiles, us).

    Raises
    ------
    RuntimeError
        If the ping did not end with its figures (its stderr in the message).
    """
    from triflex_bringup.processes import stop_processes
    from triflex_ros.domain import free_domain_id
    env = dict(host_env(free_domain_id()), TRIFLEX_EXECUTOR=kind)
    cmd = [sys.executable, '-m', 'tools.benchmark']
    pong = subprocess.Popen(hosts.prefix_argv(2, [*cmd, 'pong']), env=env,
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        ping = subprocess.run(hosts.prefix_argv(1, [*cmd, 'ping', str(n)]), env=env,
                              stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, timeout=timeout)
    finally:
        stop_processes([pong])
    lines = ping.stdout.strip().splitlines()
    if ping.returncode != 0 or not lines:
        raise RuntimeError(f'the ping on host 1 failed (status {ping.returncode}):\n'
                           f'{ping.stderr[-2000:]}')
    out = json.loads(lines[-1])
    if out['round_trips'] < n:
        raise RuntimeError(f"only {out['round_trips']} of {n} round trips between the hosts")
    return out


def lockstep_hosts(hosts, steps: int, timeout: Optional[float] = None) -> Dict:
    """Steps per second of a lockstep run with one node per host (hosts 1 to 5).

    Returns
    -------
    dict
        ``steps``, ``wall_s`` (s, the monitor's), ``steps_per_s`` (1/s), ``us_per_step`` (us).
    """
    from tools.benchmark.system import run_summary, bench_scenario
    from triflex_bringup.processes import Graph
    with tempfile.TemporaryDirectory(prefix='triflex-bench-hosts-') as tmp:
        scenario = bench_scenario(tmp, steps, stats=False)
        out = os.path.join(tmp, 'run')
        graph = Graph(scenario, os.path.join(tmp, 'logs'), out=out, env=host_env(lan=False))
        try:
            for n, (role, name) in enumerate(ROLES, start=1):
                argv = [str(NODE_SH), *role, scenario, '--network', 'lan']
                if name == 'monitor':
                    argv += ['--out', out]
                graph.spawn(name, hosts.prefix_argv(n, argv))
            s = run_summary(graph, time.monotonic() + (timeout or steps / 50.0 + 120))
        finally:
            graph.stop()
    return {'steps': s['samples'], 'wall_s': s['wall_s'],
            'steps_per_s': s['samples'] / s['wall_s'],
            'us_per_step': s['wall_s'] / s['samples'] * 1e6}


def cross_host(steps: int, round_trips: int, repeats: int, log=print) -> Dict:
    """The cross-host section: ``repeats`` rounds (see the module's text), five hosts.

    Returns
    -------
    dict
        ``{'skipped': reason}`` where namespace hosts cannot be made; else ``hosts`` (5),
        ``network`` (``lan``), ``rounds`` (per round: ``same_machine_us``, ``host_rt``,
        ``lockstep``, ``rt_ratio``, ``step_ratio``, ``step_ratio_same``), and the median
        round's figures: ``same_machine_us``, ``host_rt``, ``lockstep``, ``rt_ratio``,
        ``step_ratio`` (step over host round trip), ``step_ratio_same`` (step over the
        same-machine round trip), with the lists ``rt_ratios`` and ``step_ratios``.
    """
    reason = available()
    if reason is not None:
        log(f'[bench] across hosts: skipped ({reason})')
        return {'skipped': reason}
    from tools.benchmark.transport import pingpong_two_processes
    from tools.netns import Hosts
    rounds: List[Dict] = []
    with Hosts(len(ROLES)) as hosts:
        for _ in range(repeats):
            same = pingpong_two_processes('events', round_trips)['latency_us']['mean']
            rt = pingpong_hosts(hosts, round_trips)
            step = lockstep_hosts(hosts, steps)
            host = rt['latency_us']['mean']
            rounds.append({'same_machine_us': same, 'host_rt': rt, 'lockstep': step,
                           'rt_ratio': host / same, 'step_ratio': step['us_per_step'] / host,
                           'step_ratio_same': step['us_per_step'] / same})
            log(f'[bench] across hosts: same-machine round trip {same:.1f} us, between two '
                f'hosts {host:.1f} us ({host / same:.2f} x), lockstep step on five hosts '
                f'{step["us_per_step"]:.1f} us = {step["us_per_step"] / host:.2f} host round '
                'trips')
    ordered = sorted(rounds, key=lambda r: r['step_ratio'])
    res = dict(ordered[len(ordered) // 2])
    res.update(hosts=len(ROLES), network='lan', rounds=rounds,
               rt_ratios=[r['rt_ratio'] for r in rounds],
               step_ratios=[r['step_ratio'] for r in rounds])
    return res
