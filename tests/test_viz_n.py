"""Pictures and views of a formation of any size: the colours of n agents, the layout read
from a CSV's columns, the picture and the animation of n agents on a chain or a ring, and
the markers scene of their graph.  Synthetic runs in the monitor's n-agent layout
(triflex_core.metrics.Target.columns): no ROS graph."""

import csv
import math
import time

import numpy as np
import pytest

from triflex_core import laws
from triflex_core.metrics import COLUMNS, HEADING_COLUMNS, formation_metrics_n, target_of
from triflex_core.specs.agent import MAX_AGENTS
from triflex_sim.io.runs import layout_of, load_run
from triflex_sim.viz.style import AGENT_COLOURS, AGENT_RGBA, agent_colour, agent_rgba

pytestmark = pytest.mark.pure


def polygon(n, radius=10.0):
    """The regular polygon of ``n`` vertices on a circle of ``radius`` m, (n, 2)."""
    k = np.arange(n)
    return radius * np.stack([np.cos(2 * np.pi * k / n), np.sin(2 * np.pi * k / n)], axis=1)


def target(n, topology):
    """The Target of the distance law holding the regular polygon on ``topology``."""
    values = {'law': 'distance', 'agents': n, 'topology': topology,
              'vertices': list(polygon(n).ravel()), 'c': 1.0}
    return target_of(laws.graph_of(values), laws.desired_shape(values))


def forming(n, samples=40, seed=1):
    """Positions (sample, agent, 2), m: from a perturbed start onto the polygon, turned."""
    rng = np.random.default_rng(seed)
    start = polygon(n) + rng.normal(0.0, 2.0, (n, 2))
    turn = np.exp(0.3j)
    end = polygon(n) @ np.array([[turn.real, turn.imag], [-turn.imag, turn.real]]) + (5.0, -3.0)
    w = (1.0 - np.exp(-np.linspace(0.0, 6.0, samples)))[:, None, None]
    return start + w * (end - start)


def write_run(path, n, topology, samples=40, headings=False):
    """Write the monitor's CSV of ``n`` agents forming their polygon; return ``path``.

    Rows are written by column name from :attr:`Target.columns` (+ ``psi<j>_deg``).
    """
    goal = target(n, topology)
    columns = goal.columns + (tuple(f'psi{j}_deg' for j in range(1, n + 1)) if headings
                              else ())
    with open(path, 'w', newline='', encoding='utf-8') as fh:
        w = csv.DictWriter(fh, columns)
        w.writeheader()
        for k, p in enumerate(forming(n, samples)):
            row = {'t': 0.1 * k, **formation_metrics_n(p, goal, speed=0.0)}
            for j, (x, y) in enumerate(p, start=1):
                row[f'x{j}'], row[f'y{j}'] = x, y
                if headings:
                    row[f'psi{j}_deg'] = 15.0 * j
            w.writerow(row)
    return path


# -- colours ---------------------------------------------------------------------------------

def test_every_agent_has_its_own_colour_and_the_first_three_keep_theirs():
    assert [agent_rgba(i) for i in (1, 2, 3)] == list(AGENT_RGBA)
    assert [agent_colour(i) for i in (1, 2, 3)] == list(AGENT_COLOURS)
    rgba = [agent_rgba(i) for i in range(1, MAX_AGENTS + 1)]
    assert len(set(rgba)) == MAX_AGENTS
    assert all(len(c) == 4 and all(0.0 <= v <= 1.0 for v in c) for c in rgba)
    hexes = [agent_colour(i) for i in range(4, MAX_AGENTS + 1)]
    assert len(set(hexes)) == len(hexes) and all(h.startswith('#') for h in hexes)
    for i in (4, 10, 19, 60):           # the plots' colour is the markers' colour
        rgb = tuple(int(agent_colour(i)[k:k + 2], 16) / 255 for k in (1, 3, 5))
        assert rgb == pytest.approx(agent_rgba(i)[:3], abs=0.003)
    with pytest.raises(ValueError):
        agent_rgba(0)


# -- the layout, from the columns alone ------------------------------------------------------

