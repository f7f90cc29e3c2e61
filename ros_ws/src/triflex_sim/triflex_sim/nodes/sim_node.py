"""The simulator: true world positions, local frames, range/bearing sensors.

Integrates ``p_i' = R_i^T u_i`` (explicit Euler, fixed step ``dt``) from each
agent's command ``u_i`` in its own frame, and for each agent publishes the
range and bearing of its neighbours in that agent's frame, with optional
seeded Gaussian noise and constant range biases (triflex_core.world).  It is
the clock of the run: it publishes ``/clock`` so every other node can run on
simulated time (``use_sim_time``), and it publishes the ground truth for the
monitor.

Stepping modes
--------------
``lockstep`` (default)
    After publishing the measurements of step k it waits for step k's
    command from every agent (matched by stamp), then integrates.  The run
    goes as fast as the graph allows and is deterministic.
``free``
    Steps on a steady wall-clock timer at ``rate_hz`` and applies the latest
    command of each agent (zero-order hold), as a real system would.  An
    agent silent for ``command_timeout`` (simulated time) is treated as
    stopped until it speaks again.

The links' QoS is ``link_qos`` (``auto``: the mode's, reliable in lockstep and
``sensor_data`` in free mode; triflex_core.specs.agent.MODE_LINK_QOS); an agent
with another one never connects, which both ends log as an error.  An agent's
watchdog stop (a zero command stamped -1 s) is never taken for an answer: in
lockstep it is only counted, in free mode it holds the agent still.  Free
mode counts the commands applied late (stamped before the newest measurement
sent to their agent): ``commands applied late`` and ``most late s``.

A dead agent in lockstep: the step's measurements go again to a silent agent
every ``resend_after`` wall seconds; after ``lockstep_timeout`` wall seconds
the step proceeds with that agent held still, and it rejoins when it answers
again.  The decisions (loss and delay lines, barrier, hold, timeouts,
resends) are in :mod:`triflex_core.stepping`; this node carries its messages,
timers and logs.

Lossy and slow links: each measurement message can be dropped with
probability ``drop_probability`` and every measurement can arrive
``delay_steps`` steps late (it then carries the stamp of the step it was
taken at), both seeded by ``link_seed``.  An agent that was sent nothing in
a step keeps its previous command (zero-order hold); in lockstep the step
waits only for the agents that were sent a measurement.

Topics (relative names): publishes ``agent<i>/range_bearing``
(sensor_msgs/JointState, agent i's frame), ``ground_truth``
(geometry_msgs/PoseArray, frame ``world``, agents 1 .. n in order),
``diagnostics`` (diagnostic_msgs/DiagnosticArray: steps, lockstep timeouts,
held agents, rejoins, resends, rejected commands, lost and sent messages; once a
second and at once when an agent is held or released) and ``/clock``;
subscribes to ``agent<i>/cmd_vel`` (geometry_msgs/TwistStamped).

Robots (``robot_models``): a holonomic agent's command is ``twist.linear.x, y``
in its frame; a unicycle's is ``v = twist.linear.x`` and ``omega =
twist.angular.z`` (its linear.y is not read), its frame is its body frame and
its ground-truth pose is its controlled point oriented along its heading
(``orientation`` a rotation about z by the heading; a holonomic robot's is the
identity).  ``robot_max_speed`` and ``robot_max_turn_rate`` are physics: a
command above them moves the robot only as fast as they allow.
"""

from __future__ import annotations

import json
import math
import time
from collections import Counter
from typing import List

import numpy as np

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray, TwistStamped
from rclpy.clock import Clock, ClockType
from rclpy.task import Future
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState

from triflex_ros.interface import (CLOCK, CLOCK_QOS, DIAGNOSTICS, DIAGNOSTICS_QOS,
                                   GROUND_TRUTH, MONITOR, SIMULATOR, TRUTH_QOS, WORLD_FRAME,
                                   cmd_vel_topic, frame_name, link_event_callbacks, link_qos,
                                   link_qos_of, range_bearing_names, range_bearing_topic)
