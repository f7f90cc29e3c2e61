"""The benchmark's command line: ``python -m tools.benchmark [options]``.

``scripts/benchmark.sh`` calls it.

Runs the sections asked for (:mod:`tools.benchmark` lists them), prints every timing with its
baseline and ratio, and writes ``<out>/benchmark.json`` and ``<out>/benchmark.md``.  The same
entry point runs the helper processes: ``python -m tools.benchmark pong``, ``python -m
tools.benchmark ping N`` and ``python -m tools.benchmark skeleton agent<i>|monitor``.

``--merge`` keeps the report already in ``<out>`` and replaces only the sections this run
measured (the ping-pong baselines and the date stay those of the report; each merge is noted in
it): a section can be measured again without the whole benchmark.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import Dict

import tools.benchmark as package
from tools.benchmark import size
from tools.benchmark.before_after import before_and_after
from tools.benchmark.discovery import discovery
from tools.benchmark.hosts import cross_host, serve_ping
from tools.benchmark.numeric import reference_and_batch
from tools.benchmark.pattern import serve_skeleton, skeleton, skeleton_one_process
from tools.benchmark.profiling import format_entries, profile_lockstep
from tools.benchmark.report import machine, markdown
from tools.benchmark.system import (free_running, lockstep_one_process, lockstep_processes,
                                    memory, run_phases)
from tools.benchmark.transport import (EXECUTORS, pingpong_one_process, pingpong_two_processes,
                                       serve_pong)
from tools.paths import ROOT


def log(text: str) -> None:
    """One line of progress on stdout, flushed."""
    print(text, flush=True)


def _pingpong(res: Dict, round_trips: int) -> None:
    res['pingpong'] = {}
    for where, fn in (('one_process', pingpong_one_process),
                      ('two_processes', pingpong_two_processes)):
        for kind in EXECUTORS:
            r = fn(kind, round_trips)
            res['pingpong'][f'{where}/{kind}'] = r
            lat = r['latency_us']
            log(f'[bench] ping-pong {where:13s} {kind:6s}: {r["rt_per_s"]:8.0f} round trips/s, '
                f'p50 {lat["p50"]:7.1f} us, p99 {lat["p99"]:7.1f} us')
    one = min(res['pingpong'][f'one_process/{k}']['latency_us']['mean'] for k in EXECUTORS)
    two = min(res['pingpong'][f'two_processes/{k}']['latency_us']['mean'] for k in EXECUTORS)
    res['baseline_us'] = {'one_process': one, 'two_processes': two}
    log(f'[bench] baselines: one-process round trip {one:.1f} us, two-process {two:.1f} us')


def run_all(args) -> Dict:
    """Every section ``args`` asks for; the dictionary written to ``benchmark.json``."""
    res: Dict = {'date': time.strftime('%Y-%m-%d %H:%M'), 'machine': machine(),
                 'rmw': os.environ.get('RMW_IMPLEMENTATION', '')}
    log(f'[bench] {res["machine"]}')
    want = set(args.only.split(',')) if args.only else None

    def on(section):
        return want is None or section in want

    _pingpong(res, args.round_trips)
    _lockstep(res, args, on('lockstep'), on('processes'))
    if on('profile'):
        _profile(res, args)
    if on('recorder'):
        _recorder(res, args)
    if on('runs'):
        _runs(res, args)
    if on('discovery'):
        _discovery(res, args)
    _free(res, args, on('free'))
    _numpy(res, args, on('numpy'))
    _scale(res, args, on('scale'))
    if args.before:
        _before_after(res, args)
    if on('hosts'):
        res['hosts'] = cross_host(args.steps, args.round_trips, args.repeats, log)
    if args.memory_steps and on('memory'):
        _memory(res, args)
    if args.sizes and (want is None or 'size' in want):
        log(f'[bench] cost against size: rings of {args.sizes} agents, {args.size_steps} '
            'steps each')
        res['size'] = size.measure_all(args.sizes, args.size_steps)
        for line in size.table(res['size']):
            log(f'[bench]   {line}')
    return res


def _rounds(args, label: str, measure, base_fn) -> Dict:
    """``measure()`` ``args.repeats`` times, each right after a fresh round trip of its kind.

    The round trip is ``base_fn`` with the EventsExecutor (the fastest of the ping-pong);
    the round with the median ratio is returned, with the spread.
    """
    got = []
    for _ in range(args.repeats):
        base = base_fn('events', args.round_trips)['latency_us']['mean']
        got.append((base, measure()))
    return _median_round(label, got)


def _median_round(label: str, got) -> Dict:
    """The measurement of the round with the median ratio to its round trip, logged.

    ``got`` holds ``(round trip us, measurement)`` per round; the measurement returned has
    ``round_trips_per_step``, ``baseline_us``, ``ratios`` and ``us_all`` added.
    """
    ranked = sorted(((r['us_per_step'] / base, base, r) for base, r in got),
                    key=lambda g: g[0])
    ratio, base, r = ranked[len(ranked) // 2]
    r.update(round_trips_per_step=ratio, baseline_us=base,
             ratios=[g[0] for g in ranked], us_all=[g[2]['us_per_step'] for g in ranked])
    log(f'[bench] {label}: {r["us_per_step"]:7.1f} us = {ratio:.2f} x a {base:.1f} us round '
        f'trip (median of {len(ranked)}; ratios {min(r["ratios"]):.2f} to '
        f'{max(r["ratios"]):.2f})')
    return r


def _alternate(args, measure_off, measure_on, key: str):
    """Measure ``args.repeats`` pairs, without then with; return the pairs and the median pair.

    The median is by the ratio of ``key`` (with over without), and comes as ``without``,
    ``with``, ``ratio`` and ``ratios`` (all the ratios, sorted).
    """
    pairs = []
    for _ in range(args.repeats):
        off, with_ = measure_off(), measure_on()
        pairs.append({'without': off, 'with': with_, 'ratio': with_[key] / off[key]})
    mid = sorted(pairs, key=lambda p: p['ratio'])[len(pairs) // 2]
    return pairs, {'without': mid['without'], 'with': mid['with'], 'ratio': mid['ratio'],
                   'ratios': sorted(p['ratio'] for p in pairs)}


def _lockstep(res: Dict, args, one_process: bool, processes: bool) -> None:
    """Sections ``lockstep`` (one process, each executor) and ``processes`` (five processes).

    Each figure is a step of the full system and of the bare message pattern (with message
    objects, and as raw CDR: the nodes' way), in round trips, and the step over the raw
    pattern of the same rounds (``over_bare``).
    """
    res['lockstep'] = {}
    res['skeleton'] = {}
    res['over_bare'] = {}
    for kind in (EXECUTORS if one_process else ()):
        _step_rounds(res, args, f'one_process/{kind}', f'one process, {kind}', {
            'objects': lambda: skeleton_one_process(args.steps, kind),
            'raw': lambda: skeleton_one_process(args.steps, kind, raw=True),
            'lockstep': lambda: lockstep_one_process(args.steps, 1, kind)},
            pingpong_one_process)
    if processes:
        _step_rounds(res, args, 'processes', 'five processes', {
            'objects': lambda: skeleton(args.steps, 'events', True),
            'raw': lambda: skeleton(args.steps, 'events', True, raw=True),
            'lockstep': lambda: lockstep_processes(args.steps)}, pingpong_two_processes)


def _step_rounds(res: Dict, args, key: str, where: str, measures: Dict, base_fn) -> None:
    """``args.repeats`` rounds of a round trip, then each of ``measures`` in turn.

    ``measures`` are the bare pattern with message objects (``objects``) and as raw CDR
    (``raw``), and the lockstep step (``lockstep``).  Each goes in round trips of its own
    round, the median round reported (as :func:`_rounds`); the step over the raw pattern
    is taken round by round, its median in ``res['over_bare'][key]``.
    """
    rounds = []
    for _ in range(args.repeats):
        base = base_fn('events', args.round_trips)['latency_us']['mean']
        rounds.append((base, {name: fn() for name, fn in measures.items()}))
    names = {'objects': 'message pattern of a step alone', 'raw': 'the same as raw CDR',
             'lockstep': 'lockstep step'}
    for name in measures:
        r = _median_round(f'{names[name]}, {where}', [(base, r[name]) for base, r in rounds])
        table = 'lockstep' if name == 'lockstep' else 'skeleton'
        res[table][key if name != 'raw' else f'{key}/raw'] = r
    over = sorted(r['lockstep']['us_per_step'] / r['raw']['us_per_step'] for _, r in rounds)
    objects = sorted(r['lockstep']['us_per_step'] / r['objects']['us_per_step']
                     for _, r in rounds)
    res['over_bare'][key] = {'ratio': over[len(over) // 2], 'ratios': over,
                             'over_objects': objects[len(objects) // 2]}
    log(f'[bench] lockstep step over the raw bare pattern, {where}: {over[len(over) // 2]:.2f} '
        f'x (median of {len(over)} rounds: {over[0]:.2f} to {over[-1]:.2f}); over the pattern '
        f'with message objects {objects[len(objects) // 2]:.2f} x')


def _profile(res: Dict, args) -> None:
    """Section ``profile``: the top entries of a cProfile of the one-process lockstep step."""
    prof = profile_lockstep(min(args.steps, 2000))
    res['profile'] = prof
    log(f'[bench] profile of {prof["steps"]} one-process lockstep steps ('
        f'{prof["us_per_step"]:.1f} us/step under cProfile), top entries by own time:')
    for line in format_entries(prof):
        log(f'[bench]   {line}')


def _recorder(res: Dict, args) -> None:
    """Section ``recorder``: the same lockstep run with and without the recorder, alternately."""
    _, r = _alternate(args, lambda: lockstep_processes(args.steps),
                      lambda: lockstep_processes(args.steps, recorder=True), 'us_per_step')
    res['recorder'] = r
    off, rec = r['without'], r['with']
    log(f'[bench] lockstep step, five processes: {off["us_per_step"]:.1f} us without the '
        f'recorder, {rec["us_per_step"]:.1f} us with it: {r["ratio"]:.2f} x (median of '
        f'{len(r["ratios"])}; {min(r["ratios"]):.2f} to {max(r["ratios"]):.2f}); bag '
        f'{rec["bag"]["messages"]} messages, steps missing {rec["bag"]["holes"] or "none"}')


def _runs(res: Dict, args) -> None:
    """Section ``runs``: the user's command with and without its bag, alternately.

    Where the time goes: start, stepping and end of each run.
    """
    pairs, r = _alternate(args, lambda: run_phases(False), lambda: run_phases(True), 'total_s')
    for p in pairs:
        p['stepping_ratio'] = p['with']['stepping_s'] / p['without']['stepping_s']
    res['runs'] = dict(r, pairs=pairs,
                       stepping_ratios=sorted(p['stepping_ratio'] for p in pairs))
    sr = res['runs']['stepping_ratios']
    log(f'[bench] scripts/run.sh with its bag against --no-bag: {r["ratio"]:.2f} x '
        f'the whole command (median of {len(pairs)}), stepping {sr[len(sr) // 2]:.2f} x '
        f'({min(sr):.2f} to {max(sr):.2f})')


def _discovery(res: Dict, args) -> None:
    """Section ``discovery``: how long newcomers take to find a running node's service."""
    d = res['discovery'] = discovery(args.probes)
    log(f'[bench] a newcomer finds /agent2/set_parameters of a running scripts/run.sh in '
        f'p50 {d["run"]["p50_s"]:.2f} s, max {d["run"]["max_s"]:.2f} s '
        f'({d["run"]["over_5s"]} of {d["run"]["probes"]} over 5 s); one bare node: p50 '
        f'{d["baseline"]["p50_s"]:.2f} s; ratios {d["ratio_p50"]:.2f} and '
        f'{d["ratio_max"]:.2f}')


def _free(res: Dict, args, wanted: bool) -> None:
    """Section ``free``: free-running at 100 and 1000 Hz (empty when not ``wanted``)."""
    res['free'] = {}
    for rate in ((100.0, 1000.0) if wanted else ()):
        r = free_running(rate, args.free_seconds)
        res['free'][f'{rate:g}'] = r
        per, jit, age = r['period_ms'], r['jitter_ms'], r['command_age_ms']
        log(f'[bench] free-running {rate:6g} Hz: achieved {r["rate_hz"]:7.1f} Hz; period p50 '
            f'{per["p50"]:.3f} ms p99 {per["p99"]:.3f} ms max {per["max"]:.3f} ms; '
            f'jitter p50 {jit["p50"]:.3f} ms p99 {jit["p99"]:.3f} ms max {jit["max"]:.3f} ms; '
            f'command age p50 {age["p50"]:.3f} ms p99 {age["p99"]:.3f} ms')


def _numpy(res: Dict, args, wanted: bool) -> None:
    """Section ``numpy``: the reference model and the batch integrator (None when not ``wanted``).

    The run with the median speed-up is kept, with the spread.
    """
    r = None
    if wanted:
        runs = sorted((reference_and_batch(args.batch_n) for _ in range(args.repeats)),
                      key=lambda x: x['batch_speedup_vs_ivp'])
        r = runs[len(runs) // 2]
        r['speedups_default'] = [x['batch_speedup_vs_ivp'] for x in runs]
    res['numpy'] = r
    if r:
        log(f'[bench] reference model: {r["reference_steps_per_s"]:.0f} steps/s; batch of '
            f'{r["batch_n"]}: {r["batch_formation_steps_per_s"]:.3g} formation-steps/s = '
            f'{r["batch_s_per_formation"] * 1e3:.3f} ms per formation over '
            f'{r["horizon_s"]:g} s')
        for name, v in r['ivp'].items():
            log(f'[bench] solve_ivp loop, {name} tolerances: {v["s_per_formation"] * 1e3:.1f} ms '
                f'per formation ({v["rhs_evaluations"]:.0f} evaluations); batch speed-up '
                f'{v["batch_speedup"]:.0f} x')


def _scale(res: Dict, args, wanted: bool) -> None:
    """Section ``scale``: 1, 4 and 16 formations in one graph (empty when not ``wanted``)."""
    res['scale'] = {}
    for n in ((1, 4, 16) if wanted else ()):
        res['scale'][str(n)] = _rounds(
            args, f'{n:2d} formations in one graph, per formation-step',
            lambda: lockstep_one_process(max(args.steps // n, 500), n, 'events'),
            pingpong_one_process)


def _before_after(res: Dict, args) -> None:
    """Section ``before_after``: this code against the git revision ``args.before``."""
    r = before_and_after(args.before, args.steps, args.round_trips, args.batch_n)
    res['before_after'] = r
    for k in r['before']:
        log(f'[bench] {k:24s}: before ({args.before}) {r["before"][k]:10.3f}, '
            f'after {r["after"][k]:10.3f}')


def _memory(res: Dict, args) -> None:
    """Section ``memory``: each node's resident memory over ``args.memory_steps`` steps."""
    r = memory(args.memory_steps)
    res['memory'] = r
    first, last = r['trace'][0], r['trace'][-1]
    for name in first['rss_kib']:
        a, b = first['rss_kib'][name], last['rss_kib'][name]
        log(f'[bench] memory {name:9s}: RSS {a["rss"] / 1024:.1f} MiB at step '
            f'{first["rows"]} -> {b["rss"] / 1024:.1f} MiB at step {last["rows"]} '
            f'(peak {b["hwm"] / 1024:.1f} MiB; {len(r["trace"])} samples)')


def parser() -> argparse.ArgumentParser:
    """The options of ``scripts/benchmark.sh``."""
    p = argparse.ArgumentParser(prog='triflex-benchmark',
                                description=package.__doc__.split('\n\n')[0])
    p.add_argument('--round-trips', type=int, default=5000)
    p.add_argument('--steps', type=int, default=5000, help='lockstep steps per measurement')
    p.add_argument('--free-seconds', type=float, default=10.0,
                   help='wall seconds per free-running rate')
    p.add_argument('--batch-n', type=int, default=10000)
    p.add_argument('--repeats', type=int, default=3,
                   help='rounds of each ratio measurement (each with its own baseline); '
                        'the median is reported')
    p.add_argument('--probes', type=int, default=20,
                   help='fresh participants per discovery measurement')
    p.add_argument('--memory-steps', type=int, default=100000, help='0 skips the memory run')
    p.add_argument('--before', default='', metavar='REV',
                   help='also measure the code at this git revision (one process), '
                        'alternating with this code')
    p.add_argument('--sizes', type=int, nargs='*', default=[], metavar='N',
                   help='also measure cost against size: rings of these many agents '
                        '(section size; e.g. --sizes 3 5 10 20)')
    p.add_argument('--size-steps', type=int, default=2000,
                   help='lockstep steps of each size (default 2000)')
    p.add_argument('--out', default=str(ROOT / 'docs'))
    p.add_argument('--only', default='',
                   help='comma-separated sections: lockstep, processes, profile, recorder, '
                        'runs, discovery, free, numpy, scale, size, memory, hosts (the '
                        'ping-pong baselines always run)')
    p.add_argument('--merge', action='store_true',
                   help='keep the report in --out and replace only the sections measured now')
    return p


#: Keys of the report that are not sections: kept from the old report by ``--merge``.
_KEPT = ('date', 'machine', 'rmw', 'pingpong', 'baseline_us', 'merged')
#: Sections that are tables of entries (``{'one_process/events': ...}``): merged entry by entry.
_TABLES = ('lockstep', 'skeleton', 'over_bare', 'free', 'scale')


def merge(old: Dict, new: Dict, only: str) -> Dict:
    """``old`` with the sections ``new`` measured (non-empty) put in; the merge noted.

    A section that is a table of entries (``lockstep``, ``free``...) keeps the entries this
    run did not measure.
    """
    out = dict(old)
    for key, value in new.items():
        if key in _KEPT or not value:
            continue
        if key in _TABLES and isinstance(old.get(key), dict):
            out[key] = {**old[key], **value}
        else:
            out[key] = value
    now = set(only.split(','))          # earlier merges of only these sections are replaced
    out['merged'] = [m for m in old.get('merged', []) if set(m['only'].split(',')) - now] + [
        {'date': new['date'], 'only': only, 'machine': new['machine']}]
    return out


def main(argv=None) -> int:
    """Run the benchmark (or a helper process's role); exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ['pong']:
        return serve_pong()
    if argv[:1] == ['ping'] and len(argv) == 2:
        return serve_ping(int(argv[1]))
    if argv[:1] == ['skeleton'] and len(argv) in (2, 3):
        return serve_skeleton(argv[1], argv[2:] == ['raw'])
    args = parser().parse_args(argv)
    res = run_all(args)
    os.makedirs(args.out, exist_ok=True)
    old_path = os.path.join(args.out, 'benchmark.json')
    if args.merge and os.path.exists(old_path):
        with open(old_path, encoding='utf-8') as fh:
            res = merge(json.load(fh), res, args.only or 'all')
        log(f'[bench] merged into the report of {res["date"]} (its baselines kept)')
    with open(os.path.join(args.out, 'benchmark.json'), 'w', encoding='utf-8') as fh:
        json.dump(res, fh, indent=2)
    with open(os.path.join(args.out, 'benchmark.md'), 'w', encoding='utf-8') as fh:
        fh.write(markdown(res))
    log(f'[bench] wrote {os.path.join(args.out, "benchmark.md")} and benchmark.json')
    return 0


if __name__ == '__main__':
    sys.exit(main())
