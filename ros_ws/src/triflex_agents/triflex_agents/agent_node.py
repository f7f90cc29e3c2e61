"""One agent of the formation: its own measurements in, its own command out.

Subscribes to ``agent<id>/range_bearing`` (sensor_msgs/JointState: the range
and bearing of each neighbour in this agent's frame) and answers every
message with ``agent<id>/cmd_vel`` (geometry_msgs/TwistStamped in the same
frame, stamped with the measurement's stamp so a lockstep simulator can match
it).  A ``holonomic`` agent (the default) publishes the law's velocity as
``twist.linear.x, y``; a ``unicycle`` agent (a differential-drive robot whose
measurements are in its body frame) controls the point ``lookahead`` ahead of
its axle and publishes ``v = u_x`` as ``twist.linear.x`` and
``omega = u_y / lookahead`` as ``twist.angular.z`` (triflex_core.kinematics,
docs/robots.md).  ``max_speed`` and ``max_turn_rate`` limit the command before
it goes out, keeping its direction (holonomic) or its curvature (unicycle).
The node never sees ground truth or another agent's frame: the control law
(``law``, one of the registry triflex_core.laws) is evaluated on the message alone.  The
formation is ``agents`` agents on a ``topology`` (chain or ring): this agent measures the
agent before it and the one after it, where they exist.

Bad input never stops the node: a message with a non-finite value, a
negative range, a missing or unexpected neighbour, or a stamp too far in the
future or the past (in the clock the node runs on) is dropped, counted by
kind, and reported with a throttled warning.  A range of exactly zero
(coincident agents) makes that link contribute nothing.  A watchdog commands
zero velocity once no fresh measurement has arrived for ``watchdog_timeout``
of steady wall time (not the node clock: ``/clock`` stops with a cut link),
from the first one on, and resumes with the next fresh one; its zero command is stamped
``STOP_STAMP_NS`` (-1 s), which no measurement has, so a lockstep simulator
never takes it for an answer.  Counters go out once a second on
``diagnostics`` (diagnostic_msgs/DiagnosticArray), and at once when the
watchdog trips.  ``link_qos`` (``reliable`` or ``sensor_data``,
triflex_ros.interface) is the QoS of both links; it must be the
simulator's.

Topic names are relative, so ``-r __ns:=/f1`` moves a formation into a
namespace.  Run once per agent: ``agent --ros-args -r __node:=agent2 -p
agent_id:=2 ...``.
"""

from __future__ import annotations

import math
from collections import Counter

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TwistStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.task import Future
from sensor_msgs.msg import JointState

from triflex_core import laws
from triflex_core.control import MeasurementError, ParameterError
from triflex_core.csvlog import LINK_LOST
from triflex_ros.interface import (DIAGNOSTICS, DIAGNOSTICS_QOS, STOP_STAMP_NS, cmd_vel_topic,
                                   frame_name, link_event_callbacks, link_qos,
                                   range_bearing_names, range_bearing_topic)
from triflex_core.kinematics import (UNICYCLE, saturate_twist_scalar,
                                     saturate_velocity_scalar, unicycle_command_scalar)
from triflex_ros import cdr
from triflex_ros.clocks import ns_reader
from triflex_ros.messages import RawJointState, decode_range_bearing, diagnostics_message
from triflex_ros.params import CheckedNode, StartupError, declare
from triflex_ros.runner import FinalReport, run_node
from triflex_core.specs.agent import AGENT_SPECS, GAIN_NAMES, LIMIT_NAMES

__all__ = ['AgentNode', 'main']


