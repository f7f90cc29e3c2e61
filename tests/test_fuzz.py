"""Fuzzed measurements: every input is used or refused and counted, nothing raises.

Property-based tests (hypothesis, derandomised so CI runs the same cases every time) of the
measurement decoder, the control law on any decoded mapping and an agent's whole
measurement callback; then a live fuzz: thousands of random ``JointState`` messages on
agent 2's ``range_bearing`` while the Fig. 4 formation runs in lockstep (five nodes and
the fuzz node on one executor, real DDS on an isolated domain).

The documented drop kinds are those of ``MeasurementError`` (control.py).
"""

import math
import random
import time
from collections import Counter

import numpy as np
import pytest
from geometry_msgs.msg import TwistStamped
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from triflex_agents.agent_node import AgentNode
from triflex_core.control import (LAWS, NEIGHBOURS, FormationGains, MeasurementError,
                                  agent_command)
from triflex_ros.interface import (LINK_QOS, bearing_channel, cmd_vel_topic,
                                   range_bearing_names, range_bearing_topic, range_channel)
from triflex_ros.messages import decode_range_bearing, ns_to_stamp, stamp_to_ns
from triflex_core.reference import simulate

from test_formation import read_csv

pytestmark = [pytest.mark.graph, pytest.mark.timeout(120)]

#: The drop kinds MeasurementError documents.
KINDS = frozenset({'non-finite', 'negative range', 'unexpected neighbour', 'missing neighbour',
                   'malformed', 'future stamp', 'stale stamp'})
#: The kinds the decoder itself raises (the neighbour set is the control law's check).
DECODER_KINDS = frozenset({'non-finite', 'negative range', 'malformed'})
#: The kinds the control law raises.
LAW_KINDS = frozenset({'non-finite', 'negative range', 'unexpected neighbour',
                       'missing neighbour'})

SPECIAL = [math.nan, -math.nan, math.inf, -math.inf, 0.0, -0.0, 5e-324, -5e-324,
           2.2250738585072014e-308, 1.7976931348623157e308, -1.7976931348623157e308,
           1e300, -1e300, 1e-300, -1.0, 1.0, 30.0, math.pi]
#: Channel names that are almost right, or wrong in ways a parser can trip on.
NEAR_NAMES = [
    'agent01/range_m', 'agent001/bearing_rad', 'agent0/range_m', 'agent4/bearing_rad',
    'agent-1/range_m', 'agent+1/range_m', 'agent 1/range_m', 'agent1 /range_m',
    'agent1/range_m ', ' agent1/range_m', 'Agent1/range_m', 'AGENT1/RANGE_M', 'agent1/range',
    'agent1/bearing_deg', 'agent1/range_m/', 'agent1//range_m', 'agent/range_m',
    'agent1', 'agent1/', '/range_m', '', '/', 'agent\u00b2/range_m', 'agent\u0661/bearing_rad',
    'agent\uff11/range_m', 'agent1\x00/range_m', 'agent1/range_m\x00', 'agent1.0/range_m',
    'agent1e0/range_m', 'agent0x1/range_m', 'agent' + '9' * 5000 + '/range_m',
    'agent1234567890/range_m', 'agent999999999/bearing_rad', 'agent1/range_m\n',
    'agent\u00e9/range_m', 'range_m', 'agent1/bearing_rad/agent3/range_m',
]
VALID_NAMES = [f(j) for j in (1, 2, 3) for f in (range_channel, bearing_channel)]


def channel_of(name):
    """The oracle: ``(j, 'range' | 'bearing')`` if ``name`` is exactly a channel name.

    A channel is what :func:`range_channel` or :func:`bearing_channel` writes for an id
    of at most nine decimal digits (so the name round-trips).
    """
    head, _, _ = name.partition('/')
    digits = head[len('agent'):]
    if not (head.startswith('agent') and digits.isascii() and digits.isdigit()
            and len(digits) <= 9):
        return None
    j = int(digits)
    if name == range_channel(j):
        return j, 'range'
    if name == bearing_channel(j):
        return j, 'bearing'
    return None


