"""``ros2 launch`` of triflex_bringup's launch files, with the real ros2 command line.

``formation.launch.py`` starts the graph ``scripts/run.sh`` starts: the short Fig. 4
scenario in lockstep gives the same CSV bytes as ``scripts/run.sh`` (the session's
``one_machine`` run), in a run folder with the same files; Ctrl-C on ``ros2 launch``
ends every node cleanly (status 0) with its final report in the bag.  ``node.launch.py``
starts one node per ``ros2 launch``, as on one robot each: the five of them give the same
CSV again.  Skipped where ``ros2 launch`` is missing (``.ci/run`` installs it).  The
rest of the suite stays launch-free.
"""

import importlib.util
import os
import shutil
import signal
import subprocess

import pytest

from test_processes import last_t, wait_for
from tools.paths import SCENARIOS
from triflex_ros.domain import free_domain_id
from triflex_sim.io import bag

ROS2 = shutil.which('ros2')
if ROS2 is None or importlib.util.find_spec('ros2launch') is None:
    pytest.skip('ros2 launch not here: source a Jazzy install, or .ci/run installs the CLI',
                allow_module_level=True)

pytestmark = [pytest.mark.processes, pytest.mark.timeout(240)]

#: The nodes of a default run (the recorder first).
NODES = ('recorder', 'simulator', 'agent1', 'agent2', 'agent3', 'monitor')


def launch(args, log, domain, **kwargs):
    """``ros2 launch triflex_bringup ARGS`` in a session of its own on ``domain``."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    return subprocess.Popen([ROS2, 'launch', 'triflex_bringup', *args], env=env, stdout=log,
                            stderr=subprocess.STDOUT, start_new_session=True, **kwargs)


def ended(proc, timeout):
    """Wait for ``proc``; kill its session if it outlives ``timeout`` seconds."""
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        raise


def formation_launch_matches(scenario, one_machine, tmp_path, out, *args):
    """``ros2 launch triflex_bringup formation.launch.py`` of the short Fig. 4 (``args``
    more) into ``out``: it must end with status 0, the CSV of ``scripts/run.sh`` and its
    summary line; its output is returned."""
    with open(tmp_path / 'launch.log', 'w+') as log:
        proc = launch(['formation.launch.py', f'scenario:={scenario}', f'out:={out}', *args],
                      log, free_domain_id())
        status = ended(proc, 120)
        log.seek(0)
        text = log.read()
    assert status == 0, text[-4000:]
    assert (out / 'metrics.csv').read_bytes() == one_machine, text[-4000:]
    assert '[triflex] summary of fig4_triangle: NOT converged by t = 10.00 s' in text, text
    return text


def test_the_formation_launch_writes_the_csv_of_run_sh_in_a_full_run_folder(
        scenario, one_machine, tmp_path):
    out = tmp_path / 'run'
    text = formation_launch_matches(scenario, one_machine, tmp_path, out)
    assert f'  CSV: {out / "metrics.csv"}' in text and f'  picture: {out / "formation.png"}' \
        in text, text[-4000:]
    for name in ('scenario.yaml', 'summary.json', 'formation.png', 'ros_log',
                 *(f'{n}.log' for n in NODES)):
        assert (out / name).exists(), name
    assert bag.is_bag(out / 'bag')
    assert {n.rsplit('/', 1)[-1] for n in bag.final_reports(out / 'bag')} == {
        'simulator', 'agent1', 'agent2', 'agent3'}
    assert 'warning' not in text.split('[triflex] summary of', 1)[1], text[-4000:]
    for node in NODES:
        assert f'[{node}-' in text and 'process has finished cleanly' in text, node
    assert text.count('process has finished cleanly') == len(NODES), text[-4000:]


def test_ctrl_c_on_ros2_launch_ends_every_node_cleanly_with_its_final_report(tmp_path):
    out = tmp_path / 'run'
    with open(tmp_path / 'launch.log', 'w+') as log:
        proc = launch(['formation.launch.py', 'scenario:=fig4_triangle', f'out:={out}'], log,
                      free_domain_id())
        try:
            assert wait_for(lambda: last_t(out / 'metrics.csv') >= 2.0
                            or proc.poll() is not None, 90)
            assert proc.poll() is None
            os.killpg(proc.pid, signal.SIGINT)       # Ctrl-C: the terminal's whole group
            ended(proc, 60)
        finally:
            log.seek(0)
            text = log.read()
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
    assert text.count('process has finished cleanly') == len(NODES), text[-4000:]
    assert 'process has died' not in text, text[-4000:]
    assert {n.rsplit('/', 1)[-1] for n in bag.final_reports(out / 'bag')} == {
        'simulator', 'agent1', 'agent2', 'agent3'}, text[-4000:]
    assert '(interrupted)' in text, text[-4000:]


def test_one_node_launch_per_robot_gives_the_csv_of_run_sh(scenario, one_machine, tmp_path):
    out = tmp_path / 'run'
    domain = free_domain_id()
    roles = (('role:=simulator',), ('role:=agent', 'id:=1'), ('role:=agent', 'id:=2'),
             ('role:=agent', 'id:=3'), ('role:=monitor', f'out:={out}'))
    procs, logs = [], []
    try:
        for n, role in enumerate(roles):
            logs.append(open(tmp_path / f'node{n}.log', 'w+'))
            procs.append(launch(['node.launch.py', f'scenario:={scenario}', *role], logs[-1],
                                domain))
        assert ended(procs[-1], 120) == 0          # the monitor ends the run
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGINT)
        for p in procs:
            ended(p, 30)
        texts = []
        for log in logs:
            log.seek(0)
            texts.append(log.read())
            log.close()
    assert (out / 'metrics.csv').read_bytes() == one_machine, texts[-1][-3000:]
    assert (out / 'scenario.yaml').read_text() == scenario.read_text()


def test_the_launch_files_refuse_a_bad_scenario_before_starting_anything(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text((SCENARIOS / 'fig4_triangle.yaml').read_text().replace('theta_deg', 'theta'))
    out = f'out:={tmp_path / "run"}'
    for args in (['formation.launch.py', out], ['node.launch.py', 'role:=monitor', out],
                 ['node.launch.py', 'role:=agent', 'id:=2']):
        with open(tmp_path / 'launch.log', 'w+') as log:
            proc = launch([*args, f'scenario:={bad}'], log, free_domain_id())
            status = ended(proc, 60)
            log.seek(0)
            text = log.read()
        assert status != 0, text
        assert "unknown parameter 'theta'" in text and 'nothing was started' in text, text
        assert 'process started' not in text, text
        assert not (tmp_path / 'run').exists()


def test_the_formation_launch_in_one_process_writes_the_same_csv_and_bag(
        scenario, one_machine, tmp_path):
    out = tmp_path / 'run'
    text = formation_launch_matches(scenario, one_machine, tmp_path, out, 'one_process:=true')
    assert text.count('process started') == 1 and '[formation-' in text, text[-4000:]
    assert text.count('process has finished cleanly') == 1, text[-4000:]
    for node in NODES:
        assert (out / f'{node}.log').stat().st_size > 0, node
    assert {n.rsplit('/', 1)[-1] for n in bag.final_reports(out / 'bag')} == {
        'simulator', 'agent1', 'agent2', 'agent3'}
    assert 'warning' not in text.split('[triflex] summary of', 1)[1], text[-4000:]
