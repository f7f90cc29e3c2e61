"""The relay: an agent's stamped commands to a base that takes an unstamped ``Twist``.

Subscribes to ``agent<id>/cmd_vel`` (geometry_msgs/TwistStamped, the agent's ``link_qos``)
and publishes each command's twist as ``base_cmd_vel`` (geometry_msgs/Twist, reliable, keep
last 10, which a best-effort reader of the base takes as well).  Remap ``base_cmd_vel`` to the
base's topic: ``scripts/node.sh relay 2 --remap base_cmd_vel:=/cmd_vel``.  What goes on and
when a stop is sent is :class:`triflex_core.relay.Relay`: a command with a non-finite number
is dropped and counted, and one zero twist goes out ``timeout`` seconds (steady time) after
the last command that was not a stop, so a base does not keep driving an agent that died.
Counters go out once a second on ``diagnostics``, and a last time as the node ends.
"""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist, TwistStamped
from rclpy.clock import Clock, ClockType
from rclpy.qos import QoSProfile

from triflex_ros.interface import (DIAGNOSTICS, DIAGNOSTICS_QOS, cmd_vel_topic, frame_name,
                                   link_event_callbacks, link_qos)
from triflex_ros.messages import diagnostics_message
from triflex_ros.params import CheckedNode, StartupError, declare
from triflex_core.relay import Relay
from triflex_ros.runner import FinalReport, run_node
from triflex_core.specs.agent import RELAY_SPECS

__all__ = ['BASE_CMD_VEL', 'RelayNode', 'main']

#: The relay's output (relative): remap it to the base's ``cmd_vel``.
BASE_CMD_VEL = 'base_cmd_vel'


class RelayNode(FinalReport, CheckedNode):
    """Pass an agent's commands on as ``Twist``; see the module docstring.

    Attributes
    ----------
    relay : triflex_core.relay.Relay
        The decisions and their counters.
    """

    def __init__(self, node_name: str = 'relay', **kwargs):
        super().__init__(node_name, **kwargs)
        values = declare(self, RELAY_SPECS)
        self.agent_id = int(values['agent_id'])
        if self.agent_id > values['agents']:
            raise StartupError(f"agent_id {self.agent_id} is not in a formation of "
                               f"{values['agents']} agents (agents)")
        self.relay = Relay(values['timeout'])
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.link_qos = values['link_qos']
        topic = cmd_vel_topic(self.agent_id)
        self._pub = self.create_publisher(Twist, BASE_CMD_VEL, QoSProfile(depth=10))
        self._sub = self.create_subscription(
            TwistStamped, topic, self._on_command, link_qos(self.link_qos),
            event_callbacks=link_event_callbacks(self.get_logger(), topic, self.link_qos,
                                                 publisher=False))
        self._diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS, DIAGNOSTICS_QOS)
        self._out = Twist()
        if self.relay.timeout > 0:
            self._timer = self.create_timer(min(self.relay.timeout / 4.0, 0.1), self._tick,
                                            clock=self._steady)
        self._diag_timer = self.create_timer(1.0, self._publish_diagnostics, clock=self._steady)
        stop = (f'a zero Twist after {self.relay.timeout:g} s without a command'
                if self.relay.timeout > 0 else 'no stop on silence')
        self.get_logger().info(
            f'relay up: {self.resolve_topic_name(topic)} (TwistStamped, {self.link_qos}) -> '
            f'{self.resolve_topic_name(BASE_CMD_VEL)} (Twist); {stop}')

    def _now(self) -> float:
        return self._steady.now().nanoseconds * 1e-9

    def _send(self, values) -> None:
        t = self._out
        (t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z) = values
        self._pub.publish(t)

    def _on_command(self, msg: TwistStamped) -> None:
        try:
            lin, ang = msg.twist.linear, msg.twist.angular
            out = self.relay.command((lin.x, lin.y, lin.z, ang.x, ang.y, ang.z), self._now())
            if out is None:
                self.get_logger().warning(
                    f'command dropped: a non-finite value ({self.relay.dropped_non_finite} '
                    'so far)', throttle_duration_sec=5.0)
                return
            self._send(out)
        except Exception as exc:  # never raise out of a callback
            self.get_logger().error(f'command not relayed: {exc!r}', throttle_duration_sec=5.0)

    def _tick(self) -> None:
        out = self.relay.tick(self._now())
        if out is not None:
            self._send(out)
            self.get_logger().warning(f'no command for {self.relay.timeout:g} s: zero Twist '
                                      'sent to the base')
            self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        try:
            self._diag_pub.publish(diagnostics_message(
                self, bool(self.relay.dropped_non_finite), f'{frame_name(self.agent_id)} base',
                'relaying' + ('; ended' if self.ended else ''), self.relay.counters()))
        except Exception as exc:  # never raise out of a callback
            self.get_logger().error(f'diagnostics not published: {exc!r}',
                                    throttle_duration_sec=5.0)


def main(args=None):
    return run_node(lambda: RelayNode(), args=args)


if __name__ == '__main__':
    raise SystemExit(main())
