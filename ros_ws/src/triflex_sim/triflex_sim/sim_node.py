"""The simulator: true world positions, local frames, range/bearing sensors.

Integrates ``p_i' = R_i^T u_i`` (explicit Euler, fixed step ``dt``) from each
agent's command ``u_i`` in its own frame, and for each agent publishes the
range and bearing of its neighbours in that agent's frame, with optional
seeded Gaussian noise and constant range biases (triflex_sim.world).  It is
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

Lossy and slow links: each measurement message can be dropped with
probability ``drop_probability`` and every measurement can arrive
``delay_steps`` steps late (it then carries the stamp of the step it was
taken at), both seeded by ``link_seed``.  An agent that was sent nothing in
a step keeps its previous command (zero-order hold); in lockstep the step
waits only for the agents that were sent a measurement.

Topics (relative names): publishes ``agent<i>/range_bearing``
(sensor_msgs/JointState, agent i's frame), ``ground_truth``
(geometry_msgs/PoseArray, frame ``world``, agents 1, 2, 3 in order) and
``/clock``; subscribes to ``agent<i>/cmd_vel`` (geometry_msgs/TwistStamped).
"""

from __future__ import annotations

import json
import math
import time
from collections import Counter, deque

import numpy as np

from geometry_msgs.msg import Pose, PoseArray, TwistStamped
from rclpy.clock import Clock, ClockType
from rclpy.task import Future
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState

from triflex_agents.interface import (AGENTS, CLOCK, CLOCK_QOS, GROUND_TRUTH, LINK_QOS, SIMULATOR,
                                      TRUTH_QOS, WORLD_FRAME, cmd_vel_topic, frame_name,
                                      range_bearing_topic)
from triflex_agents.messages import encode_range_bearing, ns_to_stamp, stamp_to_ns
from triflex_agents.params import CheckedNode, StartupError, declare
from triflex_agents.runner import run_node
from triflex_sim.specs import SIM_SPECS
from triflex_sim.timing import Ring, percentiles
from triflex_sim.world import LocalFrame, SensorModel, World, WorldError, random_frames

__all__ = ['SimulatorNode', 'main']


def _frames(values):
    mode = values['frame_mode']
    if mode == 'random':
        return random_frames(values['frame_seed'])
    if mode == 'identity':
        return tuple(LocalFrame() for _ in AGENTS)
    rot, tr = values['frame_rotation_deg'], values['frame_translation']
    return tuple(LocalFrame(math.radians(rot[i]), (tr[2 * i], tr[2 * i + 1])) for i in range(3))


