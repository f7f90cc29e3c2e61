"""Node-level behaviour: parameters with descriptors, refusals, stepping
modes and namespaces, on real rclpy nodes over real DDS."""

import math
import os
import subprocess

import pytest
from rclpy.parameter import Parameter

from tools.paths import executable
from triflex_agents.agent_node import AgentNode
from triflex_agents.params import StartupError
from triflex_sim.monitor_node import MonitorNode
from triflex_sim.sim_node import SimulatorNode

pytestmark = pytest.mark.timeout(120)


def test_agent_parameters_have_units_and_ranges(ros_context):
    node = AgentNode('agent2', context=ros_context, parameter_overrides=[Parameter('agent_id', value=2)])
    try:
        # open ends as the next double inside: the descriptor's range is exactly the set
        # of values the node (and FormationGains) accept, (-180, 180) deg and (0, 1e4] m
        d = node.describe_parameter('theta_deg')
        assert '[deg]' in d.description
        assert d.floating_point_range[0].from_value == math.nextafter(-180.0, 0.0)
        assert d.floating_point_range[0].to_value == math.nextafter(180.0, 0.0)
        d = node.describe_parameter('d1')
        assert '[m]' in d.description and d.floating_point_range[0].to_value == 1e4
        assert d.floating_point_range[0].from_value == math.nextafter(0.0, 1.0)
        assert node.describe_parameter('agent_id').read_only
        assert 'triangle' in node.describe_parameter('law').additional_constraints
    finally:
        node.destroy_node()


@pytest.mark.parametrize('name,value,words', [
    ('agent_id', 4, 'agent_id'), ('d1', -3.0, 'd1'), ('d2', 0.0, 'd2'),
    ('theta_deg', 180.0, 'theta'), ('law', 'rigid', 'law'), ('c', math.inf, 'c'),
    ('mu1', 'big', 'mu1'),
])
def test_agent_refuses_bad_start_up_values_naming_the_parameter(ros_context, name, value, words):
    with pytest.raises(StartupError, match=words):
        AgentNode('agent9', context=ros_context,
                  parameter_overrides=[Parameter('agent_id', value=2), Parameter(name, value=value)])


def test_agent_refuses_bad_run_time_values_and_keeps_the_old_one(ros_context):
    node = AgentNode('agent2', context=ros_context, parameter_overrides=[Parameter('agent_id', value=2)])
    try:
        for name, value in [('theta_deg', -180.0), ('d1', 0.0), ('c', math.nan), ('law', 'x')]:
            before = node.gains
            result, = node.set_parameters([Parameter(name, value=value)])
            assert not result.successful and name.split('_')[0] in result.reason
            assert node.gains == before
        result, = node.set_parameters([Parameter('theta_deg', value=90)])   # an integer is fine
        assert result.successful and node.gains.theta == pytest.approx(math.pi / 2)
    finally:
        node.destroy_node()


def test_simulator_and_monitor_refuse_bad_values(ros_context):
    with pytest.raises(StartupError, match='initial_positions'):
        SimulatorNode(context=ros_context, parameter_overrides=[Parameter('initial_positions', value=[1.0, 2.0])])
    with pytest.raises(StartupError, match='mode'):
        SimulatorNode(context=ros_context, parameter_overrides=[Parameter('mode', value='fast')])
    with pytest.raises(StartupError, match='d1'):
        MonitorNode(context=ros_context, parameter_overrides=[Parameter('d1', value=0.0)])


def test_a_refused_node_process_exits_with_status_2_and_the_reason():
    agent = executable('agent')
    proc = subprocess.run([str(agent), '--ros-args', '-p', 'agent_id:=2', '-p', 'theta_deg:=200.0'],
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=60,
                          env=dict(os.environ, ROS_LOG_DIR=os.environ.get('TMPDIR', '/tmp')))
    assert proc.returncode == 2, proc.stdout
    assert 'theta_deg' in proc.stdout and '180' in proc.stdout


def test_free_running_mode_forms_the_triangle(formation):
    """Free mode: the simulator steps on a 1 kHz wall timer (10x real time
    at dt = 0.01 s) with the latest command of each agent; the triangle of
    Fig. 4 still forms (bands as in the lockstep test, the angle's 0.2 deg
    allowing for commands a step old)."""
    f = formation('fig4_triangle', simulator={'mode': 'free', 'rate_hz': 1000.0},
                  monitor={'tolerance_angle_deg': 0.2})
    s = f.run(timeout_sec=100)
    assert s['converged'], s
    assert abs(s['final']['e1']) < 0.01 and abs(s['final']['e2']) < 0.01
    assert s['final']['angle_deg'] == pytest.approx(60.0, abs=0.2)


def test_a_formation_runs_inside_a_namespace(formation):
    f = formation('flexible', namespace='/f1')
    s = f.run(timeout_sec=40)
    assert s['converged']
    names = {n for n, _ in f.sim.get_topic_names_and_types()}
    for t in ('/f1/agent1/range_bearing', '/f1/agent2/cmd_vel', '/f1/ground_truth', '/f1/metrics'):
        assert t in names
    assert '/agent1/range_bearing' not in names
