"""A secure formation: Fast DDS TCPv4 with mutual TLS only (docs/security.md).

The certificates are made by :mod:`triflex_bringup.certs` (``scripts/certs.sh``): one CA
per formation, one key and certificate per host.  Across the namespace hosts
of :mod:`netns` (root only; skipped elsewhere, with the reason), each node is
started as a user starts it, ``scripts/node.sh ROLE SCENARIO --network secure
--certs HOSTDIR`` (the simulator is the hub and listens, the others add
``--hub ADDRESS``), while strangers on another host try to join the same
domain through the hub: with no certificate, a self-signed one, one from
another CA (each trusting the formation's CA, the best case for them), and
plain TCP without TLS.  They publish ``cmd_vel`` to the three agents all the
while.  The run is lockstep, so a command of theirs that reached the simulator
would change the trajectory: the CSV must be the one-machine run's.
"""

import json
import os
import pathlib
import re
import signal
import subprocess
import sys
import time
import xml.dom.minidom

import pytest

import netns
from test_hosts import NAMES, ROLES, SAMPLES, base_env
from triflex_bringup import certs
from triflex_bringup.processes import Graph, environment

REASON = netns.available()
pytestmark = [pytest.mark.hosts, pytest.mark.timeout(120)]
hosts_needed = pytest.mark.skipif(REASON is not None, reason=str(REASON))

ROOT = pathlib.Path(__file__).resolve().parents[1]
NODE_SH = str(ROOT / 'scripts' / 'node.sh')
PEER = str(ROOT / 'tests' / 'secure_peer.py')
STRANGERS = ('none', 'self', 'other', 'plain')
#: The role each host folder's certificate names: host n runs ROLES[n - 1]; the member
#: reads only; the console is a person's, who may change the simulator's parameters.
HOST_ROLES = {'host1': 'simulator', 'host2': 'agent1', 'host3': 'agent2', 'host4': 'agent3',
              'host5': 'monitor', 'member': 'viewer', 'console': 'operator'}


@pytest.fixture(scope='module')
def pki(tmp_path_factory):
    """The formation's CA and host folders (host1..host5, member), and the
    strangers' folders (each with the formation's CA certificate as trusted)."""
    top = tmp_path_factory.mktemp('pki')
    ca = top / 'formation'
    certs.make_ca(ca)
    for name, role in HOST_ROLES.items():
        certs.make_host(ca, name, [role])
    other = top / 'other'
    certs.make_ca(other, 'another CA')
    certs.make_host(other, 'intruder', ['agent1'])
    (other / 'intruder' / certs.CA_CERT).write_bytes((ca / certs.CA_CERT).read_bytes())
    selfie = certs.self_signed(top / 'selfie')
    (selfie / certs.CA_CERT).write_bytes((ca / certs.CA_CERT).read_bytes())
    return {'ca': ca, 'other': other / 'intruder', 'self': selfie}


