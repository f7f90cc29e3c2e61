"""The recorder's bag, read back independently, and replayed (docs/recording.md).

One lockstep run of Fig. 4's scenario (five node processes and the recorder, real DDS) whose
simulator stops after a fixed number of steps; once every node's counters are final, the
graph is stopped and the recorder closes its bag.  The bag is then read with ``rosbags`` and
with the ``mcap`` package's own reader, compared with the monitor's CSV and with the nodes'
counters, drawn, and replayed to a real subscriber.
"""

import os
import subprocess
import time

import pytest
import yaml

from triflex_bringup import processes as launch
from tools.paths import ROOT, SCENARIOS
from triflex_bringup.run import wait_for_recorder
from triflex_ros.domain import free_domain_id
from triflex_ros.interface import AGENTS, TOPIC_TYPES, cmd_vel_topic, range_bearing_topic
from triflex_sim.io import bag
from triflex_core.csvlog import read_rows

pytestmark = [pytest.mark.processes, pytest.mark.timeout(150)]

#: Steps the simulator runs (dt 0.01 s): the monitor, told to go on far longer, sees them all
#: (STEPS + 1 samples: the state before each step and the last one).
STEPS = 200


def _scenario(path):
    with open(SCENARIOS / 'fig4_triangle.yaml', encoding='utf-8') as fh:
        doc = yaml.safe_load(fh)
    doc.setdefault('/**/simulator', {}).setdefault('ros__parameters', {}).update(
        duration=STEPS * 0.01)
    doc.setdefault('/**/monitor', {}).setdefault('ros__parameters', {}).update(
        max_time=1000.0, hold_time=1e6, log_period=0.0)
    path.write_text(yaml.safe_dump(doc, sort_keys=False), encoding='utf-8')
    return path


