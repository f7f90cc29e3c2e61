"""The user's view: the real ``ros2`` command line against a running graph.

A free-running formation is started the way a user starts it,
``scripts/run.sh <scenario.yaml> --out DIR``, on a free domain; then the
stock ROS 2 Jazzy CLI (``ros2 topic``, ``ros2 node``, ``ros2 param``) is run
against it as separate processes with the run's environment: the domain id,
discovery on this machine and the nodes' Fast DDS profile.  It checks what
the README's topic table promises a user sees.  Skipped where ``ros2`` is not
on PATH (``.ci/run`` installs it into the project's venv).

No daemon is used (``--no-daemon`` on every verb that has it; ``topic hz``
never spawns one), so every call discovers the graph itself: lists are
retried with ``--spin-time`` until complete, echoes are given the type.
"""

import json
import math
import os
import pathlib
import re
import shutil
import signal
import subprocess
import time
from concurrent.futures import ThreadPoolExecutor

import pytest
import yaml

from scenarios import triangle_yaml
from test_processes import last_t, wait_for
from triflex_ros.domain import free_domain_id

ROS2 = shutil.which('ros2')
if ROS2 is None:
    pytest.skip('ros2 CLI not on PATH: source a Jazzy install, or .ci/run installs it',
                allow_module_level=True)

ROOT = pathlib.Path(__file__).resolve().parents[1]
pytestmark = [pytest.mark.processes, pytest.mark.timeout(180)]

#: Steps per wall second of the free-running simulator, Hz, and simulated time a step, s.
RATE_HZ, DT = 100.0, 0.01

# FREE_TRIANGLE of scenarios.py at 100 Hz (real time), and a monitor that
# never ends the run (max_time and hold_time of 1e6 s simulated).
SCENARIO = triangle_yaml(
    'cli', simulator={'mode': 'free', 'rate_hz': RATE_HZ, 'dt': DT, 'command_timeout': 0.5},
    monitor={'tolerance_angle_deg': 0.2, 'max_time': 1e6, 'hold_time': 1e6})

#: The README's topic table: name, type, header.frame_id (None: none documented).
TOPICS = {
    **{f'/agent{i}/range_bearing': ('sensor_msgs/msg/JointState', f'agent{i}') for i in (1, 2, 3)},
    **{f'/agent{i}/cmd_vel': ('geometry_msgs/msg/TwistStamped', f'agent{i}') for i in (1, 2, 3)},
    '/ground_truth': ('geometry_msgs/msg/PoseArray', 'world'),
    '/metrics': ('sensor_msgs/msg/JointState', 'world'),
    '/clock': ('rosgraph_msgs/msg/Clock', None),
    '/diagnostics': ('diagnostic_msgs/msg/DiagnosticArray', None),
}
#: Who each agent measures (the README: range_bearing of agent i).
NEIGHBOURS = {1: (2,), 2: (1, 3), 3: (2,)}
NODES = {'/simulator', '/agent1', '/agent2', '/agent3', '/monitor', '/recorder'}  # run.sh's
METRICS = ['e1', 'e2', 'd3', 'e3', 'angle_deg', 'speed']


class Run:
    """``scripts/run.sh`` in its own session, and the CLI on its domain."""

    def __init__(self, tmp_path):
        self.dir = tmp_path
        scenario = tmp_path / 'scenario.yaml'
        scenario.write_text(SCENARIO)
        self.out = tmp_path / 'run'
        self.domain = free_domain_id()
        env = dict(os.environ, ROS_DOMAIN_ID=str(self.domain),
                   ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        self.cli_env = dict(env, ROS_LOG_DIR=str(tmp_path / 'cli_log'))
        self.log_path = tmp_path / 'run.log'
        with open(self.log_path, 'w') as log:
            self.proc = subprocess.Popen(
                [str(ROOT / 'scripts' / 'run.sh'), str(scenario), '--out', str(self.out)],
                env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)

    def log(self, name='run'):
        path = self.log_path if name == 'run' else self.out / f'{name}.log'
        return path.read_text() if path.exists() else ''

    def ros2(self, *args, timeout=30.0):
        """Run ``ros2 ARGS`` to the end; stdout and stderr apart."""
        return subprocess.run([ROS2, *args], env=self.cli_env, capture_output=True, text=True,
                              timeout=timeout)

    def stop(self):
        """Ctrl-C on the script (SIGINT to its process group); its exit code."""
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGINT)
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        return self.proc.returncode


@pytest.fixture(scope='module')
def run(tmp_path_factory):
    r = Run(tmp_path_factory.mktemp('cli'))
    try:
        # Running once the monitor has written 2 s of simulated time.
        assert wait_for(lambda: last_t(r.out / 'metrics.csv') >= 2.0 or r.proc.poll() is not None,
                        60), r.log()
        assert r.proc.poll() is None, r.log()
        yield r
    finally:
        r.stop()
        r.ros2('daemon', 'stop', timeout=30)   # none should run; stop it if one does


def doc(result):
    """The first message of a ``ros2 topic echo`` as a dict (YAML up to ``---``)."""
    return yaml.safe_load(result.stdout.split('\n---', 1)[0])


