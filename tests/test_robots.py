"""Robots, not points: unicycle agents and robots, axle-centre sensing, speed limits.

Five real nodes in one process over DDS, lockstep, as in tests/test_reference.py.  The
references are triflex_core.reference.simulate_robots (the same unicycle model and Euler
step, in world coordinates) and simulate (the paper's single integrators); the bounds are
triflex_core.kinematics' (derived in docs/robots.md).
"""

import csv
import math

import numpy as np
import pytest
from geometry_msgs.msg import TwistStamped
from rclpy.node import Node
from rclpy.parameter import Parameter

from scenarios import triangle_yaml
from triflex_core import kinematics as K
from triflex_core.control import formation_velocity
from triflex_agents.agent_node import AgentNode
from triflex_ros.interface import LINK_QOS, cmd_vel_topic
from triflex_ros.params import StartupError
from triflex_core import scenario
from triflex_core.metrics import batch_metrics
from triflex_core.reference import simulate, simulate_robots
from triflex_sim.nodes.sim_node import SimulatorNode
from triflex_core.world import LocalFrame, RobotModel, World, random_headings

from conftest import SCENARIOS

pytestmark = [pytest.mark.graph, pytest.mark.timeout(120)]

L = 0.2           # look-ahead, m
UNI = ['unicycle'] * 3


class CommandLog:
    """Every command each agent publishes, (linear.x, linear.y, angular.z), by agent."""

    def __init__(self, formation):
        self.node = Node('command_log', context=formation.context)
        self.got = {i: [] for i in (1, 2, 3)}
        for i in (1, 2, 3):
            self.node.create_subscription(
                TwistStamped, cmd_vel_topic(i),
                lambda m, i=i: self.got[i].append((m.twist.linear.x, m.twist.linear.y,
                                                   m.twist.angular.z)), LINK_QOS)
        formation.executor.add_node(self.node)
        formation.nodes.append(self.node)

    def array(self, i):
        return np.array(self.got[i]).reshape(-1, 3)


def run_data(f, timeout=60):
    s = f.run(timeout_sec=timeout)
    data = read_csv_with_headings(s['csv'])
    q = np.stack([np.stack([data[f'x{i}'], data[f'y{i}']], axis=1) for i in (1, 2, 3)], axis=1)
    return s, data, q


def read_csv_with_headings(path):
    with open(path, newline='') as fh:
        rows = list(csv.reader(fh))
    return {name: np.array([float(r[k]) for r in rows[1:]]) for k, name in enumerate(rows[0])}


def headings_rad(data):
    return np.radians(np.stack([data[f'psi{i}_deg'] for i in (1, 2, 3)], axis=1))


def wrapped(a):
    return np.abs(np.remainder(a + math.pi, 2 * math.pi) - math.pi)


CASES = {
    # three unicycles, headings drawn from heading_seed 7
    'unicycles': (UNI, {'heading_seed': 7}),
    # agents 1, 3 unicycles at given headings, agent 2 holonomic in a random frame
    'mixed': (['unicycle', 'holonomic', 'unicycle'],
              {'initial_headings_deg': [135.0, math.nan, -100.0], 'heading_seed': 3,
               'frame_seed': 11}),
}


@pytest.mark.parametrize('case', sorted(CASES))
def test_unicycle_fig4_with_controlled_points_is_the_unicycle_reference(formation, tmp_path, case):
    """Fig. 4 (c = 1, 60 deg), 20 s: every CSV row (controlled points and headings) is the
    centralised unicycle reference's to 1e-9 m and 1e-9 rad.  Against the single
    integrators of the controlled points (eq. pdyn1) the run differs only by Euler on the
    heading: each step puts a point within dt^2 u_y^2 / (2 l) of the point's step
    (kinematics.euler_point_error_bound), and the run stays within twice the sum of those
    over the run (O(dt); measured 0.064 m against a sum of 0.068 m for the unicycles)."""
    models, sim = CASES[case]
    f = formation('fig4_triangle', simulator=dict(sim, robot_models=models),
                  agents={'kinematics': 'unicycle', 'lookahead': L},
                  agent2={'kinematics': models[1]},
                  monitor={'output_dir': str(tmp_path), 'max_time': 20.0, 'hold_time': 1e6,
                           'headings': True})
    world = f.sim.world
    headings0 = world.headings.copy()
    uni = np.array([m == 'unicycle' for m in models])
    assert np.all(np.abs(headings0[uni]) > 0.1)
    if case == 'mixed':
        assert headings0[0] == pytest.approx(math.radians(135.0))
        assert abs(math.remainder(world.frames[1].angle, 2 * math.pi)) > 0.05
    log = CommandLog(f)
    s, data, q = run_data(f)
    steps = len(data['t']) - 1
    assert steps == 2000
    gains = f.agents[1].gains
    ref, ref_psi = simulate_robots(scenario.load(str(SCENARIOS / 'fig4_triangle.yaml'))
                                   .initial_positions, gains, 0.01, steps,
                                   [RobotModel(m, L) for m in models], headings0)
    assert np.max(np.abs(q - ref)) < 1e-9, np.max(np.abs(q - ref))
    assert np.max(wrapped(headings_rad(data) - ref_psi)) < 1e-9
    for i in np.flatnonzero(uni) + 1:       # a unicycle publishes (v, 0, omega)
        cmds = log.array(i)
        assert len(cmds) >= steps and np.all(cmds[:, 1] == 0.0) and np.any(cmds[:, 2] != 0.0)
    # against the single integrators of the controlled points
    points = simulate(ref[0], gains, 0.01, steps)
    u = formation_velocity(ref[:-1], gains)
    uy = -np.sin(ref_psi[:-1]) * u[..., 0] + np.cos(ref_psi[:-1]) * u[..., 1]
    local = np.where(uni, K.euler_point_error_bound(uy, L, 0.01), 0.0).sum(axis=0)
    dev = np.linalg.norm(q - points, axis=-1).max(axis=0)
    assert np.all(dev <= 2.0 * local.max() + 1e-12), (dev, local)
    assert dev.max() > 1e-4              # the heading's Euler step shows


