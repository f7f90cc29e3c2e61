"""Faults, bad input and live changes (in one process, real rclpy over DDS).

Process faults with separate executables are in tests/test_processes.py.
"""

import math
import time

import numpy as np
import pytest
from geometry_msgs.msg import TwistStamped
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from sensor_msgs.msg import JointState

from triflex_agents.agent_node import AgentNode
from triflex_ros.interface import LINK_QOS, STOP_STAMP_NS, cmd_vel_topic, range_bearing_topic
from triflex_core.control import FormationGains
from triflex_ros.messages import encode_range_bearing, ns_to_stamp, stamp_to_ns
from triflex_ros.runner import make_executor
from triflex_core.studies import analysis
from triflex_core.metrics import batch_metrics
from triflex_core.reference import simulate

from test_formation import read_csv

pytestmark = [pytest.mark.graph, pytest.mark.timeout(150)]


def spin_until(executor, predicate, timeout_sec):
    deadline = time.monotonic() + timeout_sec
    while not predicate() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.02)
    return predicate()


# -- 1. parameters changed live through the real parameter service ------------

def test_live_angle_change_through_the_parameter_service(formation):
    """`ros2 param set /agent2 theta_deg 90` while the formation runs: the
    service accepts the integer, the triangle moves from 60 to 90 deg; a
    value out of range or of the wrong type is refused with the parameter's
    name and the old value stays (c = 5 m/s for a faster slow mode)."""
    f = formation('fig4_triangle', agent2={'c': 5.0}, monitor={'hold_time': 1e6, 'max_time': 1e6})
    ex = f.executor
    assert spin_until(ex, lambda: f.monitor.last and f.monitor.last['t'] > 30.0
                      and abs(f.monitor.last['angle_deg'] - 60.0) < 0.1, 60)
    client_node = f.sim  # any node of the graph can host the client
    client = AsyncParameterClient(client_node, 'agent2')
    assert client.wait_for_services(timeout_sec=10.0)

    def call(params):
        fut = client.set_parameters(params)
        assert spin_until(ex, fut.done, 10.0)
        return fut.result().results[0]

    r = call([Parameter('theta_deg', value=90)])
    assert r.successful, r.reason
    t_change = f.monitor.last['t']
    assert spin_until(ex, lambda: abs(f.monitor.last['angle_deg'] - 90.0) < 0.1
                      and abs(f.monitor.last['e1']) < 0.01, 60)
    assert f.monitor.last['t'] > t_change
    print(f'theta 60 -> 90 deg at t = {t_change:.2f} s: within 0.1 deg and 1 cm after '
          f'{f.monitor.last["t"] - t_change:.2f} s')

    for bad, words in [(Parameter('theta_deg', value=180.0), 'theta'),
                       (Parameter('theta_deg', value='ninety'), "'theta_deg'"),
                       (Parameter('d1', value=-5.0), 'd1')]:
        r = call([bad])
        assert not r.successful and words in r.reason, r.reason
    fut = client.get_parameters(['theta_deg', 'd1'])
    assert spin_until(ex, fut.done, 10.0)
    assert [v.double_value for v in fut.result().values] == [90.0, 30.0]
    assert f.agents[1].gains.theta == pytest.approx(math.pi / 2)


# -- 2. bad measurements ----------------------------------------------------------

class Prober:
    """A node that talks to one agent as the simulator would."""

    def __init__(self, context, agent_id, **agent_params):
        import rclpy
        self.agent = AgentNode(f'agent{agent_id}', context=context, parameter_overrides=[
            Parameter(k, value=v) for k, v in dict(agent_params, agent_id=agent_id).items()])
        self.node = rclpy.create_node('prober', context=context)
        self.pub = self.node.create_publisher(JointState, range_bearing_topic(agent_id), LINK_QOS)
        self.cmds = []
        self.node.create_subscription(TwistStamped, cmd_vel_topic(agent_id), self.cmds.append,
                                      LINK_QOS)
        self.executor = make_executor(context)
        self.executor.add_node(self.agent)
        self.executor.add_node(self.node)
        assert spin_until(self.executor, lambda: self.pub.get_subscription_count() > 0
                          and self.agent._pub.get_subscription_count() > 0, 10)

    def now_ns(self):
        return self.agent.get_clock().now().nanoseconds

    def send(self, measurements=None, names=None, values=None, stamp_ns=None):
        msg = JointState()
        ns_to_stamp(self.now_ns() if stamp_ns is None else stamp_ns, msg.header.stamp)
        if measurements is not None:
            encode_range_bearing(msg, measurements)
        else:
            msg.name, msg.position = names, values
        self.pub.publish(msg)

    def close(self):
        self.executor.shutdown(timeout_sec=1.0)
        self.agent.destroy_node()
        self.node.destroy_node()


