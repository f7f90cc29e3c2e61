"""The benchmark's report: the machine, the markdown table and the performance targets.

:func:`markdown` renders the dictionary that ``python -m tools.benchmark`` writes to
``benchmark.json``; :func:`targets` judges it against the targets.
"""

from __future__ import annotations

import os
import platform
from typing import Dict, List, Optional, Tuple

__all__ = ['machine', 'markdown', 'targets']


def machine() -> str:
    """CPU model, core count, Python and kernel of this machine, in one line."""
    cpu = platform.processor() or platform.machine()
    try:
        with open('/proc/cpuinfo', encoding='ascii', errors='replace') as fh:
            for line in fh:
                if line.startswith('model name'):
                    cpu = line.split(':', 1)[1].strip()
                    break
    except OSError:
        pass
    return (f'{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, '
            f'{platform.system()} {platform.release()}')


def _spread(r: Dict) -> str:
    rs = r['ratios']
    return f' (median of {len(rs)}: {min(rs):.2f} to {max(rs):.2f})'


def _mib(kib: float) -> str:
    return f'{kib / 1024:.1f}'


def markdown(res: Dict) -> str:
    """The report of one run (``res`` as in ``benchmark.json``) as a markdown page."""
    one, two = res['baseline_us']['one_process'], res['baseline_us']['two_processes']
    lines = _title(res)
    lines += ['| measurement | figure | baseline | ratio |', '|---|---|---|---|']
    lines += _pingpong_rows(res['pingpong'], one, two)
    lines += _lockstep_rows(res)
    lines += _recorder_rows(res.get('recorder'))
    lines += _runs_rows(res.get('runs'))
    lines += _discovery_rows(res.get('discovery'))
    lines += _free_rows(res['free'])
    lines += _numpy_rows(res['numpy'] or {})
    lines += _scale_rows(res['scale'])
    lines += _memory_rows(res)
    lines += _hosts(res.get('hosts'))
    lines += _before_after_rows(res)
    lines += ['', 'Targets (ratios from this run):', '',
              '| target | measured | met |', '|---|---|---|']
    for text, value, ok in targets(res):
        met = '—' if ok is None else 'yes' if ok else 'no'
        lines.append(f'| {text} | {value} | {met} |')
    lines += _profile_section(res.get('profile'))
    lines += _size_section(res.get('size'))
    return '\n'.join(lines) + '\n'


def _profile_section(prof: Optional[Dict]) -> List[str]:
    """The profile's top entries (section ``profile``)."""
    if not prof:
        return []
    from tools.benchmark.profiling import format_entries
    return ['', f'Where a one-process lockstep step goes: cProfile of {prof["steps"]} steps '
            f'({prof["us_per_step"]:.0f} us/step under the profiler), the top entries by own '
            'time (`python -m tools.benchmark.profiling`):', ''] + format_entries(prof)


def _size_section(results) -> List[str]:
    """The cost against size (section ``size``: ``--sizes``)."""
    if not results:
        return []
    from tools.benchmark.size import table
    return ['', 'Cost against size: lockstep rings of n agents, each against the raw bare '
            'pattern of n agents in the same run (`--sizes ...`, `python -m '
            'tools.benchmark.size`):', ''] + table(results)


def _title(res: Dict) -> List[str]:
    """The run's date, machine and middleware, and a note for each section merged in later."""
    lines = [f'Benchmark of {res["date"]} on {res["machine"]} ({res["rmw"]}); '
             '`scripts/benchmark.sh` regenerates it.', '']
    for m in res.get('merged', []):
        lines[-1:-1] = ['', f'Measured again on {m["date"]} and merged in '
                        f'(`scripts/benchmark.sh --only {m["only"]} --merge`): `{m["only"]}`, '
                        'each ratio against the baselines of its own rounds; the rest is the '
                        'run above.']
    return lines


