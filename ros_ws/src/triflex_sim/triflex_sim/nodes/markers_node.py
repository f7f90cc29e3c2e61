"""The markers node: the formation as ``visualization_msgs/MarkerArray`` for RViz2 and Foxglove.

Subscribes to ``ground_truth`` (geometry_msgs/PoseArray, best effort: it only needs the
newest sample, and a slow viewer never holds the simulator) and every ``1 / rate_hz``
wall seconds publishes on ``markers`` a MarkerArray in frame ``world``, stamped with the
newest sample's (simulated) time: what :func:`triflex_sim.viz.markers.build_scene` draws
from it, with fixed namespaces and ids, so a viewer replaces each marker in place.
Nothing is published before the first sample.  Ground truth comes once per step (a
lockstep run: hundreds to thousands per second), so it is taken raw and only the newest
sample is decoded, at each tick: a trail gets a point at a tick with a new sample at
least ``trail_period`` of simulated time after its last point.  Headings are drawn from
the first sample whose poses carry an orientation other than the identity (unicycle
agents) on.

The formation is ``agents`` agents on a ``topology`` (chain or ring): the paper's three on
a chain without a desired shape (``vertices``) are drawn by
:func:`~triflex_sim.viz.markers.build_scene` (d1, d2, target_angle_deg), any other by
:func:`~triflex_sim.viz.markers.build_formation_scene` (every link of the graph, coloured
against ``vertices`` when given).  A ground-truth sample without one pose per agent is
logged and not drawn.

Ground truth is for the simulator, the monitor and the viewers: no agent reads it.
"""

from __future__ import annotations

import math
from typing import Iterable, Optional

from geometry_msgs.msg import Point, PoseArray
from rclpy.clock import Clock, ClockType
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from triflex_core.control import ParameterError
from triflex_core.formation import Graph
from triflex_core.specs.view import MARKERS_SPECS
from triflex_ros.interface import GROUND_TRUTH, WORLD_FRAME
from triflex_ros.params import CheckedNode, StartupError, declare
from triflex_ros.runner import run_node
from triflex_sim.viz.markers import (MARKERS_TOPIC, PAPER_GRAPH, Shape, Trail, build_scene,
                                     build_formation_scene, desired_shape, is_identity, yaw_of)

__all__ = ['MARKERS', 'MARKERS_QOS', 'VIEW_TRUTH_QOS', 'MarkersNode',
           'to_marker_array', 'main']

#: The topic (relative, triflex_sim.viz.markers.MARKERS_TOPIC) and its QoS: reliable, depth 10,
#: as RViz2's marker display subscribes by default.
MARKERS = MARKERS_TOPIC
MARKERS_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
#: The viewers' subscription to ground truth: best effort, the newest samples only.
VIEW_TRUTH_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)

_KINDS = {'sphere': Marker.SPHERE, 'text': Marker.TEXT_VIEW_FACING,
          'line_strip': Marker.LINE_STRIP, 'arrow': Marker.ARROW}


def _marker(shape: Shape, stamp, frame: str) -> Marker:
    m = Marker()
    m.header.stamp = stamp
    m.header.frame_id = frame
    m.ns, m.id, m.type, m.action = shape.ns, shape.id, _KINDS[shape.kind], Marker.ADD
    m.pose.orientation.w = 1.0
    m.color = ColorRGBA(r=shape.colour[0], g=shape.colour[1], b=shape.colour[2],
                        a=shape.colour[3])
    m.frame_locked = False
    if shape.kind in ('sphere', 'text'):
        m.pose.position.x, m.pose.position.y = shape.points[0]
        m.scale.x = m.scale.y = m.scale.z = shape.size
        m.text = shape.text
    elif shape.kind == 'arrow':        # points: tail, head; scale: shaft, head diameters
        m.points = [Point(x=x, y=y) for x, y in shape.points]
        m.scale.x, m.scale.y, m.scale.z = shape.size, 2.0 * shape.size, 0.0
    else:                              # line strip: scale.x is the width
        m.points = [Point(x=x, y=y) for x, y in shape.points]
        m.scale.x = shape.size
        m.text = shape.text
    return m


def to_marker_array(shapes: Iterable[Shape], stamp, frame: str = WORLD_FRAME) -> MarkerArray:
    """Return the MarkerArray of ``shapes`` in ``frame`` at ``stamp``.

    ``shapes`` are those of :mod:`triflex_sim.viz.markers`.
    """
    return MarkerArray(markers=[_marker(s, stamp, frame) for s in shapes])