@pytest.mark.pure
def test_certificates_are_checked_before_a_node_may_use_them(pki):
    # the OpenSSL configuration that makes the hub ask for a client certificate is
    # installed (without it, a stranger with no certificate is let in)
    assert certs.OPENSSL_CONF.is_file() and 'VerifyMode' in certs.OPENSSL_CONF.read_text()
    ca = pki['ca']
    assert certs.check_host(ca / 'host1') == []
    assert any('not signed by' in p for p in certs.check_host(pki['other']))
    assert any('not signed by' in p for p in certs.check_host(pki['self']))
    assert 'has no' in certs.check_host(ca)[0]        # the CA folder is no host folder
    with pytest.raises(FileExistsError):
        certs.make_ca(ca)
    # a key that is not the certificate's, and a key readable by others
    mixed = ca.parent / 'mixed'
    mixed.mkdir()
    for name, src in ((certs.KEY, ca / 'host2'), (certs.CERT, ca / 'host1'),
                      (certs.CA_CERT, ca)):
        (mixed / name).write_bytes((src / name).read_bytes())
    (mixed / certs.KEY).chmod(0o644)
    problems = certs.check_host(mixed)
    assert any('is not the key of' in p for p in problems), problems
    assert any('readable by others' in p for p in problems), problems
    # the profile is well-formed XML with TLS on TCPv4 and no other transport
    text = certs.profile_xml(ca / 'host2', hub=('10.0.0.1', certs.tls_port(7)))
    dom = xml.dom.minidom.parseString(text)
    assert [t.firstChild.data for t in dom.getElementsByTagName('type')] == ['TCPv4']
    assert dom.getElementsByTagName('useBuiltinTransports')[0].firstChild.data == 'false'
    assert dom.getElementsByTagName('physical_port')[0].firstChild.data == '9350'
    assert not dom.getElementsByTagName('listening_ports')
    # announced each 1 s, the hub's as well (docs/hosts.md: a ros2 verb waits 5 s for services)
    hub = xml.dom.minidom.parseString(certs.profile_xml(ca / 'host1', listen=certs.tls_port(7)))
    for d in (dom, hub):
        announce = d.getElementsByTagName('leaseAnnouncement')[0]
        assert announce.getElementsByTagName('sec')[0].firstChild.data == '1'
    assert not hub.getElementsByTagName('initialPeersList')
    # the hub behind its gate: plain TCP on loopback only, announcing the gate's addresses
    gated = xml.dom.minidom.parseString(certs.profile_xml(
        ca / 'host1', listen=9350, gate=['10.0.0.1', '192.168.1.20']))
    assert [t.firstChild.data for t in gated.getElementsByTagName('type')] == ['TCPv4']
    assert not gated.getElementsByTagName('tls')
    assert [i.getAttribute('name') for i in gated.getElementsByTagName('interface')] == ['lo']
    assert gated.getElementsByTagName('port')[0].firstChild.data == '9350'
    for tag in ('defaultUnicastLocatorList', 'metatrafficUnicastLocatorList'):
        where = gated.getElementsByTagName(tag)[0]
        assert [(a.firstChild.data, p.firstChild.data) for a, p in zip(
            where.getElementsByTagName('address'), where.getElementsByTagName('physical_port'))
        ] == [('10.0.0.1', '9350'), ('192.168.1.20', '9350')]
    for bad in ({'gate': []}, {'gate': ['10.0.0.1'], 'hub': ('10.0.0.2', 9350)}):
        with pytest.raises(ValueError, match='behind the gate'):
            certs.profile_xml(ca / 'host1', listen=9350, **bad)
    assert certs.hub_problems('10.0.0.1') == []
    assert 'loopback' in certs.hub_problems('127.0.0.1')[0]


@pytest.mark.processes
def test_node_sh_refuses_a_secure_node_without_fit_certificates(pki, scenario):
    env = dict(environment(base=base_env()))
    for argv, says in (
            (['agent', '1', '--network', 'secure', '--hub', '10.0.0.1'], 'needs --certs'),
            (['agent', '1', '--network', 'secure', '--certs', str(pki['self']),
              '--hub', '10.0.0.1'], 'is not signed by'),
            (['agent', '1', '--network', 'secure', '--certs', str(pki['ca'] / 'host2')],
             'give --hub'),
            (['agent', '1', '--network', 'secure', '--certs', str(pki['ca'] / 'host2'),
              '--hub', 'robot1'], 'IPv4 address'),
            (['monitor', '--network', 'secure', '--certs', str(pki['ca'] / 'host2'),
              '--hub', '127.0.0.1'], 'behind its gate'),
            (['simulator', '--network', 'secure', '--certs', str(pki['ca'] / 'host1'),
              '--hub', '10.0.0.1', '--listen', '9350'], 'connects to no other hub')):
        proc = subprocess.run([NODE_SH, *argv, str(scenario)], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, timeout=60)
        assert proc.returncode == 2 and says in proc.stderr, (argv, proc.stderr)


