"""One agent of the formation: its own measurements in, its own command out.

Subscribes to ``agent<id>/range_bearing`` (sensor_msgs/JointState: the range
and bearing of each neighbour in this agent's frame) and answers every
message with ``agent<id>/cmd_vel`` (geometry_msgs/TwistStamped in the same
frame, stamped with the measurement's stamp so a lockstep simulator can match
it).  The node never sees ground truth or another agent's frame: the control
law (triflex_agents.control) is evaluated on the message alone.

Topic names are relative, so ``-r __ns:=/f1`` moves a formation into a
namespace.  Run three times: ``agent --ros-args -r __node:=agent2 -p
agent_id:=2 ...``.
"""

from __future__ import annotations

import math
from collections import Counter

import rclpy
from geometry_msgs.msg import TwistStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from triflex_agents.control import (LAWS, MAX_DISTANCE, MAX_GAIN, FormationGains, MeasurementError,
                                    ParameterError, agent_command)
from triflex_agents.messages import decode_range_bearing, frame_name
from triflex_agents.params import ParamSpec, declare, StartupError
from triflex_agents.runner import run_node

__all__ = ['AgentNode', 'AGENT_PARAMS', 'main']

#: QoS of measurements and commands: reliable, so lockstep never loses a step.
LINK_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)

AGENT_PARAMS = (
    ParamSpec('agent_id', 1, '', 'Which agent this node is: 1, 2 or 3', bounds=(1, 3), read_only=True),
    ParamSpec('d1', 30.0, 'm', 'Desired length of link z1 = p1 - p2, > 0', bounds=(0.0, MAX_DISTANCE)),
    ParamSpec('d2', 10.0, 'm', 'Desired length of link z2 = p2 - p3, > 0', bounds=(0.0, MAX_DISTANCE)),
    ParamSpec('law', 'triangle', '', "Agent 2's law: flexible (eq. 3flex), biased (eq. 3flexmu), "
              'triangle (eq. 3flexW3); agents 1 and 3 always run eq. 3flex', choices=LAWS),
    ParamSpec('c', 1.0, 'm/s', 'Gain c of the triangle law', bounds=(-MAX_GAIN, MAX_GAIN)),
    ParamSpec('mu1', 0.0, 'm/s', 'Bias mu1 of the biased law', bounds=(-MAX_GAIN, MAX_GAIN)),
    ParamSpec('mu2', 0.0, 'm/s', 'Bias mu2 of the biased law', bounds=(-MAX_GAIN, MAX_GAIN)),
    ParamSpec('theta_deg', 60.0, 'deg', 'Desired signed angle from z1 to z2 (triangle law), '
              'open interval (-180, 180)', bounds=(-180.0, 180.0)),
)

_GAIN_NAMES = ('d1', 'd2', 'law', 'c', 'mu1', 'mu2', 'theta_deg')


def gains_from(values) -> FormationGains:
    """FormationGains from parameter values (theta in degrees)."""
    return FormationGains(d1=values['d1'], d2=values['d2'], law=values['law'], c=values['c'],
                          mu1=values['mu1'], mu2=values['mu2'],
                          theta=math.radians(values['theta_deg']))


class AgentNode(Node):
    """A formation agent; see the module docstring.

    Attributes
    ----------
    dropped : collections.Counter
        Measurements dropped, by reason.
    commands_sent : int
        Commands published.
    """

    def __init__(self, node_name: str = 'agent', **kwargs):
        super().__init__(node_name, **kwargs)
        values = declare(self, AGENT_PARAMS)
        self.agent_id = int(values['agent_id'])
        try:
            self.gains = gains_from(values)
        except ParameterError as exc:
            raise StartupError(str(exc)) from None
        self._values = {k: values[k] for k in _GAIN_NAMES}
        self.add_on_set_parameters_callback(self._check_gains)
        self.add_post_set_parameters_callback(self._apply_gains)

        self.dropped = Counter()
        self.commands_sent = 0
        self._frame = frame_name(self.agent_id)
        prefix = f'agent{self.agent_id}'
        self._pub = self.create_publisher(TwistStamped, f'{prefix}/cmd_vel', LINK_QOS)
        self._sub = self.create_subscription(
            JointState, f'{prefix}/range_bearing', self._on_measurement, LINK_QOS)
        self._cmd = TwistStamped()
        self._cmd.header.frame_id = self._frame
        self.get_logger().info(
            f'agent {self.agent_id} up: law={self.gains.law if self.agent_id == 2 else "flexible"} '
            f'd1={self.gains.d1:g} m d2={self.gains.d2:g} m c={self.gains.c:g} '
            f'mu=({self.gains.mu1:g}, {self.gains.mu2:g}) theta={values["theta_deg"]:g} deg')

    # -- parameters ---------------------------------------------------------
    def _candidate(self, params):
        values = dict(self._values)
        values.update({p.name: p.value for p in params if p.name in values})
        return values

    def _check_gains(self, params):
        try:
            gains_from(self._candidate(params))
        except ParameterError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_gains(self, params):
        values = self._candidate(params)
        if values != self._values:
            self._values = values
            self.gains = gains_from(values)
            self.get_logger().info(
                'parameters changed: ' + ', '.join(f'{p.name}={p.value}' for p in params))

    # -- measurements -------------------------------------------------------
    def _drop(self, reason: str, detail: str) -> None:
        self.dropped[reason] += 1
        self.get_logger().warning(
            f'dropped a measurement ({reason}: {detail}); {sum(self.dropped.values())} dropped so far',
            throttle_duration_sec=5.0)

    def _on_measurement(self, msg: JointState) -> None:
        try:
            try:
                measurements = decode_range_bearing(msg)
                u = agent_command(self.agent_id, measurements, self.gains)
            except MeasurementError as exc:
                self._drop('malformed', str(exc))
                return
            cmd = self._cmd
            cmd.header.stamp = msg.header.stamp
            cmd.twist.linear.x = float(u[0])
            cmd.twist.linear.y = float(u[1])
            self._pub.publish(cmd)
            self.commands_sent += 1
        except Exception as exc:  # a node never raises out of a callback
            self._drop('error', repr(exc))


def main(args=None):
    return run_node(lambda: AgentNode(), args=args)


if __name__ == '__main__':
    raise SystemExit(main())
