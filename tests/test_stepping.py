"""The simulator's stepping decisions without DDS (triflex_core.stepping), as exact sequences.

A small driver plays the node's part: it publishes each step, answers every message it is
sent with a command that names the agent and the step the measurement was taken at, and
records the commands each step integrates.  Wall time (lockstep) and simulated time (free
mode) are passed in by the test, so every figure below is exact.
"""

import numpy as np
import pytest

from triflex_ros.interface import STOP_STAMP_NS
from triflex_core.stepping import ZERO, Event, Stepper

pytestmark = pytest.mark.pure

AGENTS = (1, 2, 3)
DT_NS = 10_000_000          # 0.01 s, in ns


def meas(k):
    """Stand-in measurements of step k: each names its step and agent."""
    return {i: ('measured at step', k, 'by agent', i) for i in AGENTS}


def law(agent, stamp_ns):
    """A command that says who answered which step: (agent, step of the measurement)."""
    return (float(agent), float(stamp_ns // DT_NS))


def drive(stepper, steps, silent=(), now=0.0):
    """Run ``steps`` lockstep steps as the node does; agents in ``silent`` never answer.

    Returns the list of (messages sent, commands integrated) of each step that completed.
    """
    out = []
    for k in range(steps):
        sends = stepper.publish_step(k, k * DT_NS, meas(k), now)
        commands = stepper.released()
        for agent, stamp_ns, m in sends:
            assert m == meas(stamp_ns // DT_NS)[agent]
            if agent in silent:
                continue
            assert commands is None                 # the barrier waits for every answer
            commands = stepper.on_command(agent, stamp_ns, law(agent, stamp_ns), now)
        if commands is None:
            return out
        out.append((sends, commands))
    return out


def test_no_delay_no_loss_every_step_integrates_its_own_commands():
    run = drive(Stepper(AGENTS), 5)
    for k, (sends, commands) in enumerate(run):
        assert [(a, s) for a, s, _ in sends] == [(1, k * DT_NS), (2, k * DT_NS), (3, k * DT_NS)]
        assert commands == [(1.0, k), (2.0, k), (3.0, k)]


def test_delay_two_steps_0_and_1_integrate_zero_and_step_2_uses_step_0():
    st = Stepper(AGENTS, delay_steps=2)
    run = drive(st, 6)
    assert [sends for sends, _ in run[:2]] == [[], []]          # nothing arrived yet
    assert run[0][1] == run[1][1] == [ZERO, ZERO, ZERO]         # held, and proceeded at once
    for k in range(2, 6):
        sends, commands = run[k]
        assert [(a, s) for a, s, _ in sends] == [(i, (k - 2) * DT_NS) for i in AGENTS]
        assert sends[0][2] == meas(k - 2)[1]                    # the measurement of step k - 2
        assert commands == [(1.0, k - 2), (2.0, k - 2), (3.0, k - 2)]
    assert st.arrived_ns == 3 * DT_NS


def test_losses_follow_the_seeded_draws_and_a_lost_agent_keeps_its_previous_command():
    """One uniform per agent per step in agent order, only once a measurement has come out of
    the delay line: the sequence a seeded run was recorded with."""
    p, seed, delay, steps = 0.4, 3, 1, 300
    st = Stepper(AGENTS, delay_steps=delay, drop_probability=p, link_seed=seed)
    run = drive(st, steps)
    assert len(run) == steps
    rng = np.random.default_rng(seed)
    held = {i: ZERO for i in AGENTS}
    lost_counts = dict.fromkeys(AGENTS, 0)
    kinds = set()
    for k, (sends, commands) in enumerate(run):
        lost = [] if k < delay else [i for i in AGENTS if rng.random() < p]
        for i in lost:
            lost_counts[i] += 1
        assert [a for a, _, _ in sends] == [i for i in AGENTS if k >= delay and i not in lost]
        for i in AGENTS:
            if k >= delay and i not in lost:
                held[i] = (float(i), float(k - delay))
        assert commands == [held[i] for i in AGENTS], k
        kinds.add(len(lost))
    assert dict(st.dropped) == {i: n for i, n in lost_counts.items() if n}
    assert kinds == {0, 1, 2, 3}        # the seed covers one, two and all three lost in a step
    assert st.rejected == {}


def test_a_stale_stamp_is_rejected_and_counted_and_the_step_still_waits():
    st = Stepper(AGENTS)
    st.publish_step(0, 0, meas(0), 0.0)
    assert st.released() is None
    assert st.on_command(1, 0, (1.0, 0.0), 0.0) is None
    assert st.on_command(2, 5 * DT_NS, (9.0, 9.0), 0.0) is None     # not the awaited stamp
    assert st.rejected == {'stale': 1}
    assert st.on_command(2, 0, (2.0, 0.0), 0.0) is None
    assert st.on_command(3, 0, (3.0, 0.0), 0.0) == [(1.0, 0.0), (2.0, 0.0), (3.0, 0.0)]
    assert st.on_command(3, 0, (3.0, 0.0), 0.0) is None             # a duplicate, too late
    assert st.rejected == {'stale': 2}


def test_resend_after_the_policy_time_lists_exactly_the_missing_agents():
    st = Stepper(AGENTS, resend_after=1.0)
    sent = st.publish_step(4, 4 * DT_NS, meas(4), now=10.0)
    assert st.on_command(2, 4 * DT_NS, (2.0, 4.0), 10.2) is None
    assert st.poll(10.5).resend == []
    first = st.poll(11.0)
    assert first.resend == [sent[0], sent[2]]                       # agents 1 and 3, same data
    assert first.resend[0][2] is sent[0][2]                         # the noise is not drawn again
    assert first.commands is None and first.timed_out == []
    assert st.poll(11.9).resend == []                               # a second from the resend
    assert [a for a, _, _ in st.poll(12.0).resend] == [1, 3]
    assert st.resends == 2
    assert [e for e in st.take_events()] == [Event('resend', 4, (1, 3))] * 2
    assert st.on_command(1, 4 * DT_NS, (1.0, 4.0), 12.1) is None
    assert st.on_command(3, 4 * DT_NS, (3.0, 4.0), 12.2) == [(1.0, 4.0), (2.0, 4.0), (3.0, 4.0)]
    assert st.poll(20.0).resend == []                               # nothing awaited


def test_nothing_waits_in_free_mode_and_resends_are_lockstep_only():
    st = Stepper(AGENTS, mode='free', resend_after=1.0, command_timeout_ns=0)
    assert len(st.publish_step(0, 0, meas(0), 0.0)) == 3
    assert st.poll(100.0) == ([], [], None)


def test_free_mode_command_timeout_holds_an_agent_still_and_releases_it_when_it_speaks():
    st = Stepper(AGENTS, mode='free', command_timeout_ns=500_000_000)     # 0.5 s
    assert st.free_commands(0) == [ZERO, ZERO, ZERO]
    assert st.silent == set()                    # never spoken: zero, but not "gone silent"
    for i in AGENTS:
        assert st.on_command(i, 0, (float(i), 0.0), 100_000_000) is None
    assert st.free_commands(600_000_000) == [(1.0, 0.0), (2.0, 0.0), (3.0, 0.0)]   # 0.5 s: not yet
    st.on_command(1, 0, (1.5, 0.0), 600_000_000)
    st.on_command(3, 0, (3.5, 0.0), 600_000_000)
    assert st.free_commands(600_000_001) == [(1.5, 0.0), ZERO, (3.5, 0.0)]         # > 0.5 s
    assert st.silent == {2}
    assert st.free_commands(900_000_000)[1] == ZERO
    assert [e.kind for e in st.take_events()] == ['silent']                         # said once
    assert st.on_command(2, 0, (2.5, 0.0), 950_000_000) is None
    assert st.silent == set()
    assert st.take_events() == [Event('speaks', -1, (2,))]
    assert st.free_commands(1_000_000_000) == [(1.5, 0.0), (2.5, 0.0), (3.5, 0.0)]


def test_a_watchdog_stop_is_never_an_answer_in_lockstep():
    """A stop is stamped STOP_STAMP_NS (-1 s): it matches no step (not step 0, whose stamp
    0 a stop stamped with a standing clock could have had) and rejoins no held agent."""
    st = Stepper(AGENTS, resend_after=100.0, lockstep_timeout=5.0)
    st.publish_step(0, 0, meas(0), 0.0)
    assert st.on_command(1, 0, law(1, 0), 0.1) is None
    assert st.on_command(2, STOP_STAMP_NS, ZERO, 0.2) is None       # agent 2's watchdog
    assert st.on_command(3, 0, law(3, 0), 0.3) is None                # still waits for 2
    assert st.awaiting == {1: 0, 2: 0, 3: 0} and st.stops == {2: 1}
    assert st.on_command(2, 0, law(2, 0), 0.4) == [(1.0, 0.0), (2.0, 0.0), (3.0, 0.0)]
    # an answered agent's stop does not replace its answer
    st.publish_step(1, DT_NS, meas(1), 1.0)
    assert st.on_command(1, DT_NS, law(1, DT_NS), 1.1) is None
    assert st.on_command(1, STOP_STAMP_NS, ZERO, 1.2) is None
    assert st.on_command(2, DT_NS, law(2, DT_NS), 1.3) is None
    assert st.on_command(3, DT_NS, law(3, DT_NS), 1.4) == [(1.0, 1.0), (2.0, 1.0), (3.0, 1.0)]
    # a held agent's stop is no rejoin
    st.publish_step(2, 2 * DT_NS, meas(2), 2.0)
    st.on_command(1, 2 * DT_NS, law(1, 2 * DT_NS), 2.0)
    st.on_command(3, 2 * DT_NS, law(3, 2 * DT_NS), 2.0)
    st.poll(7.0)
    assert st.poll(7.1).timed_out == [2]
    st.publish_step(3, 3 * DT_NS, meas(3), 7.2)
    assert st.on_command(2, STOP_STAMP_NS, ZERO, 7.3) is None
    assert st.held == {2} and st.rejoins == 0 and st.rejected == {}
    c = st.counters()
    assert (c['watchdog stops agent1'], c['watchdog stops agent2'], c['commands applied late'],
            c['most late s']) == (1, 2, 0, 0.0)


def test_free_mode_applies_a_stop_at_once_and_counts_late_commands():
    st = Stepper(AGENTS, mode='free', command_timeout_ns=500_000_000)
    for k in range(3):
        st.publish_step(k, k * DT_NS, meas(k), 0.0)
        for i in AGENTS:
            st.on_command(i, k * DT_NS, (float(i), 1.0), k * DT_NS)
    assert st.late == 0
    st.publish_step(3, 3 * DT_NS, meas(3), 0.0)
    st.on_command(2, DT_NS, (2.0, 2.0), 3 * DT_NS)            # answers step 1, step 3 sent
    assert (st.late, st.late_max_ns) == (1, 2 * DT_NS)
    assert st.free_commands(3 * DT_NS) == [(1.0, 1.0), (2.0, 2.0), (3.0, 1.0)]   # applied
    st.on_command(2, STOP_STAMP_NS, ZERO, 3 * DT_NS)
    assert st.free_commands(4 * DT_NS) == [(1.0, 1.0), ZERO, (3.0, 1.0)]
    assert st.late == 1 and st.stops == {2: 1}
    # a stop is no sign of life: the agent still falls silent after command_timeout
    for i in (1, 3):
        st.on_command(i, 3 * DT_NS, (float(i), 1.0), 600_000_000)
    st.on_command(2, STOP_STAMP_NS, ZERO, 600_000_000)
    st.free_commands(900_000_000)
    assert st.silent == {2}
    c = st.counters()
    assert (c['commands applied late'], c['most late s']) == (1, 0.02)


def _step(st, k, now, answer=(1, 2, 3)):
    """Publish step k at wall time ``now`` and have ``answer`` reply; the released commands."""
    sends = st.publish_step(k, k * DT_NS, meas(k), now)
    result = st.released()
    for agent, stamp_ns, _ in sends:
        if agent in answer:
            assert result is None
            result = st.on_command(agent, stamp_ns, law(agent, stamp_ns), now)
    return sends, result


def test_lockstep_timeout_holds_a_dead_agent_still_and_it_rejoins_when_it_answers():
    st = Stepper(AGENTS, resend_after=1.0, lockstep_timeout=5.0)
    assert _step(st, 0, 0.0)[1] == [(1.0, 0.0), (2.0, 0.0), (3.0, 0.0)]
    sends, result = _step(st, 1, 10.0, answer=(1, 3))             # agent 2 dies
    assert result is None and len(sends) == 3
    polls = {t: st.poll(t) for t in (11.0, 12.0, 13.0, 14.0, 15.0)}
    assert all(polls[t].resend and polls[t].resend[0][0] == 2 for t in polls)   # resent 5 times
    assert all(polls[t].commands is None for t in polls)   # 15.0: late once, not declared yet
    out = st.poll(15.1)                                     # late at a second poll: timeout
    assert out.timed_out == [2] and out.resend == []
    assert out.commands == [(1.0, 1.0), ZERO, (3.0, 1.0)]   # held still from this step
    assert st.held == {2} and st.held_since == {2: 1} and st.timeouts == {2: 1}
    assert [e for e in st.take_events() if e.kind == 'timeout'] == [Event('timeout', 1, (2,))]
    # Held: still sent its measurements, not waited for, integrated with zero.
    for k in range(2, 5):
        sends, result = _step(st, k, 15.1 + k, answer=(1, 3))
        assert [a for a, _, _ in sends] == [1, 2, 3]
        assert result == [(1.0, k), ZERO, (3.0, k)]
        assert st.awaiting == {}
    sends, result = _step(st, 5, 21.0, answer=(1,))
    assert result is None and st.awaiting == {1: 5 * DT_NS, 3: 5 * DT_NS}
    # Too old an answer (step 2 was sent at 17.1 s, more than 5 s ago) does not rejoin.
    assert st.on_command(2, 2 * DT_NS, law(2, 2 * DT_NS), 22.2) is None
    assert st.held == {2} and st.rejected == {'stale': 1}
    # An answer to step 4 (sent at 19.1 s) does; it belongs to an old step and is not applied.
    assert st.on_command(2, 4 * DT_NS, law(2, 4 * DT_NS), 22.3) is None
    assert st.held == set() and st.held_since == {} and st.rejoins == 1
    assert st.take_events() == [Event('rejoin', 5, (2,))]
    assert st.on_command(3, 5 * DT_NS, (3.0, 5.0), 22.4) == [(1.0, 5.0), ZERO, (3.0, 5.0)]
    # From the next step the barrier waits for agent 2 again.
    sends, result = _step(st, 6, 23.0, answer=(1, 3))
    assert result is None and 2 in st.awaiting
    assert st.on_command(2, 6 * DT_NS, (2.0, 6.0), 23.1) == [(1.0, 6.0), (2.0, 6.0), (3.0, 6.0)]
    assert st.timeouts == {2: 1}
    c = st.counters()
    assert (c['lockstep timeouts'], c['lockstep timeouts agent2'], c['agents held'],
            c['rejoins'], c['resends'], c['rejected stale']) == (1, 1, 'none', 1, 5, 1)


def test_a_stalled_simulator_does_not_declare_a_healthy_agent_dead():
    """The first poll after a long stall finds the step late but waits one more poll, by
    which time the queued answers have come in."""
    st = Stepper(AGENTS, resend_after=100.0, lockstep_timeout=0.5)
    _step(st, 0, 0.0, answer=())
    assert st.poll(3.0) == ([], [], None)                   # stalled 3 s: late at one poll only
    for i in AGENTS:
        result = st.on_command(i, 0, law(i, 0), 3.0)
    assert result == [(1.0, 0.0), (2.0, 0.0), (3.0, 0.0)] and st.timeouts == {}


def test_zero_lockstep_timeout_waits_forever():
    st = Stepper(AGENTS, resend_after=1.0, lockstep_timeout=0.0)
    _step(st, 0, 0.0, answer=(1, 3))
    for t in np.arange(1.0, 100.0, 0.5):
        assert st.poll(float(t)).commands is None
    assert st.held == set() and st.awaiting == {1: 0, 2: 0, 3: 0} and st.resends == 99


def test_every_agent_held_nothing_is_awaited_and_the_stepper_says_idle():
    st = Stepper(AGENTS, resend_after=10.0, lockstep_timeout=1.0)
    _step(st, 0, 0.0, answer=(2,))                         # agent 2 answers, 1 and 3 do not
    st.poll(1.0)
    out = st.poll(1.1)
    assert out.timed_out == [1, 3] and out.commands == [ZERO, (2.0, 0.0), ZERO]
    assert not st.idle
    _step(st, 1, 2.0, answer=())
    st.poll(3.0)
    assert st.poll(3.1).timed_out == [2] and st.idle
    sends, result = _step(st, 2, 4.0, answer=())
    assert len(sends) == 3 and result == [ZERO, ZERO, ZERO]      # proceeds at once: all held
    assert st.counters()['agents held'] == 'agent1 agent2 agent3'


def test_counters_name_every_agent_and_reason():
    st = Stepper(AGENTS, drop_probability=0.5, link_seed=1)
    drive(st, 20)
    st.rejected['non-finite'] += 2
    c = st.counters()
    assert c['rejected non-finite'] == 2 and c['rejected stale'] == 0
    assert sum(c[f'dropped agent{i}'] for i in AGENTS) == sum(st.dropped.values()) > 0
    assert [c[f'lockstep timeouts agent{i}'] for i in AGENTS] == [0, 0, 0]


@pytest.mark.parametrize('kwargs', [{'mode': 'fast'}, {'delay_steps': -1},
                                    {'drop_probability': 1.0}])
def test_bad_settings_are_refused(kwargs):
    with pytest.raises(ValueError):
        Stepper(AGENTS, **kwargs)