def expected_decode(names, values):
    """The oracle: the mapping a correct decoder returns, or None if it must refuse."""
    if len(names) != len(values) or len(set(names)) != len(names):
        return None
    out = {}
    for name, value in zip(names, values):
        channel = channel_of(name)
        if channel is None or not math.isfinite(value):
            return None
        out.setdefault(channel[0], {})[channel[1]] = value
    if any(len(v) != 2 or v['range'] < 0.0 for v in out.values()):
        return None
    return {j: (v['range'], v['bearing']) for j, v in out.items()}


# -- strategies ---------------------------------------------------------------------------

values = st.one_of(st.floats(), st.sampled_from(SPECIAL),
                   st.floats(min_value=0.0, max_value=100.0))
names = st.one_of(
    st.sampled_from(VALID_NAMES), st.sampled_from(NEAR_NAMES), st.text(max_size=12),
    st.builds(lambda j, s: f'agent{j}/{s}', st.integers(-3, 12),
              st.sampled_from(['range_m', 'bearing_rad', 'range', ''])),
    st.builds(lambda d, s: f'agent{d}/{s}',
              st.text(st.characters(categories=['Nd', 'No', 'Nl']), min_size=1, max_size=3),
              st.sampled_from(['range_m', 'bearing_rad'])))
stamps = st.tuples(st.integers(-2**31, 2**31 - 1), st.integers(0, 2**32 - 1))


@st.composite
def messages(draw):
    """``(names, values)``: garbage, or the channels of a neighbour set spoilt a little."""
    if draw(st.booleans()):
        return (draw(st.lists(names, max_size=7)), draw(st.lists(values, max_size=7)))
    neighbours = draw(st.sampled_from([(1, 3), (2,), (1,), (3,), (3, 1), (1, 3, 4), (1, 1), ()]))
    n = list(range_bearing_names(neighbours))
    v = [draw(values) for _ in n]
    # 'negative range' and 'non-finite' make those refusals a tenth of these messages each,
    # whatever else Hypothesis draws: it also draws constants found in the local modules
    # loaded (6.170), so adding a test file once took the negative ranges of this test's
    # 1500 cases from 56 to 20, under the coverage it asks for.
    spoil = draw(st.sampled_from(['none', 'none', 'swap', 'drop name', 'drop value', 'repeat',
                                  'rename', 'append', 'negative range', 'non-finite']))
    if spoil == 'negative range' and n:         # n[0] is the first neighbour's range
        v[0] = -draw(st.floats(min_value=5e-324, max_value=1e300))
    elif spoil == 'non-finite' and v:
        v[draw(st.integers(0, len(v) - 1))] = draw(st.sampled_from([math.nan, math.inf,
                                                                    -math.inf]))
    elif spoil == 'swap' and len(n) > 1:
        i, k = draw(st.permutations(range(len(n))))[:2]
        n[i], n[k] = n[k], n[i]
    elif spoil == 'drop name' and n:
        n.pop(draw(st.integers(0, len(n) - 1)))
    elif spoil == 'drop value' and v:
        v.pop()
    elif spoil == 'repeat' and n:
        n.append(n[0])
        v.append(draw(values))
    elif spoil == 'rename' and n:
        n[draw(st.integers(0, len(n) - 1))] = draw(names)
    elif spoil == 'append':
        n.append(draw(names))
        v.append(draw(values))
    return n, v


#: Agent 2's channels with plausible values (ranges 0-100 m, bearings in [-pi, pi] rad).
good_messages = st.tuples(st.just(range_bearing_names((1, 3))),
                          st.tuples(st.floats(0.0, 100.0), st.floats(-math.pi, math.pi),
                                    st.floats(0.0, 100.0), st.floats(-math.pi, math.pi)))


def joint_state(names_, values_, stamp=(0, 0)):
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = stamp
    msg.header.frame_id = 'agent2'
    msg.name = list(names_)
    msg.position = list(values_)
    return msg