def _pingpong_rows(pingpong: Dict, one: float, two: float) -> List[str]:
    """The bare round trips, each against the baseline of its kind.

    ``one`` and ``two`` are the one-process and two-process baselines, us.
    """
    lines = []
    for key, r in pingpong.items():
        base = one if key.startswith('one') else two
        lat = r['latency_us']
        lines.append(f'| ping-pong {key} | {r["rt_per_s"]:.0f} round trips/s, p50 '
                     f'{lat["p50"]:.0f} us, p99 {lat["p99"]:.0f} us | {base:.0f} us | '
                     f'{lat["mean"] / base:.2f} |')
    return lines


def _lockstep_rows(res: Dict) -> List[str]:
    """A step of the bare message pattern, then of the full system, in round trips."""
    lines = []
    for key, r in res.get('skeleton', {}).items():
        lines.append(f'| message pattern of a step alone (bare rclpy), {key} | '
                     f'{r["steps_per_s"]:.0f} steps/s = {r["us_per_step"]:.0f} us | '
                     f'{r["baseline_us"]:.0f} us round trip | '
                     f'{r["round_trips_per_step"]:.2f} round trips{_spread(r)} |')
    for key, r in res['lockstep'].items():
        kind = 'two-process' if key == 'processes' else 'one-process'
        lines.append(f'| lockstep step, {key} | {r["steps_per_s"]:.0f} steps/s = '
                     f'{r["us_per_step"]:.0f} us | {r["baseline_us"]:.0f} us {kind} round trip | '
                     f'{r["round_trips_per_step"]:.2f} round trips{_spread(r)} |')
    return lines


def _recorder_rows(rec: Optional[Dict]) -> List[str]:
    """The lockstep step with the recorder against the same run without it."""
    if not rec:
        return []
    off, on, bag = rec['without'], rec['with'], rec['with'].get('bag', {})
    missing = ', '.join(f'{t} {n}' for t, n in sorted((bag.get('holes') or {}).items()))
    return [f'| lockstep step, five processes, with the recorder (bag of '
            f'{bag.get("messages", 0)} messages, steps missing: {missing or "none"}) | '
            f'{on["us_per_step"]:.0f} us | {off["us_per_step"]:.0f} us without it, '
            f'same run | {rec["ratio"]:.2f}{_spread(rec)} |']


def _phases(r: Dict) -> str:
    """Start, stepping and end of one ``scripts/run.sh``, and their total."""
    return (f'start {r["start_s"]:.1f} s, stepping {r["stepping_s"]:.1f} s, end '
            f'{r["end_s"]:.1f} s: {r["total_s"]:.1f} s')


def _runs_rows(runs: Optional[Dict]) -> List[str]:
    """``scripts/run.sh`` with its bag against ``--no-bag``, phase by phase."""
    if not runs:
        return []
    sr = runs['stepping_ratios']
    return [f'| `scripts/run.sh` ({runs["with"]["samples"]} samples) with its bag | '
            f'{_phases(runs["with"])} | `--no-bag`: {_phases(runs["without"])} | '
            f'{runs["ratio"]:.2f}{_spread(runs)}; stepping alone '
            f'{sr[len(sr) // 2]:.2f} ({min(sr):.2f} to {max(sr):.2f}) |']


def _discovery_rows(d: Optional[Dict]) -> List[str]:
    """How long newcomers take to find a running agent's service, against one bare node."""
    if not d:
        return []
    r, b = d['run'], d['baseline']
    return [f'| a newcomer finds `/agent2/set_parameters` of a running `scripts/run.sh` '
            f'(what `ros2 param set` waits for, 5 s at most), {r["probes"]} fresh '
            f'participants | p50 {r["p50_s"]:.2f} s, p90 {r["p90_s"]:.2f} s, max '
            f'{r["max_s"]:.2f} s; {r["over_5s"]} over 5 s | one bare node: p50 '
            f'{b["p50_s"]:.2f} s, max {b["max_s"]:.2f} s | p50 {d["ratio_p50"]:.2f}, '
            f'max {d["ratio_max"]:.2f} |']