from triflex_ros import cdr
from triflex_ros.messages import diagnostics_message, stamp_to_ns
from triflex_ros.params import CheckedNode, StartupError, declare
from triflex_ros.runner import FinalReport, run_node
from triflex_core.control import ParameterError
from triflex_core.csvlog import START_LIMIT
from triflex_core.formation import Graph
from triflex_core.specs.agent import expand_per_agent
from triflex_core.specs.simulator import SIM_SPECS
from triflex_core.stepping import Stepper
from triflex_core.timing import Ring, percentiles
from triflex_core.world import (LocalFrame, RobotModel, SensorModel, World, WorldError,
                                random_frames, random_headings)

__all__ = ['SimulatorNode', 'main']

#: Events after which the diagnostics go out at once (an agent held or released).
_REPORT_AT_ONCE = frozenset({'timeout', 'rejoin', 'silent', 'speaks'})


def _robots(values, n: int):
    """Return the robots and initial headings (rad) of the parameters, for ``n`` agents."""
    robots = tuple(RobotModel(kind, ell, vmax, wmax) for kind, ell, vmax, wmax in zip(
        values['robot_models'], values['robot_lookahead'], values['robot_max_speed'],
        values['robot_max_turn_rate']))
    drawn = random_headings(values['heading_seed'], n)
    headings = tuple(d if math.isnan(g) else math.radians(g)
                     for g, d in zip(values['initial_headings_deg'], drawn))
    return robots, headings


def _frames(values, n: int):
    """Return the ``n`` agents' local frames that ``frame_mode`` names."""
    mode = values['frame_mode']
    if mode == 'random':
        return random_frames(values['frame_seed'], n=n)
    if mode == 'identity':
        return tuple(LocalFrame() for _ in range(n))
    rot, tr = values['frame_rotation_deg'], values['frame_translation']
    return tuple(LocalFrame(math.radians(rot[i]), (tr[2 * i], tr[2 * i + 1])) for i in range(n))