def children(pid, word):
    """The pids of the children of ``pid`` whose command line has ``word``."""
    found = []
    for stat in pathlib.Path('/proc').glob('[0-9]*/stat'):
        try:
            ppid = int(stat.read_text().rsplit(')', 1)[1].split()[1])
            line = (stat.parent / 'cmdline').read_bytes().replace(b'\0', b' ').decode()
        except (OSError, ValueError, IndexError):
            continue
        if ppid == pid and word in line:
            found.append(int(stat.parent.name))
    return found


@hosts_needed
def test_the_hubs_gate_refuses_a_taken_port_and_takes_the_simulator_with_it(
        pki, scenario, tmp_path):
    argv = [NODE_SH, 'simulator', str(scenario), '--network', 'secure',
            '--certs', str(pki['ca'] / 'host1'), '--listen', '9350']
    with netns.Hosts(1) as hosts, Graph(scenario, tmp_path / 'logs', env=base_env()) as graph:
        holder = subprocess.Popen(hosts.prefix_argv(1, [
            sys.executable, '-c', 'import socket, time; s = socket.create_server(("%s", 9350)); '
            'print(1, flush=True); time.sleep(60)' % hosts.addresses[0]]),
            stdout=subprocess.PIPE, text=True)
        try:
            assert holder.stdout.readline().strip() == '1'
            taken = hosts.run(1, argv, env=graph.env)
        finally:
            holder.kill()
            holder.wait()
        node = graph.spawn('simulator', hosts.prefix_argv(1, argv))
        deadline = time.monotonic() + 30
        while 'gate: listening on' not in graph.log('simulator'):
            assert time.monotonic() < deadline and node.poll() is None, graph.tail('simulator')
            time.sleep(0.1)         # another process's output: nothing to wait on
        gates = children(node.pid, 'triflex_bringup.gate')
        assert len(gates) == 1, gates
        os.kill(gates[0], signal.SIGKILL)
        status = graph.wait('simulator', timeout=30)
        log = graph.log('simulator')
    assert taken.returncode == 2, (taken.returncode, taken.stderr[-2000:])
    assert f'cannot listen on {hosts.addresses[0]}:9350: Address already in use' in taken.stderr
    assert 'simulator up' not in taken.stdout                  # refused before it started
    assert status == 1 and 'its gate ended' in log, log[-2000:]
    assert f'gate: listening on {hosts.addresses[0]}:9350' in log


def stranger_profile(pki, kind, hub):
    """The Fast DDS profile a stranger of ``kind`` joins with (through the hub)."""
    folder = {'none': pki['ca'] / 'host1', 'self': pki['self'],
              'other': pki['other'], 'plain': pki['ca'] / 'host1'}[kind]
    text = certs.profile_xml(folder, hub=hub)
    if kind == 'none':                  # TLS, the CA trusted, no certificate of its own
        text = re.sub(r'\s*<(private_key_file|cert_chain_file)>[^<]*</\1>', '', text)
    elif kind == 'plain':               # TCP without TLS
        text = re.sub(r'\s*<tls>.*</tls>', '', text, flags=re.S)
    return text


def peer_jobs(pki, hub, peer_env, tmp_path):
    """The peers to start, ``(host, argv, env)`` each, their profiles written to
    ``tmp_path``: on host 6 one stranger of each kind, sending cmd_vel to the agents all the
    while, and on host 7 an enrolled member listening to /clock and /ground_truth, robot3
    (host 4's certificate, role agent3) answering agent 2's measurements and asking the
    simulator for a change and a read, and the console (role operator) asking the same."""
    jobs = []
    for kind in STRANGERS:
        profile = tmp_path / f'stranger_{kind}.xml'
        profile.write_text(stranger_profile(pki, kind, hub))
        jobs.append((6, [sys.executable, PEER, 'peer', '8', '1'],
                     dict(peer_env, FASTRTPS_DEFAULT_PROFILES_FILE=str(profile),
                          PEER_NAME=f'stranger_{kind}')))
    member = tmp_path / 'member.xml'
    member.write_text(certs.profile_xml(pki['ca'] / 'member', hub=hub))
    jobs.append((7, [sys.executable, PEER, 'peer', '20', '0', '/clock,/ground_truth'],
                 dict(peer_env, FASTRTPS_DEFAULT_PROFILES_FILE=str(member),
                      OPENSSL_CONF=str(certs.OPENSSL_CONF), PEER_NAME='member')))
    for name, folder, answer in (('robot3', 'host4', '1'), ('console', 'console', '0')):
        profile = tmp_path / f'{name}.xml'
        profile.write_text(certs.profile_xml(pki['ca'] / folder, hub=hub))
        jobs.append((7, [sys.executable, PEER, 'act', '30', answer],
                     dict(peer_env, FASTRTPS_DEFAULT_PROFILES_FILE=str(profile),
                          OPENSSL_CONF=str(certs.OPENSSL_CONF), PEER_NAME=name)))
    return jobs


