"""scripts/benchmark.sh from the command line, with small sizes.

A benchmark measures and asserts no time; this test only keeps the command
working: it must exit 0 and write a report with every baseline, the
sections asked for, their ratios and the table of targets.
"""

import json
import os
import pathlib
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
pytestmark = [pytest.mark.processes, pytest.mark.timeout(180)]


def test_benchmark_script_writes_a_complete_report(tmp_path):
    env = dict(os.environ)
    env.pop('ROS_DOMAIN_ID', None)
    proc = subprocess.run(
        [str(ROOT / 'scripts' / 'benchmark.sh'), '--round-trips', '200', '--steps', '300',
         '--batch-n', '200', '--repeats', '2', '--only', 'lockstep,numpy,profile',
         '--out', str(tmp_path)],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=170)
    assert proc.returncode == 0, proc.stdout[-4000:]
    res = json.loads((tmp_path / 'benchmark.json').read_text())
    assert set(res['pingpong']) == {'one_process/single', 'one_process/events',
                                    'two_processes/single', 'two_processes/events'}
    for r in res['pingpong'].values():
        assert r['round_trips'] == 200 and 0 < r['latency_us']['p50'] <= r['latency_us']['p99']
    for key in ('one_process/single', 'one_process/events'):
        assert res['lockstep'][key]['steps'] >= 299
        assert res['skeleton'][key]['steps'] == 300
        assert len(res['lockstep'][key]['ratios']) == 2          # each round with its own baseline
        assert res['lockstep'][key]['round_trips_per_step'] in res['lockstep'][key]['ratios']
        assert res['skeleton'][f'{key}/raw']['steps'] == 300 and res['skeleton'][
            f'{key}/raw']['raw'] is True
        over = res['over_bare'][key]
        assert len(over['ratios']) == 2 and over['ratio'] in over['ratios'] and over['ratio'] > 0
    top = res['profile']['top']
    assert len(top) == 12 and top[0]['own_us_per_step'] >= top[-1]['own_us_per_step'] > 0
    assert all(0 < e['share'] < 1 for e in top)
    assert res['numpy']['batch_n'] == 200 and set(res['numpy']['ivp']) == {'default', 'tight'}
    md = (tmp_path / 'benchmark.md').read_text()
    assert 'message pattern of a step alone' in md and 'Targets' in md
    assert '| lockstep step, one process: at most 4 round trips |' in md
    assert 'lockstep step, one process: at most 1.15 x the bare pattern as raw CDR' in md
    assert 'top entries by own time' in md and md.count('| own us/step |') == 1
    assert 'free-running' not in md           # not asked for