gains = st.builds(
    FormationGains,
    d1=st.floats(1e-9, 1e4), d2=st.floats(1e-9, 1e4), law=st.sampled_from(LAWS),
    c=st.floats(-100.0, 100.0), mu1=st.floats(-100.0, 100.0), mu2=st.floats(-100.0, 100.0),
    theta=st.floats(-math.pi, math.pi, exclude_min=True, exclude_max=True))

PROPERTY = settings(max_examples=1500, derandomize=True, database=None, deadline=None)


# -- 1. the decoder ---------------------------------------------------------------------

@pytest.mark.pure
def test_decoder_uses_or_refuses_any_message():
    """Any names, any lengths, any float64 values and any stamp: the decoder returns
    exactly the mapping the oracle builds (finite values, ranges >= 0), with or without
    the fast path, or raises MeasurementError with a documented kind."""
    seen = Counter()

    @PROPERTY
    @given(messages(), stamps, st.sampled_from([None, [1, 3], [2], [1], [3]]))
    def check(content, stamp, expected):
        n, v = content
        msg = joint_state(n, v, stamp)
        want = expected_decode(msg.name, msg.position)
        try:
            got = decode_range_bearing(msg, expected)
        except MeasurementError as exc:
            assert exc.kind in DECODER_KINDS, exc.kind
            assert want is None, (n, v, exc)
            seen[exc.kind] += 1
            return
        assert want is not None, (n, v, got)
        assert dict(got) == want
        for rng, bearing in got.values():
            assert math.isfinite(rng) and rng >= 0.0 and math.isfinite(bearing)
        seen['decoded'] += 1

    check()
    print(f'decoder: {sum(seen.values())} cases: {dict(sorted(seen.items()))}')
    assert seen['decoded'] > 100 and all(seen[k] > 20 for k in DECODER_KINDS), seen


# -- 2. the control law on any decoded mapping -----------------------------------------------

ranges = st.one_of(st.floats(min_value=0.0, max_value=1.7976931348623157e308),
                   st.sampled_from([0.0, 5e-324, 1e300, 1.7976931348623157e308]),
                   st.floats(0.0, 100.0))
bearings = st.one_of(st.floats(allow_nan=False, allow_infinity=False),
                     st.floats(-math.pi, math.pi))
mappings = st.dictionaries(st.integers(-1, 5), st.tuples(ranges, bearings), max_size=4)


@st.composite
def law_inputs(draw):
    agent = draw(st.sampled_from([1, 2, 3]))
    if draw(st.booleans()):
        m = {j: draw(st.tuples(ranges, bearings)) for j in NEIGHBOURS[agent]}
    else:
        m = draw(mappings)
    return agent, m


def _command_or_refusal(seen, command, m, expected):
    """Check one law call: a finite command, or a documented refusal; count which in ``seen``.

    ``command()`` evaluates the law on ``m``; with the ``expected`` neighbours and ranges up
    to 1e300 m it must give a command.
    """
    try:
        u = command()
    except MeasurementError as exc:
        assert exc.kind in LAW_KINDS, exc.kind
        assert not (set(m) == set(expected) and all(r <= 1e300 for r, _ in m.values())), \
            (m, exc)
        seen[exc.kind] += 1
        return
    assert set(m) == set(expected)
    assert len(u) == 2 and all(isinstance(x, float) and math.isfinite(x) for x in u), u
    seen['command'] += 1


@pytest.mark.pure
def test_law_gives_a_finite_command_or_refuses():
    """On any mapping the decoder can return (finite ranges >= 0 up to the largest float64,
    finite bearings, any neighbour ids) and any valid gains: a finite command, or
    MeasurementError with a documented kind; with the right neighbours and ranges up to
    1e300 m, always a command."""
    seen = Counter()

    @PROPERTY
    @given(law_inputs(), gains)
    def check(inputs, g):
        agent, m = inputs
        _command_or_refusal(seen, lambda: agent_command(agent, m, g), m, NEIGHBOURS[agent])

    check()
    print(f'control law: {sum(seen.values())} cases: {dict(sorted(seen.items()))}')
    assert seen['command'] > 300 and seen['unexpected neighbour'] > 20, seen
    assert seen['missing neighbour'] > 20, seen


