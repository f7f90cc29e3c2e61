"""Every input of ``scripts/run.sh`` checked before anything starts, and one run per folder.

As a user runs it (``scripts/run.sh``, real processes): each mistake of docs/inputs.md (a
misspelt parameter, a file that is not YAML, ``ROS_DOMAIN_ID=abc`` and ``999``, a ``--out``
folder that holds a run) and the other refused inputs give one line each on stderr, exit
status 2, and nothing started: no run folder, no ``pids``, no process left, in a few
seconds.  A folder that held a run is left as it was.  Then the checks themselves (pure),
and the monitor's summary naming every CSV of its run (in-process nodes).
"""

import json
import os
import pathlib
import subprocess
import time
import uuid

import pytest

from tools import paths
from triflex_bringup import run

ROOT = pathlib.Path(__file__).resolve().parents[1]
pytestmark = [pytest.mark.processes, pytest.mark.timeout(180)]
#: Wall seconds a refused run may take, the environment's set-up (scripts/lib/env.sh,
#: which may rebuild ros_ws) included; a run that started nodes takes seconds more.
QUICK = 60.0


def processes_with(mark):
    """Pids of the processes whose environment holds ``mark``."""
    found = []
    for pid in os.listdir('/proc'):
        if pid.isdigit():
            try:
                with open(f'/proc/{pid}/environ', 'rb') as fh:
                    if mark.encode() in fh.read():
                        found.append(int(pid))
            except OSError:
                continue
    return found


def refused(args, tmp_path, **env):
    """Run ``scripts/run.sh args`` with ``env``; assert it refused before starting anything.

    Returns its stderr lines.
    """
    mark = f'TRIFLEX_TEST_MARK={uuid.uuid4().hex}'
    environ = dict(os.environ, **env)
    environ['TRIFLEX_TEST_MARK'] = mark.split('=', 1)[1]
    runs_before = set(os.listdir(paths.RUNS)) if paths.RUNS.is_dir() else set()
    t0 = time.monotonic()
    proc = subprocess.run([str(ROOT / 'scripts' / 'run.sh'), *args], env=environ, cwd=tmp_path,
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, timeout=120)
    took = time.monotonic() - t0
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert took < QUICK, took
    assert 'run folder' not in proc.stdout and 'summary' not in proc.stdout, proc.stdout
    assert not processes_with(mark), 'a process of the refused run is running'
    mine = [n for n in set(os.listdir(paths.RUNS)) - runs_before
            if n.endswith(f'-{proc.pid}')] if paths.RUNS.is_dir() else []
    assert mine == [], 'a run folder was made'
    lines = proc.stderr.splitlines()
    assert lines, proc.stdout
    print(f'{" ".join(args)} refused in {took:.2f} s: {lines[0]}')
    return lines