def test_the_layout_of_the_papers_columns_is_three_agents_and_the_third_side():
    layout = layout_of(COLUMNS + HEADING_COLUMNS)
    assert (layout.n, layout.topology, layout.paper) == (3, 'chain', True)
    assert layout.errors == ('e1', 'e2') and layout.links == ((1, 2), (2, 3))
    assert layout.angles == ('angle_deg',) and layout.headings
    assert not layout_of(COLUMNS).headings


@pytest.mark.parametrize('n, topology, corners', [
    (6, 'ring', (1, 2, 3, 4, 5, 6)), (5, 'chain', (2, 3, 4)), (3, 'ring', (1, 2, 3)),
    (3, 'chain', (2,)), (2, 'chain', ())])
def test_a_reader_derives_n_and_the_topology_from_the_columns(tmp_path, n, topology, corners):
    path = write_run(tmp_path / 'metrics.csv', n, topology, samples=3)
    layout = layout_of(load_run(str(path)))
    assert (layout.n, layout.topology, layout.paper) == (n, topology, False)
    assert layout.corners == corners
    assert layout.links == target(n, topology).links
    assert layout.errors == tuple(f'e{k}' for k in range(1, len(layout.links) + 1))


def test_columns_of_no_formation_are_refused():
    with pytest.raises(ValueError, match='x1, y1'):
        layout_of(['t', 'x1', 'y1', 'e1'])
    with pytest.raises(ValueError, match='x1, y1'):
        layout_of(['t', 'x1', 'y1', 'x3', 'y3', 'e1'])
    with pytest.raises(ValueError, match='link errors'):
        layout_of(['t', 'x1', 'y1', 'x2', 'y2', 'x3', 'y3', 'x4', 'y4', 'e1', 'e2'])


# -- the picture and the animation ------------------------------------------------------------

def colour_fraction(img, rgba, tol=0.08):
    return np.mean(np.all(np.abs(img[..., :3] - np.array(rgba[:3])) < tol, axis=-1))


@pytest.mark.parametrize('n, topology, headings', [
    (6, 'ring', False), (10, 'chain', True), (2, 'chain', False)])
def test_a_run_of_n_agents_is_drawn_with_every_agents_colour(tmp_path, n, topology, headings):
    import matplotlib.image

    from triflex_sim.viz.plotting import main, plot_run
    path = write_run(tmp_path / 'metrics.csv', n, topology, headings=headings)
    png = plot_run(str(path), str(tmp_path / 'run.png'), title='n agents')
    img = matplotlib.image.imread(png)
    assert img.shape[0] > 500 and img.shape[1] > 900
    for i in range(1, n + 1):
        assert colour_fraction(img, agent_rgba(i), tol=0.03) > 1e-5, i
    assert main([str(path)]) == 0                 # formation.png beside the CSV
    assert (tmp_path / 'formation.png').stat().st_size > 10000


def test_a_run_of_n_agents_becomes_an_animation_of_its_links(tmp_path):
    from PIL import Image

    from triflex_sim.viz.animation import animate_run
    path = write_run(tmp_path / 'metrics.csv', 6, 'ring')
    out = animate_run(str(path), str(tmp_path / 'ring.gif'), frames=5, fps=5)
    with Image.open(out) as im:
        assert im.n_frames == 5
        im.seek(4)
        last = np.asarray(im.convert('RGB')) / 255.0
    green = np.all(np.abs(last - (0.0, 1.0, 0.0)) < 0.1, axis=-1)   # links on target
    assert green.mean() > 1e-3
    for i in range(1, 7):
        assert colour_fraction(last, agent_rgba(i), tol=0.05) > 1e-5, i


# -- the markers ------------------------------------------------------------------------------

@pytest.mark.parametrize('n, topology, links', [(6, 'ring', 6), (6, 'chain', 5),
                                                (10, 'ring', 10), (2, 'chain', 1)])
