"""Cost against size: the lockstep step and the memory of rings of n agents.

    python -m tools.benchmark.size [--sizes 3 5 10 20] [--steps 2000]

For each size ``n`` a ring of ``n`` agents (the distance law holding a regular polygon of
side 10 m, from a perturbed start, lockstep, ``scripts/run.sh``'s nodes with ``--no-bag``)
runs ``steps`` steps three ways, alternating, and the bare step pattern of ``n`` agents
(:func:`tools.benchmark.pattern.skeleton`: one measurement in and one command out per agent
and the ground truth, no triflex line, every message as raw CDR as the nodes send them)
runs in one process and as ``n + 2`` processes.  It
prints a Markdown table: the wall time per step (the monitor's first to last sample over
its samples), each against the bare pattern of the same size and run, the resident memory
(one process: the whole; processes: the largest and the mean per agent process, against a
bare agent process of the pattern), and the slope of the time per step against ``n``
(least squares, us per agent) with the bare pattern's.  A benchmark measures, it asserts
nothing.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path
from typing import Dict, List, Optional, Sequence

import numpy as np
import yaml

from tools.benchmark.pattern import skeleton


def ring_scenario(n: int, steps: int, seed: int = 0) -> str:
    """Return the YAML of a lockstep ring of ``n`` agents running ``steps`` steps."""
    radius = 5.0 / math.sin(math.pi / n)                  # side 10 m
    angle = 2 * math.pi * np.arange(n) / n
    vertices = np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=1)
    start = vertices + np.random.default_rng(seed).uniform(-2.0, 2.0, vertices.shape)
    doc = {
        '/**': {'ros__parameters': {'agents': n, 'topology': 'ring', 'law': 'distance',
                                    'c': 1.0, 'vertices': vertices.ravel().tolist()}},
        '/**/simulator': {'ros__parameters': {'dt': 0.01,
                                              'initial_positions': start.ravel().tolist()}},
        '/**/monitor': {'ros__parameters': {'scenario': f'size{n}', 'log_period': 0.0,
                                            'max_time': (steps - 1) * 0.01, 'hold_time': 1e6}},
    }
    return yaml.safe_dump(doc, sort_keys=False)


def run_system(path: Path, folder: Path, together: bool) -> Dict:
    """Run the scenario at ``path`` (one process or one per node); us per step and memory."""
    from triflex_bringup.processes import Graph, read_summary
    with Graph(path, folder, out=folder) as graph:
        if together:
            graph.start_together(graph.roles)
        else:
            graph.start_all()
        rss: Dict[str, Dict[str, int]] = {}
        deadline = time.monotonic() + 600.0
        while graph.procs['monitor'].poll() is None and time.monotonic() < deadline:
            csv = folder / 'metrics.csv'
            if not rss and csv.exists() and csv.stat().st_size > 50_000:
                rss = graph.rss_kib()
            time.sleep(0.05)
        summary = read_summary(folder)
    if summary is None:
        raise RuntimeError(f'no summary in {folder}')
    return {'us_per_step': summary['wall_s'] / max(summary['samples'] - 1, 1) * 1e6,
            'rss_kib': rss}


def measure(n: int, steps: int, root: Path) -> Dict:
    """Measure one size: the system both ways and the bare pattern both ways."""
    path = root / f'ring{n}.yaml'
    path.write_text(ring_scenario(n, steps))
    out = {'n': n}
    out['one'] = run_system(path, root / f'one{n}', together=True)
    out['bare_one'] = skeleton(steps, processes=False, agents=n, raw=True)
    out['procs'] = run_system(path, root / f'procs{n}', together=False)
    out['bare_procs'] = skeleton(steps, processes=True, agents=n, raw=True)
    return out


def measure_all(sizes: Sequence[int], steps: int) -> List[Dict]:
    """:func:`measure` of every size, in a temporary folder."""
    with tempfile.TemporaryDirectory() as tmp:
        return [measure(n, steps, Path(tmp)) for n in sizes]


def _mib(kib: Optional[float]) -> str:
    return '-' if kib is None else f'{kib / 1024:.1f}'


def table(results: Sequence[Dict]) -> List[str]:
    """Return the Markdown lines of the results, and the slopes."""
    lines = ['| n | one process, us/step | x bare (raw CDR) | processes, us/step | x bare | '
             'one process, MiB | processes in all, MiB | per agent process, MiB (bare agent) |',
             '|---|---|---|---|---|---|---|---|']
    for r in results:
        one, procs = r['one'], r['procs']
        bare_one, bare_procs = r['bare_one']['us_per_step'], r['bare_procs']['us_per_step']
        whole = one['rss_kib']['monitor']['rss'] if 'monitor' in one['rss_kib'] else None
        agents = [v['rss'] for k, v in procs['rss_kib'].items() if k.startswith('agent')]
        bare = r['bare_procs']['helper_rss_kib']
        lines.append(
            f"| {r['n']} | {one['us_per_step']:.0f} | {one['us_per_step'] / bare_one:.2f} | "
            f"{procs['us_per_step']:.0f} | {procs['us_per_step'] / bare_procs:.2f} | "
            f"{_mib(whole)} | {_mib(sum(v['rss'] for v in procs['rss_kib'].values()))} | "
            f"{_mib(np.mean(agents) if agents else None)} "
            f"({_mib(np.mean(bare) if bare else None)}) |")
    ns = [r['n'] for r in results]
    for key, bare in (('one', 'bare_one'), ('procs', 'bare_procs')):
        if len(ns) > 1:
            slope = np.polyfit(ns, [r[key]['us_per_step'] for r in results], 1)[0]
            bare_slope = np.polyfit(ns, [r[bare]['us_per_step'] for r in results], 1)[0]
            lines.append(f'\n{"one process" if key == "one" else "processes"}: '
                         f'{slope:.0f} us per agent (bare pattern {bare_slope:.0f})')
    return lines


def main(argv: Optional[Sequence[str]] = None) -> int:
    p = argparse.ArgumentParser(prog='python -m tools.benchmark.size',
                                description=__doc__.split('\n\n')[0])
    p.add_argument('--sizes', type=int, nargs='+', default=[3, 5, 10, 20])
    p.add_argument('--steps', type=int, default=2000)
    args = p.parse_args(argv)
    print('\n'.join(table(measure_all(args.sizes, args.steps))))
    return 0


if __name__ == '__main__':
    sys.exit(main())
