"""Partitions of a free-running formation across hosts (network namespaces).

The hosts and the way nodes start are those of :mod:`test_hosts`: host n runs
``scripts/node.sh ROLE SCENARIO --network lan`` (simulator, agent 1, 2, 3,
monitor), Fast DDS on UDPv4 only.  The scenario is the Fig. 4 triangle of
:func:`scenarios.triangle_yaml` (c = 5) in free mode at 100 Hz with dt = 0.01 s
(real time), the simulator's ``command_timeout`` 0.5 s (simulated), the agents'
``watchdog_timeout`` their default 1 s (steady wall time).  A partition is ``ip
link set eth0 down`` in one host's namespace for 5 s, then up again.

What a cut-off host itself reports is heard by ``tests/listen.py`` run in a
host's namespace (the cut host, or one still joined to it): the node's
diagnostics with the wall time they arrived.
"""

import json
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

import netns
from scenarios import triangle_yaml
from test_hosts import base_env, probe_env, start_formation, wait_monitor
from test_processes import csv_rows, wait_for
from triflex_bringup.processes import Graph

REASON = netns.available()
pytestmark = [pytest.mark.hosts, pytest.mark.timeout(90),
              pytest.mark.skipif(REASON is not None, reason=str(REASON))]

LISTEN = str(Path(__file__).resolve().parent / 'listen.py')
DT = 0.01                   # s, simulated step (both runs)
CUT = 5.0                   # s, wall time a host's link is down (= 5 s simulated at 100 Hz)
FREE = {'mode': 'free', 'rate_hz': 100.0, 'command_timeout': 0.5}
END = 15.0                  # s, simulated: the end of the run with two cuts


def free_100hz(links='auto', max_time=30.0):
    """The free 100 Hz scenario with the simulator's ``link_qos`` and monitor's ``max_time``."""
    return triangle_yaml('hosts_partition', simulator=dict(FREE, link_qos=links),
                         monitor={'tolerance_angle_deg': 0.2, 'max_time': max_time})


def rows(csv):
    """The complete lines of a CSV being written, as lists of floats."""
    return [[float(v) for v in r] for r in csv_rows(csv)]


def times(csv):
    """The t column of the complete lines of a CSV being written, s."""
    return [r[0] for r in rows(csv)]


def stamp_of(log, text):
    """The wall-clock stamp (s, rcutils' system time) of the first log line with ``text``."""
    for line in log.splitlines():
        if text in line and line.startswith('['):
            return float(line.split('] [', 1)[1].split(']', 1)[0])
    return None


def gaps(csv):
    """Steps missing from the CSV's t column: ``[(k_before, k_after), ...]`` (none: [])."""
    k = [round(t / DT) for t in times(csv)]
    return ([(-1, k[0])] if k and k[0] != 0 else []) + [
        (a, b) for a, b in zip(k, k[1:]) if b != a + 1]


class Listener:
    """``tests/listen.py`` on one host for ``seconds``, its lines in ``path``."""

    def __init__(self, hosts, host, env, seconds, path):
        self.path = Path(path)
        with open(self.path, 'w', encoding='utf-8') as out:
            self.proc = subprocess.Popen(
                hosts.prefix_argv(host, [sys.executable, LISTEN, str(seconds)]),
                env=probe_env(env, 'lan'), stdin=subprocess.DEVNULL, stdout=out,
                stderr=subprocess.STDOUT)

    def heard(self, name):
        """What node ``name`` reported so far: a list of (wall time, values)."""
        out = []
        for line in self.path.read_text(encoding='utf-8').splitlines():
            if line.startswith('{'):
                d = json.loads(line)
                if d['name'].rsplit('/', 1)[-1] == name:
                    out.append((d['wall'], d['values']))
        return out

    def stopped_between(self, name, start, end):
        """Wall times in [start, end] at which ``name`` said its watchdog had stopped it."""
        return [w for w, v in self.heard(name)
                if start <= w <= end and v.get('stopped by watchdog') == 'True']

    def close(self):
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()


def cut(hosts, host, seconds=CUT):
    """Cut ``host`` off for ``seconds`` (wall); the wall times (time.time()) of cut and heal."""
    hosts.link(host, up=False)
    down = time.time()
    time.sleep(seconds)         # the cut itself: a fixed time, nothing to wait for
    hosts.link(host, up=True)
    return down, time.time()


