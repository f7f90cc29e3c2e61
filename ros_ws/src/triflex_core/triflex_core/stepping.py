"""The simulator's stepping decisions, without ROS: a small state machine.

:class:`Stepper` decides, step by step, what the simulator sends, what it waits for and
which commands it integrates; :class:`~triflex_sim.nodes.sim_node.SimulatorNode` only carries
messages, timers and logs to and from it.  Time is always passed in, never read here: wall
seconds (``time.monotonic()``) for the lockstep policies, nanoseconds of simulated time for
free mode.  So every sequence is exact in a unit test (tests/test_stepping.py).

The parts, in the order a step meets them:

loss line
    Each measurement message is lost with probability ``drop_probability``: one uniform draw
    of a NumPy generator seeded with ``link_seed`` per agent per step, in agent order, and
    only once a measurement has come out of the delay line and only when the probability is
    above zero (the sequence seeded runs were recorded with).
delay line
    Measurements arrive ``delay_steps`` steps late and carry the stamp of the step they were
    taken at; nothing is sent before the first one comes out.
lockstep barrier
    Step k waits for a command from every agent that was sent a measurement at step k and is
    not held; commands are matched by stamp and any other stamp is rejected as ``stale``.
zero-order hold
    An agent that was sent nothing keeps its previous command; if no agent awaits an
    answer, the step proceeds at once with the held commands.
resend policy
    After ``resend_after`` wall seconds without progress the step's messages go again to the
    agents that have not answered (the same measurements: the noise is not drawn again).
lockstep timeout
    After ``lockstep_timeout`` wall seconds (0: never) the step proceeds without the agents
    that have not answered: each is held still (zero command), still sent its measurements
    every step but no longer waited for, until it answers a measurement sent to it within
    the last ``lockstep_timeout`` s; it then rejoins and the barrier waits for it again from
    the next step (its answer belongs to a step already integrated and is not applied).  The
    timeout is declared only when the step is found late at two consecutive polls, so a
    simulator process that was itself stalled (with the answers queued) does not declare a
    healthy agent dead.
silent agents (free mode)
    An agent whose newest command is older than ``command_timeout`` of simulated time is held
    still (zero command) until it speaks again.
watchdog stops
    A command stamped before time zero (``STOP_STAMP_NS``, -1 s, of
    :mod:`triflex_ros.interface`) is an agent's watchdog stop, never an answer: lockstep
    counts it and matches nothing with it (not a step, not a rejoin); free mode applies zero at
    once, and it is no sign of life (an agent that only stops still falls silent).
late commands (free mode)
    A command whose stamp is older than the newest measurement sent to its agent is applied
    late (the zero-order hold takes it all the same): counted, with the largest lag.
"""

from __future__ import annotations

from collections import Counter, deque
from typing import Dict, List, NamedTuple, Optional, Sequence, Tuple

import numpy as np

__all__ = ['Stepper', 'Event', 'PollResult', 'ZERO']

#: The command of an agent held still, m/s.
ZERO = (0.0, 0.0)

Command = Tuple[float, float]
#: A message to send: ``(agent, stamp_ns, measurements of that agent)``.
Send = Tuple[int, int, object]


class Event(NamedTuple):
    """Something the node should log (and report in its diagnostics).

    ``kind`` is ``'timeout'`` (lockstep timeout: ``agents`` held from ``step``),
    ``'rejoin'`` (a held agent answered again), ``'resend'`` (``agents`` sent their
    measurements again), ``'silent'`` (free mode: held after ``command_timeout``) or
    ``'speaks'`` (free mode: a silent agent spoke again).  ``step`` is the step published
    last when it happened.
    """

    kind: str
    step: int
    agents: Tuple[int, ...]


class PollResult(NamedTuple):
    """What :meth:`Stepper.poll` asks of the node.

    Attributes
    ----------
    resend : list of (agent, stamp_ns, measurements)
        Messages to send again.
    timed_out : list of int
        Agents held from now on (lockstep timeout).
    commands : list of (float, float) or None
        The commands to integrate now (the barrier was released by a timeout), m/s, in agent
        order; None if the step still waits.
    """

    resend: List[Send]
    timed_out: List[int]
    commands: Optional[List[Command]]


_NOTHING = PollResult([], [], None)