def test_axle_centre_sensing_fig4_ends_within_the_bound(formation, tmp_path):
    """Three unicycles (l = 0.2 m) whose sensors see axle centres, Fig. 4 with c = 5 m/s:
    the robots stop with their axle centres on the target (1 cm, 0.1 deg) and their
    controlled points within kinematics.axle_sensing_bound: |e_k| <= 2 l = 0.4 m, angle
    within asin(2l/d1) + asin(2l/d2) = 3.06 deg.  The run is the reference's to 1e-9 m."""
    text = triangle_yaml('axle', simulator={'robot_models': UNI, 'sensed_point': 'axle',
                                            'heading_seed': 5},
                         monitor={'max_time': 40.0, 'hold_time': 1e6, 'headings': True})
    f = formation(text, agents={'kinematics': 'unicycle', 'lookahead': L},
                  monitor={'output_dir': str(tmp_path)})
    headings0 = f.sim.world.headings.copy()
    s, data, q = run_data(f)
    psi = headings_rad(data)
    bound = K.axle_sensing_bound(L, 30.0, 10.0)
    e1, e2, ang = batch_metrics(q[-1], 30.0, 10.0)
    assert abs(e1) <= bound.link_m and abs(e2) <= bound.link_m
    assert abs(ang - 60.0) <= bound.angle_deg
    assert max(abs(e1), abs(e2)) > 0.01            # the points are off: the effect shows
    a1, a2, ang_a = batch_metrics(K.axle_centre(q[-1], psi[-1], L), 30.0, 10.0)
    assert abs(a1) < 0.01 and abs(a2) < 0.01 and abs(ang_a - 60.0) < 0.1
    assert np.linalg.norm(q[-1] - q[-101], axis=-1).max() < 0.01       # stopped
    ref, _ = simulate_robots(q[0], f.agents[1].gains, 0.01, len(q) - 1,
                             [RobotModel('unicycle', L)] * 3, headings0, sense='axle')
    assert np.max(np.abs(q - ref)) < 1e-9


def test_holonomic_speed_limit_every_step_and_the_triangle_still_forms(formation, tmp_path):
    """max_speed 0.2 m/s on every agent (and as physics): no published command is longer,
    no step moves a robot faster, and the Fig. 4 triangle still forms (c = 5 m/s)."""
    vmax = 0.2
    text = triangle_yaml('limited', simulator={'robot_max_speed': [vmax] * 3},
                         monitor={'max_time': 120.0})
    f = formation(text, agents={'max_speed': vmax}, monitor={'output_dir': str(tmp_path)})
    log = CommandLog(f)
    s, data, q = run_data(f)
    assert s['converged'], s
    assert abs(s['final']['e1']) < 0.01 and abs(s['final']['angle_deg'] - 60.0) < 0.1
    for i in (1, 2, 3):
        cmds = log.array(i)
        assert len(cmds) >= len(q) - 1
        assert np.all(np.hypot(cmds[:, 0], cmds[:, 1]) <= vmax * (1 + 1e-12))
    speed = np.linalg.norm(np.diff(q, axis=0), axis=-1) / 0.01
    assert speed.max() <= vmax * (1 + 1e-9) and speed.max() > 0.99 * vmax