#: A formation of each registered law of any size, for the fuzz of the laws (laws.build).
N_AGENT_FORMATIONS = {
    'distance chain of 5': dict(law='distance', agents=5, topology='chain', c=3.0,
                                vertices=[0.0, 0.0, 10.0, 0.0, 16.0, 8.0, 26.0, 8.0, 32.0, 0.0]),
    'distance ring of 6': dict(law='distance', agents=6, topology='ring', c=1.0,
                               vertices=[10.0, 0.0, 5.0, 8.7, -5.0, 8.7, -10.0, 0.0, -5.0, -8.7,
                                         5.0, -8.7]),
    'scale-free ring of 6': dict(law='scale_free', agents=6, topology='ring', c=5.0, d1=20.0,
                                 shape_gain=1.0, scale_gain=-0.3,
                                 vertices=[0.0, 0.0, 20.0, 0.0, 20.0, -5.0, 30.0, 5.0, 20.0,
                                           15.0, 20.0, 10.0]),
}


@st.composite
def n_law_inputs(draw):
    from triflex_core import laws
    law = laws.build(N_AGENT_FORMATIONS[draw(st.sampled_from(sorted(N_AGENT_FORMATIONS)))])
    agent = draw(st.integers(1, law.graph.n))
    expected = law.graph.neighbours(agent)
    if draw(st.booleans()):
        m = {j: draw(st.tuples(ranges, bearings)) for j in expected}
    else:
        m = draw(st.dictionaries(st.integers(-1, 8), st.tuples(ranges, bearings), max_size=4))
    return law, agent, expected, m


@pytest.mark.pure
def test_every_n_agent_law_gives_a_finite_command_or_refuses():
    """The same for the laws of any size (a five-agent distance chain, a six-agent distance
    ring, a six-agent scale-free ring: every agent of each): a finite command, or
    MeasurementError with a documented kind; with the right neighbours and ranges up to
    1e300 m, always a command."""
    seen = Counter()

    @PROPERTY
    @given(n_law_inputs())
    def check(inputs):
        law, agent, expected, m = inputs
        _command_or_refusal(seen, lambda: law.agent_velocity(agent, m), m, expected)

    check()
    print(f'laws of any size: {sum(seen.values())} cases: {dict(sorted(seen.items()))}')
    assert seen['command'] > 300 and seen['unexpected neighbour'] > 20, seen
    assert seen['missing neighbour'] > 20, seen


# -- 3. an agent's whole callback, called with each message ---------------------------------

def test_agent_callback_counts_every_message(ros_context):
    """A real agent 2 (its callback called with each message, no DDS in between): every
    message is counted as received and then either used (one command published) or
    dropped under a documented kind; never ``error``.  Stamps: zero, int32 extremes,
    nanosec up to 2^32 - 1, and close to the node's now."""
    agent = AgentNode('agent2', context=ros_context,
                      parameter_overrides=[Parameter('agent_id', value=2)])
    seen = Counter()
    try:
        def now_relative(offset_ms):
            ns = agent.get_clock().now().nanoseconds + offset_ms * 1_000_000
            return divmod(ns, 1_000_000_000)

        @settings(PROPERTY, max_examples=800,
                  suppress_health_check=[HealthCheck.function_scoped_fixture])
        @given(st.one_of(messages(), good_messages),
               st.one_of(stamps, st.just((0, 0)), st.integers(-3000, 3000).map(now_relative),
                         st.integers(-900, 400).map(now_relative)))
        def check(content, stamp):
            before = (agent.received, agent.used, sum(agent.dropped.values()),
                      agent.commands_sent)
            agent._on_measurement(joint_state(*content, stamp))
            received, used, dropped, sent = (agent.received, agent.used,
                                             sum(agent.dropped.values()), agent.commands_sent)
            assert received == before[0] + 1
            assert (used - before[1], dropped - before[2]) in ((1, 0), (0, 1))
            assert sent - before[3] == used - before[1]
            assert agent.received == agent.used + sum(agent.dropped.values())
            assert set(agent.dropped) <= KINDS, agent.dropped
            seen['used' if used > before[1] else 'dropped'] += 1

        check()
    finally:
        agent.destroy_node()
    d = agent.diagnostics()
    assert d['measurements received'] == d['measurements used'] + sum(
        v for k, v in d.items() if k.startswith('dropped '))
    print(f'agent callback: {sum(seen.values())} messages: {dict(seen)}, '
          f'dropped by kind {dict(sorted(agent.dropped.items()))}')
    assert seen['used'] > 20 and {'future stamp', 'stale stamp'} <= set(agent.dropped)