class Listener:
    """A real subscriber in this process, on a domain of its own choosing: raw messages of
    some topics, and the newest diagnostics of each node."""

    def __init__(self, domain_id, topics=(), diagnostics=True):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from triflex_ros.messages import message_class
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=domain_id)
        self.node = rclpy.create_node('bag_test_listener', context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.raw = {t: [] for t in topics}
        qos = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
        for t in topics:
            self.node.create_subscription(message_class(TOPIC_TYPES[t.lstrip('/')]), t,
                                          lambda d, t=t: self.raw[t].append((time.monotonic(), d)),
                                          qos, raw=True)
        self.diag = {}
        if diagnostics:
            from diagnostic_msgs.msg import DiagnosticArray
            self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, qos)

    def _on_diag(self, msg):
        for s in msg.status:
            self.diag[s.hardware_id] = ({kv.key: kv.value for kv in s.values}, time.monotonic())

    def spin_until(self, predicate, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not predicate():
            self.ex.spin_once(timeout_sec=0.05)
        return predicate()

    def close(self):
        import rclpy
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
    """``(run folder, the nodes' final counters by node name)`` of a recorded run."""
    tmp = tmp_path_factory.mktemp('bagrun')
    graph = launch.Graph(_scenario(tmp / 'scenario.yaml'), tmp, out=tmp)
    listener = Listener(graph.domain_id)
    try:
        graph.start('recorder')
        graph.wait_for_discovery(60, roles=['recorder'])
        for role in launch.ROLES:
            if role == 'monitor':
                wait_for_recorder(graph, 60)
            # as triflex_bringup/run.py starts it
            graph.start(role, {'wait_for_recorder': True} if role == 'monitor' else None)
        sim = graph.procs['simulator']
        assert listener.spin_until(lambda: sim.poll() is not None, 90), graph.tail('simulator')
        assert sim.returncode == 0, graph.tail('simulator')
        ended = time.monotonic()
        # Every agent's counters are final once it has reported after the simulator ended
        # (no measurement comes any more; its watchdog's stop command is counted before).
        agents = [f'agent{i}' for i in AGENTS]
        assert listener.spin_until(lambda: all(
            a in listener.diag and listener.diag[a][1] > ended + 1.5 for a in agents), 30)
        final = {name: values for name, (values, _) in listener.diag.items()}
        graph.stop(names=[n for n in graph.procs if n != 'recorder'])
        graph.stop()
        assert graph.procs['recorder'].returncode == 0, graph.tail('recorder')
    finally:
        listener.close()
        graph.stop()
    return tmp, final


def _rows(run):
    return read_rows(str(run / 'metrics.csv'))


def test_every_ground_truth_sample_is_in_the_bag_equal_to_the_csv(recorded):
    from geometry_msgs.msg import PoseArray
    from rclpy.serialization import deserialize_message
    run, _ = recorded
    rows = _rows(run)
    assert len(rows) == STEPS + 1
    truth = bag.ground_truth(run / 'bag')
    assert len(truth) == len(rows)
    for row, (stamp, xy, _) in zip(rows, truth):
        assert stamp * 1e-9 == pytest.approx(row['t'], abs=1e-12)
        assert [c for p in xy for c in p] == [row[k] for k in
                                              ('x1', 'y1', 'x2', 'y2', 'x3', 'y3')]
    # The same messages decoded by rclpy (not rosbags): the bytes are what the wire had.
    raw = [d for _, _, _, d in bag.read_messages(run / 'bag', ['/ground_truth'])]
    poses = [deserialize_message(d, PoseArray) for d in raw]
    assert [p.poses[2].position.y for p in poses] == [r['y3'] for r in rows]
    assert {p.header.frame_id for p in poses} == {'world'}


def test_counts_per_topic_match_what_the_nodes_sent(recorded):
    run, final = recorded
    counts = {t: i['count'] for t, i in bag.bag_info(run / 'bag')['topics'].items()}
    for i in AGENTS:
        agent = final[f'agent{i}']
        assert counts['/' + range_bearing_topic(i)] == int(agent['measurements received'])
        assert counts['/' + cmd_vel_topic(i)] == int(agent['commands sent'])
    # The simulator's own counters: its last diagnostics, in the bag (it reports at once
    # when its duration is reached, then ends).
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message
    sim = None
    for _, _, _, d in bag.read_messages(run / 'bag', ['/diagnostics']):
        for s in deserialize_message(d, DiagnosticArray).status:
            if s.hardware_id == 'simulator':
                sim = {kv.key: kv.value for kv in s.values}
    assert sim is not None and int(sim['steps']) == STEPS
    for i in AGENTS:
        assert counts['/' + range_bearing_topic(i)] == int(sim[f'sent agent{i}'])
    assert counts['/ground_truth'] == STEPS + 1
    # No step missing inside any topic's recording (what run.py's summary checks).
    holes = bag.holes(run / 'bag')
    assert {t: n for t, n in holes.items() if n} == {}
    # Every sender's final report is in the bag, and nothing it sent is missing from it
    # (the end of each topic's recording too, which holes cannot see).
    reports = bag.final_reports(run / 'bag')
    assert set(reports) == {'/simulator'} | {f'/agent{i}' for i in AGENTS}
    assert reports['/simulator']['/ground_truth'] == STEPS + 1
    assert reports['/agent2']['/' + cmd_vel_topic(2)] == int(final['agent2']['commands sent'])
    lost = bag.unrecorded(run / 'bag')
    assert len(lost) == 7 and set(lost.values()) == {0}, lost
    # /metrics: the monitor's, one per sample it logged; it reads ground truth (and so lets
    # the simulator start) only once the recorder reads metrics (wait_for_recorder).
    assert counts['/metrics'] == len(_rows(run))


def _diagnostics(store, name, hardware_id, message, values):
    t = store.types
    status = t['diagnostic_msgs/msg/DiagnosticStatus'](
        level=0, name=name, message=message, hardware_id=hardware_id,
        values=[t['diagnostic_msgs/msg/KeyValue'](key=k, value=str(v)) for k, v in values.items()])
    header = t['std_msgs/msg/Header'](stamp=t['builtin_interfaces/msg/Time'](sec=0, nanosec=0),
                                      frame_id='')
    return store.serialize_cdr(t['diagnostic_msgs/msg/DiagnosticArray'](
        header=header, status=[status]), 'diagnostic_msgs/msg/DiagnosticArray')


@pytest.mark.pure
def test_unrecorded_sees_what_was_lost_after_a_topics_last_recorded_message(tmp_path):
    """A bag written here (no DDS): ground truth of steps 0 to 7 with none missing inside,
    and the simulator's final report saying it sent 10; agent 1's final report says 5
    commands, 5 are there; agent 2's last report is not final; agent 3's counts went down
    (restarted).  ``holes`` sees nothing; ``unrecorded`` gives the 2 lost ground-truth
    messages and the simulator's measurements lost, and judges neither agent 2 nor 3."""
    store = bag.typestore()
    t = store.types
    writer = bag.BagWriter(tmp_path / 'b')
    diag, truth = 'diagnostic_msgs/msg/DiagnosticArray', 'geometry_msgs/msg/PoseArray'
    for k in range(8):
        header = t['std_msgs/msg/Header'](stamp=t['builtin_interfaces/msg/Time'](
            sec=0, nanosec=k * 10_000_000), frame_id='world')
        writer.write('/ground_truth', truth, 1000 + k,
                     store.serialize_cdr(t[truth](header=header, poses=[]), truth))
    for k in range(5):
        writer.write('/agent1/cmd_vel', 'geometry_msgs/msg/TwistStamped', 2000 + k,
                     store.serialize_cdr(t['geometry_msgs/msg/TwistStamped'](
                         header=t['std_msgs/msg/Header'](stamp=t['builtin_interfaces/msg/Time'](
                             sec=0, nanosec=k), frame_id='agent1'),
                         twist=t['geometry_msgs/msg/Twist'](
                             linear=t['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0),
                             angular=t['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0))),
                         'geometry_msgs/msg/TwistStamped'))
    reports = [('/simulator', 'simulator', 'ended', {
                    'steps': 9, 'sent agent1': 9, 'sent agent2': 0, 'sent agent3': 0,
                    'sent ground truth': 10}),
               ('/agent1', 'agent1', 'running; ended', {'commands sent': 5}),
               ('/agent2', 'agent2', 'running', {'commands sent': 7}),
               ('/agent3', 'agent3', 'running', {'commands sent': 9}),
               ('/agent3', 'agent3', 'running; ended', {'commands sent': 4})]
    for n, (name, hw, message, values) in enumerate(reports):
        writer.write('/diagnostics', diag, 3000 + n,
                     _diagnostics(store, name, hw, message, values))
    writer.close()
    assert {k: v for k, v in bag.holes(tmp_path / 'b').items() if v} == {}
    assert set(bag.final_reports(tmp_path / 'b')) == {'/simulator', '/agent1'}
    assert bag.unrecorded(tmp_path / 'b') == {
        '/ground_truth': 2, '/agent1/range_bearing': 9, '/agent2/range_bearing': 0,
        '/agent3/range_bearing': 0, '/agent1/cmd_vel': 0}


def test_metadata_is_what_jazzy_reads(recorded):
    run, _ = recorded
    info = bag.bag_info(run / 'bag')
    assert (info['version'], info['storage'], info['ros_distro']) == (9, 'mcap', 'jazzy')
    for name, msgtype in TOPIC_TYPES.items():
        topic = info['topics'][name if name.startswith('/') else '/' + name]
        assert topic['type'] == msgtype
        assert topic['qos'], f'{name}: no offered QoS'
        assert {q['reliability'] for q in topic['qos']} == {'reliable'}
        assert {q['durability'] for q in topic['qos']} == {'volatile'}
        assert topic['hash'].startswith('RIHS01_')
    with open(run / 'bag' / 'metadata.yaml', encoding='utf-8') as fh:
        meta = yaml.safe_load(fh)['rosbag2_bagfile_information']
    assert meta['relative_file_paths'] == ['bag.mcap']
    assert meta['message_count'] == sum(t['count'] for t in info['topics'].values())
    # Each topic's QoS in metadata.yaml is its MCAP channel's (readers match them: rosbags
    # skips the messages of a channel whose QoS differs from its metadata entry).
    from mcap.reader import make_reader
    with open(run / 'bag' / 'bag.mcap', 'rb') as fh:
        channels = make_reader(fh).get_summary().channels.values()
    for ch in channels:
        offered = yaml.safe_load(ch.metadata['offered_qos_profiles'])
        assert offered == info['topics'][ch.topic]['qos'], ch.topic


def test_the_mcap_reader_reads_the_same_messages(recorded):
    from mcap.reader import make_reader
    run, _ = recorded
    with open(run / 'bag' / 'bag.mcap', 'rb') as fh:
        reader = make_reader(fh)
        assert reader.get_header().profile == 'ros2'
        seen = [(c.topic, s.name, s.encoding, c.message_encoding, m.log_time, m.data)
                for s, c, m in reader.iter_messages(log_time_order=True)]
        summary = reader.get_summary()
    ours = list(bag.read_messages(run / 'bag'))
    assert sorted((t, ty, ns, d) for t, ty, _, _, ns, d in seen) == sorted(ours)
    # Every topic of the bag, diagnostics and logs too (whose publishers came and went).
    counts = {t: i['count'] for t, i in bag.bag_info(run / 'bag')['topics'].items()}
    assert {t: sum(1 for s in ours if s[0] == t) for t in counts} == counts
    assert {(t, ty) for t, ty, *_ in seen} >= {('/ground_truth', 'geometry_msgs/msg/PoseArray')}
    assert {e for _, _, e, *_ in seen} == {'ros2msg'} and {e for *_, e, _, _ in seen} == {'cdr'}
    assert summary.statistics.message_count == len(ours)


def test_plot_draws_a_bag_with_the_csv_columns(recorded, tmp_path):
    from triflex_sim.io.runs import load_run
    from triflex_sim.viz.plotting import plot_run
    run, _ = recorded
    rows = _rows(run)
    cols = load_run(str(run / 'bag'))
    for name in ('t', 'x1', 'y2', 'e1', 'e2', 'angle_deg'):
        assert list(cols[name][:len(rows)]) == [r[name] for r in rows], name
    png = plot_run(str(run / 'bag'), str(tmp_path / 'bag.png'))
    assert os.path.getsize(png) > 20000


def test_replay_republishes_the_bag_to_a_real_subscriber_with_its_timing(recorded):
    run, _ = recorded
    topics = ['/ground_truth', '/agent2/cmd_vel']
    want = {t: [d for _, _, _, d in bag.read_messages(run / 'bag', [t])] for t in topics}
    times = [ns for _, _, ns, _ in bag.read_messages(run / 'bag', topics)]
    span = (times[-1] - times[0]) * 1e-9
    rate = 4.0
    domain = free_domain_id()
    listener = Listener(domain, topics, diagnostics=False)
    proc = subprocess.Popen([str(ROOT / 'scripts' / 'replay.sh'), str(run / 'bag'),
                             '--rate', str(rate)],
                            env=dict(os.environ, ROS_DOMAIN_ID=str(domain)),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        done = {t: len(w) for t, w in want.items()}
        assert listener.spin_until(lambda: all(len(listener.raw[t]) >= done[t] for t in topics),
                                   60 + span / rate)
        out = proc.communicate(timeout=30)[0]
    finally:
        proc.kill() if proc.poll() is None else None
        listener.close()
    assert proc.returncode == 0, out
    assert f'ROS_DOMAIN_ID={domain}' in out
    for t in topics:
        assert [d for _, d in listener.raw[t]] == want[t], t
    got = [w for t in topics for w, _ in listener.raw[t]]
    assert max(got) - min(got) >= 0.8 * span / rate, 'the replay went faster than the rate'


def test_replay_refuses_what_is_not_a_bag(tmp_path):
    proc = subprocess.run([str(ROOT / 'scripts' / 'replay.sh'), str(tmp_path)],
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=60)
    assert proc.returncode == 2 and 'is not a readable rosbag2 bag' in proc.stdout, proc.stdout


@pytest.mark.pure
def test_a_run_without_bag_starts_no_recorder():
    from triflex_bringup import run as runpy
    assert runpy.default_extras() == ['recorder']
    assert 'bag' in runpy.RUN_FILES and 'recorder.log' in runpy.RUN_FILES
    p = runpy.EXTRA_ROLES[0]
    assert (p.name, p.option, p.first) == ('recorder', 'bag', True)