def _free_rows(free: Dict) -> List[str]:
    """Each free-running rate: achieved rate, period, command age and jitter."""
    lines = []
    for rate, r in free.items():
        per, age, jit = r['period_ms'], r['command_age_ms'], r['jitter_ms']
        lines.append(f'| free-running {rate} Hz | achieved {r["rate_hz"]:.1f} Hz; period p50 '
                     f'{per["p50"]:.2f} / p99 {per["p99"]:.2f} / max {per["max"]:.2f} ms; '
                     f'command age p50 {age["p50"]:.2f} / p99 {age["p99"]:.2f} ms | '
                     f'{1e3 / float(rate):.2f} ms period | jitter p50 {jit["p50"]:.2f} / p99 '
                     f'{jit["p99"]:.2f} / max {jit["max"]:.2f} ms |')
    return lines


def _numpy_rows(r: Dict) -> List[str]:
    """The reference model's speed and the batch integrator against a solve_ivp loop."""
    lines = []
    if r:
        lines.append(f'| reference model, one formation | {r["reference_steps_per_s"]:.0f} '
                     'steps/s | — | — |')
    for name, v in (r.get('ivp') or {}).items():
        lines.append(f'| batch integrator, {r["batch_n"]} formations, {r["horizon_s"]:g} s at '
                     f'dt {r["dt"]:g} s | {r["batch_formation_steps_per_s"]:.3g} '
                     f'formation-steps/s, {r["batch_s_per_formation"] * 1e3:.3f} ms per '
                     f'formation | solve_ivp loop ({name} tolerances, {v["rhs_evaluations"]:.0f} '
                     f'evaluations) {v["s_per_formation"] * 1e3:.1f} ms per formation | '
                     f'{v["batch_speedup"]:.0f} x faster |')
    return lines


def _scale_rows(scale: Dict) -> List[str]:
    """Several formations in one graph, per formation-step."""
    return [f'| {n} formations in one graph | {r["us_per_step"]:.0f} us per '
            f'formation-step | {r["baseline_us"]:.0f} us round trip | '
            f'{r["round_trips_per_step"]:.2f} round trips{_spread(r)} |'
            for n, r in scale.items()]


def _memory_rows(res: Dict) -> List[str]:
    """Each node's resident memory at the first and the last sample of the memory run, if any."""
    if 'memory' not in res:
        return []
    m = res['memory']
    first, last = m['trace'][0], m['trace'][-1]
    lines = []
    for name in first['rss_kib']:
        a, b = first['rss_kib'][name]['rss'], last['rss_kib'][name]['rss']
        lines.append(f'| memory of {name}, {m["steps"]} lockstep steps | RSS {_mib(a)} MiB '
                     f'at step {first["rows"]} -> {_mib(b)} MiB at step {last["rows"]} | — | '
                     f'{b / a:.3f} |')
    return lines


def _before_after_rows(res: Dict) -> List[str]:
    """The table of this code against an older git revision, if that was measured."""
    if 'before_after' not in res:
        return []
    b = res['before_after']
    lines = ['', 'Before and after (one process, EventsExecutor; before = git revision '
             f'`{b["rev"]}`, the faster of two alternating runs each):', '',
             '| figure | before | after |', '|---|---|---|']
    names = {'round_trip_us': 'bare round trip, us (the baseline: unchanged code)',
             'lockstep_us_per_step': 'lockstep step, us',
             'lockstep_round_trips': 'lockstep step, round trips',
             'reference_steps_per_s': 'reference model, steps/s',
             'batch_ms_per_formation': 'batch integrator, ms per formation '
                                       '(100 s at dt 0.01 s)'}
    for k, label in names.items():
        lines.append(f'| {label} | {b["before"][k]:.3f} | {b["after"][k]:.3f} |')
    return lines


