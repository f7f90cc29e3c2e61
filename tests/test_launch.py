"""The launcher (triflex_bringup/processes.py) with real processes: the five nodes
started and found on their domain, an early death caught with its reason,
stop() with SIGTERM then SIGKILL leaving nothing running, and the user's
run command from another working directory."""

import os
import signal
import subprocess
import sys
import time

import pytest
import yaml

from test_processes import wait_for
from tools import paths as source
from triflex_bringup import paths, processes as launch

pytestmark = [pytest.mark.processes, pytest.mark.timeout(120)]

#: The free-running simulator at 5 Hz with dt = 0.01 s (0.05x real time):
#: the flexible formation settles after 5.7 s of simulated time, about
#: 2 min of wall time, so every node is still running while a test looks.
SLOW = {'simulator': {'mode': 'free', 'rate_hz': 5.0}, 'monitor': {'max_time': 1000.0}}
#: Wall seconds between SIGTERM and SIGKILL where every node must stop by
#: itself (they take about 0.5 s; more on a loaded machine).
PATIENT = 20.0

#: Ignores SIGTERM, then says so and waits (a process only SIGKILL stops).
STUBBORN = ('import signal, time\n'
            'signal.signal(signal.SIGTERM, signal.SIG_IGN)\n'
            'print("ignoring SIGTERM", flush=True)\n'
            'time.sleep(60)\n')


def running(pid):
    """Whether ``pid`` is a live process (a zombie is not)."""
    try:
        with open(f'/proc/{pid}/stat') as fh:
            return fh.read().rsplit(')', 1)[1].split()[0] != 'Z'
    except OSError:
        return False


def built(graph, role):
    """Whether the latest ``role`` node logged the end of its constructor
    (``<node> up``).  Seen on the graph is not yet built: a SIGTERM while the
    constructor runs ends the process with an RCLError (status 1)."""
    up = f'agent {role[5:]} up' if role.startswith('agent') else f'{role} up'
    return up in graph.log(role)


def flexible_with(tmp_path, **sections):
    """The flexible scenario with ``{node: {parameter: value}}`` changed,
    written to ``tmp_path/<name>.yaml``."""
    data = yaml.safe_load((source.SCENARIOS / 'flexible.yaml').read_text())
    for node, params in sections.items():
        data.setdefault(f'/**/{node}', {'ros__parameters': {}})['ros__parameters'].update(params)
    path = tmp_path / 'changed.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.pure