def test_the_scene_of_n_agents_has_an_agent_each_and_a_segment_per_link(n, topology, links):
    from triflex_core.formation import Graph
    from triflex_sim.viz.markers import Trail, build_formation_scene, marker_ids
    graph = Graph(n, topology)
    p = forming(n)[0]
    trails = [Trail(5, 0.0) for _ in range(n)]
    shapes = build_formation_scene(p, graph, polygon(n), trails)
    assert [(s.ns, s.id) for s in shapes] == list(marker_ids(graph, True))
    agents = [s for s in shapes if s.ns == 'agents']
    assert [s.id for s in agents] == list(range(1, n + 1))
    assert [s.colour for s in agents] == [agent_rgba(j) for j in range(1, n + 1)]
    segments = [s for s in shapes if s.ns == 'links']
    assert len(segments) == links == len(graph.links)
    for s, (a, b) in zip(segments, graph.links):
        assert s.points == (tuple(p[a - 1]), tuple(p[b - 1])) and len(s.points) == 2
    if topology == 'ring':
        assert segments[-1].points == (tuple(p[n - 1]), tuple(p[0]))     # closed
    corners = [s.id for s in shapes if s.ns == 'angle']
    assert corners == [j for j in graph.agents if graph.inner(j)]
    target, = [s for s in shapes if s.ns == 'target']
    assert len(target.points) == n + (1 if topology == 'ring' else 0)


def test_the_links_follow_their_errors_and_the_target_fits_the_formation():
    from triflex_core.formation import Graph
    from triflex_core.metrics import shape_error
    from triflex_sim.viz.markers import (build_formation_scene, desired_shape, error_colour,
                                         placed_shape)
    graph, goal = Graph(6, 'ring'), target(6, 'ring')
    start, end = forming(6)[0], goal.shape + (3.0, -4.0)
    by_key = {(s.ns, s.id): s for s in build_formation_scene(start, graph, goal.shape)}
    m = formation_metrics_n(start, goal)
    for k in range(1, 7):
        assert by_key['links', k].colour == error_colour(m[f'e{k}'], 5.0)
        assert by_key['links', k].text == f'e{k} = {m[f"e{k}"]:+.3f} m'
    assert by_key['angle', 2].text.startswith(f'{m["angle2_deg"]:+.1f} deg (target +60.0')
    q = np.array(placed_shape(start, goal.shape))
    assert np.sqrt(np.mean(np.sum((q - start) ** 2, axis=1))) == pytest.approx(
        shape_error(start, goal.shape))
    on_target = {(s.ns, s.id): s for s in build_formation_scene(end, graph, goal.shape)}
    assert all(on_target['links', k].colour[:2] == pytest.approx((0.0, 1.0), abs=1e-9)
               for k in range(1, 7))
    assert np.allclose(on_target['target', 0].points, np.vstack([end, end[:1]]))
    # Without a desired shape: grey links, no target, the current angles.
    bare = build_formation_scene(start, graph)
    assert {s.colour for s in bare if s.ns == 'links'} == {error_colour(math.nan, 5.0)}
    assert all(s.ns != 'target' for s in bare)
    assert desired_shape([math.nan], 6) is None
    assert desired_shape(list(goal.shape.ravel()), 6).shape == (6, 2)
    with pytest.raises(ValueError, match='12 finite'):
        desired_shape([1.0, 2.0], 6)
    with pytest.raises(ValueError, match='positions'):
        build_formation_scene(start[:5], graph)


def test_headings_and_trails_of_n_agents():
    from triflex_core.formation import Graph
    from triflex_sim.viz.markers import Trail, build_formation_scene
    p = forming(7)[0]
    shapes = build_formation_scene(p, Graph(7, 'chain'), trails=[Trail(3, 0.0)] * 7,
                                   headings=[0.1 * j for j in range(7)])
    assert [s.id for s in shapes if s.ns == 'headings'] == list(range(1, 8))
    assert [s.id for s in shapes if s.ns == 'trails'] == list(range(1, 8))


# -- topics, the viewers' parameters, a bag ---------------------------------------------------

def test_the_topics_of_n_agents():
    from triflex_ros.interface import AGENTS, TOPIC_TYPES, topic_types
    from triflex_sim.viz.live import live_topics
    assert TOPIC_TYPES == topic_types(3) == topic_types(len(AGENTS))
    ten = topic_types(10)
    assert 'agent10/range_bearing' in ten and 'agent10/cmd_vel' in ten
    assert 'agent11/cmd_vel' not in ten
    assert len(ten) == 4 + 2 * 10
    assert set(live_topics(10)) == set(ten) | {'markers'}
    assert live_topics() == live_topics(3)
    with pytest.raises(ValueError):
        topic_types(0)


