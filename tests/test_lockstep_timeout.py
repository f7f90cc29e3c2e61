"""A dead agent in a lockstep run: the simulator's ``lockstep_timeout``.

After ``lockstep_timeout`` wall seconds without an answer the step proceeds with the silent
agent held still (zero command); the other agents move on, the event is counted in the
simulator's diagnostics and in ``summary.json``, and the agent rejoins when it answers
again.  First in one process (agent 2's node taken off the executor and put back), then with
real processes (agent 2's process killed with SIGKILL and started again).

The triangle law with c = 5 (Fig. 4's start, theta = 60 deg) forms within some 20 s of
simulated time.  While agent 2 stands still the other two move along their links to it
(the flexible law), so the inter-angle cannot change: taken off at t ~ 1 s, when the
angle is near 97 deg (the reference model), the run cannot converge before agent 2 returns.
"""

import json
import re
import time

import numpy as np
import pytest

from scenarios import triangle_yaml
from test_formation import read_csv
from test_processes import Graph, csv_rows, last_t, wait_for

pytestmark = [pytest.mark.graph, pytest.mark.timeout(240)]

DT = 0.01       # s, the scenarios' step


def spin_until(executor, predicate, timeout_sec):
    deadline = time.monotonic() + timeout_sec
    while not predicate() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.02)
    return predicate()


def test_one_process_an_agent_off_the_executor_is_held_still_and_rejoins(formation, tmp_path):
    f = formation('fig4_triangle', simulator={'lockstep_timeout': 0.5}, agent2={'c': 5.0},
                  monitor={'output_dir': str(tmp_path), 'max_time': 1e4})
    ex, sim = f.executor, f.sim
    assert spin_until(ex, lambda: sim.step > 100, 30)
    s_remove = sim.step
    ex.remove_node(f.agents[1])
    t0 = time.monotonic()
    assert spin_until(ex, lambda: 2 in sim.held, 10), sim.diagnostics()
    waited = time.monotonic() - t0
    k = sim.stepper.held_since[2]
    assert spin_until(ex, lambda: sim.step > k + 500, 30)           # the run goes on without it
    assert dict(sim.stepper.timeouts) == {2: 1}
    assert spin_until(ex, lambda: f.monitor.diagnostics.get('simulator', {}).get(
        'agents held') == 'agent2', 5), f.monitor.diagnostics
    assert f.monitor.diagnostics['simulator']['lockstep timeouts agent2'] == '1'
    s_add = sim.step
    ex.add_node(f.agents[1])
    assert spin_until(ex, lambda: 2 not in sim.held, 10)
    s_rejoin = sim.step
    assert sim.stepper.rejoins == 1
    s = f.run(timeout_sec=90)
    assert s['converged'], s
    assert abs(s['final']['e1']) < 0.01 and s['final']['angle_deg'] == pytest.approx(60.0, abs=0.1)
    assert s['lockstep_timeouts'] == 1
    diag = s['diagnostics']['simulator']
    assert (diag['lockstep timeouts agent2'], diag['rejoins'], diag['agents held']) == \
        ('1', '1', 'none'), diag
    assert {'agent1', 'agent2', 'agent3'} <= set(s['diagnostics'])   # the agents' counters too
    assert s['settling_time'] > s_rejoin * DT

    data = read_csv(s['csv'])
    row = {int(round(t / DT)): n for n, t in enumerate(data['t'])}     # step -> CSV row
    p = {j: np.stack([data[f'x{j}'], data[f'y{j}']], axis=1) for j in (1, 2, 3)}
    still = [row[n] for n in range(k, s_add + 1)]
    assert np.all(p[2][still] == p[2][row[k]])                        # exactly still
    assert np.any(p[2][row[k - 1]] != p[2][row[k]])                    # it moved until then
    assert np.abs(p[2][-1] - p[2][row[k]]).max() > 0.1                 # and again after
    for j in (1, 3):                                                   # the others did not wait
        assert np.abs(p[j][row[s_add]] - p[j][row[k]]).max() > 1e-3
    print(f'agent 2 off the executor at step {s_remove}: held from step {k} ({waited:.2f} s '
          f'wall later, lockstep_timeout 0.5 s), back at step {s_add}, rejoined by step '
          f'{s_rejoin}; in band from t = {s["settling_time"]:.2f} s '
          f'({s["settling_time"] - s_rejoin * DT:.2f} s of simulated time after the rejoin)')


