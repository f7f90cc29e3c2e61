"""A stranger's connection churn against the secure hub, with and without its gate.

Fast DDS 2.14's TLS acceptor sleeps 200 ms on the thread that carries every TLS send of the
hub after each connection that closes or fails its handshake (docs/security.md), so a
stranger with no certificate could stall the formation by connecting and closing.  Here
the five nodes of a secure formation run free at 100 Hz (:func:`scenarios.triangle_yaml`,
dt = 0.01 s: real time) on the namespace hosts of :mod:`test_secure` (root only; skipped
elsewhere, with the reason), an enrolled probe on host 7 takes ``/ground_truth`` and notes
when each sample arrives, and the test counts the rows of the monitor's CSV as it grows.
A stranger on host 6 then connects and closes :data:`RATE` times a second for :data:`ON` s,
with bare TCP or with TLS handshakes (a self-signed certificate every other time, none
otherwise), and is quiet for :data:`OFF` s, in turn, one cycle each of :data:`CYCLES`.
Quiet and churn windows alternate so that the load of whatever else runs on the machine
falls on both alike; a quiet window is counted from :data:`SETTLE` s after the churn
stopped (a hub frozen by the last connection has caught up).

The rates in the churn windows of each kind, as a ratio to the run's quiet windows, at the
monitor and at the probe, must be above :data:`KEPT`, and no agent's watchdog may trip or
the simulator hold an agent still.  ``TRIFLEX_CHURN_BEFORE=1`` also runs the same with the
hub's own TLS acceptor (``TRIFLEX_GATE=off``), the figure before the gate, which only
reports (and checks that the stall shows); it is not part of the suite.
``TRIFLEX_CHURN_RATE`` sets another :data:`RATE` (1: the stall of each connection apart).
"""

import json
import os
import re
import signal
import subprocess
import sys
import time

import pytest

import netns
from scenarios import triangle_yaml
from test_hosts import NAMES, base_env
from test_secure import PEER, pki, spawn_secure_formation  # noqa: F401 (pki: a fixture)
from triflex_bringup import certs
from triflex_bringup.processes import Graph

REASON = netns.available()
pytestmark = [pytest.mark.hosts, pytest.mark.timeout(90)]
hosts_needed = pytest.mark.skipif(REASON is not None, reason=str(REASON))
BEFORE = os.environ.get('TRIFLEX_CHURN_BEFORE') == '1'

#: The stranger's connections per wall second (``TRIFLEX_CHURN_RATE``, default 10).
RATE = float(os.environ.get('TRIFLEX_CHURN_RATE') or 10.0)
ON, OFF = 1.5, 1.5          # s, wall: a cycle's churn, then quiet
CYCLES = 'tcp,tls,tcp,tls'  # one cycle each
SETTLE = 0.3                # s, wall: the start of a quiet window not counted
LEAD = 1.5                  # s, wall: the quiet window before the first churn
KEPT = 0.98                 # the least rate ratio, churn to quiet, with the gate
POLL = 0.05                 # s, wall: between two looks at the CSV
END = 17.0                  # s, simulated: the monitor's max_time (a run free at real time)
FREE = {'mode': 'free', 'rate_hz': 100.0, 'command_timeout': 0.5}


def churn_scenario(path):
    """Write the free 100 Hz run of :data:`END` s (never converged: a 1000 s hold)."""
    path.write_text(triangle_yaml('secure_churn', simulator=FREE,
                                  monitor={'hold_time': 1000.0, 'max_time': END}))
    return path


class Rows:
    """The complete rows of a CSV being written, counted as it grows, and when."""

    def __init__(self, path):
        self.path, self.seen, self.fh = path, [], None
        self.newlines = 0

    def sample(self):
        """Count the rows now; note (monotonic s, rows); return the rows."""
        if self.fh is None:
            try:
                self.fh = open(self.path, 'rb')
            except FileNotFoundError:
                return 0
        self.newlines += self.fh.read().count(b'\n')
        rows = max(0, self.newlines - 1)            # the header is no row
        self.seen.append((time.monotonic(), rows))
        return rows

    def watch(self, seconds):
        """Sample every :data:`POLL` s for ``seconds``; the (start, end) monotonic times."""
        start = time.monotonic()
        while time.monotonic() < start + seconds:
            self.sample()
            time.sleep(POLL)        # the CSV is another process's: nothing to wait on
        return start, time.monotonic()

    def at(self, t):
        """The rows at monotonic time ``t``, linear between two samples."""
        for (t0, r0), (t1, r1) in zip(self.seen, self.seen[1:]):
            if t0 <= t <= t1:
                return r0 + (r1 - r0) * (t - t0) / (t1 - t0) if t1 > t0 else r1
        raise ValueError(f'no sample around t = {t}')

    def rate(self, window):
        """Rows per wall second within ``window`` (start, end)."""
        return (self.at(window[1]) - self.at(window[0])) / (window[1] - window[0])

    def close(self):
        if self.fh is not None:
            self.fh.close()