def scenario_file(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_a_misspelt_parameter_is_one_line_and_nothing_starts(tmp_path):
    text = (paths.SCENARIOS / 'fig4_triangle.yaml').read_text().replace(
        'theta_deg: 60.0', 'theta_degs: 90.0')
    f = scenario_file(tmp_path, 'typo.yaml', text)
    line = text.splitlines().index('    theta_degs: 90.0') + 1
    out = tmp_path / 'out'
    lines = refused(['typo.yaml', '--out', str(out)], tmp_path)
    assert lines == [
        f"typo.yaml:{line}: agent2: unknown parameter 'theta_degs' (did you mean 'theta_deg'?): "
        'agent2 does not read it',
        '[triflex] error: 1 problem in the scenario typo.yaml; nothing was started '
        '(scripts/check.sh FILE checks a file)'], lines
    assert not out.exists() and f.read_text() == text


def test_an_unstable_shape_is_refused_and_runs_only_when_allowed_marked_in_the_summary(
        tmp_path):
    text = (paths.SCENARIOS / 'fig4_triangle.yaml').read_text().replace(
        'c: 1.0', 'c: -1.0').replace('max_time: 300.0', 'max_time: 2.0')
    scenario_file(tmp_path, 'unstable.yaml', text)
    line = text.splitlines().index('    c: -1.0') + 1
    lines = refused(['unstable.yaml', '--out', str(tmp_path / 'refused')], tmp_path)
    assert lines[0].startswith(f'unstable.yaml:{line}: agent2: the desired shape is not '
                               'locally exponentially stable: eigenvalue +0.0789 1/s'), lines
    check = subprocess.run([str(ROOT / 'scripts' / 'check.sh'), 'unstable.yaml',
                            'fig4_triangle'], cwd=tmp_path, capture_output=True, text=True,
                           timeout=120)
    assert check.returncode == 2 and check.stderr.startswith(f'unstable.yaml:{line}: agent2:')
    assert 'fig4_triangle: ok; shape: locally exponentially stable: slowest rate 0.075 1/s' \
        in check.stdout, check.stdout
    env = dict(os.environ)
    env.pop('ROS_DOMAIN_ID', None)
    out = tmp_path / 'allowed'
    proc = subprocess.run([str(ROOT / 'scripts' / 'run.sh'), 'unstable.yaml', '--out', str(out),
                           '--no-bag', '--allow-unstable', '--timeout', '60'], cwd=tmp_path,
                          env=env, capture_output=True, text=True, timeout=90)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    mark = 'NOT STABLE, run anyway (--allow-unstable): not locally exponentially stable'
    assert f'  shape: {mark}' in proc.stdout, proc.stdout[-2000:]
    assert 'running it anyway (--allow-unstable)' in proc.stderr
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['shape_check'].startswith(mark) and summary['samples'] == 201


def test_a_file_that_is_not_yaml_is_one_line_with_its_line(tmp_path):
    scenario_file(tmp_path, 'broken.yaml', '/**:\n  ros__parameters:\n    d1: [30.0, \n')
    lines = refused(['broken.yaml', '--out', str(tmp_path / 'out')], tmp_path)
    assert len(lines) == 2 and lines[0].startswith('broken.yaml:4: file: not YAML: '), lines
    assert not (tmp_path / 'out').exists()


@pytest.mark.parametrize('domain', ['abc', '999', '233', '-1', '0x10', '1.5'])
def test_a_domain_id_the_rmw_refuses_is_one_line(tmp_path, domain):
    lines = refused(['flexible'], tmp_path, ROS_DOMAIN_ID=domain)
    assert lines == [
        f"[triflex] error: ROS_DOMAIN_ID must be a whole number from 0 to 232, got '{domain}': "
        'Fast DDS puts domain d on UDP ports 7400 + 250 d and up, which must stay below 65536 '
        '(unset, a free domain is chosen)'], lines


@pytest.mark.parametrize('variable, value, words', [
    ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'localhost', 'must be one of SUBNET, LOCALHOST, OFF, '
                                                   "SYSTEM_DEFAULT (or unset), got 'localhost'"),
    ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'OFF', 'OFF turns discovery off'),
    ('RMW_IMPLEMENTATION', 'rmw_nosuch_cpp', "'rmw_nosuch_cpp' is not installed here; "
                                             'available: rmw_fastrtps_cpp'),
])
def test_a_ros_variable_out_of_its_values_is_one_line(tmp_path, variable, value, words):
    (line,) = refused(['flexible'], tmp_path, **{variable: value})
    assert line.startswith(f'[triflex] error: {variable}') and words in line, line


