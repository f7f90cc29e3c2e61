"""The markers of a formation: the pure scene (triflex_sim.viz.markers) and the markers node
publishing it as a MarkerArray over real DDS."""

import math
import time

import pytest

from triflex_sim.viz.style import AGENT_RGBA
from triflex_sim.viz.markers import (MARKER_IDS, Trail, build_scene, error_colour,
                                     is_identity, target_triangle, yaw_of)
from triflex_core.metrics import formation_metrics, third_side

pytestmark = pytest.mark.pure

START = [(-20.0, 10.0), (0.0, 0.0), (5.0, 12.0)]       # fig4_triangle's initial positions


def by_key(shapes):
    return {(s.ns, s.id): s for s in shapes}


def test_the_scene_has_the_same_ids_every_time_and_agents_in_their_colours():
    trails = [Trail(5, 0.0) for _ in range(3)]
    a = build_scene(START, 30.0, 10.0, 60.0, trails)
    b = build_scene([(x + 3.0, y - 1.0) for x, y in START], 30.0, 10.0, 60.0, trails)
    assert [(s.ns, s.id) for s in a] == [(s.ns, s.id) for s in b] == list(MARKER_IDS)
    shapes = by_key(a)
    for i in (1, 2, 3):
        assert shapes['agents', i].points == (START[i - 1],)
        assert shapes['agents', i].colour == AGENT_RGBA[i - 1]
        assert shapes['labels', i].text == str(i)
    assert shapes['links', 1].points == (START[0], START[1])
    assert shapes['links', 2].points == (START[1], START[2])
    assert shapes['links', 3].points == (START[2], START[0])      # the uncontrolled side
    assert '+' in shapes['angle', 0].text and 'target 60' in shapes['angle', 0].text


def test_link_colours_follow_the_distance_error():
    assert error_colour(0.0, 5.0) == (0.0, 1.0, 0.0, 1.0)         # green on target
    assert error_colour(2.5, 5.0) == (1.0, 1.0, 0.0, 1.0)         # yellow halfway
    assert error_colour(-7.0, 5.0) == (1.0, 0.0, 0.0, 1.0)        # red beyond full
    reds = [error_colour(e, 5.0)[0] for e in (0.0, 0.5, 1.0, 2.0, 3.0, 4.0, 5.0, 9.0)]
    greens = [error_colour(-e, 5.0)[1] for e in (0.0, 0.5, 1.0, 2.0, 3.0, 4.0, 5.0, 9.0)]
    assert reds == sorted(reds) and greens == sorted(greens, reverse=True)
    # In a scene: |e1| = 7.6 m (red), |e2| = 3 m (orange, more red than green).
    shapes = by_key(build_scene(START, 30.0, 10.0, 60.0, error_full_m=5.0))
    m = formation_metrics(START, 30.0, 10.0)
    assert shapes['links', 1].colour == error_colour(m['e1'], 5.0) == (1.0, 0.0, 0.0, 1.0)
    r, g, _, _ = shapes['links', 2].colour
    assert r == 1.0 and 0.0 < g < 1.0
    on_target = target_triangle(START, 30.0, 10.0, 60.0)
    shapes = by_key(build_scene(on_target, 30.0, 10.0, 60.0))
    assert shapes['links', 1].colour[:2] == pytest.approx((0.0, 1.0), abs=1e-9)
    assert shapes['links', 2].colour[:2] == pytest.approx((0.0, 1.0), abs=1e-9)


@pytest.mark.parametrize('theta', [60.0, -120.0, 180.0, math.nan])
def test_the_target_triangle_has_the_target_shape_at_the_formations_place(theta):
    q = target_triangle(START, 30.0, 10.0, theta)
    m = formation_metrics(q, 30.0, 10.0)
    assert m['e1'] == pytest.approx(0.0, abs=1e-9) and m['e2'] == pytest.approx(0.0, abs=1e-9)
    want = theta if math.isfinite(theta) else formation_metrics(START, 30.0, 10.0)['angle_deg']
    assert abs((m['angle_deg'] - want + 180.0) % 360.0 - 180.0) < 1e-9
    if math.isfinite(theta):
        assert m['d3'] == pytest.approx(third_side(30.0, 10.0, theta), abs=1e-9)
    for k in (0, 1):        # same centroid as the formation
        assert sum(p[k] for p in q) / 3 == pytest.approx(sum(p[k] for p in START) / 3)
    z1 = (START[0][0] - START[1][0], START[0][1] - START[1][1])   # z1 keeps its direction
    assert math.atan2(q[0][1] - q[1][1], q[0][0] - q[1][0]) == pytest.approx(
        math.atan2(z1[1], z1[0]))


def test_a_trail_is_bounded_spaced_in_time_and_cleared_when_time_goes_back():
    trail = Trail(4, 0.1)
    for k in range(100):
        trail.add(k * 0.01, (k, 0.0))         # 1 s at 100 Hz: one point per 0.1 s kept
    assert len(trail.points) == 4
    assert [p[0] for p in trail.points] == [60.0, 70.0, 80.0, 90.0]
    trail.add(0.0, (-1.0, 0.0))              # a replay from the start
    assert list(trail.points) == [(-1.0, 0.0)]
    shapes = by_key(build_scene(START, 30.0, 10.0, trails=[trail, Trail(2, 0.0), Trail(2, 0.0)]))
    assert len(shapes['trails', 1].points) == 2         # a strip needs two points
    with pytest.raises(ValueError):
        Trail(1, 0.1)