def listed(run, *verb):
    """The lines of one listing verb, discovering for 2 s without the daemon."""
    result = run.ros2(*verb, '--no-daemon', '--spin-time', '2')
    assert result.returncode == 0, result.stderr
    return result.stdout.splitlines()


def test_topic_list_shows_every_topic_with_its_documented_type(run):
    types = {}

    def complete():
        for line in listed(run, 'topic', 'list', '-t'):
            name, _, kind = line.partition(' ')
            types[name] = kind.strip('[]')
        return all(name in types for name in TOPICS)

    assert wait_for(complete, 30, poll=0.0), types
    assert {name: types[name] for name in TOPICS} == {name: t for name, (t, _) in TOPICS.items()}


def test_node_list_shows_the_five_nodes_and_the_recorder(run):
    seen = set()

    def complete():
        seen.update(listed(run, 'node', 'list'))
        return NODES <= seen

    assert wait_for(complete, 30, poll=0.0), seen
    assert seen == NODES


def test_every_topic_echoes_once_with_its_type_and_frame(run):
    """One ``ros2 topic echo --once`` per topic of the README's table, all at
    once; each message has the documented frame and content."""
    with ThreadPoolExecutor(len(TOPICS)) as pool:
        results = dict(zip(TOPICS, pool.map(
            lambda name: run.ros2('topic', 'echo', '--once', '--no-daemon', name, TOPICS[name][0]),
            TOPICS)))
    msgs = {}
    for name, result in results.items():
        assert result.returncode == 0 and result.stdout.strip(), (name, result.stderr)
        msgs[name] = doc(result)
        frame = TOPICS[name][1]
        if frame is not None:
            assert msgs[name]['header']['frame_id'] == frame, (name, result.stdout)

    for i in (1, 2, 3):
        rb = msgs[f'/agent{i}/range_bearing']
        channels = [f'agent{j}/{q}' for j in NEIGHBOURS[i] for q in ('range_m', 'bearing_rad')]
        assert rb['name'] == channels, rb
        assert len(rb['position']) == len(rb['name'])
        assert all(r > 0 for r in rb['position'][0::2]), rb            # ranges, m
        assert all(abs(b) <= math.pi for b in rb['position'][1::2]), rb   # bearings, rad
        assert rb['velocity'] == [] and rb['effort'] == []
        cmd = msgs[f'/agent{i}/cmd_vel']['twist']
        assert all(math.isfinite(cmd['linear'][k]) for k in 'xy'), cmd
        assert cmd['linear']['z'] == 0.0 and cmd['angular'] == {'x': 0.0, 'y': 0.0, 'z': 0.0}

    poses = msgs['/ground_truth']['poses']
    assert len(poses) == 3 and all(p['position']['z'] == 0.0 for p in poses), poses
    metrics = msgs['/metrics']
    assert metrics['name'] == METRICS and len(metrics['position']) == len(METRICS), metrics
    clock = msgs['/clock']['clock']
    assert clock['sec'] * 1e9 + clock['nanosec'] > 0, clock           # simulated time runs
    status = msgs['/diagnostics']['status']             # from any node that reports there
    assert status and all(st['name'] in NODES and st['hardware_id'] == st['name'][1:]
                          for st in status), status
    assert all(st['values'] and all(set(kv) == {'key', 'value'} for kv in st['values'])
               for st in status), status


def sim_time(csv_path):
    """Simulated time of the newest whole row of the monitor's CSV, s (-1: none)."""
    try:
        with open(csv_path, 'rb') as fh:
            fh.seek(max(0, fh.seek(0, os.SEEK_END) - 4096))
            return float(fh.read().split(b'\n')[-2].split(b',')[0])
    except (OSError, IndexError, ValueError):
        return -1.0


