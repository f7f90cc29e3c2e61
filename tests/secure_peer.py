"""Helpers of tests/test_secure.py, run inside a namespace host.

``python tests/secure_peer.py peer SECONDS PUBLISH [EXPECT,...]`` is a ROS
node (``stranger`` or ``member``, from ``PEER_NAME``) on this process's
environment (its Fast DDS profile decides how it tries to join).  For SECONDS
wall seconds (sooner once it saw every topic of EXPECT) it subscribes to
``agent1/range_bearing`` and, if PUBLISH is 1, sends every 20 ms a
``cmd_vel`` of 5 m/s to each of the three agents; it prints (JSON) the topics
and the nodes it saw, the measurements it received and the commands it sent.

``python tests/secure_peer.py act SECONDS ANSWER`` is a ROS node (``PEER_NAME``) that tries
what a member may or may not do, in this order: if ANSWER is 1 it answers each of agent 2's
measurements as agent 2 does, a ``cmd_vel`` of 5 m/s stamped with the measurement's stamp
(in lockstep, an answer the simulator took would change the run); it asks the simulator to
set ``waiting_report`` (a change of state: the operator's), then asks it for ``mode`` (a
read, open to every member: its answer shows that what came after a refusal still
arrives).  For SECONDS wall seconds at most (sooner once it answered 50, the read was
answered, and the change was answered or not 3 s after the read); prints (JSON) what
each request got and how many measurements it answered.

``python tests/secure_peer.py handshake ADDRESS PORT [HOSTDIR]`` makes one TLS
handshake with the hub at ADDRESS:PORT with Python's own ssl module, with the
key and certificate of HOSTDIR (none if omitted), trusting no one (the server
is not verified: a stranger need not know the CA); prints (JSON) whether the
server took it and what it said.

``python tests/secure_peer.py churn ADDRESS PORT RATE ON OFF KIND,... [HOSTDIR]`` is a
stranger's churn, one cycle per KIND: RATE connections per wall second for ON seconds, then
none for OFF seconds.  Each connection is closed at once (``tcp``: connect and close;
``tls``: a TLS handshake, with HOSTDIR's certificate every other time and none otherwise,
then close), each given up after 0.8 of the period so the pace holds.  It prints (JSON)
each cycle's kind, its monotonic on and off windows (s), what its connections got and when
each began.

``python tests/secure_peer.py arrivals SECONDS`` is a ROS node (``PEER_NAME``) that takes
``/ground_truth`` (raw, as the monitor's QoS) for SECONDS wall seconds, or until SIGINT,
and prints (JSON) the monotonic time (s) each sample arrived.

``python tests/secure_peer.py sniff SECONDS ADDRESS,...`` counts, with a packet
socket in this namespace (root), the IPv4 frames between two of the given
addresses that arrive on any interface: TCP and UDP frames, and those that
carry a formation topic name in plain text (``range_bearing``, ``cmd_vel``,
``ground_truth``, ``rt/agent``); prints them (JSON) after SECONDS, or at
SIGINT.
"""

import json
import signal
import socket
import ssl
import struct
import sys
import time

ETH_P_ALL, ETH_P_IP = 0x0003, 0x0800
PACKET_OUTGOING = 4
PLAIN = (b'range_bearing', b'cmd_vel', b'ground_truth', b'rt/agent')