# -- 4. live: a fuzz node on agent 2's range_bearing while Fig. 4 runs ----------------------

#: Values a fuzz message draws from besides plausible ones.
LIVE_SPECIAL = [math.nan, math.inf, -math.inf, 1e308, -1e308, 1.7976931348623157e308,
                1e300, -1.0, -1e-9, 5e-324, -5e-324, 0.0, -0.0]
#: Characters of the random names (unicode digits, NUL, a slash); no surrogates, which
#: rclpy cannot encode as UTF-8 and so never publishes.
ALPHABET = 'agentrbimd_/0123456789\u00b2\u0661\uff11\x00 .-'


def spin_until(executor, predicate, timeout_sec):
    deadline = time.monotonic() + timeout_sec
    while not predicate() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)
    return predicate()


class Fuzzer:
    """A node that publishes random JointState messages on agent 2's ``range_bearing``.

    Each message is also decoded as the agent will receive it (ROS strings end at a NUL,
    so the prediction is made on the serialised and deserialised message) to predict
    its fate: ``used``, ``future stamp``, ``stale stamp`` or ``content`` (a plausible
    stamp, dropped for its content).  Plausible stamps are within [-0.7, +0.25] s of the
    agent's now (its limits: 1 s old, 0.5 s ahead), bad ones at least 0.8 s ahead or 1.5 s
    old; no stamp is a multiple of the simulator's step ``dt_ns``.
    """

    def __init__(self, context, gains, dt_ns, seed=2017):
        import rclpy
        self.node = rclpy.create_node('fuzz', context=context)
        self.pub = self.node.create_publisher(JointState, range_bearing_topic(2), LINK_QOS)
        self.cmd_stamps = Counter()     # 'fuzz' / 'step': stamps of agent 2's commands seen
        self.nonfinite_cmds = 0
        self.node.create_subscription(TwistStamped, cmd_vel_topic(2), self._on_cmd, 1000)
        self.rng = random.Random(seed)
        self.gains = gains
        self.dt_ns = dt_ns
        self.sent = 0
        self.predicted = Counter()
        self.shapes = Counter()

    def _on_cmd(self, msg):
        ns = stamp_to_ns(msg.header.stamp)
        self.cmd_stamps['step' if ns % self.dt_ns == 0 else 'fuzz'] += 1
        if not (math.isfinite(msg.twist.linear.x) and math.isfinite(msg.twist.linear.y)):
            self.nonfinite_cmds += 1

    def _value(self):
        r = self.rng.random()
        if r < 0.4:
            return self.rng.choice(LIVE_SPECIAL)
        return self.rng.uniform(-100.0, 100.0) if r < 0.8 else self.rng.uniform(-4.0, 4.0)

    def _name(self):
        r = self.rng.random()
        if r < 0.4:
            return self.rng.choice(VALID_NAMES)
        if r < 0.7:
            return self.rng.choice(NEAR_NAMES)
        return ''.join(self.rng.choice(ALPHABET) for _ in range(self.rng.randint(0, 16)))

    def _content(self):
        rng = self.rng
        shape = rng.choice(['good', 'good', 'good', 'spoilt', 'spoilt', 'garbage', 'garbage'])
        self.shapes[shape] += 1
        if shape == 'garbage':
            return ([self._name() for _ in range(rng.randint(0, 8))],
                    [self._value() for _ in range(rng.randint(0, 8))])
        order = (1, 3) if rng.random() < 0.8 else (3, 1)
        names_ = range_bearing_names(order)
        values_ = [rng.choice([0.0, rng.uniform(0.0, 100.0)]) if rng.random() < 0.05
                   else rng.uniform(0.0, 100.0), rng.uniform(-math.pi, math.pi),
                   rng.uniform(0.0, 100.0), rng.uniform(-math.pi, math.pi)]
        if shape == 'spoilt':
            values_[rng.randrange(4)] = rng.choice(LIVE_SPECIAL)
            if rng.random() < 0.3:
                values_[rng.randrange(4)] = rng.choice(LIVE_SPECIAL)
        return names_, values_

    def _stamp(self, now_ns):
        r = self.rng.random()
        if r < 0.75:
            ns, fate = now_ns + self.rng.randint(-700, 250) * 1_000_000, None
        elif r < 0.85:
            ns, fate = now_ns + int(self.rng.choice([0.8, 5.0, 1e3, 1e6]) * 1e9), 'future stamp'
        elif r < 0.95:
            ns, fate = now_ns - int(self.rng.choice([1.5, 5.0, 1e3, 1e6]) * 1e9), 'stale stamp'
        else:
            ns, fate = self.rng.choice([(0, 'stale stamp'), (-2**31 * 10**9, 'stale stamp'),
                                        ((2**31 - 1) * 10**9, 'future stamp')])
        if ns % self.dt_ns == 0:
            ns += 1
        return ns, fate

    def publish(self, now_ns):
        from rclpy.serialization import deserialize_message, serialize_message
        ns, fate = self._stamp(now_ns)
        msg = JointState()
        ns_to_stamp(ns, msg.header.stamp)
        msg.header.frame_id = 'agent2'
        msg.name, msg.position = self._content()
        if fate is None:
            got = deserialize_message(serialize_message(msg), JointState)
            mapping = expected_decode(list(got.name), list(got.position))
            fate = 'content'
            if mapping is not None:
                try:
                    agent_command(2, mapping, self.gains)
                    fate = 'used'
                except MeasurementError:
                    pass
        self.pub.publish(msg)
        self.sent += 1
        self.predicted[fate] += 1


