"""The relay to a base that takes an unstamped Twist (triflex_core.relay, relay_node).

Its logic against exact sequences (no ROS), then the node on real rclpy over real DDS: an
agent's stamped commands in, the same twists out as ``Twist`` to a subscriber standing for the
base, a non-finite command dropped and counted, one zero twist after the agent falls silent,
bad parameters refused with the reason; and ``scripts/node.sh``'s command line for it.
"""

import math
import time

import pytest
from rclpy.parameter import Parameter

from triflex_bringup import processes as launch
from triflex_bringup.node import role_name, size_problem
from triflex_ros.params import StartupError
from triflex_core.relay import ZERO, Relay

from conftest import SCENARIOS

pytestmark = [pytest.mark.graph, pytest.mark.timeout(60)]


@pytest.mark.pure
def test_commands_go_on_unchanged_and_a_silence_after_motion_sends_one_stop():
    r = Relay(timeout=0.5)
    assert r.tick(10.0) is None                         # nothing passed on yet: no stop
    assert r.command((0.3, 0.0, 0.0, 0.0, 0.0, -0.7), 0.0) == (0.3, 0.0, 0.0, 0.0, 0.0, -0.7)
    assert r.tick(0.49) is None
    assert r.tick(0.5) == ZERO                          # the agent fell silent while moving
    assert r.tick(5.0) is None                          # one stop, not a stream of them
    assert r.command((math.nan, 0, 0, 0, 0, 0), 6.0) is None
    assert r.command((0, 0, 0, 0, 0, math.inf), 6.1) is None
    assert r.tick(7.0) is None                          # a dropped command moves nothing
    assert r.command(ZERO, 8.0) == ZERO                 # the agent's own stop goes on
    assert r.tick(9.0) is None                          # and needs no second one
    assert r.counters() == {'commands received': 4, 'commands forwarded': 2,
                            'dropped non-finite': 2, 'timeout stops': 1}
    off = Relay(timeout=0.0)
    off.command((1.0, 0, 0, 0, 0, 0), 0.0)
    assert off.tick(1e6) is None
    for bad in (-0.1, math.nan, math.inf):
        with pytest.raises(ValueError, match='timeout'):
            Relay(bad)


def test_the_relay_node_passes_twists_on_drops_non_finite_and_stops_a_silent_agent(
        ros_context):
    from geometry_msgs.msg import Twist, TwistStamped

    from triflex_ros.interface import link_qos
    from triflex_agents.relay_node import BASE_CMD_VEL, RelayNode
    from triflex_ros.runner import make_executor
    relay = RelayNode('relay2', context=ros_context,
                      parameter_overrides=[Parameter('agent_id', value=2),
                                           Parameter('timeout', value=0.3)])
    peer = rclpy_node('peer', ros_context)
    ex = make_executor(context=ros_context)
    try:
        got = []
        agent = peer.create_publisher(TwistStamped, 'agent2/cmd_vel', link_qos('reliable'))
        peer.create_subscription(Twist, BASE_CMD_VEL, got.append, 10)
        ex.add_node(relay)
        ex.add_node(peer)
        assert spin_until(ex, lambda: agent.get_subscription_count() == 1
                          and relay._pub.get_subscription_count() == 1, 20)
        cmd = TwistStamped()
        cmd.header.frame_id = 'agent2'
        sent = [(0.25, -0.5), (math.nan, 0.1), (0.125, 0.75)]
        for vx, wz in sent:
            cmd.twist.linear.x, cmd.twist.angular.z = vx, wz
            agent.publish(cmd)
        assert spin_until(ex, lambda: len(got) == 2, 10), got
        assert [(t.linear.x, t.angular.z) for t in got] == [(0.25, -0.5), (0.125, 0.75)]
        t0 = time.monotonic()
        assert spin_until(ex, lambda: len(got) == 3, 10), got          # the agent is silent
        waited = time.monotonic() - t0
        stop = got[2]
        assert (stop.linear.x, stop.linear.y, stop.angular.z) == (0.0, 0.0, 0.0)
        assert waited < 5.0, waited                  # 0.3 s timeout, checked every 0.075 s
        spin_until(ex, lambda: False, 0.5)
        assert len(got) == 3                                           # one stop only
        assert relay.relay.counters() == {'commands received': 3, 'commands forwarded': 2,
                                          'dropped non-finite': 1, 'timeout stops': 1}
    finally:
        ex.shutdown(timeout_sec=1.0)
        relay.destroy_node()
        peer.destroy_node()


@pytest.mark.parametrize('name,value', [('agent_id', 4), ('agent_id', 101), ('timeout', -1.0),
                                        ('timeout', math.inf), ('link_qos', 'fast')])
def test_the_relay_refuses_bad_start_up_values_naming_the_parameter(ros_context, name, value):
    from triflex_agents.relay_node import RelayNode
    with pytest.raises(StartupError, match=name):
        RelayNode('relay9', context=ros_context,
                  parameter_overrides=[Parameter(name, value=value)])


@pytest.mark.pure
def test_node_sh_starts_a_relay_with_its_agent_and_the_links_qos(tmp_path):
    assert role_name('relay', '2') == role_name('relay2') == 'relay2'
    with pytest.raises(ValueError, match='relay K'):
        role_name('relay', '0')
    assert 'the scenario has 3 agents' in size_problem(role_name('relay', '4'),
                                                       SCENARIOS / 'fig4_triangle.yaml')
    free = launch.write_overrides(tmp_path / 'free.yaml', 'simulator', {'mode': 'free'})
    argv = launch.node_command('relay2', [str(free)])
    assert argv[0].endswith('/triflex_agents/relay')
    assert argv[-4:] == ['-p', 'agent_id:=2', '-p', 'link_qos:=sensor_data']
    assert 'use_sim_time:=true' not in argv                 # steady time only


def rclpy_node(name, context):
    import rclpy
    return rclpy.create_node(name, context=context)


def spin_until(executor, predicate, timeout_sec):
    deadline = time.monotonic() + timeout_sec
    while not predicate() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.02)
    return predicate()