def test_headings_are_drawn_as_arrows_only_when_given():
    assert all(s.ns != 'headings' for s in build_scene(START, 30.0, 10.0))
    shapes = by_key(build_scene(START, 30.0, 10.0, headings=[0.0, math.pi / 2, math.pi]))
    (x, y), (hx, hy) = shapes['headings', 2].points
    assert (x, y) == START[1] and hx == pytest.approx(x) and hy > y
    half = math.sqrt(0.5)
    assert is_identity((0.0, 0.0, 0.0, 1.0)) and is_identity((0.0, 0.0, 0.0, 0.0))
    assert not is_identity((0.0, 0.0, half, half))
    assert yaw_of((0.0, 0.0, half, half)) == pytest.approx(math.pi / 2)


# -- the node, over real DDS ----------------------------------------------------------------

def _pose_array(positions, t, orientation=None):
    from geometry_msgs.msg import Pose, PoseArray
    msg = PoseArray()
    msg.header.frame_id = 'world'
    msg.header.stamp.sec, msg.header.stamp.nanosec = int(t), int(round((t % 1) * 1e9))
    for x, y in positions:
        p = Pose()
        p.position.x, p.position.y = float(x), float(y)
        if orientation is not None:
            p.orientation.z, p.orientation.w = orientation
        else:
            p.orientation.w = 1.0
        msg.poses.append(p)
    return msg


def on_the_way(a, b, w):
    """The positions a fraction ``w`` of the way from positions ``a`` to positions ``b``."""
    return [(p[0] + w * (q[0] - p[0]), p[1] + w * (q[1] - p[1])) for p, q in zip(a, b)]


@pytest.fixture
def markers_graph(ros_context):
    """The markers node (50 Hz, trails of 5 points, target 60 deg) and a peer node that
    publishes ground truth (``pub``) and collects the MarkerArrays (``got``), on one
    executor (``ex``) with ``spin_until(cond, timeout=20.0)``."""
    from types import SimpleNamespace

    from geometry_msgs.msg import PoseArray
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from visualization_msgs.msg import MarkerArray

    from triflex_ros.runner import make_executor
    from triflex_sim.nodes.markers_node import MarkersNode

    node = MarkersNode(context=ros_context, parameter_overrides=[
        Parameter('rate_hz', value=50.0), Parameter('trail_length', value=5),
        Parameter('trail_period', value=0.0), Parameter('target_angle_deg', value=60.0)])
    peer = Node('markers_test_peer', context=ros_context)
    got = []
    pub = peer.create_publisher(PoseArray, 'ground_truth',
                                QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    peer.create_subscription(MarkerArray, 'markers', got.append, 10)
    ex = make_executor(ros_context)
    ex.add_node(node)
    ex.add_node(peer)

    def spin_until(cond, timeout=20.0):
        deadline = time.monotonic() + timeout
        while not cond() and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.02)
        return cond()

    try:
        yield SimpleNamespace(node=node, pub=pub, got=got, ex=ex, spin_until=spin_until)
    finally:
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()
        peer.destroy_node()


@pytest.mark.graph
def test_the_markers_node_publishes_the_scene_in_world_with_stable_ids(markers_graph):
    """Ground truth in, MarkerArray out over DDS: frame world, stamp of the newest sample,
    the same (ns, id) in every message, the link colour turning from red to green as e1
    goes to 0, each trail at most trail_length points, arrows once a heading comes."""
    node, pub, got = markers_graph.node, markers_graph.pub, markers_graph.got
    spin_until = markers_graph.spin_until
    assert spin_until(lambda: pub.get_subscription_count() > 0)
    on_target = target_triangle(START, 30.0, 10.0, 60.0)
    for k in range(20):                      # from the start to the target
        pub.publish(_pose_array(on_the_way(START, on_target, k / 19), k * 0.01))
        assert spin_until(lambda: node.samples > k)
        n = node.published
        assert spin_until(lambda: node.published > n)     # a tick with this sample
        if k in (0, 19):
            n = len(got)
            assert spin_until(lambda: len(got) > n + 1)   # a message of this sample
    first, last = got[0], got[-1]
    for msg in got:
        assert {m.header.frame_id for m in msg.markers} == {'world'}
        assert [(m.ns, m.id) for m in msg.markers] == list(MARKER_IDS)
        trails = [m for m in msg.markers if m.ns == 'trails']
        assert all(len(m.points) <= 5 for m in trails)
    link1 = {m.ns + str(m.id): m for m in first.markers}['links1']
    assert (link1.color.r, link1.color.g) == (1.0, 0.0)           # |e1| = 7.6 m
    link1 = {m.ns + str(m.id): m for m in last.markers}['links1']
    assert link1.color.r == pytest.approx(0.0, abs=1e-6) and link1.color.g == 1.0
    assert last.markers[0].header.stamp.nanosec == 190_000_000
    assert len({m.ns + str(m.id): m for m in last.markers}['trails1'].points) == 5
    # A unicycle's pose: headings join, the other ids stay.
    half = math.sqrt(0.5)
    pub.publish(_pose_array(on_target, 0.2, orientation=(half, half)))
    assert spin_until(lambda: any(m.ns == 'headings' for m in got[-1].markers))
    assert [(m.ns, m.id) for m in got[-1].markers][:len(MARKER_IDS)] == list(MARKER_IDS)