def test_bad_measurements_are_dropped_counted_and_never_crash_the_agent(ros_context):
    p = Prober(ros_context, 2)
    try:
        good = [(1, 30.0, 0.5), (3, 10.0, 2.0)]
        sent = []

        def processed():
            return p.agent.commands_sent + sum(p.agent.dropped.values())

        def send(kind, **kw):
            # one at a time: a burst deeper than the QoS history would lose messages
            before = processed()
            p.send(**kw)
            sent.append(kind)
            assert spin_until(p.executor, lambda: processed() == before + 1, 5), kind

        send('ok', measurements=good)
        send('non-finite', measurements=[(1, math.nan, 0.5), (3, 10.0, 2.0)])
        send('non-finite', measurements=[(1, 30.0, math.inf), (3, 10.0, 2.0)])
        send('negative range', measurements=[(1, -1.0, 0.5), (3, 10.0, 2.0)])
        send('unexpected neighbour', measurements=good + [(4, 5.0, 0.0)])
        send('missing neighbour', measurements=[(1, 30.0, 0.5)])
        send('malformed', names=['agent1/range_m', 'agent1/bearing_rad', 'agent3/range_m'],
             values=[30.0, 0.5, 10.0])                                  # unpaired channel
        send('malformed', names=['agent1/range_m'], values=[30.0, 0.5])   # lengths differ
        send('malformed', names=['speed'], values=[1.0])
        send('future stamp', measurements=good, stamp_ns=p.now_ns() + 10 * 10**9)
        send('stale stamp', measurements=good, stamp_ns=p.now_ns() - 10 * 10**9)
        # coincident: link 1 is silent
        send('ok', measurements=[(1, 0.0, 0.5), (3, 10.0, 2.0)])
        send('ok', measurements=good)
        n_ok = sent.count('ok')
        assert processed() == len(sent)
        assert spin_until(p.executor, lambda: len(p.cmds) == n_ok, 5)
        expected = {k: sent.count(k) for k in set(sent) if k != 'ok'}
        assert dict(p.agent.dropped) == expected
        assert p.agent.coincident == 1
        for cmd in p.cmds:
            assert math.isfinite(cmd.twist.linear.x) and math.isfinite(cmd.twist.linear.y)
        # the coincident message: only agent 2's link to agent 3 acts (e2 = 0 here), so zero;
        # the last, normal one: the full law
        u = p.cmds[-1].twist.linear
        assert math.hypot(u.x, u.y) > 0.1
        assert p.agent.diagnostics()['dropped non-finite'] == 2
    finally:
        p.close()


# -- 3. stale data: the agent's watchdog and the simulator's silent agent ----------

def test_watchdog_stops_the_agent_once_and_resumes(ros_context):
    p = Prober(ros_context, 1, watchdog_timeout=0.3)
    try:
        p.send(measurements=[(2, 35.0, 0.0)])
        assert spin_until(p.executor, lambda: len(p.cmds) == 1, 5)
        assert p.cmds[0].twist.linear.x == pytest.approx(5.0)       # e1 = 5 m towards agent 2
        assert spin_until(p.executor, lambda: p.agent.stopped_by_watchdog, 3)
        assert spin_until(p.executor, lambda: len(p.cmds) == 2, 2)
        assert (p.cmds[1].twist.linear.x, p.cmds[1].twist.linear.y) == (0.0, 0.0)
        spin_until(p.executor, lambda: False, 1.0)                   # stays stopped, says it once
        assert p.agent.watchdog_trips == 1 and len(p.cmds) == 2
        p.send(measurements=[(2, 32.0, 0.0)])
        assert spin_until(p.executor, lambda: len(p.cmds) == 3, 5)
        assert not p.agent.stopped_by_watchdog and p.cmds[2].twist.linear.x == pytest.approx(2.0)
    finally:
        p.close()


