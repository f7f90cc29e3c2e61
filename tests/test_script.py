"""scripts/run.sh as a user runs it: separate processes, a real DDS graph."""

import csv
import json
import os
import pathlib
import subprocess

import pytest

from triflex_core.metrics import COLUMNS

ROOT = pathlib.Path(__file__).resolve().parents[1]
pytestmark = [pytest.mark.processes, pytest.mark.timeout(120)]


def alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie is not running; the script reaps its children, so none should remain
    try:
        with open(f'/proc/{pid}/stat') as fh:
            return fh.read().split(')')[-1].split()[0] != 'Z'
    except OSError:
        return False


def test_run_script_runs_a_short_scenario_and_stops_everything(tmp_path):
    """The plain flexible scenario (eq. 3flex) converges in about 10 s of
    simulated time; the script must exit 0, stop all five processes, and
    leave a CSV with the documented columns and a summary."""
    out = tmp_path / 'run'
    env = dict(os.environ)
    env.pop('ROS_DOMAIN_ID', None)   # the script picks a free one
    proc = subprocess.run([str(ROOT / 'scripts' / 'run.sh'), 'flexible', '--out', str(out),
                           '--timeout', '90'], env=env, stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT, text=True, timeout=110)
    assert proc.returncode == 0, proc.stdout
    assert 'ROS_DOMAIN_ID=' in proc.stdout, proc.stdout
    assert 'summary of flexible: converged' in proc.stdout, proc.stdout

    pids = [int(line.split()[0]) for line in (out / 'pids').read_text().splitlines()]
    names = [line.split()[1] for line in (out / 'pids').read_text().splitlines()]
    assert names == ['recorder', 'simulator', 'agent1', 'agent2', 'agent3', 'monitor']
    assert not [p for p in pids if alive(p)], 'processes left running'
    # The default run records its bag beside the CSV (tests/test_bag.py reads one in depth).
    assert f'bag: {out / "bag"} (' in proc.stdout, proc.stdout
    assert (out / 'bag' / 'metadata.yaml').is_file() and (out / 'bag' / 'bag.mcap').is_file()

    with open(out / 'metrics.csv', newline='') as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == COLUMNS
    assert len(rows) > 100 and all(len(r) == len(COLUMNS) for r in rows)
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['converged'] and summary['samples'] == len(rows) - 1
    assert abs(summary['final']['e1']) < 0.01 and abs(summary['final']['e2']) < 0.01
    assert summary['csv'] == str(out / 'metrics.csv')
    assert f'picture: {out / "formation.png"}' in proc.stdout
    assert (out / 'formation.png').stat().st_size > 20000


def test_run_script_refuses_an_unknown_scenario():
    proc = subprocess.run([str(ROOT / 'scripts' / 'run.sh'), 'no_such_scenario'],
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=60)
    assert proc.returncode == 2
    assert "no scenario 'no_such_scenario'" in proc.stdout and 'fig4_triangle' in proc.stdout


def test_run_script_forms_a_ten_agent_ring(tmp_path):
    """``scripts/run.sh ring10 --no-bag``: twelve processes (the simulator, ten agents, the
    monitor); the decagon forms (the summary's outcome: the desired shape, within 1 cm RMS),
    every process stops, and the picture is there (tests/test_viz_n.py records n agents)."""
    out = tmp_path / 'run'
    env = dict(os.environ)
    env.pop('ROS_DOMAIN_ID', None)
    proc = subprocess.run([str(ROOT / 'scripts' / 'run.sh'), 'ring10', '--out', str(out),
                           '--timeout', '100', '--no-bag'], env=env, stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT, text=True, timeout=115)
    assert proc.returncode == 0, proc.stdout[-4000:]
    assert 'summary of ring10: converged' in proc.stdout, proc.stdout[-4000:]
    names = [line.split()[1] for line in (out / 'pids').read_text().splitlines()]
    assert names == ['simulator'] + [f'agent{k}' for k in range(1, 11)] + ['monitor']
    pids = [int(line.split()[0]) for line in (out / 'pids').read_text().splitlines()]
    assert not [p for p in pids if alive(p)], 'processes left running'
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['agents'] == 10 and summary['topology'] == 'ring'
    assert summary['outcome'] == 'the desired shape', summary
    assert summary['final']['shape_error'] < 0.01
    with open(out / 'metrics.csv', newline='') as fh:
        header = next(csv.reader(fh))
    assert header[:21] == ['t'] + [f'{c}{j}' for j in range(1, 11) for c in 'xy']
    assert [h for h in header if h.startswith('e')] == [f'e{k}' for k in range(1, 11)]
    assert (out / 'formation.png').stat().st_size > 20000
    print(f'\nring10 through scripts/run.sh: converged at t = {summary["settling_time"]:.2f} s '
          f'in {summary["wall_s"]:.1f} s of wall time')


@pytest.mark.parametrize('script', ['run.sh', 'node.sh', 'certs.sh', 'check.sh', 'replay.sh'])
def test_help_of_a_script_is_its_header_and_nothing_of_its_code(script):
    """``--help`` prints the script's comment header: exit 0, no line of shell after it
    (a header that grew past the lines ``usage`` prints once left ``set -euo pipefail``)."""
    proc = subprocess.run([str(ROOT / 'scripts' / script), '--help'], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert len(lines) > 3, proc.stdout
    shell = [line for line in lines if line.startswith(('set -', 'usage()', '#!'))]
    assert not shell, shell