#: Wall time into a cut by which the monitor has written what it had queued before the cut
#: (a loaded machine's monitor runs up to about 1.5 s behind: 144 rows in one suite run).
DRAIN = 2.0


def cut_watching(hosts, host, count, seconds=CUT):
    """Cut ``host`` off like :func:`cut`; also the rows ``count()`` gained between ``DRAIN``
    into the cut and its heal: what came in while cut, past the monitor's own backlog."""
    hosts.link(host, up=False)
    down = time.time()
    time.sleep(DRAIN)           # the cut itself: fixed times, nothing to wait for
    drained = count()
    time.sleep(max(0.0, seconds - (time.time() - down)))
    grown = count() - drained
    hosts.link(host, up=True)
    return down, time.time(), grown


LINKS = ('auto', 'reliable')


@pytest.fixture(scope='module')
def agent2_cuts(tmp_path_factory):
    """The agent-2 cut of each of :data:`LINKS`, run at the same time (each on hosts and a
    bridge of its own, so neither hears the other), as futures of :func:`agent2_cut`."""
    with ThreadPoolExecutor(len(LINKS)) as pool:
        yield {links: pool.submit(agent2_cut, links, tmp_path_factory.mktemp(f'cut_{links}'))
               for links in LINKS}


@pytest.mark.parametrize('links', LINKS)
def test_free_run_rides_out_a_cut_of_agent2s_host_and_returns_to_the_band(links, agent2_cuts):
    """``auto`` is free mode's sensor_data links (the default), ``reliable`` the comparison."""
    agent2_cuts[links].result()


def agent2_cut(links, tmp_path):
    """Agent 2's host cut off for :data:`CUT` s in a free run with ``links``; asserts what
    the test says (it runs in a thread of :func:`agent2_cuts`: its hosts are named by the
    thread's id, a live one as :class:`netns.Hosts` needs)."""
    scenario = tmp_path / 'free_100hz.yaml'
    scenario.write_text(free_100hz(links))
    csv = tmp_path / 'run' / 'metrics.csv'
    with netns.Hosts(5, run_id=threading.get_native_id()) as hosts, \
            Graph(scenario, tmp_path / 'logs', env=base_env()) as graph:
        start_formation(graph, hosts, scenario, 'lan', tmp_path / 'run')
        listener = Listener(hosts, 3, graph.env, 40, tmp_path / 'listen3.jsonl')   # agent 2's
        try:
            assert wait_for(lambda: len(times(csv)) >= 100 and listener.heard('agent2'),
                            30, poll=0.01), graph.tail('simulator')
            t_cut = times(csv)[-1]
            down, up = cut(hosts, 3)
            t_heal = times(csv)[-1]
            assert wait_monitor(graph, 40) == 0, graph.tail('monitor')
        finally:
            listener.close()
        agent2, simulator = graph.log('agent2'), graph.log('simulator')
    summary = json.loads((tmp_path / 'run' / 'summary.json').read_text())
    assert 'treated as stopped' in simulator and 'agent2 speaks again' in simulator, \
        simulator[-2000:]
    # the watchdog runs on steady time: it trips while the host is cut off (its clock,
    # /clock, stands still), and the node says so on its own host
    said = listener.stopped_between('agent2', down, up)
    assert said, listener.heard('agent2')[-5:]
    trip = stamp_of(agent2, 'commanding zero velocity')
    assert trip is not None and down + 0.9 < trip < up, (trip - down, up - down)
    # agent 2 held still from command_timeout after the cut to the heal, every sample (the
    # simulator steps at 100 Hz or a little slower on a loaded machine)
    held = [r[3:5] for r in rows(csv) if t_cut + 0.6 < r[0] < t_heal - 0.1]
    assert len(held) >= round((t_heal - t_cut - 0.7) / DT) - 1 and len(held) > 200, \
        (len(held), t_cut, t_heal)
    assert all(p == held[0] for p in held)
    assert summary['converged'], summary
    sim = summary['diagnostics']['simulator']
    to_band = summary['settling_time'] - t_heal
    resumed = stamp_of(agent2, 'resuming') - up                 # its first fresh measurement
    spoke = stamp_of(simulator, 'agent2 speaks again') - up      # its first command back
    print(f'links {links}: cut of agent 2 at t = {t_cut:.2f} s, heal at t = {t_heal:.2f} s, in '
          f'band from t = {summary["settling_time"]:.2f} s: heal to band {to_band:.2f} s; '
          f'watchdog tripped {trip - down:.2f} s into the cut (heard on its host '
          f'{said[0] - down:.2f} s in); held still for {len(held)} samples; after the heal '
          f'fresh measurements in {resumed:.2f} s, its command back in {spoke:.2f} s; commands '
          f'applied late {sim["commands applied late"]} (most late {sim["most late s"]} s), '
          f'watchdog stops received {sim["watchdog stops agent2"]}')
    assert 0.0 < to_band < 20.0, to_band