def fuzz_until_the_run_ends(f, fuzz, start):
    """Publish fuzz while the formation runs, until the monitor's summary (or 80 s after
    ``start``), paced: one only while fewer than 3 messages are in flight to agent 2 and
    fewer than two per simulator step have gone since the fuzzing began."""
    sim, agent, ex = f.sim, f.agents[1], f.executor
    first_step = sim.step
    while not f.monitor.done.done() and time.monotonic() - start < 80:
        in_flight = fuzz.sent + sim.sent[2] - agent.received
        if in_flight < 3 and fuzz.sent < 2 * (sim.step - first_step):
            fuzz.publish(agent.get_clock().now().nanoseconds)
        ex.spin_once(timeout_sec=0.01)


def settle_fuzz_counters(f, fuzz):
    """Spin (up to 10 s) until agent 2 has received everything sent to it and each used
    fuzz message's command has reached the fuzz node and been rejected by the simulator."""
    sim, agent = f.sim, f.agents[1]
    fuzz_used = fuzz.predicted['used']

    def settled():
        return (agent.received == fuzz.sent + sim.sent[2]
                and fuzz.cmd_stamps['fuzz'] == fuzz_used
                and sim.rejected['stale'] == fuzz_used)

    spin_until(f.executor, settled, 10)


def reference_and_run(csv_path, gains):
    """The positions of the run's CSV and of the unfuzzed reference model, (sample, agent,
    xy), from the Fig. 4 start with dt 0.01 s."""
    data = read_csv(csv_path)
    ref = simulate([-20.0, 10.0, 0.0, 0.0, 5.0, 12.0], gains, 0.01, len(data['t']) - 1)
    got = np.stack([np.stack([data[f'x{i}'], data[f'y{i}']], axis=1) for i in (1, 2, 3)], axis=1)
    return got, ref