class SimulatorNode(FinalReport, CheckedNode):
    """The simulator; see the module docstring.

    Attributes
    ----------
    world : triflex_core.world.World
        The true state.
    stepper : triflex_core.stepping.Stepper
        The stepping decisions and their counters.
    step : int
        Index of the step whose measurements were last published.
    sent : collections.Counter
        Measurement messages published, by agent (resends included; the loss line's are
        not sent, so not counted).
    finished : rclpy.task.Future
        Done when ``duration`` is reached.
    """

    def __init__(self, node_name: str = SIMULATOR, **kwargs):
        super().__init__(node_name, **kwargs)
        values = declare(self, SIM_SPECS)      # every one read-only: the world exists from t = 0
        values = self._read_graph(values)
        self._build_world(values)
        self._read_stepping(values)
        self._init_counters(values)
        self._make_messages()
        self._make_links()
        self._make_publishers(values)
        self._make_timers(values)
        self._log_start(values)

    # -- construction, in the order __init__ takes the steps -----------------------
    def _read_graph(self, values):
        """Read who measures whom (``agents``, ``topology``); return the values with it.

        The per-agent arrays come back checked against the graph, one-for-all values
        repeated for every agent.
        """
        try:
            self.graph = Graph(values['agents'], values['topology'])
            values = expand_per_agent(SIM_SPECS, values, self.graph)
        except ParameterError as exc:
            raise StartupError(str(exc)) from None
        self.agents = self.graph.agents
        return values

    def _build_world(self, values) -> None:
        """Build :attr:`world` (robots, frames, sensors) from the parameters."""
        n = self.graph.n
        try:
            robots, headings = _robots(values, n)
            self.world = World(
                values['initial_positions'], _frames(values, n), values['dt'],
                SensorModel(values['range_noise_std'],
                            math.radians(values['bearing_noise_std_deg']),
                            values['range_bias'], values['noise_seed']),
                robots=robots, headings=headings, sense=values['sensed_point'],
                graph=self.graph)
        except WorldError as exc:
            raise StartupError(str(exc)) from None

    def _read_stepping(self, values) -> None:
        """Read the mode, the links' QoS, the step and its policies; build :attr:`stepper`."""
        self.mode = values['mode']
        try:
            self.link_qos = link_qos_of(self.mode, values['link_qos'])
        except ValueError as exc:
            raise StartupError(str(exc)) from None
        self._rate_hz = values['rate_hz']
        self.dt_ns = int(round(values['dt'] * 1e9))
        self.max_steps = (int(round(values['duration'] / values['dt']))
                          if values['duration'] > 0 else None)
        self._wait_for_monitor = values['wait_for_monitor']
        self._waiting_report = values['waiting_report']
        self._start_timeout = values['start_timeout']
        self._gate_report = values['gate_report']
        self._gate_refused: dict = {}
        #: The process's exit status (:func:`triflex_ros.runner.run_node`): START_LIMIT once
        #: ``start_timeout`` passed before the start.
        self.exit_status = 0
        self._resend_after = values['resend_after']
        self._lockstep_timeout = values['lockstep_timeout']
        self.stepper = Stepper(
            self.agents, self.mode, delay_steps=values['delay_steps'],
            drop_probability=values['drop_probability'], link_seed=values['link_seed'],
            resend_after=self._resend_after,
            command_timeout_ns=int(values['command_timeout'] * 1e9),
            lockstep_timeout=self._lockstep_timeout)

    def _init_counters(self, values) -> None:
        """Start the step, the counters and (if ``stats_file``) the benchmark records."""
        self.step = 0
        self.sent = Counter()
        #: Ground-truth messages published.
        self.truth_sent = 0
        self.started = False
        self.finished = Future()
        # Benchmark records (constant memory), only when asked for.
        self._stats_file = values['stats_file']
        self._step_times = Ring() if self._stats_file else None     # wall time of each step, s
        self._ages = Ring() if self._stats_file else None           # measurement sent -> answer, s
        self._sent_at = {}                                          # stamp_ns -> wall time sent

    def _make_messages(self) -> None:
        """Make the messages every step fills in again (measurements, ground truth, clock)."""
        # The messages of a step go out as their CDR bytes (triflex_ros.cdr): each agent's
        # measurements have a fixed frame and names, only stamp and values change.
        self._meas_writers = {}                 # (agent, neighbours) -> JointStateWriter
        self._cmd_readers = {i: cdr.TwistReader(frame_name(i)) for i in self.agents}
        self._unicycle = [r.unicycle for r in self.world.robots]

    def _make_links(self) -> None:
        """Make each agent's links: its measurements' publisher, its commands' subscription."""
        qos, log, kind = link_qos(self.link_qos), self.get_logger(), self.link_qos
        self._meas_pubs = [self.create_publisher(
            JointState, range_bearing_topic(i), qos, event_callbacks=link_event_callbacks(
                log, range_bearing_topic(i), kind, publisher=True)) for i in self.agents]
        self._cmd_subs = [self.create_subscription(
            TwistStamped, cmd_vel_topic(i), lambda msg, i=i: self._on_command(i, msg), qos,
            raw=True,
            event_callbacks=link_event_callbacks(log, cmd_vel_topic(i), kind, publisher=False))
            for i in self.agents]

    def _make_publishers(self, values) -> None:
        """Make the publishers of ground truth, ``/clock`` (if ``publish_clock``), diagnostics."""
        self._truth_pub = self.create_publisher(PoseArray, GROUND_TRUTH, TRUTH_QOS)
        self._clock_pub = (self.create_publisher(ClockMsg, CLOCK, CLOCK_QOS)
                           if values['publish_clock'] else None)
        self._clock_every = max(1, int(round(values['clock_period'] / values['dt'])))
        self._diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS, DIAGNOSTICS_QOS)

    def _make_timers(self, values) -> None:
        """Make the steady timers: the start-up wait, the mode's stepping ones, diagnostics."""
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._wait_timer = self.create_timer(0.02, self._try_start, clock=steady)
        self._waiting_since = self._waiting_said = time.monotonic()
        self._tick_timer = None
        self._poll_timer = None
        self._idle_timer = None
        self._idle_commands = None
        if self.mode == 'free':
            self._tick_timer = self.create_timer(1.0 / values['rate_hz'], self._tick, clock=steady,
                                                 autostart=False)
        else:
            period = min(self._resend_after, 0.5)
            if self._lockstep_timeout > 0:      # a timeout is declared at the second late poll
                period = min(period, self._lockstep_timeout / 4.0)
            self._poll_timer = self.create_timer(period, self._poll, clock=steady)
            # Every agent held: nothing to wait for, so steps go at real time, not in a busy loop.
            self._idle_timer = self.create_timer(values['dt'], self._idle_step, clock=steady,
                                                 autostart=False)
        self._diag_timer = self.create_timer(1.0, self._publish_diagnostics, clock=steady)

    def _log_start(self, values) -> None:
        """Log that the simulator is up: its mode, step, frames or robots, and lossy links."""
        frames = ', '.join(
            f'agent{i}: unicycle, l={r.lookahead:g} m, body frame at heading '
            f'{math.degrees(psi):.1f} deg' if r.unicycle else
            f'agent{i}: {math.degrees(f.angle):.1f} deg, '
            f'tau=({f.translation[0]:.2f}, {f.translation[1]:.2f}) m'
            for i, f, r, psi in zip(self.agents, self.world.frames, self.world.robots,
                                    self.world.headings))
        if any(self._unicycle):
            frames += f'; sensing {values["sensed_point"]} points'
        drop_p, delay = values['drop_probability'], values['delay_steps']
        links = f'; links: drop {drop_p:g}, delay {delay} steps' if (drop_p or delay) else ''
        self.get_logger().info(
            f'simulator up: mode={self.mode} dt={values["dt"]:g} s frames [{frames}]{links}; '
            'waiting for the agents' + (' and the monitor' if self._wait_for_monitor else ''))

    # -- the stepper's counters, under their old names ----------------------------
    @property
    def rejected(self):
        """Commands not used, by reason (collections.Counter)."""
        return self.stepper.rejected

    @property
    def dropped(self):
        """Measurement messages lost on purpose, by agent (collections.Counter)."""
        return self.stepper.dropped

    @property
    def resends(self) -> int:
        """Lockstep resend rounds."""
        return self.stepper.resends

    @property
    def silent(self) -> set:
        """Free mode: agents held still after ``command_timeout``."""
        return self.stepper.silent

    @property
    def held(self) -> set:
        """Lockstep: agents held still after ``lockstep_timeout``."""
        return self.stepper.held

    # -- start-up -------------------------------------------------------------
    def _missing(self) -> List[str]:
        """Return who the start still waits for, one entry each.

        An agent whose measurements have no reader or whose commands no writer yet, and the
        monitor while it does not read ground truth.
        """
        out = []
        for i, pub, sub in zip(self.agents, self._meas_pubs, self._cmd_subs):
            lacks = [what for what, ok in (('no reader of its range_bearing',
                                            pub.get_subscription_count() > 0),
                                           ('no writer of its cmd_vel',
                                            sub.get_publisher_count() > 0)) if not ok]
            if lacks:
                out.append(f'agent{i} ({", ".join(lacks)})')
        if self._wait_for_monitor and not self._monitor_listens():
            out.append('the monitor (not reading ground_truth)')
        return out

    def _graph_ready(self) -> bool:
        missing = self._missing()
        now = time.monotonic()
        waited = now - self._waiting_since
        if missing and 0 < self._start_timeout <= waited:
            self._give_up(waited, missing)
        elif missing and now - self._waiting_said >= self._waiting_report:
            self._waiting_said = now
            self.get_logger().info(f'still waiting after {waited:.0f} s for '
                                   + '; '.join(missing))
        return not missing

    def _give_up(self, waited: float, missing: List[str]) -> None:
        """Say who is missing and end with :data:`START_LIMIT`: the start limit has passed."""
        self._wait_timer.cancel()
        self.exit_status = START_LIMIT
        self.get_logger().error(
            f'start_timeout of {self._start_timeout:g} s passed (waited {waited:.0f} s) '
            'without the formation: no step was made; still missing ' + '; '.join(missing)
            + f' (exit status {START_LIMIT})')
        if not self.finished.done():
            self.finished.set_result(0)

    def _monitor_listens(self) -> bool:
        # The monitor itself, not any reader of ground truth: a recorder or a `ros2 topic
        # echo` started first must not start the run before the monitor can log it.
        if self._truth_pub.get_subscription_count() == 0:
            return False
        return any(info.node_name == MONITOR
                   for info in self.get_subscriptions_info_by_topic(self._truth_pub.topic_name))

    def _try_start(self) -> None:
        if self.started or not self._graph_ready():
            return
        self.started = True
        self._wait_timer.cancel()
        self.get_logger().info('all agents connected: stepping')
        if self._tick_timer is not None:
            self._publish_step()
            self._tick_timer.reset()
        else:
            self._run_lockstep()

    # -- stepping -------------------------------------------------------------
    @property
    def stamp_ns(self) -> int:
        """Return the simulated time of the current step, ns."""
        return self.step * self.dt_ns

    def _publish_truth(self) -> None:
        """Publish the ground truth: each agent's pose, oriented by its heading (unicycles)."""
        poses = []
        for k, (x, y) in enumerate(self.world.positions.tolist()):
            if self._unicycle[k]:       # a rotation about z by the heading
                half = 0.5 * float(self.world.headings[k])
                poses.append((x, y, 0.0, 0.0, 0.0, math.sin(half), math.cos(half)))
            else:
                poses.append((x, y, 0.0, 0.0, 0.0, 0.0, 1.0))
        sec, nanosec = divmod(self.stamp_ns, 1_000_000_000)
        self._truth_pub.publish(cdr.pose_array_bytes(sec, nanosec, WORLD_FRAME, poses))
        self.truth_sent += 1

    def _send(self, agent: int, stamp_ns: int, measurements) -> None:
        """Publish agent ``agent``'s ``[(neighbour, range, bearing), ...]``, stamped."""
        key = (agent,) + tuple(m[0] for m in measurements)
        writer = self._meas_writers.get(key)
        if writer is None:
            names = range_bearing_names(key[1:])
            writer = self._meas_writers[key] = cdr.JointStateWriter(
                frame_name(agent), names, len(names))
        sec, nanosec = divmod(stamp_ns, 1_000_000_000)
        self._meas_pubs[agent - 1].publish(
            writer.write(sec, nanosec, [v for m in measurements for v in m[1:]]))
        self.sent[agent] += 1

    def _publish_step(self) -> None:
        """Publish the measurements due at this step, the ground truth and the clock.

        The stepper notes which agents the step waits for.
        """
        ns = self.stamp_ns
        # Noise is drawn every step, whatever is lost, so a run's noise does
        # not depend on its losses.
        sends = self.stepper.publish_step(self.step, ns, self.world.measure(), time.monotonic())
        if self._step_times is not None and self.stepper.arrived_ns is not None:
            now = time.perf_counter()
            self._step_times.record(now)
            self._sent_at[self.stepper.arrived_ns] = now
            if len(self._sent_at) > 64:
                self._sent_at.pop(next(iter(self._sent_at)))
        for agent, src_ns, measurements in sends:
            self._send(agent, src_ns, measurements)
        # The ground truth after them: the agents' measurements are the critical path,
        # the monitor only records.  The clock last: it wakes every node on simulated
        # time, which only checks stamps against it (clock_period well below max_future);
        # sent first it made the measurements of its step wait (10 agents free at 100 Hz:
        # command age p99 about 3.5 ms).
        self._publish_truth()
        if self._clock_pub is not None and self.step % self._clock_every == 0:
            self._clock_pub.publish(cdr.clock_bytes(*divmod(ns, 1_000_000_000)))

    def _integrate(self, commands) -> bool:
        """One Euler step; False once the duration is reached."""
        self.world.step(commands)
        self.step += 1
        if self.max_steps is not None and self.step >= self.max_steps:
            self._stop()
            return False
        return True

    def _run_lockstep(self, commands=None) -> None:
        """Integrate (if given commands) and publish steps until one awaits an answer."""
        while True:
            if commands is not None and not self._integrate(commands):
                return
            self._publish_step()
            commands = self.stepper.released()  # None: the step waits; else zero-order hold
            if commands is None:
                return
            if self.stepper.idle:               # every agent held: the next step on a timer
                self._idle_commands = commands
                self._idle_timer.reset()
                return

    def _idle_step(self) -> None:
        try:
            self._idle_timer.cancel()
            if self._idle_commands is None or self.finished.done():
                return
            commands, self._idle_commands = self._idle_commands, None
            self._run_lockstep(commands)
        except Exception as exc:  # never raise out of a callback
            self.get_logger().error(f'step {self.step} failed: {exc!r}', throttle_duration_sec=5.0)

    def _stop(self) -> None:
        for timer in (self._tick_timer, self._poll_timer, self._idle_timer):
            if timer is not None:
                timer.cancel()
        self._publish_truth()                   # the final state still reaches the monitor
        self.get_logger().info(f'duration reached after {self.step} steps')
        self.write_stats()
        self._publish_diagnostics()
        if not self.finished.done():
            self.finished.set_result(self.step)

    def timing(self) -> dict:
        """Step periods and command ages recorded so far (ms), if recording."""
        if self._step_times is None:
            return {}
        t = np.sort(self._step_times.values())
        period = np.diff(t)
        out = {'mode': self.mode, 'steps': self.step,
               'rate_hz': float((t.size - 1) / (t[-1] - t[0])) if t.size > 1 else float('nan'),
               'period_ms': percentiles(period, 1e3),
               'command_age_ms': percentiles(self._ages.values(), 1e3)}
        if self.mode == 'free':
            # jitter: how far each step period is from the requested one
            out['jitter_ms'] = percentiles(np.abs(period - 1.0 / self._rate_hz), 1e3)
        return out

    def write_stats(self) -> None:
        """Write :meth:`timing` to ``stats_file`` (if set)."""
        if not self._stats_file:
            return
        try:
            with open(self._stats_file, 'w', encoding='utf-8') as fh:
                json.dump(self.timing(), fh, indent=2)
        except OSError as exc:
            self.get_logger().error(f'cannot write {self._stats_file}: {exc}')

    def destroy_node(self):
        if self._stats_file and not self.finished.done():
            self.write_stats()
        return super().destroy_node()

    def _on_command(self, agent: int, msg) -> None:
        """Take agent ``agent``'s command: its CDR bytes (or a ``TwistStamped``)."""
        try:
            if isinstance(msg, bytes):
                try:
                    sec, nanosec, lx, ly, _, _, _, az = self._cmd_readers[agent].read(msg)
                except cdr.CdrError as exc:
                    self.stepper.rejected['malformed'] += 1
                    self.get_logger().warning(f'agent{agent}: malformed command dropped: {exc}',
                                              throttle_duration_sec=5.0)
                    return
                stamp_ns = sec * 1_000_000_000 + nanosec
            else:
                lx, ly, az = msg.twist.linear.x, msg.twist.linear.y, msg.twist.angular.z
                stamp_ns = stamp_to_ns(msg.header.stamp)
            u = (lx, az if self._unicycle[agent - 1] else ly)
            if not all(math.isfinite(v) for v in u):
                self.stepper.rejected['non-finite'] += 1
                self.get_logger().warning(f'agent{agent}: non-finite command dropped',
                                          throttle_duration_sec=5.0)
                return
            if self.finished.done() or not self.started:
                return
            if self._ages is not None:
                sent = self._sent_at.get(stamp_ns)
                if sent is not None:
                    self._ages.record(time.perf_counter() - sent)
            now = self.stamp_ns if self.mode == 'free' else time.monotonic()
            commands = self.stepper.on_command(agent, stamp_ns, u, now)
            if self.stepper.events:
                self._report()
            if commands is not None:
                self._run_lockstep(commands)
        except Exception as exc:  # never raise out of a callback
            self.stepper.rejected['error'] += 1
            self.get_logger().error(f'command from agent{agent} not used: {exc!r}',
                                    throttle_duration_sec=5.0)

    def _tick(self) -> None:
        try:
            if self.finished.done():
                return
            commands = self.stepper.free_commands(self.stamp_ns)
            if self.stepper.events:
                self._report()
            if self._integrate(commands):
                self._publish_step()
        except Exception as exc:  # never raise out of a callback
            self.get_logger().error(f'step {self.step} failed: {exc!r}', throttle_duration_sec=5.0)

    def _poll(self) -> None:
        """Lockstep policies on a steady timer: lockstep timeout and resend."""
        try:
            if not self.started or self.finished.done():
                return
            result = self.stepper.poll(time.monotonic())
            for agent, src_ns, measurements in result.resend:   # same step: noise not redrawn
                self._send(agent, src_ns, measurements)
            if self.stepper.events:
                self._report()
            if result.commands is not None:
                self._run_lockstep(result.commands)
        except Exception as exc:  # never raise out of a callback
            self.get_logger().error(f'step {self.step}: poll failed: {exc!r}',
                                    throttle_duration_sec=5.0)

    # -- logs and diagnostics ------------------------------------------------------
    def _report(self) -> None:
        """Log the stepper's events; publish the diagnostics if an agent was held or released."""
        log = self.get_logger()
        at_once = False
        for ev in self.stepper.take_events():
            names = ', '.join(f'agent{i}' for i in ev.agents)
            at_once = at_once or ev.kind in _REPORT_AT_ONCE
            if ev.kind == 'timeout':
                log.warning(f'step {ev.step}: no command from {names} for '
                            f'{self._lockstep_timeout:g} s (lockstep_timeout): held still, the '
                            'lockstep goes on without it until it answers again')
            elif ev.kind == 'rejoin':
                log.info(f'{names} answers again: rejoins the lockstep from step {ev.step + 1}')
            elif ev.kind == 'resend':
                log.warning(f'step {ev.step}: no command from agents {list(ev.agents)} for '
                            f'{self._resend_after:g} s, measurements sent again',
                            throttle_duration_sec=5.0)
            elif ev.kind == 'silent':
                log.warning(f'{names} silent for more than '
                            f'{self.stepper.timeout_ns * 1e-9:g} s: treated as stopped')
            elif ev.kind == 'speaks':
                log.info(f'{names} speaks again')
        if at_once:
            self._publish_diagnostics()

    def diagnostics(self) -> dict:
        """Counters of this node, by name: the stepper's and the messages sent to each agent.

        Behind the secure gate (``gate_report``) also what it refused by role: ``refused by
        role`` names each certificate and what it tried (:func:`refusals_line`).
        """
        values = {'steps': self.step, **self.stepper.counters(),
                  **{f'sent agent{i}': self.sent[i] for i in self.agents},
                  'sent ground truth': self.truth_sent}
        if self._gate_report:
            values.update(self._refused_by_role())
        return values

    def _refused_by_role(self) -> dict:
        """Return the gate's refusals by role, from its report; log each new one once."""
        try:
            with open(self._gate_report, encoding='utf-8') as fh:
                refused = json.load(fh).get('refused', [])
            now = {(r['who'], r['address'], r['what']): int(r['count']) for r in refused}
        except FileNotFoundError:
            now = {}
        except (OSError, ValueError, TypeError, KeyError, AttributeError) as exc:
            self.get_logger().warning(f'the gate report {self._gate_report} is unreadable '
                                      f'({exc!r})', throttle_duration_sec=30.0)
            now = dict(self._gate_refused)
        for key in sorted(set(now) - set(self._gate_refused)):
            who, address, what = key
            why = ' (not its role)' if what.startswith('writer on ') else ''
            self.get_logger().warning(f'the gate refused {who} at {address}: {what}{why}')
        self._gate_refused = now
        return {'refused by role': refusals_line(now),
                'refused by role, messages': sum(now.values())}

    def _publish_diagnostics(self) -> None:
        try:
            values = self.diagnostics()
            held = values['agents held'] != 'none'
            state = ('ended' if self.ended else 'finished' if self.finished.done() else
                     'stepping' if self.started else 'waiting for the graph')
            self._diag_pub.publish(diagnostics_message(
                self, held, self.get_name(),
                state + (f'; held still: {values["agents held"]}' if held else ''), values))
        except Exception as exc:  # never raise out of a callback
            self.get_logger().error(f'diagnostics not published: {exc!r}',
                                    throttle_duration_sec=5.0)


def refusals_line(refused: dict) -> str:
    """``'CN=robot3 [agent3] at 10.0.0.7: writer on rt/agent2/cmd_vel 12; ...'`` or ``'none'``.

    ``refused`` maps ``(certificate, address, what)`` to a count (the gate's report).
    """
    return '; '.join(f'{who} at {address}: {what} {n}'
                     for (who, address, what), n in sorted(refused.items())) or 'none'


def main(args=None):
    return run_node(lambda: SimulatorNode(), args=args)


if __name__ == '__main__':
    raise SystemExit(main())