HEXAGON_SCENARIO = """\
/**:
  ros__parameters:
    agents: 6
    topology: ring
    law: {law}
    d1: {d1}
    vertices: {vertices}
"""


def scenario_file(path, law='distance', d1=10.0):
    """Write a scenario of six agents on a ring holding the hexagon (side 10 m)."""
    path.write_text(HEXAGON_SCENARIO.format(law=law, d1=d1,
                                            vertices=[float(v) for v in polygon(6).ravel()]))
    return path


def test_the_viewers_get_the_graph_and_the_monitors_shape_of_a_formation(tmp_path):
    from triflex_bringup.inputs import view_params
    from triflex_sim.io.runs import scenario_target
    params = view_params(scenario_file(tmp_path / 'hexagon.yaml'))
    markers = params['markers']
    assert (markers['agents'], markers['topology']) == (6, 'ring')
    assert params['live'] == {'agents': 6, 'topology': 'ring'}
    shape = np.array(markers['vertices']).reshape(6, 2)
    assert target(6, 'ring').links == scenario_target(tmp_path / 'hexagon.yaml').links
    for a, b in target(6, 'ring').links:
        assert np.hypot(*(shape[a - 1] - shape[b - 1])) == pytest.approx(10.0)
    # scale_free holds the hexagon's shape at the size d1: the markers get that size
    big = view_params(scenario_file(tmp_path / 'big.yaml', 'scale_free', 20.0))['markers']
    shape = np.array(big['vertices']).reshape(6, 2)
    assert np.hypot(*(shape[0] - shape[1])) == pytest.approx(20.0)
    assert scenario_target(tmp_path / 'none.yaml') is None