@pytest.mark.parametrize('args, words', [
    (['flexible', '--timeout', '0'], "argument --timeout: takes a positive number of seconds, "
                                     "got '0'"),
    (['flexible', '--timeout', 'inf'], 'takes a positive number of seconds'),
    (['flexible', '--timeout'], 'argument --timeout: expected one argument'),
    (['flexible', '--tiemout', '5'], 'unrecognized arguments: --tiemout 5'),
    (['flexible', 'fig4_triangle'], 'unrecognized arguments: fig4_triangle'),
    (['no_such_scenario'], "no scenario 'no_such_scenario' (neither a file nor one of: "
                           'bias_drift, chain5, chain5_unstable, fig2_collinear'),
])
def test_a_bad_option_is_one_line(tmp_path, args, words):
    (line,) = refused(args, tmp_path)
    assert line.startswith('[triflex] error: ') and words in line, line


def test_an_out_folder_that_cannot_be_made_is_one_line(tmp_path):
    (tmp_path / 'a_file').write_text('x')
    (line,) = refused(['flexible', '--out', str(tmp_path / 'a_file' / 'run')], tmp_path)
    assert line == f'[triflex] error: --out {tmp_path / "a_file" / "run"} cannot be made: ' \
                   f'{tmp_path / "a_file"} is a file'
    (line,) = refused(['flexible', '--out', str(tmp_path / 'a_file')], tmp_path)
    assert line == f'[triflex] error: --out {tmp_path / "a_file"} is a file, not a folder'


def test_every_problem_at_once(tmp_path):
    """Several mistakes: each its line, all before anything starts."""
    text = ('/**/agent2:\n  ros__parameters:\n    thetadeg: 90.0\n'
            '/**/monitor:\n  ros__parameters:\n    d1: -3.0\n')
    scenario_file(tmp_path, 'two.yaml', text)
    lines = refused(['two.yaml'], tmp_path, ROS_DOMAIN_ID='abc')
    assert [line.split(':')[0] for line in lines] == [
        '[triflex] error', 'two.yaml', 'two.yaml', '[triflex] error'], lines
    assert lines[-1].startswith('[triflex] error: 2 problems in the scenario two.yaml')


@pytest.mark.timeout(240)
def test_a_folder_holding_a_run_is_refused_and_left_as_it_was(tmp_path):
    """A second run into the same --out folder used to add metrics-1.csv and overwrite the
    summary, the picture, the scenario and the logs: now it is refused."""
    out = tmp_path / 'run'
    env = dict(os.environ)
    env.pop('ROS_DOMAIN_ID', None)
    proc = subprocess.run([str(ROOT / 'scripts' / 'run.sh'), 'flexible', '--out', str(out),
                           '--timeout', '90'], env=env, stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT, text=True, timeout=150)
    assert proc.returncode == 0, proc.stdout
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['csv'] == str(out / 'metrics.csv')
    assert summary['csv_files'] == [str(out / 'metrics.csv')]
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    assert {'summary.json', 'metrics.csv', 'scenario.yaml', 'pids', 'formation.png'} <= set(before)
    (line,) = refused(['fig4_triangle', '--out', str(out)], tmp_path, **env)
    assert line.startswith(f'[triflex] error: --out {out} holds a run already (summary.json, '
                           'metrics.csv, scenario.yaml, pids, ...): a run folder holds one run')
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before


# -- the checks themselves (pure) ---------------------------------------------------------

@pytest.mark.pure
@pytest.mark.parametrize('marker', ['summary.json', 'metrics.csv', 'metrics-3.csv', 'pids',
                                    'scenario.yaml', 'formation.png', 'agent2.log', 'ros_log'])
def test_any_file_of_a_run_marks_a_folder_as_taken(tmp_path, marker):
    assert run.run_folder_problem(tmp_path) is None            # empty: fine
    (tmp_path / 'notes.txt').write_text('mine')
    assert run.run_folder_problem(tmp_path) is None            # unrelated files: fine
    (tmp_path / marker).mkdir() if marker == 'ros_log' else (tmp_path / marker).write_text('')
    assert f'holds a run already ({marker})' in run.run_folder_problem(tmp_path)
    assert run.run_folder_problem(tmp_path / 'new' / 'deeper') is None


