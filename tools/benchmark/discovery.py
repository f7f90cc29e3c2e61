"""How long a newcomer takes to find a running graph's parameter service.

Each ``ros2 param set`` or ``get`` makes a fresh participant and gives the node's parameter
services a fixed 5 s (ros2cli 0.32.2).  This measures that wait as a user meets it: a free run
of ``scripts/run.sh`` (six nodes at 100 Hz), then ``probes`` fresh contexts one after another,
each timing ``wait_for_service`` on ``/agent2/set_parameters``.  The baseline, in the same
run: the same probes against one bare node in a helper process on a domain of its own.  The
participants use the environment's Fast DDS profile (``scripts/lib/env.sh``'s, as the CLI of
``tests/test_cli.py`` does), whose announcement period bounds a newcomer whose first exchange
went unanswered (docs/hosts.md).
"""

from __future__ import annotations

import os
import signal
import subprocess
import tempfile
import time
from typing import Dict, List

from tools.paths import ROOT

__all__ = ['probe_service', 'discovery']

#: A newcomer that has not found the service after this long counts as not found (s).
PROBE_TIMEOUT = 20.0


def probe_service(domain: int, service: str, probes: int) -> List[float]:
    """Seconds each of ``probes`` fresh participants took to find ``service`` (inf: never)."""
    import rclpy
    from rclpy.context import Context
    from rcl_interfaces.srv import SetParameters
    out = []
    for _ in range(probes):
        ctx = Context()
        rclpy.init(context=ctx, domain_id=domain)
        try:
            t0 = time.monotonic()
            node = rclpy.create_node('bench_newcomer', context=ctx)
            client = node.create_client(SetParameters, service)
            found = client.wait_for_service(timeout_sec=PROBE_TIMEOUT)
            out.append(time.monotonic() - t0 if found else float('inf'))
            node.destroy_node()
        finally:
            rclpy.try_shutdown(context=ctx)
    return out


def _summary(seconds: List[float]) -> Dict:
    s = sorted(seconds)
    found = [x for x in s if x != float('inf')]
    return {'probes': len(s), 'found': len(found), 'p50_s': s[len(s) // 2],
            'p90_s': s[min(len(s) - 1, (9 * len(s)) // 10)], 'max_s': s[-1],
            'over_5s': sum(1 for x in s if x > 5.0)}


def discovery(probes: int = 20) -> Dict:
    """The newcomer's wait in a running formation, and against one bare node (the baseline).

    Returns
    -------
    dict
        ``run`` and ``baseline``: ``probes``, ``found``, ``p50_s``, ``p90_s``, ``max_s`` (s) and
        ``over_5s`` (probes slower than ``ros2 param``'s 5 s); ``ratio_p50`` and ``ratio_max``,
        the run's against the baseline's median.
    """
    from tools.benchmark.system import bench_scenario
    from tools.benchmark.transport import spawn_helper, stop_processes
    from triflex_ros.domain import free_domain_id
    domain = free_domain_id()
    server = spawn_helper(['pong'], domain, 'events')
    try:
        probe_service(domain, '/bench_pong/set_parameters', 1)    # until the helper is up
        base = probe_service(domain, '/bench_pong/set_parameters', probes)
    finally:
        stop_processes([server])
    with tempfile.TemporaryDirectory(prefix='triflex-bench-') as tmp:
        # free at 100 Hz (real time), a monitor that does not end it (1e6 s simulated)
        scenario = bench_scenario(tmp, 10**8, mode='free', rate=100.0, stats=False)
        domain = free_domain_id()
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
        out = os.path.join(tmp, 'run')
        run = subprocess.Popen([str(ROOT / 'scripts' / 'run.sh'), scenario, '--out', out],
                               env=env, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT,
                               start_new_session=True)
        try:
            deadline = time.monotonic() + 120
            csv = os.path.join(out, 'metrics.csv')
            while time.monotonic() < deadline and run.poll() is None:
                if os.path.exists(csv) and os.path.getsize(csv) > 20000:   # ~2 s of rows
                    break
                time.sleep(0.2)                 # another process's output
            if run.poll() is not None or not os.path.exists(csv):
                raise RuntimeError(f'the free run did not start (status {run.poll()})')
            seconds = probe_service(domain, '/agent2/set_parameters', probes)
        finally:
            if run.poll() is None:
                os.killpg(run.pid, signal.SIGINT)
                try:
                    run.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    os.killpg(run.pid, signal.SIGKILL)
                    run.wait()
    res = {'run': _summary(seconds), 'baseline': _summary(base)}
    b = res['baseline']['p50_s']
    res['ratio_p50'] = res['run']['p50_s'] / b
    res['ratio_max'] = res['run']['max_s'] / b
    return res