def test_live_fuzz_of_a_running_formation(formation, tmp_path):
    """Thousands of random JointState messages on agent 2's range_bearing while the Fig. 4
    formation runs in lockstep.  Paced (at most 3 messages in flight on the reliable,
    depth-10 link, and about one per simulator step) so none is lost in DDS.  The agent
    never raises, its counters add up (received = fuzz sent + simulator sent = used +
    dropped), each message meets the fate predicted for it, the simulator rejects each
    fuzz-stamped command as stale, and the formation forms the Fig. 4 triangle on the very
    trajectory of the unfuzzed reference model."""
    start = time.monotonic()
    f = formation('fig4_triangle', monitor={'output_dir': str(tmp_path)})
    sim, agent, ex = f.sim, f.agents[1], f.executor
    fuzz = Fuzzer(f.context, agent.gains, sim.dt_ns)
    ex.add_node(fuzz.node)
    try:
        assert spin_until(ex, lambda: fuzz.pub.get_subscription_count() > 0
                          and agent._pub.get_subscription_count() >= 2 and sim.step >= 200, 30)
        fuzz_until_the_run_ends(f, fuzz, start)
        assert f.monitor.done.done(), f'no summary; sim at step {sim.step}'
        summary = f.monitor.summary
        fuzz_used = fuzz.predicted['used']
        settle_fuzz_counters(f, fuzz)
        received, used, dropped = agent.received, agent.used, dict(agent.dropped)
        sim_sent = sim.sent[2]
    finally:
        ex.remove_node(fuzz.node)
        fuzz.node.destroy_node()
    elapsed = time.monotonic() - start
    print(f'live fuzz: {fuzz.sent} fuzz messages ({dict(fuzz.shapes)}) and {sim_sent} from '
          f'the simulator in {sim.step} steps; agent 2 received {received}, used {used} '
          f'({fuzz_used} fuzz), dropped {dict(sorted(dropped.items()))}; simulator rejected '
          f'{dict(sim.rejected)}, resends {sim.resends}; in band from t = '
          f'{summary["settling_time"]:.2f} s; {elapsed:.1f} s wall')
    assert fuzz.sent >= 2000
    assert 'error' not in dropped and set(dropped) <= KINDS, dropped
    assert received == fuzz.sent + sim_sent                     # nothing lost on the way
    assert received == used + sum(dropped.values())             # nothing vanished inside
    assert used == fuzz_used + sim_sent                         # every step's message used
    assert sum(dropped.values()) == fuzz.sent - fuzz_used
    for kind in ('future stamp', 'stale stamp'):
        assert dropped.get(kind, 0) == fuzz.predicted[kind], (kind, dropped, fuzz.predicted)
    # A stall of the loaded machine longer than watchdog_timeout (steady time) trips the
    # watchdog: its zero command is stamped STOP_STAMP_NS, which no step takes for an answer.
    assert agent.commands_sent == used + agent.watchdog_trips
    assert fuzz.cmd_stamps['fuzz'] == fuzz_used and fuzz.nonfinite_cmds == 0
    assert sim.rejected['stale'] == fuzz_used and sim.resends == 0, dict(sim.rejected)
    assert sim.rejected['non-finite'] == 0
    assert summary['converged'], summary
    fin = summary['final']
    assert abs(fin['e1']) < 0.01 and abs(fin['e2']) < 0.01
    assert fin['angle_deg'] == pytest.approx(60.0, abs=0.1)
    got, ref = reference_and_run(summary['csv'], agent.gains)
    assert np.max(np.abs(got - ref)) < 1e-9     # the fuzz changed nothing, to 1e-9 m
