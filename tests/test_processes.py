"""Process faults and isolation, with the real executables as separate
processes on a free domain: killing and restarting an agent, killing and
restarting the monitor, and Ctrl-C on scripts/run.sh (DDS traffic kept on
this machine: test_isolation.py)."""

import json
import os
import pathlib
import signal
import subprocess
import time

import numpy as np
import pytest

from scenarios import FREE_TRIANGLE
from triflex_bringup import processes as launch
from tools.paths import ROOT
from triflex_core.metrics import COLUMNS

pytestmark = [pytest.mark.processes, pytest.mark.timeout(180)]


def wait_for(predicate, timeout_sec, poll=0.05):
    deadline = time.monotonic() + timeout_sec
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(poll)        # polling another process's files: nothing to spin here
    return predicate()


def csv_rows(path):
    """Rows of a CSV being written: complete lines only."""
    try:
        text = pathlib.Path(path).read_text()
    except FileNotFoundError:
        return []
    lines = text.split('\n')
    return [line.split(',') for line in lines[1:-1]]   # the last piece is '' or a partial line


def last_t(path):
    rows = csv_rows(path)
    return float(rows[-1][0]) if rows else -1.0


class Graph(launch.Graph):
    """The nodes of one formation as processes (the launcher's Graph) in a
    test's folder: the scenario written from ``yaml_text`` to
    ``scenario.yaml``, each process's log beside it (``<name>.log``, then
    ``<name>-<n>.log`` for its n-th start), the monitor's output in ``run``.
    """

    def __init__(self, tmp_path, yaml_text):
        self.dir = tmp_path
        self.yaml = tmp_path / 'scenario.yaml'
        self.yaml.write_text(yaml_text)
        super().__init__(self.yaml, tmp_path, out=tmp_path / 'run',
                         ros_log_dir=tmp_path / 'ros_log', grace=10.0)

    def log(self, name, n=1):
        """The log of the n-th start of ``name`` (default: the first)."""
        return super().log(name, n)


@pytest.fixture
def graph(tmp_path):
    g = Graph(tmp_path, FREE_TRIANGLE)
    try:
        yield g
    finally:
        g.close()


def agent_track(rows, agent):
    a = np.array([[float(r[0]), float(r[1 + 2 * (agent - 1)]), float(r[2 + 2 * (agent - 1)])]
                  for r in rows])
    return a[:, 0], a[:, 1:]


def test_killed_agent_is_held_still_and_the_formation_recovers_after_restart(graph):
    """Free-running at 400 Hz (4x real time).  Agent 2's process is killed
    (SIGKILL) at t ~ 5 s: after command_timeout = 0.5 s the simulator holds
    it still; a new agent 2 process started ~10 s later takes over and the
    triangle forms (60 deg within 0.2 deg, errors within 1 cm)."""
    csv_path = graph.out / 'metrics.csv'
    graph.start_all()
    assert wait_for(lambda: last_t(csv_path) >= 5.0, 60), graph.log('simulator')
    graph.kill('agent2')
    t_kill = last_t(csv_path)
    assert wait_for(lambda: last_t(csv_path) >= t_kill + 10.0, 30)
    t_restart = last_t(csv_path)
    graph.start('agent2')
    assert wait_for(lambda: graph.procs['monitor'].poll() is not None, 90), \
        'no convergence after restart'
    assert graph.procs['monitor'].returncode == 0
    summary = json.loads((graph.out / 'summary.json').read_text())
    assert summary['converged'], summary
    assert summary['final']['angle_deg'] == pytest.approx(60.0, abs=0.2)
    assert summary['settling_time'] > t_restart
    t, p2 = agent_track(csv_rows(csv_path), 2)
    held = (t > t_kill + 1.0) & (t < t_restart)
    assert held.sum() > 100
    assert np.max(np.abs(p2[held] - p2[held][0])) < 1e-12      # agent 2 did not move
    print(f'agent 2 killed at t = {t_kill:.2f} s, restarted at t = {t_restart:.2f} s, in band '
          f'from t = {summary["settling_time"]:.2f} s '
          f'(recovery {summary["settling_time"] - t_restart:.2f} s); '
          f'final e1 {summary["final"]["e1"]:+.5f} m e2 {summary["final"]["e2"]:+.5f} m '
          f'angle {summary["final"]["angle_deg"]:+.4f} deg')
    assert 'treated as stopped' in graph.log('simulator')
    assert 'speaks again' in graph.log('simulator')


def test_killed_monitor_leaves_a_whole_csv_and_its_successor_writes_a_new_file(graph):
    csv_path = graph.out / 'metrics.csv'
    graph.start_all()
    assert wait_for(lambda: last_t(csv_path) >= 3.0, 60)
    graph.kill('monitor')
    text = csv_path.read_text()
    assert text.endswith('\n'), 'last row cut'
    lines = text.splitlines()
    assert tuple(lines[0].split(',')) == COLUMNS
    rows = [line.split(',') for line in lines[1:]]
    assert len(rows) > 100 and all(len(r) == len(COLUMNS) for r in rows)
    t = np.array([float(r[0]) for r in rows])
    assert np.all(np.diff(t) > 0)
    graph.start('monitor')
    second = graph.out / 'metrics-1.csv'
    assert wait_for(lambda: len(csv_rows(second)) > 50, 30), graph.log('monitor', 2)
    assert csv_path.read_text() == text                          # the first file is untouched
    assert float(csv_rows(second)[0][0]) > t[-1]                  # the new file continues the run


def test_ctrl_c_on_the_script_stops_everything_and_closes_the_csv(tmp_path):
    """Ctrl-C in a terminal sends SIGINT to the script's whole process group;
    every node stops, none is left behind, the CSV ends with a whole row and
    the summary says the run was interrupted.  While it runs, its nodes are
    on the domain the script printed, with discovery kept on this machine."""
    out = tmp_path / 'run'
    env = dict(os.environ)
    env.pop('ROS_DOMAIN_ID', None)
    proc = subprocess.Popen([str(ROOT / 'scripts' / 'run.sh'), 'fig3_travelling',
                             '--out', str(out)],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    try:
        assert wait_for(lambda: len(csv_rows(out / 'metrics.csv')) > 200, 90)
        pids = {line.split()[1]: int(line.split()[0])
                for line in (out / 'pids').read_text().splitlines()}
        environ = dict(kv.split('=', 1) for kv in
                       pathlib.Path(f'/proc/{pids["agent2"]}/environ').read_text().split('\0')
                       if '=' in kv)
        assert environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
        domain = environ['ROS_DOMAIN_ID']
        os.killpg(proc.pid, signal.SIGINT)
        stdout, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, stdout
    assert f'ROS_DOMAIN_ID={domain}' in stdout
    for name, pid in pids.items():
        assert not os.path.exists(f'/proc/{pid}') or \
            pathlib.Path(f'/proc/{pid}/stat').read_text().split(')')[-1].split()[0] == 'Z', name
    text = (out / 'metrics.csv').read_text()
    assert text.endswith('\n')
    assert all(len(line.split(',')) == len(COLUMNS) for line in text.splitlines())
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['interrupted'] and not summary['converged']
    assert summary['samples'] == len(text.splitlines()) - 1