def test_the_watchdog_trips_on_steady_time_while_the_node_clock_stands_still(ros_context):
    """On simulated time with no /clock (a host cut off from the simulator) the agent's
    clock stands at 0; the watchdog still trips after watchdog_timeout of wall time, and
    its zero command carries the stop stamp (-1 s), which no measurement has."""
    p = Prober(ros_context, 1, watchdog_timeout=0.3, use_sim_time=True)
    try:
        assert p.now_ns() == 0
        p.send(measurements=[(2, 35.0, 0.0)], stamp_ns=0)
        assert spin_until(p.executor, lambda: len(p.cmds) == 1, 5)
        assert stamp_to_ns(p.cmds[0].header.stamp) == 0          # an answer: the step's stamp
        t0 = time.monotonic()
        assert spin_until(p.executor, lambda: len(p.cmds) == 2, 3)
        waited = time.monotonic() - t0
        assert p.now_ns() == 0 and p.agent.watchdog_trips == 1    # the clock stood still
        stop = p.cmds[1]
        assert stamp_to_ns(stop.header.stamp) == STOP_STAMP_NS
        assert (stop.twist.linear.x, stop.twist.linear.y) == (0.0, 0.0)
        assert 0.25 < waited < 1.5, waited
    finally:
        p.close()


def test_an_agent_that_never_had_a_measurement_leaves_after_join_within(ros_context):
    """A secure member whose connection came up and carried nothing never gets a
    measurement: with ``join_within`` it ends (LINK_LOST) that long after its start, for
    ``scripts/node.sh`` to start it again; one that got a measurement in time stays."""
    from triflex_core.csvlog import LINK_LOST
    t0 = time.monotonic()
    p = Prober(ros_context, 1, join_within=0.6)
    try:
        assert spin_until(p.executor, lambda: p.agent.finished.done(), 3)
        assert p.agent.exit_status == LINK_LOST and 0.6 <= time.monotonic() - t0 < 3
    finally:
        p.close()
    p = Prober(ros_context, 1, join_within=0.6)
    try:
        p.send(measurements=[(2, 35.0, 0.0)])
        assert spin_until(p.executor, lambda: len(p.cmds) == 1, 5)
        spin_until(p.executor, lambda: p.agent.finished.done(), 1.0)
        assert not p.agent.finished.done() and p.agent.exit_status == 0
    finally:
        p.close()


def test_an_agent_on_other_links_than_the_simulators_is_told_so(ros_context):
    """A sensor_data agent (best effort) and a reliable simulator: its commands could never
    reach the simulator (a reliable reader, a best-effort writer), and both ends log it."""
    import rclpy

    from triflex_ros.interface import link_event_callbacks

    class Said:
        def __init__(self):
            self.errors = []

        def error(self, text, **_):
            self.errors.append(text)

    agent = AgentNode('agent1', context=ros_context, parameter_overrides=[
        Parameter('agent_id', value=1), Parameter('link_qos', value='sensor_data')])
    said = Said()
    sim = rclpy.create_node('sim_end', context=ros_context)
    ex = make_executor(ros_context)
    try:
        sim.create_subscription(TwistStamped, cmd_vel_topic(1), lambda _: None, LINK_QOS,
                                event_callbacks=link_event_callbacks(
                                    said, cmd_vel_topic(1), 'reliable', publisher=False))
        ex.add_node(agent)
        ex.add_node(sim)
        assert spin_until(ex, lambda: said.errors, 10)
        assert 'RELIABILITY' in said.errors[0] and 'will never connect' in said.errors[0]
        assert agent.link_qos == 'sensor_data' and agent._pub.get_subscription_count() == 0
    finally:
        ex.shutdown(timeout_sec=1.0)
        sim.destroy_node()
        agent.destroy_node()


def test_free_running_simulator_stops_a_silent_agent_and_it_recovers(formation):
    """Agent 2 goes silent (its node leaves the executor); after
    command_timeout the simulator holds it still instead of applying its
    last command forever; when it returns the triangle forms."""
    f = formation('fig4_triangle',
                  simulator={'mode': 'free', 'rate_hz': 500.0, 'command_timeout': 0.5},
                  agent2={'c': 5.0}, monitor={'hold_time': 2.0, 'tolerance_angle_deg': 0.2})
    ex = f.executor
    assert spin_until(ex, lambda: f.sim.step > 500, 30)
    ex.remove_node(f.agents[1])
    assert spin_until(ex, lambda: 2 in f.sim.silent, 10)
    p_held = f.sim.world.positions[1].copy()
    t_held = f.sim.step
    assert spin_until(ex, lambda: f.sim.step > t_held + 500, 30)
    np.testing.assert_array_equal(f.sim.world.positions[1], p_held)   # agent 2 stood still
    ex.add_node(f.agents[1])
    assert spin_until(ex, lambda: 2 not in f.sim.silent, 10)
    s = f.run(timeout_sec=90)
    assert s['converged'] and s['final']['angle_deg'] == pytest.approx(60.0, abs=0.2)
    print(f'silent agent 2: held from step {t_held}, in band from t = {s["settling_time"]:.2f} s, '
          f'final angle {s["final"]["angle_deg"]:+.4f} deg')


