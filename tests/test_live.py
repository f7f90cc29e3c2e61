"""The live view: a Foxglove WebSocket server carrying the formation's topics while a run
goes, checked with a real WebSocket client (websockets) speaking Foxglove's protocol."""

import json
import struct
import threading
import time

import pytest

from triflex_sim.viz.live import SEPARATOR, Throttle, live_topics, ros2msg_definition

pytestmark = [pytest.mark.pure, pytest.mark.timeout(120)]

#: The subprotocol of foxglove-sdk 0.30's server (its predecessor foxglove.websocket.v1 is
#: refused with HTTP 400).
SUBPROTOCOL = 'foxglove.sdk.v1'


def test_a_schema_is_the_msg_text_then_each_type_it_uses():
    text = ros2msg_definition('visualization_msgs/msg/MarkerArray')
    head, *rest = text.split(SEPARATOR + '\n')
    assert head.strip() == 'Marker[] markers'
    names = [part.split('\n', 1)[0] for part in rest]
    assert {'MSG: visualization_msgs/Marker', 'MSG: std_msgs/ColorRGBA', 'MSG: std_msgs/Header',
            'MSG: geometry_msgs/Point', 'MSG: builtin_interfaces/Time'} <= set(names)
    assert len(names) == len(set(names))
    for type_name in live_topics().values():
        assert ros2msg_definition(type_name).endswith('\n')
    with pytest.raises(ValueError):
        ros2msg_definition('visualization_msgs/MarkerArray')


def test_the_throttle_lets_one_message_through_per_period():
    th = Throttle(10.0)
    sent = [k for k in range(100) if th.due(k * 0.01)]          # 1 s at 100 Hz
    assert len(sent) == 10 and sent[:2] == [0, 10]
    assert all(Throttle(0.0).due(0.0) for _ in range(3))


def _client(port, want, out, stop):
    """Connect, read the advertised channels, subscribe to ``want``, collect messages."""
    from websockets.sync.client import connect
    with connect(f'ws://127.0.0.1:{port}', subprotocols=[SUBPROTOCOL],
                 open_timeout=10) as ws:
        out['subprotocol'] = ws.subprotocol
        channels = {}
        subscribed = {}
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and not stop.is_set():
            try:
                frame = ws.recv(timeout=0.5)
            except TimeoutError:
                continue
            if isinstance(frame, str):
                msg = json.loads(frame)
                out.setdefault('ops', []).append(msg['op'])
                if msg['op'] == 'advertise':
                    for ch in msg['channels']:
                        channels[ch['id']] = ch
                    new = [{'id': len(subscribed) + k + 1, 'channelId': ch['id']}
                           for k, ch in enumerate(c for c in msg['channels']
                                                  if c['topic'] in want)]
                    if new:
                        subscribed.update({s['id']: channels[s['channelId']] for s in new})
                        ws.send(json.dumps({'op': 'subscribe', 'subscriptions': new}))
                continue
            opcode, sub_id, stamp = struct.unpack_from('<BIQ', frame)
            assert opcode == 1           # message data
            topic = subscribed[sub_id]['topic']
            out.setdefault(topic, []).append((stamp, bytes(frame[13:])))
            if all(len(out.get(t, ())) >= 3 for t in want):
                break
        out['channels'] = channels


@pytest.mark.graph
def test_a_client_gets_the_channels_and_the_data_of_a_running_formation(formation):
    """fig4_triangle runs in this process with the markers node and the live node (any
    free port); a WebSocket client sees the server's info and every topic advertised with
    its ROS type, ros2msg schema and cdr encoding, subscribes to markers, metrics and
    ground truth, and decodes the CDR it gets into MarkerArray, JointState and PoseArray
    of the run: in frame world, moving on."""
    from geometry_msgs.msg import PoseArray
    from rclpy.parameter import Parameter
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    from visualization_msgs.msg import MarkerArray
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    from triflex_sim.nodes.live_node import LiveNode
    from triflex_sim.nodes.markers_node import MarkersNode

    f = formation('fig4_triangle')
    markers = MarkersNode(context=f.context, parameter_overrides=[
        Parameter('rate_hz', value=20.0), Parameter('target_angle_deg', value=60.0)])
    live = LiveNode(context=f.context, parameter_overrides=[Parameter('port', value=0)])
    try:
        for n in (markers, live):
            f.executor.add_node(n)
        with pytest.raises(InvalidStatus):      # the old subprotocol alone
            connect(f'ws://127.0.0.1:{live.port}', subprotocols=['foxglove.websocket.v1'],
                    open_timeout=10)
        want = ('/markers', '/metrics', '/ground_truth')
        out, stop = {}, threading.Event()
        client = threading.Thread(target=_client, args=(live.port, want, out, stop))
        client.start()
        deadline = time.monotonic() + 60.0
        while client.is_alive() and time.monotonic() < deadline:
            f.executor.spin_once(timeout_sec=0.02)
        stop.set()
        client.join(timeout=10)
        assert not client.is_alive()
        assert out['subprotocol'] == SUBPROTOCOL and out['ops'][0] == 'serverInfo'
        advertised = {c['topic']: c for c in out['channels'].values()}
        types = {('/' + t).replace('//', '/'): ty for t, ty in live_topics().items()}
        assert {t: c['schemaName'] for t, c in advertised.items()} == types
        assert {(c['encoding'], c['schemaEncoding']) for c in advertised.values()} == {
            ('cdr', 'ros2msg')}
        assert advertised['/markers']['schema'] == ros2msg_definition(types['/markers'])
        for topic in want:
            assert len(out.get(topic, ())) >= 3, (topic, {t: len(v) for t, v in out.items()
                                                          if t.startswith('/')})
        arrays = [deserialize_message(data, MarkerArray) for _, data in out['/markers']]
        assert all({m.header.frame_id for m in a.markers} == {'world'} for a in arrays)
        assert all(len(a.markers) == len(arrays[0].markers) for a in arrays)
        truths = [deserialize_message(data, PoseArray) for _, data in out['/ground_truth']]
        stamps = [t.header.stamp.sec * 10**9 + t.header.stamp.nanosec for t in truths]
        assert stamps == sorted(stamps) and stamps[-1] > stamps[0]        # the run moves on
        metrics = deserialize_message(out['/metrics'][-1][1], JointState)
        assert list(metrics.name[:2]) == ['e1', 'e2']
        assert live.forwarded['/ground_truth'] >= 3
    finally:
        live.destroy_node()
        markers.destroy_node()
