"""Formations of any size, distributed: real nodes over DDS, each agent in its own frame.

The scenarios are the shipped ones (ros_ws/src/triflex_bringup/scenarios): ``chain5``
(five agents on a chain, the distance law), ``hexagon`` (six on a ring), ``nonconvex_ring``
(six on the scale-free ring).  In lockstep the distributed run must follow the centralised
reference (triflex_core.reference.simulate of the scenario's law, triflex_core.laws) step
for step: every CSV row to 1e-9 m (measured: 5e-15 m over 1000 steps).
"""

import csv
import math

import numpy as np
import pytest
from rclpy.parameter import Parameter

from triflex_core import scenario
from triflex_core.metrics import shape_error
from triflex_core.reference import simulate

from conftest import SCENARIOS

pytestmark = [pytest.mark.graph, pytest.mark.timeout(120)]


def positions(path, n):
    """Return the CSV's times (s) and positions (rows, n, 2), m, read by column name."""
    with open(path, newline='') as fh:
        rows = list(csv.DictReader(fh))
    t = np.array([float(r['t']) for r in rows])
    p = np.array([[[float(r[f'x{j}']), float(r[f'y{j}'])] for j in range(1, n + 1)]
                  for r in rows])
    return t, p, rows


@pytest.mark.parametrize('name, agents, topology',
                         [('chain5', 5, 'chain'), ('hexagon', 6, 'ring')])
def test_distributed_run_of_n_agents_equals_the_reference(formation, tmp_path, name, agents,
                                                          topology):
    f = formation(name, monitor={'output_dir': str(tmp_path), 'max_time': 10.0,
                                 'hold_time': 1e6})
    assert [a.agent_id for a in f.agents] == list(range(1, agents + 1))
    assert f.sim.graph.topology == topology
    frames = f.sim.world.frames
    assert all(abs(math.remainder(fr.angle, 2 * math.pi)) > 1e-3 for fr in frames)
    assert len({fr.angle for fr in frames}) == agents        # every agent its own frame
    s = f.run(timeout_sec=90)
    sc = scenario.load(str(SCENARIOS / f'{name}.yaml'))
    t, got, rows = positions(s['csv'], agents)
    assert len(rows) == 1001
    links = agents - 1 if topology == 'chain' else agents
    assert [k for k in rows[0] if k.startswith('e')] == [f'e{k}' for k in range(1, links + 1)]
    ref = simulate(sc.initial_positions, sc.controller, sc.dt, len(rows) - 1)
    np.testing.assert_allclose(t, np.arange(len(rows)) * sc.dt, rtol=0, atol=1e-12)
    dev = float(np.max(np.abs(got - ref)))
    assert dev < 1e-9, dev
    print(f'\n{name}: {agents} agents on a {topology}, {len(rows)} rows, largest deviation '
          f'from the reference {dev:.2e} m')


def test_a_scale_free_ring_forms_and_one_distance_rescales_it_live(formation, tmp_path):
    """``nonconvex_ring`` forms its arrow at d1 = 20 m; at t = 35 s ``d1`` changes to 30 m on
    the two agents of link z1 (agents 1 and 2, through their parameters as ``ros2 param
    set`` does), nothing else: the whole arrow grows by half and holds its shape."""
    f = formation('nonconvex_ring', monitor={'output_dir': str(tmp_path), 'max_time': 80.0,
                                             'hold_time': 1e6})
    sc = scenario.load(str(SCENARIOS / 'nonconvex_ring.yaml'))
    desired = sc.controller.shape()
    assert f.spin_until(_at_step(f, 3500), 60)
    for agent in f.agents[:2]:
        result = agent.set_parameters([Parameter('d1', value=30.0)])[0]
        assert result.successful, result.reason
    refused = f.agents[0].set_parameters([Parameter('d1', value=-1.0)])[0]
    assert not refused.successful and 'd1' in refused.reason
    s = f.run(timeout_sec=90)
    t, p, _ = positions(s['csv'], 6)
    before = p[np.searchsorted(t, 34.99)]
    after = p[-1]
    assert shape_error(before, desired) < 0.01
    assert shape_error(after, 1.5 * desired) < 0.01, shape_error(after, 1.5 * desired)
    assert math.hypot(*(after[0] - after[1])) == pytest.approx(30.0, abs=0.01)
    print(f'\nrescaled live: shape error {shape_error(before, desired):.4f} m at d1 = 20 m '
          f'(t = 35 s), {shape_error(after, 1.5 * desired):.4f} m at d1 = 30 m (t = {t[-1]:g} s)')


def _at_step(f, step):
    """Return a future done once the simulator has published ``step``."""
    from rclpy.task import Future
    done = Future()

    def check():
        if f.sim.step >= step and not done.done():
            done.set_result(True)

    timer = f.sim.create_timer(0.01, check)
    done.add_done_callback(lambda _: timer.cancel())
    return done


def test_an_agent_beyond_the_formation_is_refused(ros_context):
    from triflex_agents.agent_node import AgentNode
    from triflex_ros.params import StartupError
    args = ['--ros-args', '--params-file', str(SCENARIOS / 'square.yaml')]
    with pytest.raises(StartupError, match='agent_id 5 is not in a formation of 4 agents'):
        AgentNode('agent5', context=ros_context, cli_args=args,
                  parameter_overrides=[Parameter('agent_id', value=5)])


def test_speed_limited_unicycles_hold_a_ring_as_the_reference_does(formation, tmp_path):
    """``unicycle_ring``: four unicycles (l = 0.2 m) on the distance ring, each limited to
    0.5 m/s and 1 rad/s by its agent and by physics: every row of the first 20 s (controlled
    points and headings) is the centralised robot reference's (reference.simulate_robots
    of the same law and limits) to 1e-9 m and 1e-9 rad, the limits bind (the fastest
    law asks for more than 2 m/s at the start), and the square forms."""
    from triflex_core.reference import simulate_robots
    f = formation('unicycle_ring', monitor={'output_dir': str(tmp_path), 'max_time': 20.0,
                                            'hold_time': 1e6})
    world = f.sim.world
    headings0 = world.headings.copy()
    assert all(r.unicycle and r.max_speed == 0.5 and r.max_turn_rate == 1.0
               for r in world.robots)
    s = f.run(timeout_sec=90)
    sc = scenario.load(str(SCENARIOS / 'unicycle_ring.yaml'))
    t, q, rows = positions(s['csv'], 4)
    psi = np.radians([[float(r[f'psi{j}_deg']) for j in range(1, 5)] for r in rows])
    ref, ref_psi = simulate_robots(sc.initial_positions, sc.controller, sc.dt, len(rows) - 1,
                                   world.robots, headings0)
    assert np.max(np.abs(q - ref)) < 1e-9, np.max(np.abs(q - ref))
    turn = np.angle(np.exp(1j * (psi - ref_psi)))
    assert np.max(np.abs(turn)) < 1e-9
    wanted = np.linalg.norm(sc.controller.velocity(q[0]), axis=-1).max()
    speed = np.linalg.norm(np.diff(q, axis=0), axis=-1).max() / sc.dt
    assert wanted > 2.0 and speed <= 0.5 + 0.2 * 1.0 + 1e-9   # |v| <= 0.5, |l omega| <= 0.2
    assert s['final']['shape_error'] < 0.5