def test_every_agent_gone_the_simulator_steps_at_real_time_and_they_all_rejoin(formation):
    """With nobody left to wait for, the lockstep steps go at real time (one per dt of wall
    time, a steady timer that can only lose ticks) instead of a busy loop that would starve
    the executor; the world stands still, and the agents rejoin when they are back."""
    f = formation('fig4_triangle', simulator={'lockstep_timeout': 0.3}, agent2={'c': 5.0},
                  monitor={'max_time': 1e4})
    ex, sim = f.executor, f.sim
    assert spin_until(ex, lambda: sim.step > 100, 30)
    for agent in f.agents:
        ex.remove_node(agent)
    assert spin_until(ex, lambda: sim.held == {1, 2, 3}, 10), sim.diagnostics()
    p_held = sim.world.positions.copy()
    s0, w0 = sim.step, time.monotonic()
    spin_until(ex, lambda: False, 1.0)                     # a second of wall time, spinning
    steps, wall = sim.step - s0, time.monotonic() - w0
    assert 10 < steps <= wall / DT + 2, (steps, wall)
    np.testing.assert_array_equal(sim.world.positions, p_held)
    for agent in f.agents:
        ex.add_node(agent)
    assert spin_until(ex, lambda: not sim.held, 10), sim.diagnostics()
    assert sim.stepper.rejoins == 3
    s = f.run(timeout_sec=90)
    assert s['converged'] and s['lockstep_timeouts'] == sum(sim.stepper.timeouts.values()) == 3
    print(f'every agent held: {steps} steps in {wall:.2f} s of wall time (dt = {DT} s); all '
          f'rejoined, in band from t = {s["settling_time"]:.2f} s')


LOCKSTEP_TRIANGLE = triangle_yaml(
    'lockstep_dead_agent', simulator={'mode': 'lockstep', 'dt': DT, 'lockstep_timeout': 2.0},
    monitor={'max_time': 100000.0})


@pytest.fixture
def graph(tmp_path):
    g = Graph(tmp_path, LOCKSTEP_TRIANGLE)
    try:
        yield g
    finally:
        g.close()


@pytest.mark.processes
def test_killed_agent_in_lockstep_is_held_still_rejoins_after_restart_and_is_reported(graph):
    """Agent 2's process is killed (SIGKILL) at t ~ 1 s of a lockstep run with
    lockstep_timeout = 2 s: the run goes on with agent 2 exactly still, a new agent 2
    process rejoins the lockstep, the triangle forms, and summary.json counts the timeout."""
    csv_path = graph.out / 'metrics.csv'
    graph.start_all()
    assert wait_for(lambda: last_t(csv_path) >= 1.0, 60), graph.log('simulator')
    graph.kill('agent2')
    w_kill = time.monotonic()
    t_kill = last_t(csv_path)
    pattern = re.compile(r'step (\d+): no command from agent2 for 2 s \(lockstep_timeout\)')
    assert wait_for(lambda: pattern.search(graph.log('simulator')), 30), graph.log('simulator')
    w_timeout = time.monotonic() - w_kill
    k = int(pattern.search(graph.log('simulator')).group(1))
    t_timeout = k * DT
    assert round(t_kill / DT) <= k          # the monitor cannot be ahead of the awaited step
    assert wait_for(lambda: last_t(csv_path) >= t_timeout + 20.0, 60), 'the CSV stopped growing'
    t_restart = last_t(csv_path)
    graph.start('agent2')
    w_restart = time.monotonic()
    rejoined = re.compile(r'agent2 answers again: rejoins the lockstep from step (\d+)')
    assert wait_for(lambda: rejoined.search(graph.log('simulator')), 60), graph.log('simulator')
    w_rejoin = time.monotonic() - w_restart
    t_rejoin = int(rejoined.search(graph.log('simulator')).group(1)) * DT
    assert t_rejoin >= t_restart
    assert wait_for(lambda: graph.procs['monitor'].poll() is not None, 120), 'no convergence'
    assert graph.procs['monitor'].returncode == 0
    summary = json.loads((graph.out / 'summary.json').read_text())
    assert summary['converged'], summary
    assert summary['final']['angle_deg'] == pytest.approx(60.0, abs=0.1)
    assert summary['settling_time'] > t_rejoin
    assert summary['lockstep_timeouts'] == 1, summary['diagnostics']
    sim = summary['diagnostics']['simulator']
    assert (sim['lockstep timeouts agent2'], sim['rejoins'], sim['agents held']) == \
        ('1', '1', 'none'), sim

    rows = csv_rows(csv_path)
    t = np.array([float(r[0]) for r in rows])
    p2 = np.array([[float(r[3]), float(r[4])] for r in rows])
    step = np.round(t / DT).astype(int)
    held = (step >= k) & (t <= t_restart)
    assert held.sum() >= 1000                                  # 20 s of steps while it was dead
    assert np.all(p2[held] == p2[held][0])                     # agent 2 did not move at all
    assert np.abs(p2[-1] - p2[held][0]).max() > 0.1            # until it came back
    log = graph.log('simulator')
    assert log.count('(lockstep_timeout)') == 1 and len(rejoined.findall(log)) == 1
    settled = summary['settling_time']
    print(f'agent 2 killed at t = {t_kill:.2f} s; held from step {k} (t = {t_timeout:.2f} s, '
          f'{w_timeout:.2f} s wall after the kill); restarted at t = {t_restart:.2f} s, rejoined '
          f'at t = {t_rejoin:.2f} s ({w_rejoin:.2f} s wall after the restart); in band from '
          f't = {settled:.2f} s ({settled - t_rejoin:.2f} s of simulated time after the rejoin); '
          f'final e1 {summary["final"]["e1"]:+.5f} m '
          f'angle {summary["final"]["angle_deg"]:+.4f} deg')