def test_topic_hz_sees_the_free_running_rate(run, tmp_path):
    """``ros2 topic hz /agent1/cmd_vel`` until three reports after its first
    (one a wall second; its window holds every interval since its first
    message), then Ctrl-C.  Its rate over those three seconds, from the
    windows and rates it printed, is compared with the rate the graph stepped
    at meanwhile: the monitor's simulated time (dt = 10 ms a step) against
    the wall clock.  Agent 1 answers every measurement, one a step.

    Asserted: the CLI's rate is within 10 % of the graph's (sampled within
    20 ms of each report, over 3 s: < 2 %; the rest for an observer starved
    on a loaded machine), and within 70 to 102 Hz.  The simulator steps on a
    10 ms steady timer (rate_hz = 100) that skips the ticks it misses, so
    the rate cannot exceed 100 Hz but for the jitter of the first and last
    arrival (< 1 % over 3 s); CPU contention lowers it (85 to 97 Hz measured
    at load averages of 11 to 14 on this 2-core machine, 100.0 Hz idle).
    The band tells the free run from FREE_TRIANGLE's 400 Hz or lockstep."""
    out = tmp_path / 'hz.txt'
    csv_path = run.out / 'metrics.csv'
    with open(out, 'w') as fh:
        hz = subprocess.Popen([ROS2, 'topic', 'hz', '/agent1/cmd_vel'], env=run.cli_env,
                              stdout=fh, stderr=subprocess.STDOUT, start_new_session=True)
    marks = []                              # (reports printed, wall s, simulated s)
    try:
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and (not marks or marks[-1][0] < marks[0][0] + 3):
            n = out.read_text().count('average rate')
            if n and (not marks or n > marks[-1][0]):
                marks.append((n, time.monotonic(), sim_time(csv_path)))
            time.sleep(0.02)                # polling another process's output
    finally:
        hz.send_signal(signal.SIGINT)
        try:
            hz.wait(timeout=10)
        except subprocess.TimeoutExpired:
            hz.kill()
            hz.wait()
    text = out.read_text()
    assert marks and marks[-1][0] >= marks[0][0] + 3, text
    rates = [float(r) for r in re.findall(r'average rate: ([0-9.]+)', text)]
    windows = [int(w) for w in re.findall(r'window: (\d+)', text)]
    (i, wall_i, sim_i), (j, wall_j, sim_j) = marks[0], marks[-1]
    spans = [(w - 1) / r for w, r in zip(windows, rates)]         # s, the window's intervals
    cli_hz = (windows[j - 1] - windows[i - 1]) / (spans[j - 1] - spans[i - 1])
    graph_hz = (sim_j - sim_i) / DT / (wall_j - wall_i)
    print(f'ros2 topic hz /agent1/cmd_vel: reports {rates} Hz, windows {windows}; '
          f'{cli_hz:.2f} Hz over reports {i} to {j}, graph stepping at {graph_hz:.2f} Hz')
    assert cli_hz == pytest.approx(graph_hz, rel=0.1), text
    assert 70.0 <= cli_hz <= 102.0, text


def angle_deg(run):
    result = run.ros2('topic', 'echo', '--once', '--no-daemon', '/metrics', TOPICS['/metrics'][0])
    assert result.returncode == 0, result.stderr
    metrics = doc(result)
    return metrics['position'][metrics['name'].index('angle_deg')]


def test_param_set_changes_theta_live_and_refuses_out_of_range(run):
    """``ros2 param set /agent2 theta_deg 90`` is taken at once: ``param get``
    reads 90, agent 2 logs the change and the monitor's angle leaves the
    60 deg formation for 90 deg.  200 deg is refused with the reason (the
    parameter and its range, theta in (-180, 180) deg) and 90 stays."""
    assert wait_for(lambda: abs(angle_deg(run) - 60.0) < 2.0, 30, poll=0.0), 'no 60 deg formation'

    def param(*args):
        result = run.ros2('param', *args, '--no-daemon', '--timeout', '10')
        assert result.returncode == 0, result.stdout + result.stderr
        return result.stdout + result.stderr

    assert 'Set parameter successful' in param('set', '/agent2', 'theta_deg', '90')
    assert param('get', '/agent2', 'theta_deg').strip() == 'Double value is: 90.0'
    assert wait_for(lambda: 'parameters changed: theta_deg=90.0' in run.log('agent2'), 10)
    t0 = time.monotonic()
    assert wait_for(lambda: angle_deg(run) > 80.0, 30, poll=0.0), 'angle did not move towards 90'
    print(f'metrics angle above 80 deg {time.monotonic() - t0:.1f} s (wall) after the set')

    refused = param('set', '/agent2', 'theta_deg', '200')
    assert 'Setting parameter failed' in refused and 'theta_deg' in refused, refused
    assert re.search(r'-180\D+180', refused), refused                  # the allowed range
    assert param('get', '/agent2', 'theta_deg').strip() == 'Double value is: 90.0'
    print(f'refusal as the CLI prints it: {refused.strip()}')


def test_no_node_met_an_incompatible_reader_or_writer(run):
    """After the echoes, the rate and the parameter calls: no node logged an incompatible
    QoS.  The recorder's readers of the links exist before their publishers, as best
    effort in this free run (its ``link_qos``), and each CLI verb adapts to what is
    offered; a reliable reader of a best-effort link would never match (both ends log
    it: the agents' and the simulator's link event callbacks)."""
    for name in ('simulator', 'agent1', 'agent2', 'agent3', 'monitor', 'recorder'):
        assert 'incompatible' not in run.log(name), (name, run.log(name))


def test_ctrl_c_stops_the_run_cleanly(run):
    """Last: SIGINT to the script's process group, as Ctrl-C in its terminal
    does, ends it with 130 and the summary says it was interrupted; no node
    of the run is left."""
    pids = [int(line.split()[0]) for line in (run.out / 'pids').read_text().splitlines()]
    assert len(pids) == len(NODES)
    assert run.stop() == 130, run.log()
    assert 'interrupted: stopping every node' in run.log()
    summary = json.loads((run.out / 'summary.json').read_text())
    assert summary['interrupted'] and not summary['converged'], summary
    for pid in pids:
        assert not os.path.exists(f'/proc/{pid}') or \
            pathlib.Path(f'/proc/{pid}/stat').read_text().split(')')[-1].split()[0] == 'Z', pid