def test_paths_and_command_lines(tmp_path):
    assert (source.ROOT / 'scripts' / 'run.sh').is_file()
    assert (source.SCENARIOS / 'flexible.yaml').is_file()
    install = source.WORKSPACE / 'install'
    assert paths.executable('agent3') == \
        install / 'triflex_agents' / 'lib' / 'triflex_agents' / 'agent'
    assert paths.executable('monitor') == \
        install / 'triflex_sim' / 'lib' / 'triflex_sim' / 'monitor'
    assert paths.command('run') == install / 'triflex_bringup' / 'lib' / 'triflex_bringup' / 'run'
    with pytest.raises(ValueError, match='agentx'):
        paths.executable('agentx')
    argv = launch.node_command('agent2', ['s.yaml', 'o.yaml'])
    assert argv == [str(paths.executable('agent')), '--ros-args', '-r', '__node:=agent2',
                    '--params-file', 's.yaml', '--params-file', 'o.yaml',
                    '-p', 'agent_id:=2', '-p', 'use_sim_time:=true']
    assert launch.node_command('monitor', 's.yaml', '/o')[-4:] == \
        ['-p', 'use_sim_time:=true', '-p', 'output_dir:=/o']
    assert launch.node_command('agent2', 's.yaml', sim_time=False)[-2:] == \
        ['-p', 'use_sim_time:=false']               # robots without the simulator
    assert launch.node_command('simulator', source.SCENARIOS / 'x.yaml')[-2:] == \
        ['--params-file', str(source.SCENARIOS / 'x.yaml')]
    with pytest.raises(ValueError, match='agent<i>'):
        launch.node_command('agent', 's.yaml')
    # an agent gets the simulator's link QoS: its mode's, or its link_qos (a later file wins)
    fig4 = source.SCENARIOS / 'fig4_triangle.yaml'
    free = launch.write_overrides(tmp_path / 'free.yaml', 'simulator', {'mode': 'free'})
    pinned = launch.write_overrides(tmp_path / 'pin.yaml', 'simulator', {'link_qos': 'reliable'})
    for files, kind in (([fig4], 'reliable'), ([fig4, free], 'sensor_data'),
                        ([fig4, free, pinned], 'reliable')):
        assert launch.node_command('agent1', files)[-2:] == ['-p', f'link_qos:={kind}'], files
        assert launch.node_command('recorder', files)[-2:] == ['-p', f'link_qos:={kind}']
        assert launch.link_qos(files) == kind
    written = launch.write_overrides(tmp_path / 'o.yaml', 'agent2',
                                     {'theta_deg': 90.0, 'w': [1.0, 2.0]})
    assert yaml.safe_load(written.read_text()) == \
        {'/**/agent2': {'ros__parameters': {'theta_deg': 90.0, 'w': [1.0, 2.0]}}}
    assert launch.environment(7, '/l', base={}) == {'ROS_DOMAIN_ID': '7', 'ROS_LOG_DIR': '/l'}
    assert 1 <= int(launch.environment(base={})['ROS_DOMAIN_ID']) <= 100


def test_a_process_the_stop_has_to_kill_is_named_and_the_run_warns_of_it(tmp_path, capsys):
    """A process that ignores SIGTERM is killed after the grace period; the graph names it
    (``killed``) and the run's report warns that what it had left is lost."""
    from triflex_bringup import run
    with launch.Graph(source.SCENARIOS / 'fig4_triangle.yaml', tmp_path, grace=0.3) as graph:
        graph.spawn('stubborn', [sys.executable, '-c', 'import signal, time; signal.signal('
                                 'signal.SIGTERM, signal.SIG_IGN); print("up", flush=True); '
                                 'time.sleep(60)'])
        graph.spawn('willing', [sys.executable, '-c', 'import time; print("up", flush=True); '
                                'time.sleep(60)'])
        assert wait_for(lambda: graph.log('stubborn') and graph.log('willing'), 10.0)
        graph.stop()
        assert graph.killed == {'stubborn'}, graph.returncodes()
        run._say_killed(graph)
    said = capsys.readouterr().err
    assert said.count('warning: ') == 1 and ('stubborn did not end within 0.3 s of SIGTERM and '
                                             'was killed') in said, said


def test_a_waiting_simulator_names_who_is_missing_and_since_when(tmp_path):
    """With agents 1 and 2 up and neither agent 3 nor the monitor, the simulator's log says
    every ``waiting_report`` s (here 1 s; 5 s by default) who the start still waits for, by
    name, with the time waited."""
    with launch.Graph(source.SCENARIOS / 'fig4_triangle.yaml', tmp_path,
                      params={'simulator': {'waiting_report': 1.0}}) as graph:
        for role in ('simulator', 'agent1', 'agent2'):
            graph.start(role)
        line = 'still waiting after '
        assert wait_for(lambda: graph.log('simulator').count(line) >= 2, 30.0), \
            graph.log('simulator')
        said = [s.split(line, 1)[1] for s in graph.log('simulator').splitlines() if line in s]
        waited = [int(s.split(' s for ', 1)[0]) for s in said]      # whole seconds
        assert waited[0] >= 1 and waited[1] - waited[0] >= 1, said
        assert said[1].endswith('for agent3 (no reader of its range_bearing, no writer of '
                                'its cmd_vel); the monitor (not reading ground_truth)'), said
        assert 'agent1' not in said[1] and 'agent2' not in said[1], said


