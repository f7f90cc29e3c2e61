"""Where a lockstep step's time goes: a cProfile of the one-process step, its top entries.

The profile covers the stepping alone (set-up and discovery left out) of the one-process
lockstep run of :func:`tools.benchmark.system.lockstep_one_process`.  Entries are ranked by
their own time (``tottime``: time in the function itself, not in what it calls), given per
step (us) and as a share of the profiled wall time.  The profiler adds its own cost to every
Python call (not to C code), so the profiled step is slower than the measured one and Python
functions weigh more in it than they would without it; the ranking, not the microseconds,
is what it gives.

``python -m tools.benchmark.profiling [--steps N] [--top K]`` prints the table.
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import sys
from typing import Dict, List

__all__ = ['profile_lockstep', 'top_entries', 'format_entries', 'main']


def _where(func) -> str:
    """``module-ish/file.py:line(name)`` of a pstats key, shortened to the package path."""
    filename, line, name = func
    if filename == '~':                     # a built-in: '<method 'publish' of ...>'
        return name
    parts = filename.replace(os.sep, '/').split('/')
    for anchor in ('site-packages', 'src', 'tools'):
        if anchor in parts:
            parts = parts[len(parts) - parts[::-1].index(anchor):]
            break
    return f'{"/".join(parts[-2:])}:{line}({name})'


def top_entries(stats: pstats.Stats, steps: int, wall_s: float, top: int = 12) -> List[Dict]:
    """The ``top`` entries of ``stats`` by own time.

    Returns
    -------
    list of dict
        ``function`` (file:line(name)), ``calls_per_step``, ``own_us_per_step`` (us),
        ``cum_us_per_step`` (us), ``share`` (own time over the profiled wall time, 0..1).
    """
    rows = []
    for func, (_cc, calls, tottime, cumtime, _callers) in stats.stats.items():
        rows.append({'function': _where(func), 'calls_per_step': calls / steps,
                     'own_us_per_step': tottime / steps * 1e6,
                     'cum_us_per_step': cumtime / steps * 1e6,
                     'share': tottime / wall_s if wall_s > 0 else 0.0})
    rows.sort(key=lambda r: -r['own_us_per_step'])
    return rows[:top]


def profile_lockstep(steps: int = 2000, top: int = 12) -> Dict:
    """Profile ``steps`` one-process lockstep steps of Fig. 4; the top entries.

    Returns
    -------
    dict
        ``steps``, ``us_per_step`` (us, profiled), ``top`` (:func:`top_entries`).
    """
    from tools.benchmark.system import lockstep_one_process
    profiler = cProfile.Profile()
    r = lockstep_one_process(steps, 1, 'events', profiler=profiler)
    stats = pstats.Stats(profiler)
    return {'steps': r['steps'], 'us_per_step': r['us_per_step'],
            'top': top_entries(stats, r['steps'], r['wall_s'], top)}


def format_entries(prof: Dict) -> List[str]:
    """Markdown table rows of a :func:`profile_lockstep` result (header first)."""
    lines = ['| own us/step | share | calls/step | cum us/step | function |',
             '|---|---|---|---|---|']
    for e in prof['top']:
        lines.append(f'| {e["own_us_per_step"]:.1f} | {100 * e["share"]:.1f} % | '
                     f'{e["calls_per_step"]:.1f} | {e["cum_us_per_step"]:.1f} | '
                     f'`{e["function"]}` |')
    return lines


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog='python -m tools.benchmark.profiling',
                                description=__doc__.split('\n\n')[0])
    p.add_argument('--steps', type=int, default=2000, help='lockstep steps (default 2000)')
    p.add_argument('--top', type=int, default=12, help='entries to print (default 12)')
    args = p.parse_args(argv)
    prof = profile_lockstep(args.steps, args.top)
    print(f'{prof["steps"]} steps, {prof["us_per_step"]:.1f} us/step under the profiler')
    print('\n'.join(format_entries(prof)))
    return 0


if __name__ == '__main__':
    sys.exit(main())