class AgentNode(FinalReport, CheckedNode):
    """A formation agent; see the module docstring.

    Attributes
    ----------
    received : int
        Measurement messages received: every entry into the subscription callback.
    used : int
        Measurement messages a command was computed from and published for.  Every
        message received is either used or dropped, so ``received == used +
        sum(dropped.values())`` always holds.
    dropped : collections.Counter
        Measurements dropped, by kind (see MeasurementError; ``error`` for anything else
        that went wrong in the callback, which should never happen).
    coincident : int
        Measurements used with a neighbour at range 0.
    commands_sent : int
        Commands published: one per message used plus the watchdog's zero commands, so it
        is ``used + watchdog_trips``.
    stopped_by_watchdog : bool
        Whether the watchdog has stopped the agent and no fresh data came since.
    """

    def __init__(self, node_name: str = 'agent', **kwargs):
        super().__init__(node_name, **kwargs)
        values = declare(self, AGENT_SPECS)
        self._read_law(values)
        self._init_counters()
        self._init_freshness(values)
        self._make_topics(values)
        self._make_timers()
        self._log_start(values)

    # -- construction, in the order __init__ takes the steps ----------------------
    def _read_law(self, values) -> None:
        """Read the id, law, kinematics and limits; check and apply their later changes."""
        self.agent_id = int(values['agent_id'])
        self._values = {k: values[k] for k in GAIN_NAMES + laws.GRAPH_PARAMETERS}
        try:
            self._set_controller(laws.build(self._values))
        except ParameterError as exc:
            raise StartupError(str(exc)) from None
        if self.agent_id > self.graph.n:
            raise StartupError(f'agent_id {self.agent_id} is not in a formation of '
                               f'{self.graph.n} agents (agents)')
        self.kinematics = values['kinematics']
        self._unicycle = self.kinematics == UNICYCLE
        self._lookahead = values['lookahead']
        self._limits = tuple(values[k] for k in LIMIT_NAMES)    # m/s, rad/s; 0: none
        self.add_on_set_parameters_callback(self._check_gains)
        self.add_post_set_parameters_callback(self._apply_gains)

    def _set_controller(self, controller) -> None:
        """Use ``controller`` (:mod:`triflex_core.laws`) from the next measurement on."""
        self.controller = controller
        self.graph = controller.graph
        #: The paper's gains (FormationGains) under a paper law, else None.
        self.gains = getattr(controller, 'gains', None)

    def _init_counters(self) -> None:
        """Start the counters of messages and commands at zero."""
        self.received = 0
        self.used = 0
        self.dropped = Counter()
        self.coincident = 0
        self.commands_sent = 0
        self.stopped_by_watchdog = False
        self.watchdog_trips = 0

    def _init_freshness(self, values) -> None:
        """Read the stamp limits and the watchdog's timeout; make its clock and stop stamp."""
        self._watchdog_timeout = values['watchdog_timeout']
        self._rejoin_after = values['rejoin_after']
        self._join_within = values['join_within']
        #: Done when the node should end by itself (``rejoin_after``, ``join_within``), with
        #: ``exit_status``.
        self.finished = Future()
        self.exit_status = 0
        self._max_age_ns = int(values['max_age'] * 1e9)
        self._max_future_ns = int(values['max_future'] * 1e9)
        # The watchdog runs on a steady clock: a simulated clock (/clock) stops with the link
        # that carries it, and a watchdog on it would never trip while its host is cut off.
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._steady_ns = ns_reader(self._steady)
        self._clock_ns = ns_reader(self.get_clock())    # simulated time under use_sim_time
        self._last_fresh_ns = None              # steady-clock time of the newest usable one
        self._stop_stamp = divmod(STOP_STAMP_NS, 1_000_000_000)      # (sec, nanosec): (-1, 0)

    def _make_topics(self, values) -> None:
        """Make the links (commands out, measurements in) and the diagnostics publisher."""
        self._frame = frame_name(self.agent_id)
        self._neighbours = list(self.graph.neighbours(self.agent_id))
        self._names = range_bearing_names(self._neighbours)
        self._fast = cdr.JointStateReader(self._frame, self._names, len(self._names))
        self.link_qos = values['link_qos']
        qos, cmd_topic = link_qos(self.link_qos), cmd_vel_topic(self.agent_id)
        meas_topic = range_bearing_topic(self.agent_id)
        self._pub = self.create_publisher(
            TwistStamped, cmd_topic, qos, event_callbacks=link_event_callbacks(
                self.get_logger(), cmd_topic, self.link_qos, publisher=True))
        self._sub = self.create_subscription(
            JointState, meas_topic, self._on_measurement, qos, raw=True,
            event_callbacks=link_event_callbacks(self.get_logger(), meas_topic, self.link_qos,
                                                 publisher=False))
        self._diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS, DIAGNOSTICS_QOS)
        self._cmd = cdr.TwistWriter(self._frame)       # commands go out as their CDR bytes

    def _make_timers(self) -> None:
        """Make the steady timers: the watchdog's (if ``watchdog_timeout``), diagnostics."""
        limits = [t for t in (self._watchdog_timeout, self._rejoin_after, self._join_within)
                  if t > 0]
        if limits:
            self._started_ns = self._steady_ns()
            period = min(limits)
            self._watchdog = self.create_timer(min(period / 4.0, 0.25),
                                               self._check_watchdog, clock=self._steady)
        self._diag_timer = self.create_timer(1.0, self._publish_diagnostics, clock=self._steady)

    def _log_start(self, values) -> None:
        """Log that the agent is up, with its law, gains, kinematics and limits."""
        self.get_logger().info(
            f'agent {self.agent_id} up: one of {self.graph.n} on a {self.graph.topology}, '
            f'{self._law_text(values)} kinematics={self.kinematics}'
            + (f' lookahead={self._lookahead:g} m' if self._unicycle else '')
            + (f' max_speed={self._limits[0]:g} m/s' if self._limits[0] else '')
            + (f' max_turn_rate={self._limits[1]:g} rad/s'
               if self._limits[1] and self._unicycle else ''))

    def _law_text(self, values) -> str:
        """Return this agent's law and its values in words, for the log."""
        g = self.gains
        if g is not None:
            return (f'law={g.law if self.agent_id == 2 else "flexible"} d1={g.d1:g} m '
                    f'd2={g.d2:g} m c={g.c:g} mu=({g.mu1:g}, {g.mu2:g}) '
                    f'theta={values["theta_deg"]:g} deg')
        return (f'law={values["law"]} neighbours {list(self._neighbours)} c={values["c"]:g} '
                + (f'd1={values["d1"]:g} m shape_gain={values["shape_gain"]:g} '
                   f'scale_gain={values["scale_gain"]:g}' if values['law'] == 'scale_free'
                   else ''))

    # -- parameters ---------------------------------------------------------
    def _candidate(self, params):
        values = dict(self._values)
        values.update({p.name: p.value for p in params if p.name in values})
        return values

    def _check_gains(self, params):
        try:
            laws.build(self._candidate(params))
        except ParameterError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_gains(self, params):
        limits = dict(zip(LIMIT_NAMES, self._limits))
        limits.update({p.name: p.value for p in params if p.name in limits})
        if tuple(limits.values()) != self._limits:
            self._limits = tuple(limits.values())
            self.get_logger().info('limits changed: ' + ', '.join(
                f'{k}={v:g}' for k, v in limits.items()))
        values = self._candidate(params)
        if values != self._values:
            self._values = values
            self._set_controller(laws.build(values))
            self.get_logger().info(
                'parameters changed: ' + ', '.join(f'{p.name}={p.value}' for p in params))

    # -- measurements -------------------------------------------------------
    def _drop(self, kind: str, detail: str) -> None:
        self.dropped[kind] += 1
        try:                    # counted once whatever the logger does
            self.get_logger().warning(
                f'dropped a measurement ({kind}: {detail}); '
                f'{sum(self.dropped.values())} dropped so far',
                throttle_duration_sec=5.0)
        except Exception:       # pragma: no cover - a logger that raises
            pass

    def _check_stamp(self, stamp_ns: int, now_ns: int) -> None:
        if self._max_future_ns and stamp_ns - now_ns > self._max_future_ns:
            raise MeasurementError(f'stamped {(stamp_ns - now_ns) * 1e-9:.3f} s in the future',
                                   'future stamp')
        if self._max_age_ns and now_ns - stamp_ns > self._max_age_ns:
            raise MeasurementError(f'stamped {(now_ns - stamp_ns) * 1e-9:.3f} s ago',
                                   'stale stamp')

    def _on_measurement(self, msg) -> None:
        """Answer one measurement message: its CDR bytes (or a ``JointState``)."""
        self.received += 1      # then exactly one of: used += 1, or a drop
        try:
            now_ns = self._clock_ns()
            try:
                stamp, msg = self._read(msg)
                self._check_stamp(stamp[0] * 1_000_000_000 + stamp[1], now_ns)
                measurements = decode_range_bearing(msg, self._neighbours)
                u = self.controller.agent_velocity(self.agent_id, measurements)
                command = self._command(u[0], u[1])
            except MeasurementError as exc:
                self._drop(exc.kind, str(exc))
                return
            if any(r == 0.0 for r, _ in measurements.values()):
                self.coincident += 1
                self.get_logger().warning(
                    'a neighbour at range 0 (coincident): that link contributes nothing',
                    throttle_duration_sec=5.0)
            self._last_fresh_ns = self._steady_ns()
            if self.stopped_by_watchdog:
                self.stopped_by_watchdog = False
                self.get_logger().info('fresh measurements again: resuming')
            self._send(stamp, *command)
            self.used += 1
        except Exception as exc:  # a node never raises out of a callback
            self._drop('error', repr(exc))

    def _read(self, msg):
        """Return ``((sec, nanosec), message)`` of a measurement's bytes or object."""
        if not isinstance(msg, bytes):
            return (msg.header.stamp.sec, msg.header.stamp.nanosec), msg
        fast = self._fast.read(msg)             # the simulator's: this frame, these names
        if fast is not None:
            return fast[:2], RawJointState(self._names, fast[2])
        try:
            stamp, _, names, position, velocity, effort = cdr.read_joint_state(msg)
        except cdr.CdrError as exc:
            raise MeasurementError(f'not a JointState: {exc}') from None
        return stamp, RawJointState(names, position, velocity, effort)

    def _command(self, ux: float, uy: float):
        """Return the law's velocity ``u`` (this frame, m/s) as the robot's command, limited.

        Holonomic: ``u`` scaled to ``max_speed`` if longer; unicycle: ``(v, omega)`` (m/s,
        rad/s) scaled by one factor to ``max_speed`` and ``max_turn_rate``.
        """
        vmax, wmax = self._limits
        if self._unicycle:
            v, omega = unicycle_command_scalar(ux, uy, self._lookahead)
            if not math.isfinite(omega):
                raise MeasurementError(f'the turn rate overflows: u_y {uy!r} m/s over '
                                       f'lookahead {self._lookahead!r} m', 'non-finite')
            return saturate_twist_scalar(v, omega, vmax, wmax)
        return saturate_velocity_scalar(ux, uy, vmax)

    def _send(self, stamp, a: float, b: float) -> None:
        """Publish ``(vx, vy)`` (holonomic) or ``(v, omega)`` (unicycle), stamped ``stamp``.

        ``stamp`` is ``(sec, nanosec)``.
        """
        if self._unicycle:
            data = self._cmd.write(stamp[0], stamp[1], float(a), 0.0, 0.0, 0.0, 0.0, float(b))
        else:
            data = self._cmd.write(stamp[0], stamp[1], float(a), float(b), 0.0, 0.0, 0.0, 0.0)
        self._pub.publish(data)
        self.commands_sent += 1

    # -- watchdog and diagnostics ---------------------------------------------
    def _check_watchdog(self) -> None:
        try:
            now_ns = self._steady_ns()
            if self._last_fresh_ns is None:         # armed by the first usable measurement:
                waited = (now_ns - self._started_ns) * 1e-9     # before it, no command was sent
                if 0 < self._join_within < waited and not self.finished.done():
                    self._end_link_lost(
                        f'no measurement in {waited:.1f} s since it started (join_within '
                        f'{self._join_within:g} s): its link to the simulator carries '
                        'nothing, or the simulator is not up')
                return
            age = (now_ns - self._last_fresh_ns) * 1e-9
            if 0 < self._rejoin_after < age and not self.finished.done():
                self._end_link_lost(f'no measurement for {age:.1f} s (rejoin_after '
                                    f'{self._rejoin_after:g} s): the link to the simulator '
                                    'is gone')
            if 0 < self._watchdog_timeout < age and not self.stopped_by_watchdog:
                self.stopped_by_watchdog = True
                self.watchdog_trips += 1
                # Stamped STOP_STAMP_NS (-1 s): no simulator takes it for an answer to a step.
                self._send(self._stop_stamp, 0.0, 0.0)
                self.get_logger().warning(
                    f'no fresh measurement for {age:.2f} s '
                    f'(timeout {self._watchdog_timeout:g} s): commanding zero velocity')
                self._publish_diagnostics()             # the trip is seen at once
        except Exception as exc:
            self.get_logger().error(f'watchdog: {exc!r}', throttle_duration_sec=5.0)

    def _end_link_lost(self, why: str) -> None:
        """End with :data:`LINK_LOST`, saying ``why`` (``rejoin_after`` or ``join_within``)."""
        self.exit_status = LINK_LOST
        self.get_logger().error(f'{why}; ending (exit status {LINK_LOST}) so that a new '
                                'process can join')
        self.finished.set_result(None)

    def diagnostics(self) -> dict:
        """Counters of this node, by name.

        ``measurements received`` = ``measurements used`` + the ``dropped <kind>`` counts;
        ``commands sent`` includes the watchdog's zero commands.
        """
        out = {f'dropped {k}': v for k, v in sorted(self.dropped.items())}
        out.update({'measurements received': self.received, 'measurements used': self.used,
                    'commands sent': self.commands_sent, 'coincident neighbour': self.coincident,
                    'watchdog trips': self.watchdog_trips,
                    'stopped by watchdog': self.stopped_by_watchdog})
        return out

    def _publish_diagnostics(self) -> None:
        self._diag_pub.publish(diagnostics_message(
            self, bool(self.stopped_by_watchdog or self.dropped), self._frame,
            ('stopped by watchdog' if self.stopped_by_watchdog else 'running')
            + ('; ended' if self.ended else ''), self.diagnostics()))


def main(args=None):
    return run_node(lambda: AgentNode(), args=args)


if __name__ == '__main__':
    raise SystemExit(main())
