"""Node-level behaviour: parameters with descriptors, refusals, stepping
modes and namespaces, on real rclpy nodes over real DDS."""

import math
import os
import subprocess
import sys
import time

import pytest
from rclpy.parameter import Parameter

from triflex_bringup.paths import executable
from triflex_agents.agent_node import AgentNode
from triflex_ros.params import StartupError
from triflex_sim.nodes.monitor_node import MonitorNode
from triflex_sim.nodes.sim_node import SimulatorNode

pytestmark = [pytest.mark.graph, pytest.mark.timeout(120)]


def test_agent_parameters_have_units_and_ranges(ros_context):
    node = AgentNode('agent2', context=ros_context,
                     parameter_overrides=[Parameter('agent_id', value=2)])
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
    # the robot's (docs/robots.md): lookahead > 0, limits >= 0, all finite, a known kinematics
    ('lookahead', 0.0, 'lookahead'), ('lookahead', -0.1, 'lookahead'),
    ('lookahead', math.inf, 'lookahead'), ('lookahead', math.nan, 'lookahead'),
    ('max_speed', -1.0, 'max_speed'), ('max_speed', math.nan, 'max_speed'),
    ('max_turn_rate', -0.5, 'max_turn_rate'), ('max_turn_rate', math.inf, 'max_turn_rate'),
    ('kinematics', 'tank', 'kinematics'),
])
def test_agent_refuses_bad_start_up_values_naming_the_parameter(ros_context, name, value, words):
    with pytest.raises(StartupError, match=words):
        AgentNode('agent9', context=ros_context,
                  parameter_overrides=[Parameter('agent_id', value=2),
                                       Parameter(name, value=value)])


def test_agent_refuses_bad_run_time_values_and_keeps_the_old_one(ros_context):
    node = AgentNode('agent2', context=ros_context,
                     parameter_overrides=[Parameter('agent_id', value=2)])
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
        SimulatorNode(context=ros_context,
                      parameter_overrides=[Parameter('initial_positions', value=[1.0, 2.0])])
    with pytest.raises(StartupError, match='mode'):
        SimulatorNode(context=ros_context, parameter_overrides=[Parameter('mode', value='fast')])
    with pytest.raises(StartupError, match='d1'):
        MonitorNode(context=ros_context, parameter_overrides=[Parameter('d1', value=0.0)])


@pytest.mark.processes
def test_a_refused_node_process_exits_with_status_2_and_the_reason():
    agent = executable('agent')
    proc = subprocess.run([str(agent), '--ros-args', '-p', 'agent_id:=2',
                           '-p', 'theta_deg:=200.0'],
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=60,
                          env=dict(os.environ, ROS_LOG_DIR=os.environ.get('TMPDIR', '/tmp')))
    assert proc.returncode == 2, proc.stdout
    assert 'theta_deg' in proc.stdout and '180' in proc.stdout


@pytest.mark.processes
@pytest.mark.parametrize('after_ms', [0, 5, 20])
def test_sigterm_while_a_node_is_being_built_stops_it_without_a_traceback(tmp_path, after_ms):
    """SIGTERM may come while the node is still being built (a launcher stopping a graph
    that is starting).  The signal goes in once the process has a DDS participant on its
    domain (its first bound RTPS port) and ``after_ms`` later, while the constructor
    creates its endpoints: the process ends with status 0, never with a traceback and
    status 1 (what rclpy's "context is invalid" error gave before runner.run_node
    treated it as the stop it is)."""
    from triflex_ros.domain import domain_in_use, free_domain_id
    domain = free_domain_id()
    env = dict(os.environ, ROS_LOG_DIR=str(tmp_path), ROS_DOMAIN_ID=str(domain))
    proc = subprocess.Popen([str(executable('agent')), '--ros-args', '-p', 'agent_id:=2'],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 30.0
        while not domain_in_use(domain) and proc.poll() is None and time.monotonic() < deadline:
            try:
                proc.wait(timeout=0.001)
            except subprocess.TimeoutExpired:
                pass
        assert domain_in_use(domain), 'the agent never joined its domain'
        try:
            proc.wait(timeout=after_ms / 1000.0)
        except subprocess.TimeoutExpired:
            pass
        proc.terminate()
        out, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert 'Traceback' not in out, out
    assert proc.returncode == 0, out


@pytest.mark.processes
def test_a_stop_signal_after_the_node_has_ended_does_not_kill_its_process(tmp_path):
    """Once run_node's node has ended, SIGTERM and SIGINT are ignored: ``ros2 launch``
    may send a SIGTERM to a node already ending after the terminal's Ctrl-C, and with the
    default handlers put back it died in the interpreter's teardown, status -15."""
    from triflex_ros.domain import free_domain_id
    script = (
        'import os, signal\n'
        'from rclpy.node import Node\n'
        'from rclpy.task import Future\n'
        'from triflex_ros.runner import run_node\n'
        'def build():\n'
        '    node = Node("ended_at_once")\n'
        '    node.finished = Future()\n'
        '    node.finished.set_result(None)\n'
        '    return node\n'
        'status = run_node(build)\n'
        'os.kill(os.getpid(), signal.SIGTERM)\n'
        'os.kill(os.getpid(), signal.SIGINT)\n'
        'print("still here, status", status, flush=True)\n')
    env = dict(os.environ, ROS_LOG_DIR=str(tmp_path), ROS_DOMAIN_ID=str(free_domain_id()))
    proc = subprocess.run([sys.executable, '-c', script], env=env, stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT, text=True, timeout=60)
    assert proc.returncode == 0, proc.stdout
    assert 'still here, status 0' in proc.stdout, proc.stdout