def spawn_secure_formation(graph, hosts, pki, scenario, out):
    """Start the five nodes as a user does, node n on host n with host n's certificates
    (``scripts/node.sh ROLE SCENARIO --network secure --certs``): the simulator is the
    hub, the others connect to it (``--hub``); the monitor writes to ``out``."""
    for n, role in enumerate(ROLES, start=1):
        argv = [NODE_SH, *role, str(scenario), '--network', 'secure',
                '--certs', str(pki['ca'] / f'host{n}')]
        if n > 1:
            argv += ['--hub', hosts.addresses[0]]
        if role[0] == 'monitor':
            argv += ['--out', str(out)]
        graph.spawn(NAMES[n - 1], hosts.prefix_argv(n, argv))


def handshakes(hosts, pki, hub, peer_env):
    """TLS handshakes with the hub from a stranger's host (6), by Python's ssl, with the
    member's certificate, none, a self-signed one and another CA's (each retried for 20 s
    while the hub refuses the connection): what each got, by kind."""
    shake = {}
    for kind, folder in (('member', pki['ca'] / 'member'), ('none', None),
                         ('self', pki['self']), ('other', pki['other'])):
        argv = [sys.executable, PEER, 'handshake', hub[0], str(hub[1])]
        argv += [str(folder)] if folder else []
        deadline = time.monotonic() + 20
        while True:
            res = json.loads(hosts.run(6, argv, env=peer_env).stdout)
            if 'ConnectionRefused' not in res['said'] or time.monotonic() > deadline:
                break
            time.sleep(0.2)
        shake[kind] = res
    return shake


#: How Fast DDS 2.14's TCP transport once aborted a stranger peer (one run of the eight of
#: this file on 2026-12-17; where in the peer's life is not known): the peer now says what
#: it saw before it tears its node down, so an abort there loses nothing, and one before
#: that still fails the test.
TEARDOWN_ABORT = 'local_endpoint: Bad file descriptor'


def peer_results(jobs, procs):
    """What each peer saw (its last line, JSON), by its PEER_NAME, once it has ended well:
    status 0, or the transport's abort in the teardown after the peer said what it saw."""
    seen = {}
    for (_h, argv, e), p in zip(jobs, procs):
        stdout, stderr = p.communicate(timeout=60)
        lines = stdout.strip().splitlines()
        aborted_after = p.returncode == -signal.SIGABRT and TEARDOWN_ABORT in stderr and lines
        assert p.returncode == 0 or aborted_after, stderr[-2000:]
        seen[e['PEER_NAME']] = json.loads(lines[-1])
    return seen


def wait_for_the_monitor(graph):
    """The monitor's exit status; the test fails, with every node's log, after 60 s."""
    try:
        return graph.wait('monitor', timeout=60)
    except subprocess.TimeoutExpired:
        pytest.fail('the secure run did not end in 60 s:\n' + '\n'.join(
            f'--- {name}\n{graph.tail(name)}' for name in NAMES))