def arrivals_in(times, window):
    """How many of the arrival ``times`` fall within ``window`` (start, end), and the
    longest wait (s) in it."""
    a, b = window
    inside = [t for t in times if a <= t <= b]
    edges = [a] + inside + [b]
    return len(inside), max(y - x for x, y in zip(edges, edges[1:]))


def stranger_churn(hosts, hub, env, rows, hostdir):
    """Run the churn cycles of :data:`CYCLES` from host 6, sampling ``rows`` the while;
    the cycles, as the churner says them (windows, attempts and outcomes)."""
    argv = [sys.executable, PEER, 'churn', hub[0], str(hub[1]), str(RATE), str(ON), str(OFF),
            CYCLES, str(hostdir)]
    proc = subprocess.Popen(hosts.prefix_argv(6, argv), env=env, stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        while proc.poll() is None:
            rows.watch(POLL)
        out, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    rows.watch(2 * POLL)                    # a sample after the last window
    assert proc.returncode == 0, err[-2000:]
    return json.loads(out.strip().splitlines()[-1])['cycles']


def start_probe(hosts, folder, hub, env, tmp_path):
    """The enrolled probe on host 7 (:func:`secure_peer.arrivals`) with the certificates of
    ``folder``, as a process."""
    profile = tmp_path / 'probe.xml'
    profile.write_text(certs.profile_xml(folder, hub=hub))
    env = dict(env, ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET', PEER_NAME='probe',
               FASTRTPS_DEFAULT_PROFILES_FILE=str(profile), OPENSSL_CONF=str(certs.OPENSSL_CONF))
    return subprocess.Popen(hosts.prefix_argv(7, [sys.executable, PEER, 'arrivals', '80']),
                            env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def probe_times(probe):
    """The probe's arrival times, once it is told to end (SIGINT)."""
    probe.send_signal(signal.SIGINT)
    out, err = probe.communicate(timeout=30)
    assert out.strip(), err[-2000:]
    return json.loads(out.strip().splitlines()[-1])['t']


def churn_run(folders, tmp_path, gated):
    """The run of the module's text, the hub behind its gate or not; what it measured."""
    scenario = churn_scenario(tmp_path / 'secure_churn.yaml')
    out = tmp_path / 'run'
    env = dict(base_env(), TRIFLEX_GATE='on' if gated else 'off')
    with netns.Hosts(7) as hosts, Graph(scenario, tmp_path / 'logs', env=env) as graph:
        hub = (hosts.addresses[0], certs.tls_port(graph.env['ROS_DOMAIN_ID']))
        stranger_env = dict(graph.env)
        stranger_env.pop('OPENSSL_CONF', None)
        spawn_secure_formation(graph, hosts, folders, scenario, out)
        probe = start_probe(hosts, folders['ca'] / 'member', hub, graph.env, tmp_path)
        rows = Rows(out / 'metrics.csv')
        try:
            wait_for_rows(rows, graph, 100)
            rows.watch(0.5)                                 # the start's transients
            lead = rows.watch(LEAD)
            cycles = stranger_churn(hosts, hub, stranger_env, rows, folders['self'])
            times = probe_times(probe)
            status = wait_monitor(graph, 60)
        finally:
            rows.close()
            if probe.poll() is None:
                probe.kill()
                probe.wait()
    logs = {name: graph.log(name) for name in NAMES}      # the gate's last line included
    summary = json.loads((out / 'summary.json').read_text())
    return {'rows': rows, 'times': times, 'lead': lead, 'cycles': cycles, 'status': status,
            'logs': logs, 'summary': summary}


def wait_for_rows(rows, graph, n, timeout=40.0):
    """Wait until the monitor's CSV has ``n`` rows (the run steps); fail with the logs."""
    deadline = time.monotonic() + timeout
    while rows.sample() < n:
        if time.monotonic() > deadline:
            pytest.fail(f'no {n} rows in {timeout:g} s:\n' + '\n'.join(
                f'--- {name}\n{graph.tail(name)}' for name in NAMES))
        time.sleep(POLL)


def wait_monitor(graph, timeout):
    """The monitor's exit status, at :data:`END`; the test fails with the logs otherwise."""
    try:
        return graph.wait('monitor', timeout=timeout)
    except subprocess.TimeoutExpired:
        pytest.fail(f'the run did not end in {timeout} s:\n' + '\n'.join(
            f'--- {name}\n{graph.tail(name)}' for name in NAMES))


def windows(lead, cycles):
    """The windows by kind, as lists of (start, end): ``'lead'`` the quiet one before any
    churn, ``'quiet'`` that and those between the churns, then the churns by kind."""
    out = {'lead': [lead], 'quiet': [lead]}
    for c in cycles:
        out.setdefault(c['kind'], []).append(tuple(c['on']))
        out['quiet'].append((c['off'][0] + SETTLE, c['off'][1]))
    return out


def figures(run, reference='quiet'):
    """By window kind: rates at the monitor and the probe (1/s), their ratios to those of
    the ``reference`` windows, and the longest wait for a sample at the probe (s)."""
    out = {}
    for kind, spans in windows(run['lead'], run['cycles']).items():
        seconds = sum(b - a for a, b in spans)
        rows = sum(run['rows'].at(b) - run['rows'].at(a) for a, b in spans)
        counted = [arrivals_in(run['times'], w) for w in spans]
        out[kind] = {'monitor_hz': rows / seconds,
                     'probe_hz': sum(n for n, _ in counted) / seconds,
                     'longest_s': max(w for _, w in counted)}
    for f in out.values():
        f['monitor_ratio'] = f['monitor_hz'] / out[reference]['monitor_hz']
        f['probe_ratio'] = f['probe_hz'] / out[reference]['probe_hz']
    return out


def watchdogs(run):
    """What tripped: agents' watchdogs, agents the simulator held still, its watchdog stops."""
    logs, sim = run['logs'], run['summary']['diagnostics'].get('simulator', {})
    return {'agent trips': sum(logs[f'agent{i}'].count('commanding zero velocity')
                               for i in (1, 2, 3)),
            'held still': logs['simulator'].count('treated as stopped'),
            'watchdog stops': sum(int(sim.get(f'watchdog stops agent{i}', 0))
                                  for i in (1, 2, 3))}


def long_waits(run, longer=0.1):
    """The probe's waits for a sample over ``longer`` s in the churn cycles: (when, s after
    the stranger's latest connection, how long), s."""
    times, out = run['times'], []
    starts = sorted(t for c in run['cycles'] for t in c['at'])
    begin, end = run['cycles'][0]['on'][0], run['cycles'][-1]['off'][1]
    for a, b in zip(times, times[1:]):
        if b - a > longer and begin <= a <= end:
            latest = max((t for t in starts if t <= a), default=float('nan'))
            out.append((round(a - begin, 2), round(a - latest, 3), round(b - a, 3)))
    return out


def report(gated, run, fig, tripped):
    """Print the figures, one line (``-s`` shows it)."""
    parts = [f'{name}: monitor {f["monitor_hz"]:.1f} Hz ({f["monitor_ratio"]:.3f}), probe '
             f'{f["probe_hz"]:.1f} Hz ({f["probe_ratio"]:.3f}), longest wait '
             f'{f["longest_s"] * 1e3:.0f} ms' for name, f in fig.items()]
    said = [f'{c["kind"]} {c["said"]}' for c in run['cycles']]
    print(f'secure churn, hub {"behind its gate" if gated else "without its gate"}: '
          + '; '.join(parts) + f'; churn {said}; {tripped}; waits over 0.1 s (s into the '
          f'churn, s after a connection, s): {long_waits(run)[:10]}')


@hosts_needed
@pytest.mark.parametrize('gated', [
    True, pytest.param(False, marks=pytest.mark.skipif(
        not BEFORE, reason='the hub without its gate, for the figure before it: '
                           'TRIFLEX_CHURN_BEFORE=1'))])
def test_a_strangers_connect_and_close_leaves_the_secure_formations_rate(
        pki, tmp_path, gated):  # noqa: F811 (pki: test_secure's fixture)
    run = churn_run(pki, tmp_path, gated)
    # without the gate the hub is still frozen between two churns: only the lead is quiet
    fig, tripped = figures(run, 'quiet' if gated else 'lead'), watchdogs(run)
    report(gated, run, fig, tripped)
    assert run['status'] == 0, run['logs']['monitor'][-3000:]
    assert all(c['attempts'] >= RATE * ON - 1 for c in run['cycles']), run['cycles']
    assert 90 < fig['lead']['monitor_hz'] < 101, fig
    if not gated:                   # the stall the gate removes (Fast DDS 2.14.5)
        assert fig['tcp']['monitor_ratio'] < 0.9, fig
        return
    for kind in ('tcp', 'tls'):
        assert fig[kind]['monitor_ratio'] > KEPT and fig[kind]['probe_ratio'] > KEPT, fig
    assert tripped == {'agent trips': 0, 'held still': 0, 'watchdog stops': 0}, tripped
    # every stranger's connection refused by the gate, none reached Fast DDS
    last = [line for line in run['logs']['simulator'].splitlines() if 'gate: stopped' in line]
    assert last, run['logs']['simulator'][-3000:]
    refused = int(re.search(r'refused (\d+)', last[-1]).group(1))
    assert refused >= sum(c['attempts'] for c in run['cycles']), last[-1]
