"""A formation across hosts: one node per host, each host a network namespace.

The hosts are those of :mod:`netns` (root only; the tests skip with the reason
elsewhere): ``10.231.<run>.<n>/24`` on a bridge of the test's own.  Each node is
started as a user starts it on a robot, ``scripts/node.sh ROLE SCENARIO
--network lan|peers`` (``ip netns exec <host>`` in front, through
:meth:`triflex_bringup.processes.Graph.spawn`), with Fast DDS on UDPv4 only: no shared memory,
which would join processes of one machine whatever their namespaces.

The scenario is the shipped Fig. 4 (``fig4_triangle``) with the monitor's
``max_time`` cut to 10 s simulated (1001 samples, lockstep, dt = 0.01 s), and the
one-machine run it is compared with is ``scripts/run.sh`` of the same file (both
fixtures are conftest's, shared with tests/test_secure.py).
"""

import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest

import netns
from triflex_bringup.processes import Graph, environment

REASON = netns.available()
pytestmark = [pytest.mark.hosts, pytest.mark.timeout(90)]
hosts_needed = pytest.mark.skipif(REASON is not None, reason=str(REASON))

ROOT = pathlib.Path(__file__).resolve().parents[1]
NODE_SH = str(ROOT / 'scripts' / 'node.sh')
PROBE = str(ROOT / 'tools' / 'netns.py')
#: One node per host: host n runs ROLES[n - 1].
ROLES = (('simulator',), ('agent', '1'), ('agent', '2'), ('agent', '3'), ('monitor',))
NAMES = ('simulator', 'agent1', 'agent2', 'agent3', 'monitor')
SAMPLES = 1001                      # t = 0 to 10 s simulated, dt = 0.01 s


def base_env():
    """This process's environment without its discovery set-up (node.sh makes its own)."""
    env = dict(os.environ)
    for name in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'FASTRTPS_DEFAULT_PROFILES_FILE',
                 'ROS_STATIC_PEERS', 'TRIFLEX_NETWORK', 'ROS_DOMAIN_ID'):
        env.pop(name, None)
    return env


@pytest.fixture(scope='module')
def patient(scenario):
    """The same with ``lockstep_timeout: 0`` (a step waits for ever): a cut longer
    than the default 5 s cannot hold an agent still and change the run."""
    text = scenario.read_text()
    head = '/**/simulator:\n  ros__parameters:\n'
    assert head in text
    path = scenario.with_name('fig4_short_patient.yaml')
    path.write_text(text.replace(head, head + '    lockstep_timeout: 0.0\n'))
    return path


def start_formation(graph, hosts, scenario, network, out, peers=None):
    """Start the five nodes, host n running ``ROLES[n - 1]``."""
    for n, role in enumerate(ROLES, start=1):
        argv = [NODE_SH, *role, str(scenario), '--network', network]
        if peers:
            argv += ['--peers', peers]
        if role[0] == 'monitor':
            argv += ['--out', str(out)]
        graph.spawn(NAMES[n - 1], hosts.prefix_argv(n, argv))


def probe_argv(hosts, host, seconds, expect=()):
    """A probe node on ``host`` for ``seconds`` (sooner once it saw ``expect``)."""
    return hosts.prefix_argv(host, [sys.executable, PROBE, 'probe', str(seconds),
                                    f'probe{host}', ','.join(expect)])


def probe_env(env, network, peers=None):
    """``env`` with the discovery set-up of ``scripts/node.sh --network <network>``."""
    env = dict(env, ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET',
               FASTRTPS_DEFAULT_PROFILES_FILE=str(ROOT / 'scripts' / 'lib'
                                                  / f'fastdds_{network}.xml'))
    if peers:
        env['ROS_STATIC_PEERS'] = peers
    return env


