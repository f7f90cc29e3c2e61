"""Partitions of a free-running formation across hosts (network namespaces).

The hosts and the way nodes start are those of :mod:`test_hosts`: host n runs
``scripts/node.sh ROLE SCENARIO --network lan`` (simulator, agent 1, 2, 3,
monitor), Fast DDS on UDPv4 only.  The scenario is the Fig. 4 triangle of
:func:`scenarios.triangle_yaml` (c = 5) in free mode at 100 Hz with dt = 0.01 s
(real time), the simulator's ``command_timeout`` 0.5 s (simulated), the agents'
``watchdog_timeout`` their default 1 s.  A partition is ``ip link set eth0
down`` in one host's namespace for 5 s, then up again.
"""

import json
import time

import pytest

import netns
from scenarios import triangle_yaml
from test_hosts import base_env, start_formation, wait_monitor
from test_processes import csv_rows, wait_for
from tools.launch import Graph

REASON = netns.available()
pytestmark = [pytest.mark.timeout(90),
              pytest.mark.skipif(REASON is not None, reason=str(REASON))]

DT = 0.01                   # s, simulated step (both runs)
CUT = 5.0                   # s, wall time a host's link is down (= 5 s simulated at 100 Hz)
FREE_100HZ = triangle_yaml(
    'hosts_partition', simulator={'mode': 'free', 'rate_hz': 100.0, 'command_timeout': 0.5},
    monitor={'tolerance_angle_deg': 0.2, 'max_time': 30.0})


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


@pytest.fixture
def scenario(tmp_path):
    path = tmp_path / 'free_100hz.yaml'
    path.write_text(FREE_100HZ)
    return path


def test_free_run_rides_out_a_cut_of_agent2s_host_and_returns_to_the_band(scenario, tmp_path):
    csv = tmp_path / 'run' / 'metrics.csv'
    with netns.Hosts(5) as hosts, Graph(scenario, tmp_path / 'logs', env=base_env()) as graph:
        start_formation(graph, hosts, scenario, 'lan', tmp_path / 'run')
        assert wait_for(lambda: len(times(csv)) >= 100, 30, poll=0.01), graph.tail('simulator')
        hosts.link(3, up=False)             # agent 2's host
        t_cut = times(csv)[-1]
        cut_at = time.monotonic()
        silent = wait_for(lambda: 'treated as stopped' in graph.log('simulator'), CUT, poll=0.01)
        time.sleep(max(0.0, cut_at + CUT - time.monotonic()))   # the cut lasts CUT s
        hosts.link(3, up=True)
        heal_wall = time.time()
        t_heal = times(csv)[-1]
        assert wait_monitor(graph, 40) == 0, graph.tail('monitor')
        agent2, simulator = graph.log('agent2'), graph.log('simulator')
    summary = json.loads((tmp_path / 'run' / 'summary.json').read_text())
    assert silent and 'agent2 speaks again' in simulator, simulator[-2000:]
    # agent 2 runs on /clock (use_sim_time), which stops reaching it with its link down:
    # its clock stands still, so its watchdog (a timer on that clock) cannot trip.
    trip = stamp_of(agent2, 'commanding zero velocity')
    tripped = 'no' if trip is None else f'{trip - heal_wall:+.2f} s after the heal'
    held = [r[3:5] for r in rows(csv) if t_cut + 0.6 < r[0] < t_heal - 0.1]
    assert len(held) > 300 and all(p == held[0] for p in held), len(held)   # agent 2 still
    assert summary['converged'], summary
    to_band = summary['settling_time'] - t_heal
    print(f'cut of agent 2 at t = {t_cut:.2f} s, heal at t = {t_heal:.2f} s, in band from '
          f't = {summary["settling_time"]:.2f} s: heal to band {to_band:.2f} s; '
          f'agent 2 watchdog tripped: {tripped}; held still '
          f'for {len(held)} samples')
    assert 0.0 < to_band < 20.0, to_band
