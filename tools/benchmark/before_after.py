"""Before and after: the core figures of an older git revision and of this checkout, alternated.

The old revision is checked out into a temporary git worktree.  Its ``triflex_agents`` and
``triflex_sim`` sources go first on the PYTHONPATH of a child process that runs *these* tools
(:func:`core_sections`), so no build is needed; :mod:`tools.benchmark.compat` bridges what moved
since.  Each side runs twice, alternately, to even out drifts of the machine.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
from typing import Dict

from tools.paths import ROOT, SCENARIOS

__all__ = ['core_sections', 'before_and_after']

#: The scenario of the lockstep figure, relative to a checkout's root.
_SCENARIO = (SCENARIOS / 'fig4_triangle.yaml').relative_to(ROOT)


def core_sections(steps: int, round_trips: int, batch_n: int, scenario: str = '') -> Dict:
    """The one-process figures a code change moves, for the packages on the path.

    The round trip, lockstep with the EventsExecutor (``scenario``, default this checkout's
    Fig. 4) and the batch integrator.

    Returns
    -------
    dict
        ``round_trip_us`` (us), ``lockstep_us_per_step`` (us), ``lockstep_round_trips``,
        ``reference_steps_per_s`` (1/s), ``batch_ms_per_formation`` (ms).
    """
    from tools.benchmark.numeric import reference_and_batch
    from tools.benchmark.system import lockstep_one_process
    from tools.benchmark.transport import pingpong_one_process
    rt = pingpong_one_process('events', round_trips)
    lock = lockstep_one_process(steps, 1, 'events',
                                scenario=scenario or str(SCENARIOS / 'fig4_triangle.yaml'))
    num = reference_and_batch(batch_n, 100.0, 0)
    return {'round_trip_us': rt['latency_us']['mean'],
            'lockstep_us_per_step': lock['us_per_step'],
            'lockstep_round_trips': lock['us_per_step'] / rt['latency_us']['mean'],
            'reference_steps_per_s': num['reference_steps_per_s'],
            'batch_ms_per_formation': num['batch_s_per_formation'] * 1e3}


def _run_side(key: str, code: str, packages: str) -> Dict:
    """One child process running ``code`` with ``packages`` (a path list) before the rest."""
    env = dict(os.environ)
    path = [p for p in (packages, str(ROOT), env.get('PYTHONPATH', '')) if p]
    env['PYTHONPATH'] = os.pathsep.join(path)
    p = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True,
                       timeout=900)
    line = [x for x in p.stdout.splitlines() if x.startswith('RESULT ')]
    if p.returncode != 0 or not line:
        raise RuntimeError(f'{key} run failed: {p.stderr[-2000:]}')
    return json.loads(line[0][len('RESULT '):])


def before_and_after(rev: str, steps: int, round_trips: int, batch_n: int) -> Dict:
    """:func:`core_sections` of the code at git revision ``rev`` and of this code.

    Returns
    -------
    dict
        ``rev``, and ``before`` and ``after``: the run with the faster lockstep step (with its
        own round trip), the best reference and batch figures of the two.
    """
    tmp = tempfile.mkdtemp(prefix='triflex-before-')
    tree = os.path.join(tmp, 'tree')
    subprocess.run(['git', '-C', str(ROOT), 'worktree', 'add', '--detach', tree, rev],
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        src = os.path.join(tree, 'ros_ws', 'src')     # every package source of that revision
        old_path = os.pathsep.join(os.path.join(src, p) for p in sorted(os.listdir(src)))
        sides = {'before': (old_path, os.path.join(tree, _SCENARIO)),
                 'after': ('', str(SCENARIOS / 'fig4_triangle.yaml'))}
        out = {'rev': rev, 'before': [], 'after': []}
        for _ in range(2):                      # alternate, to even out drifts of the machine
            for key, (packages, scenario) in sides.items():
                code = ('import json; from tools.benchmark.before_after import core_sections; '
                        'print("RESULT " + json.dumps(core_sections('
                        f'{steps}, {round_trips}, {batch_n}, {scenario!r})))')
                out[key].append(_run_side(key, code, packages))
        for key in ('before', 'after'):
            runs = out[key]
            best = dict(min(runs, key=lambda r: r['lockstep_us_per_step']))  # its own round trip
            best['reference_steps_per_s'] = max(r['reference_steps_per_s'] for r in runs)
            best['batch_ms_per_formation'] = min(r['batch_ms_per_formation'] for r in runs)
            out[key] = best
        return out
    finally:
        subprocess.run(['git', '-C', str(ROOT), 'worktree', 'remove', '--force', tree],
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        shutil.rmtree(tmp, ignore_errors=True)