def test_unicycle_limits_every_step_and_physics_caps_a_faster_command(formation, tmp_path):
    """Unicycles with max_speed 0.3 m/s and max_turn_rate 1 rad/s: agents 1 and 3 publish
    within them, agent 2 (no limits of its own) publishes faster, yet the simulator's
    physics (the same limits) moves no robot faster on any step: |v| from the axle
    centres' steps, |omega| from the headings'."""
    vmax, wmax = 0.3, 1.0
    text = triangle_yaml('uni_limited', simulator={
        'robot_models': UNI, 'robot_max_speed': [vmax] * 3, 'robot_max_turn_rate': [wmax] * 3},
        monitor={'max_time': 10.0, 'hold_time': 1e6, 'headings': True})
    f = formation(text, agents={'kinematics': 'unicycle', 'lookahead': L, 'max_speed': vmax,
                                'max_turn_rate': wmax},
                  agent2={'max_speed': 0.0, 'max_turn_rate': 0.0},
                  monitor={'output_dir': str(tmp_path)})
    log = CommandLog(f)
    s, data, q = run_data(f)
    for i in (1, 3):
        cmds = log.array(i)
        assert np.all(np.abs(cmds[:, 0]) <= vmax * (1 + 1e-12))
        assert np.all(np.abs(cmds[:, 2]) <= wmax * (1 + 1e-12))
    fast = log.array(2)
    assert np.abs(fast[:, 0]).max() > 2 * vmax or np.abs(fast[:, 2]).max() > 2 * wmax
    psi = headings_rad(data)
    axle = K.axle_centre(q, psi, L)
    v = np.linalg.norm(np.diff(axle, axis=0), axis=-1) / 0.01
    w = wrapped(np.diff(psi, axis=0)) / 0.01
    assert v.max() <= vmax * (1 + 1e-6) and w.max() <= wmax * (1 + 1e-6)
    assert w.max() > 0.99 * wmax                    # the limit was reached


@pytest.mark.pure
def test_world_physics_caps_commands_keeping_direction_and_curvature():
    """World.step with commands far above the limits: a holonomic robot moves dt * vmax
    along its command's direction, a unicycle turns and drives on the same curvature."""
    robots = (RobotModel('holonomic', max_speed=0.5), RobotModel('unicycle', 0.25, 0.3, 2.0),
              RobotModel('holonomic'))
    w = World([0.0, 0.0, 10.0, 0.0, 0.0, 10.0], [LocalFrame(0.3), LocalFrame(), LocalFrame()],
              0.1, robots=robots, headings=[0.0, 0.5, 0.0])
    axle0 = w.axles[1].copy()
    w.step([[30.0, 40.0], [3.0, 40.0], [1.0, 0.0]])
    np.testing.assert_allclose(np.linalg.norm(w.positions[0]), 0.05)
    u_world = LocalFrame(0.3).vector_to_world([30.0, 40.0])
    np.testing.assert_allclose(w.positions[0] / 0.05, u_world / 50.0, atol=1e-12)
    s = min(0.3 / 3.0, 2.0 / 40.0)                                 # one factor: curvature kept
    assert w.headings[1] == pytest.approx(0.5 + 0.1 * 40.0 * s)
    np.testing.assert_allclose(w.axles[1] - axle0, 0.1 * 3.0 * s * np.array(
        [math.cos(0.5), math.sin(0.5)]), atol=1e-15)
    np.testing.assert_allclose(w.positions[2], [0.1, 10.0])          # unlimited
    assert random_headings(1) == random_headings(1) != random_headings(2)


def test_agent_refuses_bad_limits_at_run_time_and_applies_good_ones(ros_context):
    node = AgentNode('agent2', context=ros_context,
                     parameter_overrides=[Parameter('agent_id', value=2),
                                          Parameter('kinematics', value='unicycle')])
    try:
        for name, value in [('max_speed', -0.5), ('max_speed', math.nan),
                            ('max_turn_rate', -1.0), ('max_turn_rate', math.inf),
                            ('lookahead', 0.5), ('kinematics', 'holonomic')]:
            result, = node.set_parameters([Parameter(name, value=value)])
            assert not result.successful and name in result.reason, (name, result.reason)
            assert node._limits == (0.0, 0.0) and node._lookahead == 0.2
        result, = node.set_parameters([Parameter('max_speed', value=1)])     # an integer
        assert result.successful
        result, = node.set_parameters([Parameter('max_turn_rate', value=0.5)])
        assert result.successful and node._limits == (1.0, 0.5)
        # u = (3, 0.4) m/s: (v, omega) = (3, 2); s = min(1/3, 0.5/2) = 1/4
        assert node._command(3.0, 0.4) == pytest.approx((0.75, 0.5))
    finally:
        node.destroy_node()


@pytest.mark.parametrize('name,value', [
    ('robot_lookahead', [0.2, 0.0, 0.2]), ('robot_max_speed', [0.0, -1.0, 0.0]),
    ('robot_max_turn_rate', [0.0, 0.0, math.nan]), ('robot_models', ['holonomic', 'tank',
                                                                     'unicycle']),
    ('initial_headings_deg', [0.0, math.inf, 0.0]), ('sensed_point', 'wheel'),
])
def test_simulator_refuses_bad_robot_values_at_start_up(ros_context, name, value):
    with pytest.raises(StartupError, match=name):
        SimulatorNode(context=ros_context, parameter_overrides=[Parameter(name, value=value)])
