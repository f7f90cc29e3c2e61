"""What the gate's role check costs a secure lockstep step (docs/security.md).

``python -m tools.benchmark.roles [--rounds R] [--steps N]`` (root: namespace hosts) runs
the secure Fig. 4 formation as a user starts it, ``scripts/node.sh ROLE fig4 --network
secure --certs HOSTDIR`` on five namespace hosts (tools/netns.py), lockstep for N steps,
2R times: with the gate judging every member's frames by its certificate's roles (the
default) and with ``TRIFLEX_ROLES=off`` (the gate carries the bytes unread), in turn, the
first of each round alternating.  The step time is the monitor's ``wall_s`` (its first to
its last sample) over the steps.  It prints each run and the ratio with the check to
without it, round by round and their median, as JSON on the last line; it asserts no time.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Dict, List

from tools import netns
from tools.paths import ROOT

NODE_SH = ROOT / 'scripts' / 'node.sh'
#: host n runs ROLES[n - 1], with a certificate of that role
ROLES = (('simulator',), ('agent', '1'), ('agent', '2'), ('agent', '3'), ('monitor',))
CERT_ROLES = ('simulator', 'agent1', 'agent2', 'agent3', 'monitor')


def scenario(folder: Path, steps: int) -> Path:
    """Fig. 4 cut to ``steps`` steps of 0.01 s (the monitor's ``max_time``)."""
    text = (ROOT / 'ros_ws/src/triflex_bringup/scenarios/fig4_triangle.yaml').read_text()
    assert 'max_time: 300.0' in text
    path = folder / 'fig4_roles.yaml'
    path.write_text(text.replace('max_time: 300.0', f'max_time: {steps * 0.01:g}'))
    return path


def certificates(folder: Path) -> Path:
    """A CA and one host folder per host (host1 .. host5), each of its node's role."""
    from triflex_bringup import certs
    ca = folder / 'pki'
    certs.make_ca(ca)
    for n, role in enumerate(CERT_ROLES, start=1):
        certs.make_host(ca, f'host{n}', [role])
    return ca


def one_run(hosts, ca: Path, yaml: Path, out: Path, check: str, timeout: float) -> Dict:
    """One secure run with the role check ``on`` or ``off``: its steps and wall time."""
    from triflex_bringup.processes import Graph
    env = {k: v for k, v in os.environ.items()
           if k not in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'FASTRTPS_DEFAULT_PROFILES_FILE',
                        'ROS_STATIC_PEERS', 'TRIFLEX_NETWORK', 'ROS_DOMAIN_ID')}
    env['TRIFLEX_ROLES'] = check
    with Graph(yaml, out / 'logs', env=env) as graph:
        names = []
        for n, role in enumerate(ROLES, start=1):
            argv = [str(NODE_SH), *role, str(yaml), '--network', 'secure',
                    '--certs', str(ca / f'host{n}')]
            if n > 1:
                argv += ['--hub', hosts.addresses[0]]
            if role[0] == 'monitor':
                argv += ['--out', str(out / 'run')]
            name = ''.join(role)
            names.append(name)
            graph.spawn(name, hosts.prefix_argv(n, argv))
        status = graph.wait('monitor', timeout=timeout)
        gate_line = [line for line in graph.log('simulator').splitlines()
                     if 'gate: listening' in line]
    summary = json.loads((out / 'run' / 'summary.json').read_text())
    if status != 0:
        raise RuntimeError(f'the {check} run ended with status {status}')
    steps = summary['samples'] - 1
    return {'check': check, 'steps': steps, 'wall_s': summary['wall_s'],
            'us_per_step': summary['wall_s'] / steps * 1e6,
            'gate': gate_line[-1].split('), ')[-1] if gate_line else ''}


def measure(rounds: int, steps: int, log=print) -> Dict:
    """Run the rounds (see the module's text) and return every run and the ratios."""
    reason = netns.available()
    if reason:
        return {'skipped': reason}
    runs: List[Dict] = []
    with tempfile.TemporaryDirectory(prefix='triflex-roles-') as tmp, netns.Hosts(5) as hosts:
        folder = Path(tmp)
        ca, yaml = certificates(folder), scenario(folder, steps)
        for r in range(rounds):
            for check in (('on', 'off') if r % 2 == 0 else ('off', 'on')):
                t0 = time.monotonic()
                run = one_run(hosts, ca, yaml, folder / f'r{r}{check}', check, 60 + steps / 50)
                run['round'], run['command_s'] = r, time.monotonic() - t0
                log(f'round {r} roles {check}: {run["us_per_step"]:.1f} us/step '
                    f'({run["steps"]} steps in {run["wall_s"]:.3f} s)')
                runs.append(run)
    by = {(x['round'], x['check']): x['us_per_step'] for x in runs}
    ratios = [by[(r, 'on')] / by[(r, 'off')] for r in range(rounds)]
    return {'steps': steps, 'runs': runs, 'ratios': ratios, 'ratio': statistics.median(ratios),
            'us_per_step_on': statistics.median(by[(r, 'on')] for r in range(rounds)),
            'us_per_step_off': statistics.median(by[(r, 'off')] for r in range(rounds))}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='python -m tools.benchmark.roles',
                                     description="The gate's role check, its cost per step.")
    parser.add_argument('--rounds', type=int, default=3)
    parser.add_argument('--steps', type=int, default=2000)
    args = parser.parse_args(argv)
    result = measure(args.rounds, args.steps)
    if 'ratio' in result:
        print(f"role check on: {result['us_per_step_on']:.1f} us/step, off: "
              f"{result['us_per_step_off']:.1f} us/step (medians); on/off "
              f"{result['ratio']:.3f} (rounds: "
              + ', '.join(f'{x:.3f}' for x in result['ratios']) + ')')
    print(json.dumps(result))
    return 0


if __name__ == '__main__':
    sys.exit(main())