def write_bag(folder, n, topology, samples=10, metrics=True):
    """Write a bag of ``n`` agents forming their polygon: ground truth (and metrics)."""
    from triflex_sim.io.bag import BagWriter, typestore
    types = typestore().types
    goal, out = target(n, topology), BagWriter(folder / 'bag')
    store = typestore()
    for k, p in enumerate(forming(n, samples)):
        stamp = types['builtin_interfaces/msg/Time'](sec=k // 10, nanosec=(k % 10) * 10**8)
        header = types['std_msgs/msg/Header'](stamp=stamp, frame_id='world')
        poses = [types['geometry_msgs/msg/Pose'](
            position=types['geometry_msgs/msg/Point'](x=float(x), y=float(y), z=0.0),
            orientation=types['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0))
            for x, y in p]
        truth = types['geometry_msgs/msg/PoseArray'](header=header, poses=poses)
        out.write('/ground_truth', 'geometry_msgs/msg/PoseArray', k * 10**7,
                  store.serialize_cdr(truth, 'geometry_msgs/msg/PoseArray'))
        if metrics:
            m = formation_metrics_n(p, goal, speed=0.0)
            msg = types['sensor_msgs/msg/JointState'](
                header=header, name=list(goal.names),
                position=np.array([m[k] for k in goal.names]), velocity=np.zeros(0),
                effort=np.zeros(0))
            out.write('/metrics', 'sensor_msgs/msg/JointState', k * 10**7 + 1,
                      store.serialize_cdr(msg, 'sensor_msgs/msg/JointState'))
    out.close()
    return folder / 'bag'


@pytest.mark.parametrize('metrics', [True, False])
def test_a_bag_of_n_agents_reads_as_their_csv_and_is_drawn(tmp_path, metrics):
    from triflex_sim.io.bag import bag_columns
    from triflex_sim.viz.plotting import plot_run
    scenario_file(tmp_path / 'scenario.yaml')
    bag = write_bag(tmp_path, 6, 'ring', metrics=metrics)
    d = bag_columns(bag)
    goal = target(6, 'ring')
    assert tuple(d) == goal.columns
    layout = layout_of(d)
    assert (layout.n, layout.topology, layout.paper) == (6, 'ring', False)
    p = forming(6, 10)
    assert np.allclose(d['x6'], p[:, 5, 0]) and np.allclose(d['y1'], p[:, 0, 1])
    assert np.allclose(d['shape_error'], [formation_metrics_n(q, goal)['shape_error']
                                          for q in p])
    assert plot_run(str(bag), str(tmp_path / 'bag.png'), title='bag')
    assert (tmp_path / 'bag.png').stat().st_size > 10000


def test_a_bag_of_n_agents_without_metrics_needs_their_scenario(tmp_path):
    from triflex_sim.io.bag import bag_columns
    bag = write_bag(tmp_path, 6, 'ring', metrics=False)
    with pytest.raises(ValueError, match='desired shape of 6 agents'):
        bag_columns(bag)


# -- the nodes, over real DDS -----------------------------------------------------------------

def pose_array(positions, t):
    from geometry_msgs.msg import Pose, PoseArray
    msg = PoseArray()
    msg.header.frame_id = 'world'
    msg.header.stamp.sec, msg.header.stamp.nanosec = int(t), int(round((t % 1) * 1e9))
    for x, y in positions:
        pose = Pose()
        pose.position.x, pose.position.y = float(x), float(y)
        pose.orientation.w = 1.0
        msg.poses.append(pose)
    return msg


@pytest.mark.graph
@pytest.mark.parametrize('topology', ['ring', 'chain'])
def test_the_markers_node_draws_the_links_of_n_agents(ros_context, topology):
    """agents 6 on a ring or a chain, the hexagon as vertices: the MarkerArray has six agents
    and a segment per link, the links green once the formation holds the hexagon; a sample
    of the wrong size is not drawn."""
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from geometry_msgs.msg import PoseArray
    from visualization_msgs.msg import MarkerArray

    from triflex_ros.runner import make_executor
    from triflex_sim.nodes.markers_node import MarkersNode
    from triflex_sim.viz.markers import marker_ids
    node = MarkersNode(context=ros_context, parameter_overrides=[
        Parameter('rate_hz', value=50.0), Parameter('agents', value=6),
        Parameter('topology', value=topology),
        Parameter('vertices', value=[float(v) for v in polygon(6).ravel()])])
    peer = Node('markers_n_peer', context=ros_context)
    got = []
    pub = peer.create_publisher(PoseArray, 'ground_truth',
                                QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    peer.create_subscription(MarkerArray, 'markers', got.append, 10)
    ex = make_executor(ros_context)
    for n in (node, peer):
        ex.add_node(n)

    def spin_until(cond, timeout=20.0):
        deadline = time.monotonic() + timeout
        while not cond() and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.02)
        return cond()
    try:
        assert spin_until(lambda: pub.get_subscription_count() > 0)
        pub.publish(pose_array(forming(5)[0], 0.0))              # five poses: refused
        pub.publish(pose_array(polygon(6) + (2.0, 1.0), 0.5))
        assert spin_until(lambda: got and got[-1].markers[0].header.stamp.nanosec > 0)
        markers = got[-1].markers
        assert [(m.ns, m.id) for m in markers] == list(marker_ids(node.graph, True))
        assert sum(m.ns == 'agents' for m in markers) == 6
        links = [m for m in markers if m.ns == 'links']
        assert len(links) == (6 if topology == 'ring' else 5)
        assert all(len(m.points) == 2 and m.color.g == 1.0 for m in links)
        assert all(m.color.r == pytest.approx(0.0, abs=1e-6) for m in links)
    finally:
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()
        peer.destroy_node()


@pytest.mark.graph
def test_the_live_view_and_the_recorder_take_the_topics_of_n_agents(ros_context, tmp_path):
    from rclpy.parameter import Parameter

    from triflex_sim.nodes.live_node import LiveNode
    from triflex_sim.nodes.recorder_node import RecorderNode
    live = LiveNode(context=ros_context, parameter_overrides=[
        Parameter('port', value=0), Parameter('agents', value=5)])
    try:
        assert '/agent5/cmd_vel' in live.forwarded and '/agent5/range_bearing' in live.forwarded
        assert '/agent6/cmd_vel' not in live.forwarded and '/markers' in live.forwarded
    finally:
        live.destroy_node()
    recorder = RecorderNode(context=ros_context, parameter_overrides=[
        Parameter('output_dir', value=str(tmp_path)), Parameter('agents', value=5)])
    try:
        assert {f'/agent{i}/{t}' for i in range(1, 6) for t in ('cmd_vel', 'range_bearing')} \
            <= set(recorder.received)
        assert '/agent6/cmd_vel' not in recorder.received
    finally:
        recorder.destroy_node()