class SimulatorNode(CheckedNode):
    """The simulator; see the module docstring.

    Attributes
    ----------
    world : triflex_sim.world.World
        The true state.
    step : int
        Index of the step whose measurements were last published.
    rejected : collections.Counter
        Commands not used, by reason.
    finished : rclpy.task.Future
        Done when ``duration`` is reached.
    """

    def __init__(self, node_name: str = SIMULATOR, **kwargs):
        super().__init__(node_name, **kwargs)
        values = declare(self, SIM_SPECS)      # every one read-only: the world exists from t = 0
        try:
            self.world = World(
                values['initial_positions'], _frames(values), values['dt'],
                SensorModel(values['range_noise_std'], math.radians(values['bearing_noise_std_deg']),
                            values['range_bias'], values['noise_seed']))
        except WorldError as exc:
            raise StartupError(str(exc)) from None
        self.mode = values['mode']
        self._rate_hz = values['rate_hz']
        self.dt_ns = int(round(values['dt'] * 1e9))
        self.max_steps = int(round(values['duration'] / values['dt'])) if values['duration'] > 0 else None
        self._wait_for_monitor = values['wait_for_monitor']
        self._resend_after = values['resend_after']
        self._timeout_ns = int(values['command_timeout'] * 1e9)
        self._drop_p = values['drop_probability']
        self._delay = values['delay_steps']
        self._link_rng = np.random.default_rng(values['link_seed'])

        self.step = 0
        self.started = False
        self.finished = Future()
        self.rejected = Counter()
        self.dropped = Counter()                # measurement messages lost on purpose, by agent
        self.resends = 0
        self.silent = set()                     # free mode: agents treated as stopped
        self._latest = [(0.0, 0.0)] * 3         # newest command of each agent
        self._latest_ns = [None] * 3            # simulated time it arrived
        self._pending = {}                      # lockstep: agent -> command for the awaited stamp
        self._awaiting = {}                     # lockstep: agent -> stamp (ns) it was sent
        self._history = deque(maxlen=self._delay + 1)   # (stamp_ns, measurements) of recent steps
        # Benchmark records (constant memory), only when asked for.
        self._stats_file = values['stats_file']
        self._step_times = Ring() if self._stats_file else None     # wall time of each step, s
        self._ages = Ring() if self._stats_file else None           # measurement sent -> command in, s
        self._sent_at = {}                                          # stamp_ns -> wall time sent
        self._meas_msgs = [JointState() for _ in AGENTS]
        for i, msg in zip(AGENTS, self._meas_msgs):
            msg.header.frame_id = frame_name(i)
        self._truth = PoseArray()
        self._truth.header.frame_id = WORLD_FRAME
        self._truth.poses = [Pose() for _ in AGENTS]
        self._clock_msg = ClockMsg()

        self._meas_pubs = [self.create_publisher(JointState, range_bearing_topic(i), LINK_QOS)
                           for i in AGENTS]
        self._cmd_subs = [self.create_subscription(
            TwistStamped, cmd_vel_topic(i), lambda msg, i=i: self._on_command(i, msg), LINK_QOS)
            for i in AGENTS]
        self._truth_pub = self.create_publisher(PoseArray, GROUND_TRUTH, TRUTH_QOS)
        self._clock_pub = (self.create_publisher(ClockMsg, CLOCK, CLOCK_QOS)
                           if values['publish_clock'] else None)
        self._clock_every = max(1, int(round(values['clock_period'] / values['dt'])))

        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._last_progress = time.monotonic()
        self._wait_timer = self.create_timer(0.02, self._try_start, clock=steady)
        self._tick_timer = None
        self._resend_timer = None
        if self.mode == 'free':
            self._tick_timer = self.create_timer(1.0 / values['rate_hz'], self._tick, clock=steady,
                                                 autostart=False)
        else:
            self._resend_timer = self.create_timer(
                min(self._resend_after, 0.5), self._maybe_resend, clock=steady)
        frames = ', '.join(f'agent{i}: {math.degrees(f.angle):.1f} deg, tau=({f.translation[0]:.2f}, '
                           f'{f.translation[1]:.2f}) m' for i, f in zip(AGENTS, self.world.frames))
        links = (f'; links: drop {self._drop_p:g}, delay {self._delay} steps'
                 if (self._drop_p or self._delay) else '')
        self.get_logger().info(
            f'simulator up: mode={self.mode} dt={values["dt"]:g} s frames [{frames}]{links}; '
            'waiting for the agents' + (' and the monitor' if self._wait_for_monitor else ''))

    # -- start-up -------------------------------------------------------------
    def _graph_ready(self) -> bool:
        if not all(p.get_subscription_count() > 0 for p in self._meas_pubs):
            return False
        if not all(s.get_publisher_count() > 0 for s in self._cmd_subs):
            return False
        return not self._wait_for_monitor or self._truth_pub.get_subscription_count() > 0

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
        """Simulated time of the current step, ns."""
        return self.step * self.dt_ns

    def _publish_truth(self) -> None:
        truth = self._truth
        ns_to_stamp(self.stamp_ns, truth.header.stamp)
        for pose, (x, y) in zip(truth.poses, self.world.positions):
            pose.position.x, pose.position.y = float(x), float(y)
        self._truth_pub.publish(truth)

    def _publish_step(self) -> None:
        """Publish the clock, the measurements due at this step and the
        ground truth; in lockstep, note which agents are awaited."""
        ns = self.stamp_ns
        if self._clock_pub is not None and self.step % self._clock_every == 0:
            ns_to_stamp(ns, self._clock_msg.clock)
            self._clock_pub.publish(self._clock_msg)
        # Noise is drawn every step, whatever is lost, so a run's noise does
        # not depend on its losses.
        self._history.append((ns, self.world.measure()))
        self._awaiting = {}
        if len(self._history) > self._delay:    # else nothing has arrived yet
            self._publish_measurements()
        # The ground truth goes last: the agents' measurements are the
        # critical path, the monitor only records.
        self._publish_truth()

    def _publish_measurements(self) -> None:
        """Send each agent the oldest measurements in the delay line (unless lost)."""
        src_ns, measurements = self._history[0]
        if self._step_times is not None:
            now = time.perf_counter()
            self._step_times.record(now)
            self._sent_at[src_ns] = now
            if len(self._sent_at) > 64:
                self._sent_at.pop(next(iter(self._sent_at)))
        for i, msg, pub in zip(AGENTS, self._meas_msgs, self._meas_pubs):
            if self._drop_p and self._link_rng.random() < self._drop_p:
                self.dropped[i] += 1
                continue
            ns_to_stamp(src_ns, msg.header.stamp)
            encode_range_bearing(msg, measurements[i])
            pub.publish(msg)
            self._awaiting[i] = src_ns
        self._last_progress = time.monotonic()

    def _integrate(self, commands) -> bool:
        """One Euler step; False once the duration is reached."""
        self.world.step(commands)
        self.step += 1
        if self.max_steps is not None and self.step >= self.max_steps:
            self._stop()
            return False
        return True

    def _run_lockstep(self, commands=None) -> None:
        """Integrate (if given commands) and publish steps until one awaits
        an agent's answer."""
        while True:
            if commands is not None and not self._integrate(commands):
                return
            self._publish_step()
            if self._awaiting:
                return
            commands = list(self._latest)       # nobody was sent anything: zero-order hold

    def _stop(self) -> None:
        if self._tick_timer is not None:
            self._tick_timer.cancel()
        if self._resend_timer is not None:
            self._resend_timer.cancel()
        self._publish_truth()                   # the final state still reaches the monitor
        self.get_logger().info(f'duration reached after {self.step} steps')
        self.write_stats()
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
               'period_ms': percentiles(period, 1e3), 'command_age_ms': percentiles(self._ages.values(), 1e3)}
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

    def _on_command(self, agent: int, msg: TwistStamped) -> None:
        try:
            u = (msg.twist.linear.x, msg.twist.linear.y)
            if not all(math.isfinite(v) for v in u):
                self.rejected['non-finite'] += 1
                self.get_logger().warning(f'agent{agent}: non-finite command dropped',
                                          throttle_duration_sec=5.0)
                return
            if self.finished.done() or not self.started:
                return
            if self._ages is not None:
                sent = self._sent_at.get(stamp_to_ns(msg.header.stamp))
                if sent is not None:
                    self._ages.record(time.perf_counter() - sent)
            if self.mode == 'free':
                self._latest[agent - 1] = u
                self._latest_ns[agent - 1] = self.stamp_ns
                if agent in self.silent:
                    self.silent.discard(agent)
                    self.get_logger().info(f'agent{agent} speaks again')
                return
            if self._awaiting.get(agent) != stamp_to_ns(msg.header.stamp):
                self.rejected['stale'] += 1
                return
            self._pending[agent] = u
            if len(self._pending) == len(self._awaiting):
                for i, cmd in self._pending.items():
                    self._latest[i - 1] = cmd
                self._pending = {}
                self._run_lockstep(list(self._latest))
        except Exception as exc:  # never raise out of a callback
            self.rejected['error'] += 1
            self.get_logger().error(f'command from agent{agent} not used: {exc!r}',
                                    throttle_duration_sec=5.0)

    def _free_commands(self):
        """Latest commands, zero for agents silent longer than the timeout."""
        out = []
        for i, (u, t) in zip(AGENTS, zip(self._latest, self._latest_ns)):
            silent = self._timeout_ns > 0 and (t is None or self.stamp_ns - t > self._timeout_ns)
            if silent and t is not None and i not in self.silent:
                self.silent.add(i)
                self.get_logger().warning(
                    f'agent{i} silent for more than {self._timeout_ns * 1e-9:g} s: treated as stopped')
            out.append((0.0, 0.0) if silent else u)
        return out

    def _tick(self) -> None:
        try:
            if self.finished.done():
                return
            if self._integrate(self._free_commands()):
                self._publish_step()
        except Exception as exc:  # never raise out of a callback
            self.get_logger().error(f'step {self.step} failed: {exc!r}', throttle_duration_sec=5.0)

    def _maybe_resend(self) -> None:
        if not self.started or self.finished.done() or not self._awaiting:
            return
        if time.monotonic() - self._last_progress < self._resend_after:
            return
        # Same step, same messages: the noise is not drawn again.
        missing = [i for i in self._awaiting if i not in self._pending]
        for i in missing:
            self._meas_pubs[i - 1].publish(self._meas_msgs[i - 1])
        self.resends += 1
        self._last_progress = time.monotonic()
        self.get_logger().warning(
            f'step {self.step}: no command from agents {missing} for {self._resend_after:g} s, '
            'measurements sent again', throttle_duration_sec=5.0)


def main(args=None):
    return run_node(lambda: SimulatorNode(), args=args)


if __name__ == '__main__':
    raise SystemExit(main())