class MarkersNode(CheckedNode):
    """The markers node; see the module docstring.

    Attributes
    ----------
    samples : int
        Ground-truth samples received (each decoded only if it is the newest at a tick).
    published : int
        MarkerArray messages published.
    trails : list of Trail
        Each agent's trail.
    graph : triflex_core.formation.Graph
        The formation's agents and links (``agents``, ``topology``).
    shape : ndarray (n, 2) or None
        The desired shape (``vertices``), m, or None.
    """

    def __init__(self, node_name: str = 'markers', **kwargs):
        super().__init__(node_name, **kwargs)
        v = declare(self, MARKERS_SPECS)
        self.params = v
        try:
            self.graph = Graph(v['agents'], v['topology'])
            self.shape = desired_shape(v['vertices'], self.graph.n)
        except (ParameterError, ValueError) as exc:
            raise StartupError(f'markers: {exc}') from None
        self._paper = self.graph == PAPER_GRAPH and self.shape is None
        self.trails = [Trail(v['trail_length'], v['trail_period']) for _ in self.graph.agents]
        self.samples = 0
        self.published = 0
        self._latest: Optional[PoseArray] = None
        self._raw: Optional[bytes] = None       # the newest sample, not yet decoded
        self._headings = False
        self._pub = self.create_publisher(MarkerArray, MARKERS, MARKERS_QOS)
        self._sub = self.create_subscription(PoseArray, GROUND_TRUTH, self._on_raw,
                                             VIEW_TRUTH_QOS, raw=True)
        # Wall time: a viewer wants a steady rate whether the run steps fast or not at all.
        self._timer = self.create_timer(1.0 / v['rate_hz'], self._publish,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))
        what = (f"d1={v['d1']:g} m d2={v['d2']:g} m target angle "
                f"{v['target_angle_deg']:g} deg" if self._paper else
                f"{self.graph.n} agents on a {self.graph.topology}, "
                + ('a desired shape' if self.shape is not None else 'no desired shape'))
        self.get_logger().info(
            f"markers up: {v['rate_hz']:g} Hz on {MARKERS} in frame {WORLD_FRAME}, {what}")

    def _on_raw(self, data: bytes) -> None:
        self._raw = data
        self.samples += 1

    def _take(self) -> None:
        """Decode the newest raw sample, if one came since the last tick, and use it."""
        data, self._raw = self._raw, None
        if data is not None:
            self._on_truth(deserialize_message(data, PoseArray))

    def _on_truth(self, msg: PoseArray) -> None:
        try:
            if len(msg.poses) != self.graph.n:
                raise ValueError(f'ground truth has {len(msg.poses)} poses, expected '
                                 f'{self.graph.n}')
            t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            for trail, pose in zip(self.trails, msg.poses):
                trail.add(t, (pose.position.x, pose.position.y))
            if not self._headings:
                self._headings = any(not is_identity(_quaternion(p)) for p in msg.poses)
            self._latest = msg
        except Exception as exc:  # never raise out of a callback
            self.get_logger().error(f'ground truth sample not used: {exc!r}',
                                    throttle_duration_sec=5.0)

    def scene(self):
        """Return the shapes of the newest sample, or None before the first."""
        msg = self._latest
        if msg is None:
            return None
        v = self.params
        xy = [(p.position.x, p.position.y) for p in msg.poses]
        headings = ([yaw_of(_quaternion(p)) for p in msg.poses] if self._headings else None)
        if self._paper:
            return build_scene(xy, v['d1'], v['d2'], v['target_angle_deg'], self.trails,
                               v['error_full_m'], headings)
        return build_formation_scene(xy, self.graph, self.shape, self.trails,
                                     v['error_full_m'], headings)

    def _publish(self) -> None:
        try:
            self._take()
            shapes = self.scene()
            if shapes is None or not all(math.isfinite(c) for s in shapes
                                         for pt in s.points for c in pt):
                return
            self._pub.publish(to_marker_array(shapes, self._latest.header.stamp))
            self.published += 1
        except Exception as exc:  # never raise out of a callback
            self.get_logger().error(f'markers not published: {exc!r}',
                                    throttle_duration_sec=5.0)


def _quaternion(pose):
    o = pose.orientation
    return (o.x, o.y, o.z, o.w)


def main(args=None):
    """Run the markers node."""
    return run_node(MarkersNode, args=args)


if __name__ == '__main__':
    raise SystemExit(main())