def _hosts(h: Optional[Dict]) -> List[str]:
    """The cross-host table (:mod:`tools.benchmark.hosts`), or the reason it was not measured."""
    if not h:
        return []
    head = ['', 'Across hosts (one Linux network namespace per host on a bridge, '
            '`scripts/node.sh --network lan`: UDPv4, no shared memory; '
            '`tools/benchmark/hosts.py`):', '']
    if 'skipped' in h:
        return head + [f'Not measured: {h["skipped"]}.']
    same, lat, step = h['same_machine_us'], h['host_rt']['latency_us'], h['lockstep']
    rt, sr = h['rt_ratios'], h['step_ratios']
    spread = f'(median of {len(sr)}: {min(sr):.2f} to {max(sr):.2f})'
    return head + [
        '| measurement | figure | baseline | ratio |', '|---|---|---|---|',
        f'| round trip on one machine, two processes (events) | mean {same:.0f} us | — | — |',
        f'| round trip between two namespace hosts (events) | '
        f'{h["host_rt"]["rt_per_s"]:.0f} round trips/s, p50 {lat["p50"]:.0f} us, p99 '
        f'{lat["p99"]:.0f} us | {same:.0f} us same-machine round trip | {lat["mean"] / same:.2f}'
        f' (rounds: {min(rt):.2f} to {max(rt):.2f}) |',
        f'| lockstep step across {h["hosts"]} namespace hosts | {step["steps_per_s"]:.0f} '
        f'steps/s = {step["us_per_step"]:.0f} us | {lat["mean"]:.0f} us host round trip | '
        f'{h["step_ratio"]:.2f} round trips {spread} |',
        f'| the same step against the same-machine round trip | | {same:.0f} us | '
        f'{h["step_ratio_same"]:.2f} round trips |']


def targets(res: Dict) -> List[Tuple[str, str, Optional[bool]]]:
    """(target, measured, met) for each performance target; met None: no target.

    The targets: a lockstep step of at most 4 one-process round trips in one process and 2
    two-process round trips in five; at 100 Hz free-running, p99 jitter under 2 ms and p99
    command age under 5 ms; a batch integrator at least 100 x faster per formation than a
    solve_ivp loop; resident memory growing by under 1 MiB.
    """
    out = []
    lock = res['lockstep']
    for key, where, limit, unit in (
            ('one_process/events', 'one process', 4.0, 'round trips'),
            ('processes', 'five processes', 2.0, 'two-process round trips')):
        if key not in lock:
            continue
        v = lock[key]['round_trips_per_step']
        out.append((f'lockstep step, {where}: at most {limit:g} {unit}', f'{v:.2f}', v <= limit))
        sk = res.get('skeleton', {}).get(key)
        if sk:
            out.append((f'(for reference: the bare message pattern of a step, {where})',
                        f'{sk["round_trips_per_step"]:.2f}', None))
    for key, where, limit in (('one_process/events', 'one process', 1.15),
                              ('processes', 'five processes', 1.3)):
        over = res.get('over_bare', {}).get(key)
        if over:
            out.append((f'lockstep step, {where}: at most {limit:g} x the bare pattern as raw '
                        'CDR, round by round', f'{over["ratio"]:.2f} (rounds '
                        f'{over["ratios"][0]:.2f} to {over["ratios"][-1]:.2f}; '
                        f'{over["over_objects"]:.2f} x the pattern with message objects)',
                        over['ratio'] <= limit))
    if '100' in res['free']:
        f = res['free']['100']
        out.append(('free-running 100 Hz: p99 period jitter under 2 ms',
                    f'{f["jitter_ms"]["p99"]:.2f} ms', f['jitter_ms']['p99'] < 2.0))
        out.append(('free-running 100 Hz: p99 command age under 5 ms',
                    f'{f["command_age_ms"]["p99"]:.2f} ms', f['command_age_ms']['p99'] < 5.0))
    if res.get('numpy') and res['numpy'].get('ivp'):
        v = res['numpy']['ivp']['default']['batch_speedup']
        sp = res['numpy'].get('speedups_default') or [v]
        out.append(('batch integrator at least 100 x faster per formation than a solve_ivp loop '
                    '(scipy default tolerances)',
                    f'{v:.0f} x (median of {len(sp)}: {min(sp):.0f} to {max(sp):.0f})',
                    v >= 100.0))
    if 'memory' in res:
        m = res['memory']
        first, last = m['trace'][0]['rss_kib'], m['trace'][-1]['rss_kib']
        growth = max(last[n]['rss'] - first[n]['rss'] for n in first)
        out.append((f'resident memory of every node flat over {m["steps"]} lockstep steps '
                    '(growth under 1 MiB)', f'largest growth {growth / 1024:.2f} MiB',
                    growth < 1024))
    return out
