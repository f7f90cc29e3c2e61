"""Free running at size: the rate a ring of n agents keeps, its period jitter and command age.

    python -m tools.benchmark.rates [--sizes 3 10] [--rates 100 200 400 800] [--seconds 10]

For each size ``n`` a ring of ``n`` agents (:func:`tools.benchmark.size.ring_scenario`, the
distance law) free-runs at each rate asked, one process per node as ``scripts/run.sh
--no-bag`` starts them, for ``seconds`` of wall time (``seconds`` x rate steps of 0.01 s).
The simulator's own records (``stats_file``) give the rate it kept, the period jitter (how
far each step period is from the asked one) and the command age (from a step's
measurements sent to each agent's answer taken), each as percentiles.  A rate is
*sustained* when the simulator kept it within 1 % and the p99 command age is under one
period (each command is in before the next step).  Each (n, rate) runs ``repeats`` times;
the table gives every run's p99 figures.  Before each size the same run measures its
baseline, a two-process round trip (:func:`tools.benchmark.transport.pingpong_two_processes`,
EventsExecutor, 2000 round trips): the command age p99 is also given in those round trips,
which moves less than milliseconds do when the machine's speed changes.  A benchmark
measures, it asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Dict, List, Optional, Sequence

import yaml

from tools.benchmark.size import ring_scenario

#: A rate counts as kept within this fraction of the one asked.
KEPT = 0.01


def free_scenario(n: int, rate: float, seconds: float, stats: Path) -> str:
    """Return the YAML of :func:`ring_scenario` free-running at ``rate`` Hz for ``seconds``."""
    steps = max(int(rate * seconds), 10)
    doc = yaml.safe_load(ring_scenario(n, steps))
    sim = doc['/**/simulator']['ros__parameters']
    sim.update(mode='free', rate_hz=float(rate), stats_file=str(stats))
    doc['/**/monitor']['ros__parameters']['scenario'] = f'free{n}_{rate:g}'
    return yaml.safe_dump(doc, sort_keys=False)


def run_free(n: int, rate: float, seconds: float, folder: Path) -> Dict:
    """One free-running run as processes; the simulator's timing records (ms), ``sustained``."""
    from triflex_bringup.processes import Graph
    folder.mkdir(parents=True)
    stats = folder / 'stats.json'
    path = folder / 'scenario.yaml'
    path.write_text(free_scenario(n, rate, seconds, stats))
    with Graph(path, folder, out=folder) as graph:
        graph.start_all()
        deadline = time.monotonic() + seconds * 5 + 120.0
        while graph.procs['monitor'].poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
    if not stats.exists():
        raise RuntimeError(f'the simulator wrote no {stats} (logs in {folder})')
    out = dict(json.loads(stats.read_text()), n=n, requested_hz=rate)
    out['sustained'] = (out['rate_hz'] >= rate * (1.0 - KEPT)
                        and out['command_age_ms']['p99'] < 1e3 / rate)
    return out


def round_trip_us(n: int = 2000) -> float:
    """The baseline: median two-process round trip with the EventsExecutor, us."""
    from tools.benchmark.transport import pingpong_two_processes
    return pingpong_two_processes('events', n)['latency_us']['p50']


def measure(sizes: Sequence[int], rates: Sequence[float], seconds: float,
            repeats: int) -> List[Dict]:
    """:func:`run_free` of every size and rate, ``repeats`` times, in a temporary folder.

    Each result has ``round_trip_us``: the baseline measured just before its size.
    """
    results = []
    with tempfile.TemporaryDirectory(prefix='triflex-rates-') as tmp:
        for n in sizes:
            rt = round_trip_us()
            for rate in rates:
                for k in range(repeats):
                    r = run_free(n, rate, seconds, Path(tmp) / f'{n}_{rate:g}_{k}')
                    results.append(dict(r, round_trip_us=rt))
    return results


def in_round_trips(result: Dict) -> float:
    """A run's p99 command age over its baseline round trip."""
    return result['command_age_ms']['p99'] * 1e3 / result['round_trip_us']


#: The table's per-run columns: heading, the figure of a run, its format.
COLUMNS = (('rate kept (Hz)', lambda r: r['rate_hz'], '.1f'),
           ('period jitter p99 (ms)', lambda r: r['jitter_ms']['p99'], '.2f'),
           ('command age p50 (ms)', lambda r: r['command_age_ms']['p50'], '.2f'),
           ('command age p99 (ms)', lambda r: r['command_age_ms']['p99'], '.2f'),
           ('p99 in round trips', in_round_trips, '.1f'))


def table(results: Sequence[Dict]) -> List[str]:
    """Return the Markdown lines: one row per (n, rate), then each n's highest sustained rate."""
    heads = ['agents', 'rate asked (Hz)'] + [c[0] for c in COLUMNS] + ['sustained']
    lines = ['| ' + ' | '.join(heads) + ' |', '|' + '---|' * len(heads)]
    groups: Dict[tuple, List[Dict]] = {}
    for r in results:
        groups.setdefault((r['n'], r['requested_hz']), []).append(r)
    best: Dict[int, Optional[float]] = {}
    for (n, rate), runs in groups.items():
        held = sum(r['sustained'] for r in runs)
        cells = [', '.join(format(figure(r), spec) for r in runs) for _, figure, spec in COLUMNS]
        lines.append(f"| {n} | {rate:g} | {' | '.join(cells)} | {held} of {len(runs)} |")
        best.setdefault(n, None)
        if held == len(runs):
            best[n] = max(rate, best[n] or 0.0)
    lines.append('')
    for n in best:
        rt = next(r['round_trip_us'] for r in results if r['n'] == n)
        lines.append(f'{n} agents: baseline round trip {rt:.0f} us (two processes, median)')
    for n, rate in best.items():
        lines.append(f'{n} agents: highest rate sustained in every run: '
                     + (f'{rate:g} Hz' if rate else 'none of those tried'))
    return lines


def main(argv: Optional[Sequence[str]] = None) -> int:
    p = argparse.ArgumentParser(prog='python -m tools.benchmark.rates',
                                description=__doc__.split('\n\n')[0])
    p.add_argument('--sizes', type=int, nargs='+', default=[3, 10])
    p.add_argument('--rates', type=float, nargs='+', default=[100.0, 200.0, 400.0, 800.0])
    p.add_argument('--seconds', type=float, default=10.0, help='wall seconds per run')
    p.add_argument('--repeats', type=int, default=1)
    args = p.parse_args(argv)
    print('\n'.join(table(measure(args.sizes, args.rates, args.seconds, args.repeats))))
    return 0


if __name__ == '__main__':
    sys.exit(main())