class Stepper:
    """Loss line, delay line, barrier, hold, timeouts and resends of one simulator.

    Parameters
    ----------
    agents : sequence of int
        Agent ids, in the order of every command list.
    mode : {'lockstep', 'free'}
        See the simulator.
    delay_steps : int
        Steps by which every measurement arrives late.
    drop_probability : float
        Probability that one measurement message is lost, in [0, 1).
    link_seed : int
        Seed of the losses.
    resend_after : float
        Lockstep: wall time without progress before a resend, s.
    command_timeout_ns : int
        Free mode: simulated time after which a silent agent is held still, ns; 0 disables.
    lockstep_timeout : float
        Lockstep: wall time after which the step proceeds without an agent, s; 0 waits
        forever.

    Attributes
    ----------
    latest : dict
        Agent -> the command it is integrated with while it says nothing new, m/s.
    awaiting : dict
        Lockstep: agent -> stamp (ns) of the measurement the barrier waits on its answer to.
    held : set of int
        Lockstep: agents held still after a lockstep timeout.
    held_since : dict
        Lockstep: held agent -> the step that timed out (the first it is held still in).
    silent : set of int
        Free mode: agents held still after ``command_timeout``.
    dropped : collections.Counter
        Measurement messages lost by the loss line, by agent.
    rejected : collections.Counter
        Commands not used, by reason (``stale`` here; the node adds its own).
    timeouts : collections.Counter
        Lockstep timeouts, by agent.
    rejoins, resends : int
        Held agents that answered again; resend rounds.
    arrived_ns : int or None
        Stamp of the measurements that came out of the delay line at the last step.
    events : list of Event
        What happened since the node last called :meth:`take_events`.
    """

    def __init__(self, agents: Sequence[int], mode: str = 'lockstep', delay_steps: int = 0,
                 drop_probability: float = 0.0, link_seed: int = 0, resend_after: float = 1.0,
                 command_timeout_ns: int = 0, lockstep_timeout: float = 0.0):
        if mode not in ('lockstep', 'free'):
            raise ValueError(f"mode must be 'lockstep' or 'free', got {mode!r}")
        if delay_steps < 0 or not 0.0 <= drop_probability < 1.0:
            raise ValueError(f'need delay_steps >= 0 and 0 <= drop_probability < 1, got '
                             f'{delay_steps} and {drop_probability}')
        self.agents = tuple(agents)
        self.lockstep = mode == 'lockstep'
        self.delay = int(delay_steps)
        self.drop_p = float(drop_probability)
        self._rng = np.random.default_rng(link_seed)
        self.resend_after = float(resend_after)
        self.timeout_ns = int(command_timeout_ns)
        self.lockstep_timeout = float(lockstep_timeout)

        self.step = -1
        self.latest: Dict[int, Command] = {i: ZERO for i in self.agents}
        self.awaiting: Dict[int, int] = {}
        self.held = set()
        self.held_since: Dict[int, int] = {}
        self.silent = set()
        self.dropped = Counter()
        self.rejected = Counter()
        self.timeouts = Counter()
        self.rejoins = 0
        self.resends = 0
        self.stops = Counter()
        self.late = 0
        self.late_max_ns = 0
        self.arrived_ns: Optional[int] = None
        self._sent_ns: Dict[int, Optional[int]] = {i: None for i in self.agents}
        self.events: List[Event] = []
        self._pending: Dict[int, Command] = {}          # lockstep: answers to awaited stamps
        self._history = deque(maxlen=self.delay + 1)    # (stamp_ns, measurements) of recent steps
        self._latest_ns: Dict[int, Optional[int]] = {i: None for i in self.agents}
        self._recent: Dict[int, Dict[int, float]] = {}  # held agent -> {stamp sent: wall time}
        self._sent_at = 0.0                             # wall time the step was sent
        self._last_progress = 0.0                       # ... or last resent
        self._late_polls = 0

    # -- the step ---------------------------------------------------------------
    def publish_step(self, k: int, stamp_ns: int, measurements, now: float = 0.0) -> List[Send]:
        """Start step ``k``: the messages to send for it.

        Parameters
        ----------
        k : int
            Step index.
        stamp_ns : int
            Simulated time of step k, ns.
        measurements : mapping
            Agent -> its measurements taken at step k (anything; passed through).
        now : float
            Wall time, s.

        Returns
        -------
        list of (agent, stamp_ns, measurements)
            The delayed measurements that survived the loss line, in agent order.
        """
        self.step = k
        self._history.append((stamp_ns, measurements))
        self.awaiting = {}
        self._pending = {}
        self._late_polls = 0
        self.arrived_ns = None
        sends = []
        if len(self._history) <= self.delay:    # nothing has come out of the delay line yet
            return sends
        src_ns, arrived = self._history[0]
        self.arrived_ns = src_ns
        for i in self.agents:
            if self.drop_p and self._rng.random() < self.drop_p:
                self.dropped[i] += 1
                continue
            sends.append((i, src_ns, arrived[i]))
            self._sent_ns[i] = src_ns
            if i in self.held:
                recent = self._recent[i]
                recent[src_ns] = now
                while now - next(iter(recent.values())) > self.lockstep_timeout:
                    del recent[next(iter(recent))]
            else:
                self.awaiting[i] = src_ns
        self._sent_at = self._last_progress = now
        return sends

    def released(self) -> Optional[List[Command]]:
        """Return the commands to integrate if the step's barrier is complete, else None.

        Free mode never waits: it integrates :meth:`free_commands` on its timer instead.
        """
        if len(self._pending) < len(self.awaiting):
            return None
        for i, u in self._pending.items():
            self.latest[i] = u
        self._pending = {}
        self.awaiting = {}
        return [self.latest[i] for i in self.agents]

    @property
    def idle(self) -> bool:
        """Lockstep: every agent is held, so no step will ever wait for an answer."""
        return len(self.held) == len(self.agents)

    def on_command(self, agent: int, stamp_ns: int, u: Command,
                   now: float) -> Optional[List[Command]]:
        """Take a command that arrived.

        Parameters
        ----------
        agent : int
            Who sent it.
        stamp_ns : int
            Its stamp (that of the measurement it answers), ns.
        u : (float, float)
            The command, m/s (finite: the node rejects the others).
        now : float
            Lockstep: wall time, s.  Free mode: simulated time of the current step, ns.

        Returns
        -------
        list of (float, float) or None
            Lockstep: the commands to integrate if this answer completed the barrier.
        """
        if stamp_ns < 0:                # a watchdog stop (interface.STOP_STAMP_NS)
            self.stops[agent] += 1
            if not self.lockstep:
                self.latest[agent] = ZERO
            return None
        if not self.lockstep:
            sent = self._sent_ns[agent]
            if sent is not None and stamp_ns < sent:
                self.late += 1
                self.late_max_ns = max(self.late_max_ns, sent - stamp_ns)
            self.latest[agent] = u
            self._latest_ns[agent] = now
            if agent in self.silent:
                self.silent.discard(agent)
                self.events.append(Event('speaks', self.step, (agent,)))
            return None
        if agent in self.held:
            sent = self._recent[agent].get(stamp_ns)
            if sent is not None and now - sent <= self.lockstep_timeout:
                self.held.discard(agent)
                del self._recent[agent], self.held_since[agent]
                self.rejoins += 1
                self.events.append(Event('rejoin', self.step, (agent,)))
            else:
                self.rejected['stale'] += 1
            return None
        if self.awaiting.get(agent) != stamp_ns:
            self.rejected['stale'] += 1
            return None
        self._pending[agent] = u
        return self.released()

    def poll(self, now: float) -> PollResult:
        """Lockstep policies, called on a timer: lockstep timeout, then resend.

        Parameters
        ----------
        now : float
            Wall time, s.
        """
        if not self.lockstep or not self.awaiting:
            return _NOTHING
        missing = [i for i in self.awaiting if i not in self._pending]
        if self.lockstep_timeout > 0 and now - self._sent_at >= self.lockstep_timeout:
            self._late_polls += 1
            if self._late_polls >= 2:
                for i in missing:
                    self.held.add(i)
                    self.held_since[i] = self.step
                    self.timeouts[i] += 1
                    self.latest[i] = ZERO
                    self._recent[i] = {}
                    del self.awaiting[i]
                self.events.append(Event('timeout', self.step, tuple(missing)))
                return PollResult([], missing, self.released())
        if now - self._last_progress >= self.resend_after:
            self._last_progress = now
            self.resends += 1
            src_ns, arrived = self._history[0]
            self.events.append(Event('resend', self.step, tuple(missing)))
            return PollResult([(i, src_ns, arrived[i]) for i in missing], [], None)
        return _NOTHING

    # -- free mode ----------------------------------------------------------------
    def free_commands(self, now_ns: int) -> List[Command]:
        """Free mode: the latest command of each agent, zero for the silent ones.

        Parameters
        ----------
        now_ns : int
            Simulated time of the step about to be integrated, ns.
        """
        out = []
        for i in self.agents:
            t = self._latest_ns[i]
            silent = self.timeout_ns > 0 and (t is None or now_ns - t > self.timeout_ns)
            if silent and t is not None and i not in self.silent:
                self.silent.add(i)
                self.events.append(Event('silent', self.step, (i,)))
            out.append(ZERO if silent else self.latest[i])
        return out

    # -- reporting ----------------------------------------------------------------
    def take_events(self) -> List[Event]:
        """Return the events since the last call, and forget them."""
        out, self.events = self.events, []
        return out

    def counters(self) -> Dict[str, object]:
        """Return the counters by name, for the diagnostics.

        Lockstep timeouts (in all and by agent), held agents, rejoins, resends, rejected
        commands by reason, messages lost by the loss line, by agent, watchdog stops by agent,
        and free mode's late commands (how many, and the largest lag in s).
        """
        held = sorted(self.held | self.silent)
        out = {'lockstep timeouts': sum(self.timeouts.values())}
        out.update({f'lockstep timeouts agent{i}': self.timeouts[i] for i in self.agents})
        out.update({'agents held': ' '.join(f'agent{i}' for i in held) or 'none',
                    'rejoins': self.rejoins, 'resends': self.resends})
        for reason in sorted(set(self.rejected) | {'stale', 'non-finite'}):
            out[f'rejected {reason}'] = self.rejected[reason]
        out.update({f'dropped agent{i}': self.dropped[i] for i in self.agents})
        out.update({f'watchdog stops agent{i}': self.stops[i] for i in self.agents})
        out.update({'commands applied late': self.late,
                    'most late s': round(self.late_max_ns * 1e-9, 9)})
        return out
