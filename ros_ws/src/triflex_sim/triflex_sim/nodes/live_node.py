"""The live view: the formation's topics on a Foxglove WebSocket server, no ROS desktop needed.

Starts a Foxglove WebSocket server (the ``foxglove-sdk`` package) on ``host:port``
(``ws://127.0.0.1:8765`` by default, what the Foxglove app's "Open connection" offers)
and forwards every topic of the formation of ``agents`` agents and the markers
(:func:`triflex_sim.viz.live.live_topics`) to it unchanged: subscribed raw (best effort: a
slow viewer never holds the run), each channel advertised with its ROS type as schema
name, ``ros2msg`` schema (:func:`triflex_sim.viz.live.ros2msg_definition`) and ``cdr``
encoding, so Foxglove shows them as it shows a ROS 2 bag.  Each topic goes at most
``max_rate_hz`` per wall second; between two slots the newest message waits and goes at
the next one (so the last state of a run is always shown).  A channel's topic is the
subscription's full name (``/ground_truth``, ``/f1/markers`` in a namespace).
"""

from __future__ import annotations

import time
from typing import Dict, Optional, Tuple

from rclpy.clock import Clock, ClockType
from rclpy.qos import QoSProfile, ReliabilityPolicy

from triflex_ros.messages import message_class
from triflex_ros.params import CheckedNode, StartupError, declare
from triflex_ros.runner import run_node
from triflex_sim.viz.live import Throttle, live_topics, ros2msg_definition
from triflex_core.specs.view import LIVE_SPECS

__all__ = ['LIVE_QOS', 'LiveNode', 'main']

#: Every forwarded subscription: best effort (matches reliable and best-effort publishers).
LIVE_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
#: Wall seconds between two looks for messages waiting for their slot.
FLUSH_PERIOD = 0.02


class LiveNode(CheckedNode):
    """The live view node; see the module docstring.

    Attributes
    ----------
    port : int
        The port the server listens on.
    forwarded : dict
        Full topic name -> messages sent to the server.
    """

    def __init__(self, node_name: str = 'live', **kwargs):
        super().__init__(node_name, **kwargs)
        v = declare(self, LIVE_SPECS)
        self.params = v
        import foxglove
        self._fox = foxglove.Context()
        self._server = None
        self.forwarded: Dict[str, int] = {}
        self._channels = {}
        self._throttles: Dict[str, Throttle] = {}
        self._pending: Dict[str, Tuple[bytes, int]] = {}
        self._subs = []
        for topic, type_name in live_topics(v['agents']).items():
            sub = self.create_subscription(message_class(type_name), topic,
                                           self._forwarder(topic), LIVE_QOS, raw=True)
            full = sub.topic_name
            schema = foxglove.Schema(name=type_name, encoding='ros2msg',
                                     data=ros2msg_definition(type_name).encode('utf-8'))
            self._channels[topic] = foxglove.Channel(full, schema=schema, message_encoding='cdr',
                                                     context=self._fox)
            self._throttles[topic] = Throttle(v['max_rate_hz'])
            self.forwarded[full] = 0
            self._subs.append(sub)
        # Every channel exists before the server: a client never sees half of them.
        try:
            self._server = foxglove.start_server(name='triflex', host=v['host'], port=v['port'],
                                                 context=self._fox)
        except Exception as exc:      # the port is taken, the address not ours
            raise StartupError(f"cannot serve on {v['host']}:{v['port']}: {exc}") from None
        self.port = self._server.port
        self._timer = self.create_timer(FLUSH_PERIOD, self._flush,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(
            f"live view on ws://{v['host']}:{self.port} (Foxglove: Open connection, Foxglove "
            f'WebSocket): {len(self._channels)} topics, at most {v["max_rate_hz"]:g} Hz each')

    def _forwarder(self, topic: str):
        def forward(data: bytes) -> None:
            try:
                stamp = time.time_ns()
                if self._throttles[topic].due(time.monotonic()):
                    self._send(topic, data, stamp)
                    self._pending.pop(topic, None)
                else:
                    self._pending[topic] = (data, stamp)
            except Exception as exc:  # never raise out of a callback
                self.get_logger().error(f'{topic} not forwarded: {exc!r}',
                                        throttle_duration_sec=5.0)
        return forward

    def _send(self, topic: str, data: bytes, stamp: int) -> None:
        channel = self._channels[topic]
        channel.log(bytes(data), log_time=stamp)
        self.forwarded[channel.topic()] += 1

    def _flush(self) -> None:
        now = time.monotonic()
        for topic in [t for t in self._pending if self._throttles[t].due(now)]:
            self._send(topic, *self._pending.pop(topic))

    def destroy_node(self):
        server: Optional[object] = getattr(self, '_server', None)
        if server is not None:
            server.stop()
            self._server = None
        return super().destroy_node()


def main(args=None):
    """Run the live view node."""
    return run_node(LiveNode, args=args)


if __name__ == '__main__':
    raise SystemExit(main())
