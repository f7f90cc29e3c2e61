"""Where a step's time goes across processes: each process's CPU per lockstep step.

    python -m tools.benchmark.cpu [--steps 15000] [--repeats 1]

The bare step pattern of three agents as processes (:func:`tools.benchmark.pattern.
skeleton`, raw CDR; its simulator is this process's main thread) and triflex's lockstep
Fig. 4 as five processes (:func:`tools.benchmark.system.lockstep_processes`) run one after
the other.  During each run every process of it is sampled from ``/proc`` (user and system
CPU time, each 0.25 s); over the middle third of the samples each process's CPU time per
step is its share of a core times the run's wall time per step.  So a process's CPU per
step against the step itself tells how much of the step is work and how much is waiting
(for the other processes, or for the two cores).  A benchmark measures, it asserts nothing.
"""

from __future__ import annotations

import argparse
import os
import sys
import threading
import time
from typing import Callable, Dict, List, Optional, Sequence, Tuple

#: Seconds between two looks at /proc.
PERIOD = 0.25


def cpu_seconds(pid: int, tid: Optional[int] = None) -> Optional[float]:
    """User plus system CPU time of process ``pid`` (or its thread ``tid``), s; None if gone."""
    path = f'/proc/{pid}/stat' if tid is None else f'/proc/{pid}/task/{tid}/stat'
    try:
        with open(path, encoding='ascii', errors='replace') as fh:
            fields = fh.read().rsplit(')', 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _matching(patterns: Sequence[Tuple[str, str]]) -> Dict[int, str]:
    """The running processes whose command line holds a pattern: pid -> the pattern's name."""
    out = {}
    for entry in os.listdir('/proc'):
        if not entry.isdigit():
            continue
        try:
            with open(f'/proc/{entry}/cmdline', 'rb') as fh:
                cmd = fh.read().replace(b'\0', b' ').decode(errors='replace')
        except OSError:
            continue
        name = next((n for n, pat in patterns if pat in cmd), None)
        if name is not None:
            out[int(entry)] = name
    return out


class Sampler:
    """Sample the CPU time of matching processes (and this one's main thread) in a thread.

    Parameters
    ----------
    patterns : sequence of (name, text)
        A process whose command line holds ``text`` is sampled as ``name``.
    own : str, optional
        Also sample this process's main thread, as ``own``.
    """

    def __init__(self, patterns: Sequence[Tuple[str, str]], own: Optional[str] = None):
        self.patterns, self.own = patterns, own
        self.samples: List[Tuple[float, Dict[str, float]]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _look(self) -> Dict[str, float]:
        now = {}
        for pid, name in _matching(self.patterns).items():
            s = cpu_seconds(pid)
            if s is not None:
                now[f'{name} ({pid})'] = s
        if self.own:
            s = cpu_seconds(os.getpid(), os.getpid())
            if s is not None:
                now[self.own] = s
        return now

    def _run(self) -> None:
        while not self._stop.is_set():
            self.samples.append((time.monotonic(), self._look()))
            self._stop.wait(PERIOD)

    def __enter__(self) -> 'Sampler':
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()

    def shares(self) -> Dict[str, float]:
        """Each process's share of one core over the middle third of the samples."""
        n = len(self.samples)
        if n < 6:
            raise RuntimeError(f'only {n} samples: run more steps')
        (t0, a), (t1, b) = self.samples[n // 3], self.samples[2 * n // 3]
        return {k: (b[k] - a[k]) / (t1 - t0) for k in b if k in a}


def profile_run(run: Callable[[], Dict], patterns, own: Optional[str] = None) -> Dict:
    """Run ``run()`` (a result with ``us_per_step``) while sampling; CPU per step of each."""
    with Sampler(patterns, own) as sampler:
        result = run()
    us = result['us_per_step']
    return {'us_per_step': us,
            'cpu_us_per_step': {k: v * us for k, v in sorted(sampler.shares().items())}}


def measure(steps: int) -> Dict[str, Dict]:
    """The bare pattern's processes, then triflex's, each while sampled."""
    from tools.benchmark.pattern import skeleton
    from tools.benchmark.system import lockstep_processes
    bare = profile_run(lambda: skeleton(steps, processes=True, agents=3, raw=True),
                       [(f'agent{i}', f'skeleton agent{i}') for i in (1, 2, 3)]
                       + [('monitor', 'skeleton monitor')], own='simulator')
    full = profile_run(lambda: lockstep_processes(steps),
                       [(role, f'__node:={role} ')
                        for role in ('simulator', 'agent1', 'agent2', 'agent3', 'monitor')])
    return {'bare': bare, 'triflex': full}


def table(result: Dict[str, Dict]) -> List[str]:
    """Return the Markdown lines: CPU per step of each process, bare pattern and triflex."""
    lines = ['| process | bare pattern, CPU us/step | triflex, CPU us/step |', '|---|---|---|']

    def by_role(r):
        out: Dict[str, List[float]] = {}
        for k, v in r['cpu_us_per_step'].items():
            out.setdefault(k.split(' (')[0], []).append(v)
        return out
    bare, full = by_role(result['bare']), by_role(result['triflex'])
    for role in sorted(set(bare) | set(full)):
        def fmt(d):
            return ', '.join(f'{v:.0f}' for v in d.get(role, [])) or '-'
        lines.append(f'| {role} | {fmt(bare)} | {fmt(full)} |')
    lines.append(f"| **the step (wall)** | {result['bare']['us_per_step']:.0f} | "
                 f"{result['triflex']['us_per_step']:.0f} |")
    return lines


def main(argv: Optional[Sequence[str]] = None) -> int:
    p = argparse.ArgumentParser(prog='python -m tools.benchmark.cpu',
                                description=__doc__.split('\n\n')[0])
    p.add_argument('--steps', type=int, default=15000)
    p.add_argument('--repeats', type=int, default=1)
    args = p.parse_args(argv)
    for _ in range(args.repeats):
        print('\n'.join(table(measure(args.steps))) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