def assert_each_held_to_its_role(seen, out, simulator_log, robot3_address):
    """robot3's certificate read agent 2's measurements and answered them, and the simulator
    never had its answers (the caller checks the CSV) nor its request for a change, while its
    read, asked after both, was answered; the console's change reached the simulator (refused
    there: its parameters are read-only).  robot3 is named by its certificate, in the
    simulator's log and diagnostics and the summary, and no one else is."""
    r, c = seen['robot3'], seen['console']
    assert r['answered'] >= 50 and r['set'] == 'asked, no answer' and r['get'] == ['lockstep'], r
    assert c['get'] == ['lockstep'] and len(c['set']) == 1, c
    assert not c['set'][0]['successful'] and 'read-only' in c['set'][0]['reason'], c
    named = f'CN=host4 [agent3] at {robot3_address}'
    said = json.loads((out / 'summary.json').read_text())['diagnostics']['simulator']
    refused = said['refused by role']
    assert refused.count(named) == 2 and 'writer on rt/agent2/cmd_vel' in refused and \
        'rq/simulator/set_parametersRequest' in refused, said
    assert 'CN=host2' not in refused and 'CN=console' not in refused, refused
    assert f'the gate refused {named}: writer on rt/agent2/cmd_vel' in simulator_log


@hosts_needed
def test_only_enrolled_hosts_join_and_a_strangers_cmd_vel_moves_no_agent(
        pki, scenario, one_machine, tmp_path):
    out = tmp_path / 'run'
    env = base_env()
    with netns.Hosts(7) as hosts, Graph(scenario, tmp_path / 'logs', env=env) as graph:
        port = certs.tls_port(graph.env['ROS_DOMAIN_ID'])
        hub = (hosts.addresses[0], port)
        peer_env = dict(graph.env, ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET')
        peer_env.pop('OPENSSL_CONF', None)
        jobs = peer_jobs(pki, hub, peer_env, tmp_path)
        sniff = subprocess.Popen(['ip', 'netns', 'exec', hosts.bridge_ns, sys.executable, PEER,
                                  'sniff', '90', ','.join(hosts.addresses[:5])],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        t0 = time.monotonic()
        spawn_secure_formation(graph, hosts, pki, scenario, out)
        procs = [subprocess.Popen(hosts.prefix_argv(h, argv), env=e, stdin=subprocess.DEVNULL,
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                 for h, argv, e in jobs]
        try:
            shake = handshakes(hosts, pki, hub, peer_env)
            seen = peer_results(jobs, procs)
            status = wait_for_the_monitor(graph)
            wall = time.monotonic() - t0
            sniff.send_signal(signal.SIGINT)        # the whole run captured
            wire = json.loads(sniff.communicate(timeout=30)[0])
        finally:
            for p in procs + [sniff]:
                if p.poll() is None:
                    p.kill()
                    p.wait()
        logs = {name: graph.log(name) for name in NAMES}
    assert status == 0, logs['monitor'][-3000:]
    assert 'TLS (mutual)' in logs['simulator'] and 'listening on TCP port' in logs['simulator']
    assert not any('without security' in text for text in logs.values())
    # the strangers saw nothing of the formation and nobody took their commands ...
    for kind in STRANGERS:
        s = seen[f'stranger_{kind}']
        assert s['sent'] > 100, (kind, s)
        assert (s['foreign'], s['received'], s['range_bearing_publishers'],
                s['cmd_vel_subscribers']) == ([], 0, 0, 0), (kind, s)
    # ... while an enrolled host on the same footing saw it
    m = seen['member']
    assert {'/clock', '/ground_truth'} <= set(m['foreign']) and m['received'] > 0, m
    assert_each_held_to_its_role(seen, out, logs['simulator'], hosts.addresses[6])
    assert shake['member']['accepted'], shake
    assert not any(shake[k]['accepted'] for k in ('none', 'self', 'other')), shake
    # lockstep: a command of theirs applied would change the trajectory
    csv = (out / 'metrics.csv').read_bytes()
    assert csv.count(b'\n') == SAMPLES + 1
    assert csv == one_machine, 'the secure formation CSV differs from the one-machine one'
    # the formation's traffic (between its five hosts) is TCP, none of it readable
    assert wire['tcp'] > 1000 and wire['udp'] == 0 and wire['plain'] == 0, wire
    print(f'secure, five hosts: {SAMPLES} samples in {wall:.1f} s wall, CSV byte-identical; '
          f'strangers sent {[seen["stranger_" + k]["sent"] for k in STRANGERS]} commands, '
          f'saw {[seen["stranger_" + k]["foreign"] for k in STRANGERS]}; handshakes '
          f'{ {k: v["said"][:60] for k, v in shake.items()} }; wire {wire}')


@hosts_needed
def test_a_member_whose_connection_is_killed_leaves_and_joins_again_as_a_new_process(
        pki, tmp_path):
    """Fast DDS 2.14.5 takes a member that connects again from the same process back never
    (docs/security.md): with the gate's connection to agent 2's host killed on the hub's host
    (``ss -K``) in a free 100 Hz run, agent 2 falls silent and is held still; after
    ``rejoin_after`` (5 s) without a measurement it ends (status 5), ``scripts/node.sh``
    starts it again as a new process, the hub takes that one, and the simulator says agent 2
    speaks again.  All the while robot3's certificate (role agent3) answers agent 2's
    measurements from a sixth host: in free mode as in lockstep the gate takes none of it."""
    from scenarios import triangle_yaml
    scenario = tmp_path / 'rejoin.yaml'
    scenario.write_text(triangle_yaml('rejoin', simulator={'mode': 'free', 'rate_hz': 100.0,
                                                           'command_timeout': 0.5},
                                      monitor={'hold_time': 1000.0, 'max_time': 40.0}))
    with netns.Hosts(6) as hosts, Graph(scenario, tmp_path / 'logs', env=base_env()) as graph:
        spawn_secure_formation(graph, hosts, pki, scenario, tmp_path / 'run')
        robot3 = tmp_path / 'robot3.xml'
        robot3.write_text(certs.profile_xml(pki['ca'] / 'host4', hub=(
            hosts.addresses[0], certs.tls_port(graph.env['ROS_DOMAIN_ID']))))
        graph.spawn('robot3', hosts.prefix_argv(6, [
            'env', f'FASTRTPS_DEFAULT_PROFILES_FILE={robot3}', 'PEER_NAME=robot3',
            f'OPENSSL_CONF={certs.OPENSSL_CONF}', 'ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET',
            sys.executable, PEER, 'act', '8', '1']))
        csv = tmp_path / 'run' / 'metrics.csv'
        assert wait_until(lambda: csv.exists() and csv.stat().st_size > 20_000, 40), \
            graph.tail('simulator')
        kill = subprocess.run(hosts.prefix_argv(1, ['ss', '-K', 'dst', hosts.addresses[2]]),
                              capture_output=True, text=True)
        assert hosts.addresses[2] in kill.stdout, kill          # the connection was there
        cut = time.monotonic()
        assert wait_until(lambda: 'agent2 speaks again' in graph.log('simulator'), 30), (
            graph.tail('simulator', 30) + graph.tail('agent2', 30))
        print(f'agent 2 speaks again {time.monotonic() - cut:.1f} s after its connection was '
              'killed')
        sim, agent = graph.log('simulator'), graph.log('agent2')
        assert graph.wait('robot3', timeout=20) == 0, graph.tail('robot3')
        seen = json.loads([line for line in graph.log('robot3').splitlines()
                           if line.startswith('{')][-1])
    assert seen['answered'] >= 50, seen
    assert f'the gate refused CN=host4 [agent3] at {hosts.addresses[5]}: writer on ' \
        'rt/agent2/cmd_vel' in sim, sim[-3000:]
    assert sim.index('agent2 silent for more than 0.5 s') < sim.index('agent2 speaks again')
    assert agent.count('rejoin_after 5 s): the link to the simulator is gone') == 1, agent
    assert agent.count('starting it again as a new process') == 1, agent
    assert agent.count('agent 2 up') == 2, agent


def wait_until(predicate, seconds):
    """Poll ``predicate`` (another process's files and logs) until it holds or ``seconds``."""
    deadline = time.monotonic() + seconds
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.1)
    return True