@pytest.mark.pure
def test_the_default_folder_is_always_a_new_one(tmp_path):
    first = run.make_run_folder(tmp_path / 'flexible-1', given=False)
    second = run.make_run_folder(tmp_path / 'flexible-1', given=False)
    assert first == tmp_path / 'flexible-1' and second == tmp_path / 'flexible-1-2'


@pytest.mark.pure
@pytest.mark.parametrize('domain, ok, note', [
    ('', True, False), ('0', True, False), ('101', True, False), ('102', True, True),
    ('232', True, True), ('233', False, False), ('007', False, False), (' 5', False, False),
    ('²', False, False), ('+5', False, False)])
def test_domain_ids_from_0_to_232_and_a_note_above_101(domain, ok, note):
    errors, notes = run.environment_problems({'ROS_DOMAIN_ID': domain})
    assert (errors == []) == ok and bool(notes) == note, (errors, notes)
    if note:
        port = 7400 + 250 * int(domain)
        assert f'its ports (from {port}) are in the ephemeral range' in notes[0]
    assert 7400 + 250 * 232 + 11 + 2 * 62 < 65536 <= 7400 + 250 * 233    # the ports, as said


@pytest.mark.pure
def test_the_rmw_implementations_of_this_environment():
    have = run.available_rmw()
    assert have is not None and 'rmw_fastrtps_cpp' in have, have
    ours = {**os.environ, 'RMW_IMPLEMENTATION': 'rmw_fastrtps_cpp'}
    assert run.environment_problems(ours)[0] == []
    assert run.available_rmw({}) is None         # nothing to look in: not refused
    assert run.environment_problems({'RMW_IMPLEMENTATION': 'rmw_x'}) == ([], [])


@pytest.mark.graph
def test_the_summary_names_every_csv_of_its_run(ros_context, tmp_path):
    """A monitor restarted in one run folder writes metrics-1.csv; its summary names that
    file as its own and lists both (in-process: two monitors in turn, one sample each)."""
    import rclpy
    from geometry_msgs.msg import Pose, PoseArray
    from rclpy.parameter import Parameter

    from triflex_ros.interface import GROUND_TRUTH, TRUTH_QOS
    from triflex_ros.runner import make_executor
    from triflex_sim.nodes.monitor_node import MonitorNode

    pub_node = rclpy.create_node('truth', context=ros_context)
    pub = pub_node.create_publisher(PoseArray, GROUND_TRUTH, TRUTH_QOS)
    summaries = []
    for n in range(2):
        monitor = MonitorNode(context=ros_context, parameter_overrides=[
            Parameter('output_dir', value=str(tmp_path)), Parameter('max_time', value=0.0)])
        executor = make_executor(ros_context)
        executor.add_node(monitor)
        executor.add_node(pub_node)
        msg = PoseArray()
        msg.poses = [Pose() for _ in range(3)]
        for i, (x, y) in enumerate([(-20.0, 10.0), (0.0, 0.0), (5.0, 12.0)]):
            msg.poses[i].position.x, msg.poses[i].position.y = x, y
        deadline = time.monotonic() + 30
        k = 1
        while not monitor.done.done() and time.monotonic() < deadline:
            if pub.get_subscription_count():
                msg.header.stamp.nanosec = k * 10_000_000
                k += 1
                pub.publish(msg)
            executor.spin_once(timeout_sec=0.05)
        assert monitor.done.done(), 'the monitor never ended'
        summaries.append(json.loads((tmp_path / 'summary.json').read_text()))
        executor.shutdown(timeout_sec=1.0)
        monitor.destroy_node()
    pub_node.destroy_node()
    first, second = summaries
    assert first['csv'] == str(tmp_path / 'metrics.csv')
    assert first['csv_files'] == [str(tmp_path / 'metrics.csv')]
    assert second['csv'] == str(tmp_path / 'metrics-1.csv')
    assert second['csv_files'] == [str(tmp_path / 'metrics.csv'), str(tmp_path / 'metrics-1.csv')]