def test_free_run_rides_out_cuts_of_the_simulators_host_and_the_monitors(tmp_path):
    """One run, two cuts: the simulator's host at t ~ 1 s (the agents stop by their watchdogs,
    the run goes on after the heal), then the monitor's host (no sample lost)."""
    scenario = tmp_path / 'free_100hz.yaml'
    scenario.write_text(free_100hz(max_time=END))
    csv = tmp_path / 'run' / 'metrics.csv'
    with netns.Hosts(5) as hosts, Graph(scenario, tmp_path / 'logs', env=base_env()) as graph:
        start_formation(graph, hosts, scenario, 'lan', tmp_path / 'run')
        listener = Listener(hosts, 5, graph.env, 40, tmp_path / 'listen5.jsonl')   # monitor's
        try:
            assert wait_for(lambda: len(times(csv)) >= 100 and all(
                listener.heard(f'agent{i}') for i in (1, 2, 3)), 30, poll=0.01), \
                graph.tail('simulator')
            before_sim = len(times(csv))
            sim_down, sim_up, during_sim = cut_watching(    # the simulator's host
                hosts, 1, lambda: len(times(csv)))
            assert wait_for(lambda: len(times(csv)) > before_sim + 550, 20, poll=0.01)
            before_mon = len(times(csv))
            mon_down, mon_up, during_mon = cut_watching(    # the monitor's host
                hosts, 5, lambda: len(times(csv)))
            assert wait_monitor(graph, 40) == 0, graph.tail('monitor')
        finally:
            listener.close()
        logs = {i: graph.log(f'agent{i}') for i in (1, 2, 3)}
    summary = json.loads((tmp_path / 'run' / 'summary.json').read_text())
    # every agent's watchdog stopped it while the simulator was cut off ...
    said = {i: listener.stopped_between(f'agent{i}', sim_down, sim_up) for i in (1, 2, 3)}
    assert all(said.values()), {i: listener.heard(f'agent{i}')[-3:] for i in (1, 2, 3)}
    trips = {i: stamp_of(logs[i], 'commanding zero velocity') for i in (1, 2, 3)}
    assert all(t is not None and sim_down + 0.9 < t < sim_up for t in trips.values()), trips
    resumed = {i: stamp_of(logs[i], 'resuming') for i in (1, 2, 3)}
    assert all(t is not None and t > sim_up for t in resumed.values()), resumed
    # ... and the run went on after the heal, to its end, without losing a sample
    t = times(csv)
    assert gaps(csv) == [], gaps(csv)[:10]
    assert all(abs(x - n * DT) < 1e-9 for n, x in enumerate(t))
    assert summary['samples'] == len(t) and t[-1] >= END - DT / 2, (summary['samples'], t[-1])
    assert summary['missing_samples'] == 0 and summary['gaps'] == []
    # nothing came in while cut (past what the monitor had queued before it)
    assert during_sim == 0 and during_mon == 0, (during_sim, during_mon)
    r = rows(csv)
    k_heal = before_sim + round(CUT / DT) + 100         # 1 s after the simulator's heal
    assert r[-1][1:7] != r[k_heal][1:7]                 # the formation moved on
    print(f'simulator cut {sim_up - sim_down:.1f} s from row {before_sim}: {during_sim} rows '
          f'from {DRAIN:g} s into the cut to its heal; watchdogs tripped '
          + ', '.join(f'agent{i} {trips[i] - sim_down:.2f} s' for i in (1, 2, 3))
          + ' into the cut; resumed '
          + ', '.join(f'{resumed[i] - sim_up:.2f} s' for i in (1, 2, 3))
          + f' after the heal; monitor cut {mon_up - mon_down:.1f} s from row {before_mon}: '
          f'{during_mon} rows from {DRAIN:g} s in; {len(t)} rows at the end (t = {t[-1]:.2f} s), '
          'none missing')