def test_a_silent_agent_is_named_and_the_start_limit_ends_the_simulator_with_status_4(
        tmp_path):
    """Agent 3 is stopped (SIGSTOP) as it starts, before it can join: it never appears,
    as an agent whose connection carries nothing.  The simulator names it (and the
    monitor, not started) every second; after its ``start_timeout`` of 3 s it says so, names
    them again, and ends with exit status 4 without a step.  A monitor with no simulator
    ends by its own start limit, status 4, saying no simulator publishes ground truth."""
    params = {'simulator': {'waiting_report': 1.0, 'start_timeout': 3.0},
              'monitor': {'start_timeout': 1.5}}
    with launch.Graph(source.SCENARIOS / 'fig4_triangle.yaml', tmp_path,
                      params=params) as graph:
        for role in ('simulator', 'agent1', 'agent2', 'agent3'):
            graph.start(role)
        graph.procs['agent3'].send_signal(signal.SIGSTOP)     # before its Python is up
        try:
            assert graph.wait('simulator', 60) == 4, graph.log('simulator')
        finally:
            graph.procs['agent3'].send_signal(signal.SIGCONT)
        log = graph.log('simulator')
        assert 'still waiting after ' in log, log
        error = [line for line in log.splitlines() if 'start_timeout of 3 s passed' in line]
        assert len(error) == 1, log
        assert error[0].endswith('no step was made; still missing agent3 (no reader of its '
                                 'range_bearing, no writer of its cmd_vel); the monitor (not '
                                 'reading ground_truth) (exit status 4)'), error
        assert 'stepping' not in log, log
    with launch.Graph(source.SCENARIOS / 'fig4_triangle.yaml', tmp_path / 'alone',
                      params=params) as graph:
        graph.start('monitor')
        assert graph.wait('monitor', 60) == 4, graph.log('monitor')
        assert ('start_timeout of 1.5 s passed without ground truth: no simulator publishes '
                'ground_truth (exit status 4)') in graph.log('monitor'), graph.log('monitor')