def peer(seconds, publish, expect=()):
    """See the module's text."""
    import os
    import rclpy
    from geometry_msgs.msg import TwistStamped
    from sensor_msgs.msg import JointState

    rclpy.init(args=[])
    node = rclpy.create_node(os.environ.get('PEER_NAME', 'stranger'), enable_rosout=False,
                             start_parameter_services=False)
    got = []
    node.create_subscription(JointState, 'agent1/range_bearing', got.append, 10)
    sent = [0]
    if publish:
        pubs = [node.create_publisher(TwistStamped, f'agent{i}/cmd_vel', 10) for i in (1, 2, 3)]

        def push():
            for i, pub in enumerate(pubs, start=1):
                msg = TwistStamped()
                msg.header.frame_id = f'agent{i}'
                msg.header.stamp = node.get_clock().now().to_msg()
                msg.twist.linear.x = 5.0
                pub.publish(msg)
                sent[0] += 1
        node.create_timer(0.02, push)
    mine = {'/parameter_events', '/rosout', '/agent1/range_bearing',
            '/agent1/cmd_vel', '/agent2/cmd_vel', '/agent3/cmd_vel'}
    topics, nodes = set(), set()
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
        for name, _types in node.get_topic_names_and_types():
            topics.add(name)
        nodes.update(n for n, _ in node.get_node_names_and_namespaces())
        if expect and set(expect) <= topics and got:
            break
    nodes.discard(node.get_name())
    out = {'topics': sorted(topics), 'foreign': sorted(topics - mine), 'nodes': sorted(nodes),
           'received': len(got), 'sent': sent[0],
           'range_bearing_publishers': node.count_publishers('agent1/range_bearing'),
           'cmd_vel_subscribers': node.count_subscribers('agent1/cmd_vel')}
    # Said before the teardown: Fast DDS 2.14's TCP transport once aborted a stranger
    # ("local_endpoint: Bad file descriptor"; tests/test_secure.py, TEARDOWN_ABORT).
    print(json.dumps(out), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return None


def act(seconds, answer):
    """See the module's text."""
    import os
    import rclpy
    from geometry_msgs.msg import TwistStamped
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import GetParameters, SetParameters
    from sensor_msgs.msg import JointState
    from triflex_ros.interface import LINK_QOS, SENSOR_LINK_QOS

    rclpy.init(args=[])
    node = rclpy.create_node(os.environ.get('PEER_NAME', 'actor'), enable_rosout=False,
                             start_parameter_services=False)
    answered = [0]
    if answer:
        pub = node.create_publisher(TwistStamped, 'agent2/cmd_vel', LINK_QOS)

        def reply(msg):
            cmd = TwistStamped()
            cmd.header.stamp, cmd.header.frame_id = msg.header.stamp, 'agent2'
            cmd.twist.linear.x = 5.0
            pub.publish(cmd)
            answered[0] += 1
        # best effort: it takes lockstep's reliable measurements and free mode's alike
        node.create_subscription(JointState, 'agent2/range_bearing', reply, SENSOR_LINK_QOS)
    setter = node.create_client(SetParameters, '/simulator/set_parameters')
    getter = node.create_client(GetParameters, '/simulator/get_parameters')
    value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=5.0)
    asks = {'set': (setter, SetParameters.Request(
        parameters=[Parameter(name='waiting_report', value=value)])),
        'get': (getter, GetParameters.Request(names=['mode']))}
    got, futures = {}, {}
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
        for what, (client, request) in asks.items():
            if what not in futures and client.service_is_ready():
                futures[what] = client.call_async(request)
        for what, future in futures.items():
            if what not in got and future.done():
                got[what] = _said(what, future.result())
                got.setdefault('at', {})[what] = time.monotonic()
        # a set still unanswered 3 s after the get, asked after it, is not coming
        settled = 'set' in got or time.monotonic() > got.get('at', {}).get('get', 1e18) + 3
        if 'get' in got and settled and (answered[0] >= 50 or not answer):
            break
    got.pop('at', None)
    for what in asks:
        got.setdefault(what, 'asked, no answer' if what in futures else 'no service')
    print(json.dumps({'answered': answered[0], **got}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return None


def _said(what, result):
    """A service's answer as a few words: a get's value, a set's verdict and reason."""
    if what == 'get':
        return [v.string_value for v in result.values]
    return [{'successful': r.successful, 'reason': r.reason} for r in result.results]


def handshake(address, port, hostdir=None):
    """See the module's text."""
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    ctx.check_hostname = False
    ctx.verify_mode = ssl.CERT_NONE
    if hostdir:
        ctx.load_cert_chain(f'{hostdir}/cert.pem', f'{hostdir}/key.pem')
    try:
        with socket.create_connection((address, int(port)), timeout=5) as raw:
            with ctx.wrap_socket(raw) as tls:
                # TLS 1.3: the server judges the client certificate after the
                # client's Finished; its verdict arrives with the first read
                tls.settimeout(1.0)
                try:
                    data = tls.recv(1)
                    said = 'closed' if data == b'' else 'data'
                except socket.timeout:
                    said = 'open'
                return {'accepted': said != 'closed', 'said': said, 'version': tls.version()}
    except (ssl.SSLError, OSError) as exc:
        return {'accepted': False, 'said': f'{type(exc).__name__}: {exc}'}


def churn(address, port, rate, on, off, kinds, hostdir=None):
    """See the module's text."""
    kinds = kinds.split(',')
    if not set(kinds) <= {'tcp', 'tls'} or not float(rate) > 0:
        raise ValueError(f'churn takes tcp or tls and a positive rate, not {kinds} {rate}')
    cycles = []
    for kind in kinds:
        t0 = time.monotonic()
        said, at = _churn_for(address, int(port), float(rate), float(on), kind, hostdir)
        t1 = max(time.monotonic(), t0 + float(on))
        time.sleep(float(off))
        cycles.append({'kind': kind, 'on': [t0, t1], 'off': [t1, time.monotonic()],
                       'attempts': sum(said.values()), 'said': said, 'at': at})
    return {'cycles': cycles}


def _churn_for(address, port, rate, seconds, kind, hostdir):
    """Connect and close ``rate`` times a second for ``seconds``; the outcomes, counted,
    and when each connection began (monotonic s)."""
    said, at = {}, []
    period, t0, n = 1.0 / rate, time.monotonic(), 0
    while n * period < seconds:
        time.sleep(max(0.0, t0 + n * period - time.monotonic()))
        at.append(round(time.monotonic(), 5))
        what = _connect_and_close(address, port, kind, hostdir if n % 2 else None,
                                  0.8 * period)
        said[what] = said.get(what, 0) + 1
        n += 1
    time.sleep(max(0.0, t0 + seconds - time.monotonic()))
    return said, at


def _connect_and_close(address, port, kind, hostdir, timeout):
    """One connection of :func:`churn`, given up after ``timeout`` s (the pace is kept);
    what it got, in a word."""
    try:
        with socket.create_connection((address, port), timeout=timeout) as raw:
            if kind == 'tcp':
                return 'connected'
            ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
            ctx.check_hostname = False
            ctx.verify_mode = ssl.CERT_NONE
            if hostdir:
                ctx.load_cert_chain(f'{hostdir}/cert.pem', f'{hostdir}/key.pem')
            with ctx.wrap_socket(raw):
                return 'handshake'       # TLS 1.3: the server judges the certificate after
    except (ssl.SSLError, OSError) as exc:
        return type(exc).__name__


def arrivals(seconds):
    """See the module's text."""
    import os
    import rclpy
    from geometry_msgs.msg import PoseArray
    from triflex_ros.interface import GROUND_TRUTH, TRUTH_QOS

    rclpy.init(args=[])
    node = rclpy.create_node(os.environ.get('PEER_NAME', 'probe'), enable_rosout=False,
                             start_parameter_services=False)
    times = []
    node.create_subscription(PoseArray, GROUND_TRUTH, lambda _m: times.append(time.monotonic()),
                             TRUTH_QOS, raw=True)
    stop = []
    signal.signal(signal.SIGINT, lambda _signum, _frame: stop.append(True))
    deadline = time.monotonic() + seconds
    while not stop and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    print(json.dumps({'t': [round(t, 5) for t in times]}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return None


def sniff(seconds, addresses):
    """See the module's text."""
    wanted = {socket.inet_aton(a) for a in addresses}
    sock = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(ETH_P_ALL))
    sock.settimeout(0.1)
    counts = {'tcp': 0, 'udp': 0, 'plain': 0, 'bytes': 0, 'samples': []}
    deadline = time.monotonic() + seconds
    stop = []       # SIGINT: the end, sooner (a flag: an exception could land mid-frame)
    signal.signal(signal.SIGINT, lambda _signum, _frame: stop.append(True))
    while not stop and time.monotonic() < deadline:
        try:
            frame, (_ifname, _proto, pkttype, *_rest) = sock.recvfrom(65536)
        except socket.timeout:
            continue
        if pkttype == PACKET_OUTGOING or len(frame) < 34:
            continue                        # each frame once: where it arrives
        if struct.unpack_from('!H', frame, 12)[0] != ETH_P_IP:
            continue
        ip = frame[14:]
        if ip[12:16] not in wanted or ip[16:20] not in wanted:
            continue
        counts['bytes'] += len(ip)
        if ip[9] == 6:
            counts['tcp'] += 1
        elif ip[9] == 17:
            counts['udp'] += 1
        if any(p in ip for p in PLAIN):
            counts['plain'] += 1
            if len(counts['samples']) < 3:
                counts['samples'].append(ip[:120].hex())
    sock.close()
    return counts


if __name__ == '__main__':
    mode, args = (sys.argv[1], sys.argv[2:]) if len(sys.argv) > 1 else ('', [])
    if mode == 'peer' and len(args) in (2, 3):
        expect = args[2].split(',') if len(args) == 3 and args[2] else ()
        result = peer(float(args[0]), args[1] == '1', expect)
    elif mode == 'act' and len(args) == 2:
        result = act(float(args[0]), args[1] == '1')
    elif mode == 'handshake' and len(args) in (2, 3):
        result = handshake(*args)
    elif mode == 'sniff' and len(args) == 2:
        result = sniff(float(args[0]), args[1].split(','))
    elif mode == 'churn' and len(args) in (6, 7):
        result = churn(*args)
    elif mode == 'arrivals' and len(args) == 1:
        result = arrivals(float(args[0]))
    else:
        sys.exit('usage: python tests/secure_peer.py peer SECONDS 0|1 [EXPECT,...] | '
                 'act SECONDS 0|1 | '
                 'handshake ADDRESS PORT [HOSTDIR] | sniff SECONDS ADDRESS,... | '
                 'churn ADDRESS PORT RATE ON OFF KIND,... [HOSTDIR] | arrivals SECONDS')
    if result is not None:
        print(json.dumps(result), flush=True)