def probes(jobs, timeout=40):
    """Run probes at once, ``[(argv, env), ...]``; the names each one saw."""
    procs = [subprocess.Popen(argv, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for argv, env in jobs]
    seen = []
    try:
        for p in procs:
            out, err = p.communicate(timeout=timeout)
            assert p.returncode == 0, err[-2000:]
            seen.append(json.loads(out.strip().splitlines()[-1]))
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    return seen


def wait_monitor(graph, timeout):
    try:
        return graph.wait('monitor', timeout=timeout)
    except subprocess.TimeoutExpired:
        pytest.fail(f'no end of the run after {timeout} s; simulator:\n{graph.tail("simulator")}'
                    f'\nmonitor:\n{graph.tail("monitor")}')


@hosts_needed
def test_lockstep_fig4_on_five_hosts_writes_the_one_machine_csv(scenario, one_machine, tmp_path):
    out = tmp_path / 'run'
    with netns.Hosts(5) as hosts, Graph(scenario, tmp_path / 'logs', env=base_env()) as graph:
        t0 = time.monotonic()
        start_formation(graph, hosts, scenario, 'lan', out)
        assert wait_monitor(graph, 40) == 0, graph.tail('monitor')
        wall = time.monotonic() - t0
        log = graph.log('simulator')
    assert 'network lan' in log and 'no shared memory' in log, log
    csv = (out / 'metrics.csv').read_bytes()
    assert csv.count(b'\n') == SAMPLES + 1
    assert csv == one_machine, 'the five-host CSV differs from the one-machine one'
    print(f'five hosts, lan: {SAMPLES} samples in {wall:.1f} s wall, CSV byte-identical')


@hosts_needed
def test_a_host_whose_link_is_down_is_reached_by_nothing(scenario, tmp_path):
    out = tmp_path / 'run'
    with netns.Hosts(5) as hosts, Graph(scenario, tmp_path / 'logs', env=base_env()) as graph:
        hosts.link(5, up=False)                  # the monitor's host: cable out before start
        start_formation(graph, hosts, scenario, 'lan', out)
        lan = probe_env(graph.env, 'lan')
        there, here = probes([(probe_argv(hosts, 5, 4.0), lan),
                              (probe_argv(hosts, 1, 20.0, NAMES[:4]), lan)])
        assert graph.running() == list(NAMES), graph.tail('monitor')
        assert not (set(there) & set(NAMES[:4])), there
        assert set(here) >= set(NAMES[:4]) and 'monitor' not in here, here
        # the simulator waits for the monitor: not one step, not one sample
        assert 'stepping' not in graph.log('simulator')
        csv = out / 'metrics.csv'
        rows = csv.read_text().count('\n') if csv.exists() else 0
        assert rows <= 1, rows
    print(f'link down: host 5 saw {there}, host 1 saw {here}')


@hosts_needed
def test_lockstep_waits_out_a_cut_of_agent2s_host_and_ends_with_the_same_csv(
        patient, one_machine, tmp_path):
    out = tmp_path / 'run'
    csv = out / 'metrics.csv'

    def rows():
        return csv.read_bytes().count(b'\n') if csv.exists() else 0

    with netns.Hosts(5) as hosts, Graph(patient, tmp_path / 'logs', env=base_env()) as graph:
        start_formation(graph, hosts, patient, 'lan', out)
        deadline = time.monotonic() + 30
        while rows() < 300 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert rows() >= 300, graph.tail('simulator')
        hosts.link(3, up=False)             # agent 2's host (one step is at most in flight)
        time.sleep(0.5)
        cut = rows()
        time.sleep(2.0)
        stalled = rows()
        hosts.link(3, up=True)
        t_heal = time.monotonic()
        while rows() == stalled and time.monotonic() - t_heal < 30:
            time.sleep(0.01)
        resumed = time.monotonic() - t_heal
        assert wait_monitor(graph, 40) == 0, graph.tail('monitor')
        ended = time.monotonic() - t_heal
    assert stalled == cut < SAMPLES + 1, (cut, stalled)
    assert csv.read_bytes() == one_machine, 'after the cut, not the one-machine CSV'
    # the stall (2 s) outlasts the agents' watchdogs (1 s of steady time): agents 1 and 3
    # stopped, and the simulator took their stops (stamped -1 s) for no step's answer
    sim = json.loads((out / 'summary.json').read_text())['diagnostics']['simulator']
    stops = [int(sim[f'watchdog stops agent{i}']) for i in (1, 2, 3)]
    assert stops[0] >= 1 and stops[2] >= 1, sim
    print(f'cut of agent 2 at row {cut}: {stalled} rows 2 s later; after the heal, steps again '
          f'in {resumed:.2f} s, the end in {ended:.1f} s, with the one-machine CSV; watchdog '
          f'stops received {stops}, none taken for an answer')


@hosts_needed
def test_unicast_peers_without_multicast_run_the_formation(scenario, one_machine, tmp_path):
    out = tmp_path / 'run'
    with netns.Hosts(7, multicast=False) as hosts, \
            Graph(scenario, tmp_path / 'logs', env=base_env()) as graph:
        peers = ';'.join(hosts.addresses[:5])
        t0 = time.monotonic()
        start_formation(graph, hosts, scenario, 'peers', out, peers=peers)
        # multicast unavailable: two hosts outside the peers, with multicast
        # discovery (--network lan), find neither each other nor the formation
        lan = probe_env(graph.env, 'lan')
        alone = probes([(probe_argv(hosts, 6, 3.0), lan), (probe_argv(hosts, 7, 3.0), lan)])
        assert alone == [[], []], alone
        assert wait_monitor(graph, 40) == 0, graph.tail('monitor')
        wall = time.monotonic() - t0
        log = graph.log('agent2')
    assert 'network peers' in log and f'ROS_STATIC_PEERS={peers}' in log, log
    csv = (out / 'metrics.csv').read_bytes()
    assert csv == one_machine, 'the unicast-peers CSV differs from the one-machine one'
    print(f'peers, no multicast: {SAMPLES} samples in {wall:.1f} s wall, CSV byte-identical; '
          f'multicast-only probes saw {alone}')


@hosts_needed
def test_with_the_peers_profile_only_listed_hosts_are_found_even_with_multicast():
    env = environment(base=base_env())
    with netns.Hosts(3, multicast=True) as hosts:
        pair = ';'.join(hosts.addresses[:2])
        seen = probes([(probe_argv(hosts, host, 4.0), probe_env(env, 'peers', peers))
                       for host, peers in ((1, pair), (2, pair), (3, hosts.addresses[2]))])
    # hosts 1 and 2 list each other; host 3 lists only itself and nobody lists it
    assert seen == [['probe2'], ['probe1'], []], seen


@pytest.mark.processes
def test_node_sh_refuses_bad_input_and_stops_on_sigint(scenario):
    env = dict(environment(base=base_env()))
    for argv, says in ((['agent', '4'], 'agent4: the scenario has 3 agents'),
                       (['simulator', 'no_such_scenario'], "no scenario 'no_such_scenario'"),
                       (['monitor', '--network', 'peers'], 'needs --peers'),
                       (['agent', '2', '--out', 'x'], "--out is the monitor's folder"),
                       (['agent', '2', '--clock', 'gps'], '--clock takes sim or wall'),
                       (['simulator', '--clock', 'wall'], '--clock is for an agent or the'),
                       (['agent', '2', '--start-timeout', '30'],
                        '--start-timeout is for the simulator or the monitor'),
                       (['simulator', '--start-timeout', '-1'],
                        'takes a positive number of seconds')):
        proc = subprocess.run([NODE_SH, *argv], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, timeout=60)
        assert proc.returncode == 2 and says in proc.stderr, (argv, proc.stderr)
    # on this machine's wall clock, as on a robot without the simulator (docs/deployment.md)
    node = subprocess.Popen([NODE_SH, 'agent', '1', str(scenario), '--clock', 'wall'], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        lines = []
        deadline = time.monotonic() + 30
        while not any('agent 1 up' in line for line in lines) and time.monotonic() < deadline:
            lines.append(node.stdout.readline())
        assert any('agent 1 up' in line for line in lines), lines
        node.send_signal(signal.SIGINT)
        rest, _ = node.communicate(timeout=15)
    finally:
        if node.poll() is None:
            node.kill()
            node.wait()
    text = ''.join(lines) + rest
    assert node.returncode == 130, text
    assert (f"network local, ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}, "
            'ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST') in text, text
    assert 'profile scripts/lib/fastdds_localhost.xml' in text, text
    assert 'agent1: stopped (SIGINT' in text, text
    assert "agent1: clock this machine's wall clock (no simulator)" in text, text


@pytest.fixture(scope='module')
def square_short(tmp_path_factory):
    """The shipped ``square`` (four agents on a ring) with ``max_time`` 10 s simulated."""
    text = (ROOT / 'ros_ws' / 'src' / 'triflex_bringup' / 'scenarios' / 'square.yaml').read_text()
    assert 'max_time: 200.0' in text
    path = tmp_path_factory.mktemp('square') / 'square_short.yaml'
    path.write_text(text.replace('max_time: 200.0', 'max_time: 10.0'))
    return path


@hosts_needed
def test_four_agents_on_six_hosts_follow_the_reference(square_short, tmp_path):
    """A formation of four, one node per host (simulator, agent 1 .. 4, monitor on hosts 1 to
    6), each started as on a robot (``scripts/node.sh agent K square``): lockstep over UDP
    between namespaces follows the centralised reference of the ring's law to 1e-9 m."""
    import numpy as np
    from triflex_core import scenario as scenario_values
    from triflex_core.reference import simulate
    roles = [('simulator',)] + [('agent', str(k)) for k in range(1, 5)] + [('monitor',)]
    names = ['simulator'] + [f'agent{k}' for k in range(1, 5)] + ['monitor']
    out = tmp_path / 'run'
    with netns.Hosts(6) as hosts, Graph(square_short, tmp_path / 'logs', env=base_env()) as graph:
        t0 = time.monotonic()
        for n, role in enumerate(roles, start=1):
            argv = [NODE_SH, *role, str(square_short), '--network', 'lan']
            if role[0] == 'monitor':
                argv += ['--out', str(out)]
            graph.spawn(names[n - 1], hosts.prefix_argv(n, argv))
        assert wait_monitor(graph, 60) == 0, graph.tail('monitor')
        wall = time.monotonic() - t0
    sc = scenario_values.load(str(square_short))
    rows = (out / 'metrics.csv').read_text().splitlines()
    header = rows[0].split(',')
    data = np.array([[float(x) for x in r.split(',')] for r in rows[1:]])
    assert len(data) == SAMPLES
    got = np.stack([data[:, [header.index(f'x{j}'), header.index(f'y{j}')]]
                    for j in range(1, 5)], axis=1)
    dev = float(np.abs(got - simulate(sc.initial_positions, sc.controller, sc.dt,
                                      SAMPLES - 1)).max())
    assert dev < 1e-9, dev
    print(f'four agents on six hosts: {SAMPLES} samples in {wall:.1f} s wall, largest '
          f'deviation from the reference {dev:.1e} m')