# -- 4. lossy and slow links --------------------------------------------------------

def test_triangle_forms_with_thirty_percent_of_measurements_lost(formation):
    """Each measurement message is lost with probability 0.3 (seeded); an
    agent that receives nothing keeps its last command for that step.  The
    Fig. 4 triangle still forms within the usual bands (1 cm, 0.1 deg)."""
    f = formation('fig4_triangle', simulator={'drop_probability': 0.3, 'link_seed': 11})
    s = f.run(timeout_sec=90)
    assert s['converged'], s
    assert abs(s['final']['e1']) < 0.01 and s['final']['angle_deg'] == pytest.approx(60.0, abs=0.1)
    lost = sum(f.sim.dropped.values()) / (3 * f.sim.step)
    print(f'30 % loss: lost {lost:.3f} of messages, in band from t = '
          f'{s["settling_time"]:.2f} s, final '
          f'e1 {s["final"]["e1"]:+.5f} m angle {s["final"]["angle_deg"]:+.4f} deg')
    assert lost == pytest.approx(0.3, abs=0.02)


@pytest.mark.pure
def test_delay_margin_is_measured_not_guessed():
    """The delay the Fig. 4 loop tolerates at the default gains (c = 1,
    dt = 0.01 s).  Linear analysis: the fastest shape eigenvalue at U is
    -2.5 1/s, and x_{k+1} = x_k - 0.025 x_{k-d} is stable up to d = 62 steps
    (0.62 s; the continuous bound pi / (2 * 2.5) = 0.628 s).  The nonlinear
    reference model agrees: with 62 steps of delay it converges, with 63 it
    ends in a sustained oscillation of about 1 m."""
    g = FormationGains(law='triangle', c=1.0, theta=math.radians(60.0))
    u = [e for e in analysis.equilibria(30.0, 10.0, 1.0, g.theta) if e.name == 'U'][0]
    shape = analysis.shape_eigenvalues(analysis.position_jacobian(u.positions, g))
    assert analysis.delay_margin_steps(shape, 0.01) == 62
    p0 = [-20.0, 10.0, 0.0, 0.0, 5.0, 12.0]
    for d, converges in ((62, True), (63, False)):
        e1, _, _ = batch_metrics(simulate(p0, g, 0.01, 60000, delay_steps=d), 30.0, 10.0)
        tail = np.max(np.abs(e1[-2000:]))
        assert (tail < 1e-3) == converges, (d, tail)
        if not converges:
            assert tail > 0.3


@pytest.mark.parametrize('delay,converges', [(50, True), (70, False)])
def test_distributed_run_with_delayed_measurements(formation, tmp_path, delay, converges):
    """The distributed system on both sides of the measured margin (62
    steps): 50 steps (0.5 s) late, the triangle forms; 70 steps late, the
    distance errors keep oscillating above 0.5 m."""
    f = formation('fig4_triangle', simulator={'delay_steps': delay},
                  monitor={'output_dir': str(tmp_path), 'max_time': 150.0 if converges else 60.0})
    s = f.run(timeout_sec=90)
    data = read_csv(s['csv'])
    last = data['t'] > data['t'][-1] - 10.0
    print(f'delay {delay} steps: converged={s["converged"]} final e1 {s["final"]["e1"]:+.4f} m '
          f'angle {s["final"]["angle_deg"]:+.3f} deg, max |e1| over the last 10 s '
          f'{np.max(np.abs(data["e1"][last])):.4f} m')
    if converges:
        assert s['converged'], s
        assert s['final']['angle_deg'] == pytest.approx(60.0, abs=0.1)
    else:
        assert not s['converged']
        assert np.max(np.abs(data['e1'][last])) > 0.5


def test_delayed_distributed_run_matches_the_delayed_reference(formation, tmp_path):
    """With a delay the lockstep run still follows the reference model
    (u_k = f(p_{k-d}), still before the first measurement) to 1e-9 m."""
    f = formation('fig4_triangle', simulator={'delay_steps': 7},
                  monitor={'output_dir': str(tmp_path), 'max_time': 10.0, 'hold_time': 1e6})
    data = read_csv(f.run(timeout_sec=60)['csv'])
    ref = simulate([-20.0, 10.0, 0.0, 0.0, 5.0, 12.0], f.agents[1].gains, 0.01, len(data['t']) - 1,
                   delay_steps=7)
    got = np.stack([np.stack([data[f'x{i}'], data[f'y{i}']], axis=1) for i in (1, 2, 3)], axis=1)
    assert np.max(np.abs(got - ref)) < 1e-9
