"""``scripts/run.sh --one-process``: every node of a run in one process, on one executor.

The same scenario as the host tests (Fig. 4, ``max_time`` 10 s, lockstep: conftest's
``scenario``), run by ``scripts/run.sh`` as one process, must write the bytes of the
five-process run (conftest's ``one_machine``); with the recorder, its bag must hold every
message the run sent (the run's own bag check says nothing is missing); each node still
logs to its own file, and the pids file lists the one process.
"""

import json
import os
import subprocess

import pytest

from conftest import ROOT

pytestmark = [pytest.mark.processes, pytest.mark.timeout(120)]


def run_one_process(scenario, out, *options):
    env = dict(os.environ)
    env.pop('ROS_DOMAIN_ID', None)
    proc = subprocess.run([str(ROOT / 'scripts' / 'run.sh'), str(scenario), '--one-process',
                           '--out', str(out), '--timeout', '90', *options], env=env,
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                          timeout=110)
    assert proc.returncode == 0, proc.stdout[-3000:]
    return proc.stdout


def test_one_process_writes_the_csv_of_five_processes(scenario, one_machine, tmp_path):
    out = tmp_path / 'run'
    said = run_one_process(scenario, out, '--no-bag')
    assert (out / 'metrics.csv').read_bytes() == one_machine
    assert [line.split()[1] for line in (out / 'pids').read_text().splitlines()] == \
        ['formation']
    for role in ('simulator', 'agent1', 'agent2', 'agent3', 'monitor'):
        assert f'[{role}]' in (out / f'{role}.log').read_text(), role
    assert 'summary of fig4_short: NOT converged' in said or 'summary of' in said
    assert f'picture: {out / "formation.png"}' in said


def test_one_process_with_the_recorder_has_every_message_in_the_bag(scenario, tmp_path):
    out = tmp_path / 'run'
    said = run_one_process(scenario, out)
    assert f'bag: {out / "bag"} (' in said, said[-2000:]
    assert 'the bag lacks' not in said and 'no final report' not in said, said[-2000:]
    summary = json.loads((out / 'summary.json').read_text())
    from rosbags.rosbag2 import Reader
    with Reader(out / 'bag') as bag:
        counts = {c.topic: c.msgcount for c in bag.connections}
    assert counts['/metrics'] == summary['samples'] == 1001     # every sample the monitor used
    steps = counts['/ground_truth']             # what the simulator published, a step more
    assert 1001 <= steps <= 1003, counts        # than the monitor's last at most
    assert all(counts[f'/agent{i}/range_bearing'] == steps for i in (1, 2, 3)), counts
    assert all(steps - 1 <= counts[f'/agent{i}/cmd_vel'] <= steps for i in (1, 2, 3)), counts