def test_the_run_command_ends_with_status_4_and_the_reason_when_its_start_limit_passes(
        tmp_path):
    """``scripts/run.sh --start-timeout 3`` with agent 3 stopped as it starts (read from the
    run's ``pids`` file): the run ends with status 4, saying that the simulator gave up and
    who it still waited for; a start limit that is not a positive number is refused."""
    out = tmp_path / 'run'
    run = [str(source.ROOT / 'scripts' / 'run.sh'), 'fig4_triangle', '--no-bag']
    env = {k: v for k, v in os.environ.items() if k != 'ROS_DOMAIN_ID'}
    proc = subprocess.Popen(run + ['--start-timeout', '3', '--out', str(out)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    stopped = None
    try:
        def agent3():
            try:
                return next(int(line.split()[0]) for line in (out / 'pids').read_text()
                            .splitlines() if line.endswith(' agent3'))
            except (OSError, StopIteration):
                return None
        assert wait_for(lambda: agent3() is not None, 60.0, poll=0.005)
        stopped = agent3()
        os.kill(stopped, signal.SIGSTOP)                # before its Python is up
        lines = []
        for line in proc.stderr:
            lines.append(line)
            if 'did not start' in line:
                break
        os.kill(stopped, signal.SIGCONT)
        stopped = None
        lines += proc.stderr.readlines()
        assert proc.wait(60) == 4, ''.join(lines)
    finally:
        if stopped is not None:
            os.kill(stopped, signal.SIGCONT)
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    said = [line for line in lines if 'did not start' in line]
    assert len(said) == 1 and said[0].startswith(
        '[triflex] error: the run did not start: simulator: start_timeout of 3 s passed'), lines
    assert 'still missing agent3 (no reader of its range_bearing' in said[0], said
    bad = subprocess.run(run + ['--start-timeout', '0'], env=env, capture_output=True,
                         text=True, timeout=60)
    assert bad.returncode == 2 and 'takes a positive number of seconds' in bad.stderr, bad


def test_a_graph_is_discovered_restarted_and_stopped_with_nothing_left(tmp_path):
    """All five nodes are seen on the graph's domain; a restarted agent logs
    to agent2-2.log and is seen again; SIGTERM stops every node cleanly
    (status 0, before the grace period ends) and no process is left."""
    with launch.Graph(source.SCENARIOS / 'flexible.yaml', tmp_path, params=SLOW,
                      grace=PATIENT, pids_file=tmp_path / 'pids') as graph:
        graph.start_all()
        t0 = time.monotonic()
        assert graph.wait_for_discovery(60) == sorted(launch.ROLES)
        print(f'discovery of five nodes {time.monotonic() - t0:.2f} s')
        assert wait_for(lambda: all(built(graph, r) for r in launch.ROLES), 60)
        rss = graph.rss_kib()
        assert sorted(rss) == sorted(launch.ROLES)
        assert all(20_000 < r['rss'] <= r['hwm'] < 2_000_000 for r in rss.values()), rss   # KiB
        first = graph.procs['agent2'].pid
        graph.restart('agent2')
        assert graph.procs['agent2'].pid != first and not running(first)
        assert graph.starts['agent2'] == 2 and graph.log_path('agent2').name == 'agent2-2.log'
        assert graph.wait_for_discovery(60, roles=['agent2']) == ['agent2']
        assert wait_for(lambda: built(graph, 'agent2'), 60), graph.log('agent2', 2)
        assert graph.kill('agent3') == -signal.SIGKILL
        assert graph.dead() == []                 # what the graph stopped itself is no death
        pids = [int(line.split()[0]) for line in (tmp_path / 'pids').read_text().splitlines()]
        names = [line.split()[1] for line in (tmp_path / 'pids').read_text().splitlines()]
        assert names == list(launch.ROLES) + ['agent2']
        t0 = time.monotonic()
        status = graph.stop()
        took = time.monotonic() - t0
    assert status == {'simulator': 0, 'agent1': 0, 'agent2': 0, 'agent3': -signal.SIGKILL,
                      'monitor': 0}, status
    assert took < PATIENT, f'stop took {took:.2f} s: a node needed SIGKILL'
    assert not [p for p in pids if running(p) or os.path.exists(f'/proc/{p}')], 'not reaped'
    assert (tmp_path / 'agent2.log').is_file() and (tmp_path / 'agent2-2.log').is_file()
    print(f'stop of five nodes by SIGTERM {took:.2f} s')


def test_an_early_death_is_named_with_its_reason(tmp_path):
    """An agent refused at start (theta_deg = 200 is outside [-180, 180])
    exits 2; dead() names it, its log says why, and a discovery wait that
    needs it fails with that reason instead of waiting."""
    with launch.Graph(source.SCENARIOS / 'flexible.yaml', tmp_path, params=SLOW) as graph:
        graph.start('simulator')
        graph.start('agent2', params={'theta_deg': 200.0})
        assert wait_for(lambda: graph.dead(), 60), graph.log('agent2')
        assert graph.dead() == ['agent2']
        assert graph.procs['agent2'].returncode == 2
        assert 'theta_deg' in graph.log('agent2')
        with pytest.raises(launch.LaunchError, match='agent2 exited with status 2') as err:
            graph.wait_for_discovery(30, roles=['simulator', 'agent2'])
        assert 'theta_deg' in str(err.value)
        assert graph.wait_for_discovery(60) == ['simulator']       # the living ones
        with pytest.raises(launch.LaunchError, match='simulator is running'):
            graph.start('simulator')


def test_stop_sends_term_then_kill_after_the_grace_period(tmp_path):
    """One child ends on SIGTERM at once; one that ignores SIGTERM is killed
    when the grace period (1 s) is over; both are reaped."""
    graph = launch.Graph(source.SCENARIOS / 'flexible.yaml', tmp_path, grace=1.0)
    try:
        polite = graph.spawn('polite', [sys.executable, '-c', 'import time; time.sleep(60)'])
        stubborn = graph.spawn('stubborn', [sys.executable, '-c', STUBBORN])
        assert wait_for(lambda: 'ignoring SIGTERM' in graph.log('stubborn'), 30)
        t0 = time.monotonic()
        status = graph.stop()
        took = time.monotonic() - t0
    finally:
        graph.stop()
    assert status == {'polite': -signal.SIGTERM, 'stubborn': -signal.SIGKILL}
    assert 1.0 <= took < 30.0, took             # not the child's 60 s
    assert not running(polite.pid) and not running(stubborn.pid)
    assert not os.path.exists(f'/proc/{stubborn.pid}')                   # reaped, no zombie


def test_the_run_command_from_another_folder_with_a_relative_scenario(tmp_path):
    """The installed run command (``ros2 run triflex_bringup run``) works from any folder
    and reads a scenario path relative to the working directory."""
    scenario = flexible_with(tmp_path)
    env = dict(os.environ)
    env.pop('ROS_DOMAIN_ID', None)
    proc = subprocess.run([sys.executable, str(paths.command('run')),
                           scenario.name, '--out', 'here', '--timeout', '90'],
                          cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                          text=True, timeout=110)
    assert proc.returncode == 0, proc.stdout
    assert f'[triflex] scenario changed ({scenario})' in proc.stdout
    assert 'summary of flexible: converged' in proc.stdout
    assert f'  CSV: {tmp_path / "here" / "metrics.csv"}' in proc.stdout
    assert f'  picture: {tmp_path / "here" / "formation.png"}' in proc.stdout


@pytest.mark.timeout(240)
def test_the_run_command_reports_an_early_death_and_a_timeout(tmp_path):
    env = dict(os.environ)
    env.pop('ROS_DOMAIN_ID', None)
    cmd = [sys.executable, str(paths.command('run'))]
    # free-running at 0.05x real time: agent3 killed once it is up, while the run goes on
    # (a refused parameter no longer gets this far: tests/test_run_checks.py)
    slow = flexible_with(tmp_path, simulator={'mode': 'free', 'rate_hz': 5.0})
    killed = tmp_path / 'killed'
    with open(tmp_path / 'killed.out', 'w+') as out, open(tmp_path / 'killed.err', 'w+') as err:
        proc = subprocess.Popen(cmd + [str(slow), '--out', str(killed)], env=env, stdout=out,
                                stderr=err, text=True)
        try:
            assert wait_for(lambda: (killed / 'agent3.log').is_file()
                            and 'agent 3 up' in (killed / 'agent3.log').read_text(), 60)
            agent3 = [int(line.split()[0]) for line in (killed / 'pids').read_text().splitlines()
                      if line.split()[1] == 'agent3']
            os.kill(agent3[0], signal.SIGKILL)
            proc.wait(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        err.seek(0)
        stderr = err.read()
    assert proc.returncode == 1, stderr
    assert f'[triflex] error: agent3 exited early (status {-signal.SIGKILL}); its log:' in stderr
    # no convergence within 2 s of wall time
    t0 = time.monotonic()
    proc = subprocess.run(cmd + [str(slow), '--out', str(tmp_path / 'slow'), '--timeout', '2'],
                          env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                          timeout=100)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert '[triflex] error: no summary after 2 s of wall time' in proc.stderr
    assert time.monotonic() - t0 < 60
    pids = [int(line.split()[0]) for line in (tmp_path / 'slow' / 'pids').read_text().splitlines()]
    assert len(pids) == 6 and not [p for p in pids if running(p)]     # five and the recorder
