"""One certificate, one role: the roles' rules (triflex_bringup/roles.py), the certificates
that name them (certs.py) and the gate's judge of a member's RTPS (rtps.py), without a DDS
graph: the RTPS messages here are built by hand as RTPS 2.3 lays them out (9.4), the SEDP
announcement as Fast DDS writes it (PL_CDR_LE, the endpoint's GUID and topic name).  That
the judge reads Fast DDS's own traffic right is tests/test_secure.py's (namespace hosts).
"""

import struct

import pytest

from triflex_bringup import certs, roles, rtps

pytestmark = pytest.mark.pure

PREFIX = bytes.fromhex('010f0a0b0c0d0e0f10111213')
OTHER = bytes.fromhex('010f99999999999999999999')
USER_WRITER = bytes.fromhex('00000103')           # a user writer without key
SEDP_READER = bytes.fromhex('000003c7')
PORT = 7411                                       # a logical port: RTPS, not control


def test_each_formation_topic_has_its_owner_in_any_namespace():
    from triflex_ros.interface import topic_types
    expected = {'ground_truth': 'simulator', 'metrics': 'monitor', 'diagnostics': None,
                '/clock': 'simulator'}
    for i in range(1, 6):
        expected[f'agent{i}/range_bearing'] = 'simulator'
        expected[f'agent{i}/cmd_vel'] = f'agent{i}'
    assert set(expected) == set(topic_types(5))
    for topic, who in expected.items():
        for ns in ('', 'f1/', 'a/b/'):
            name = 'rt/' + (topic[1:] if topic.startswith('/') else ns + topic)
            assert roles.owner(name) == who, name
    # open: the ROS graph's own topics, a relay's output, look-alikes that are no agent's
    for name in ('rt/rosout', 'rt/parameter_events', 'ros_discovery_info', 'rt/cmd_vel',
                 'rt/base_cmd_vel', 'rt/agent01/cmd_vel', 'rt/agent0/cmd_vel',
                 'rt/robot2/cmd_vel', 'rt/agent2/cmd_vel_other', ''):
        assert roles.owner(name) is None, name


def test_a_change_to_a_formation_node_is_the_operators_and_its_reply_the_nodes_own():
    assert roles.owner('rq/simulator/set_parametersRequest') == 'operator'
    assert roles.owner('rq/f1/agent2/set_parameters_atomicallyRequest') == 'operator'
    assert roles.owner('rq/monitor/any_serviceRequest') == 'operator'
    for read in roles.READ_ONLY_SERVICES:
        assert roles.owner(f'rq/simulator/{read}Request') is None
    assert roles.owner('rr/simulator/get_parametersReply') == 'simulator'
    assert roles.owner('rr/relay2/set_parametersReply') == 'agent2'
    assert roles.owner('rr/recorder/list_parametersReply') == 'monitor'
    # not a formation node's: a ros2 CLI node's, a user's
    assert roles.owner('rq/_ros2cli_123/set_parametersRequest') is None
    assert roles.owner('rr/my_node/set_parametersReply') is None
    assert roles.may_write({'agent2'}, 'rt/agent2/cmd_vel')
    assert not roles.may_write({'agent3'}, 'rt/agent2/cmd_vel')
    assert not roles.may_write(set(), 'rq/simulator/set_parametersRequest')
    assert roles.may_write({'viewer'}, 'rt/rosout')


def test_roles_are_checked_and_a_certificate_names_them(tmp_path):
    assert roles.check_roles(['simulator', 'monitor', 'simulator']) == ('simulator', 'monitor')
    for bad in (['agent0'], ['agent'], ['relay2'], ['admin'], []):
        with pytest.raises(ValueError):
            roles.check_roles(bad)
    certs.make_ca(tmp_path)
    laptop = certs.make_host(tmp_path, 'laptop', ['simulator', 'monitor'])
    robot3 = certs.make_host(tmp_path, 'robot3', 'agent3')
    assert certs.roles_of(laptop) == {'simulator', 'monitor'}
    assert certs.roles_of(robot3) == {'agent3'}
    assert certs.check_host(robot3) == []
    with pytest.raises(ValueError, match="no role 'pilot'"):
        certs.make_host(tmp_path, 'pilot', ['pilot'])
    assert certs.node_role_problem(robot3, 'agent3') is None
    assert certs.node_role_problem(robot3, 'relay3') is None
    assert certs.node_role_problem(laptop, 'monitor') is None
    said = certs.node_role_problem(robot3, 'agent2')
    assert 'names the roles agent3, not agent2' in said and 'host CA_DIR NAME agent2' in said
    old = certs.self_signed(tmp_path / 'old')            # a certificate without roles
    assert 'names no role' in certs.node_role_problem(old, 'simulator')


def test_certs_sh_host_needs_a_role(tmp_path):
    assert certs.main(['ca', str(tmp_path)]) == 0
    with pytest.raises(SystemExit):
        certs.main(['host', str(tmp_path), 'robot1'])
    assert certs.main(['host', str(tmp_path), 'robot1', 'agent1']) == 0
    assert certs.roles_of(tmp_path / 'robot1') == {'agent1'}


# -- RTPS by hand -------------------------------------------------------------------------

def cdr_string(text):
    raw = text.encode() + b'\0'
    return struct.pack('<I', len(raw)) + raw + b'\0' * (-len(raw) % 4)


def plist(params):
    return b''.join(struct.pack('<HH', pid, len(v)) + v for pid, v in params) + \
        struct.pack('<HH', rtps.PID_SENTINEL, 0)


def data(writer, sn, payload=b'\x00\x01\x00\x00', inline=None, reader=b'\0\0\0\0'):
    """A DATA submessage (little-endian) of ``writer``'s sample ``sn``."""
    flags = 0x01 | (0x04 if payload is not None else 0) | (0x02 if inline else 0)
    sn_bytes = struct.pack('<iI', sn >> 32, sn & 0xffffffff)
    body = struct.pack('<HH', 0, 16) + reader + writer + sn_bytes
    body += plist(inline) if inline else b''
    body += payload or b''
    return struct.pack('<BBH', rtps.DATA, flags, len(body)) + body


def announcement(topic, entity, sn=1, prefix=PREFIX):
    """The SEDP DATA(w) of a writer ``prefix + entity`` on DDS topic ``topic``."""
    payload = b'\x00\x03\x00\x00' + plist([(rtps.PID_ENDPOINT_GUID, prefix + entity),
                                           (rtps.PID_TOPIC_NAME, cdr_string(topic))])
    return data(rtps.SEDP_PUB_WRITER, sn, payload, reader=SEDP_READER)


def message(*subs, prefix=PREFIX):
    body = b'RTPS\x02\x03\x01\x0f' + prefix + b''.join(subs)
    return rtps.frame(body, PORT)


def info_ts():
    return struct.pack('<BBH', rtps.INFO_TS, 0x01, 8) + b'\x01\x00\x00\x00\x02\x00\x00\x00'


def test_frames_are_cut_from_a_stream_in_any_pieces():
    frames = [message(info_ts()), rtps.frame(b'control', 0), message(data(USER_WRITER, 3))]
    stream = b''.join(frames)
    cutter = rtps.Frames()
    got = []
    for i in range(0, len(stream), 5):
        got += cutter.feed(stream[i:i + 5])
    assert got == frames
    assert rtps.checksum(frames[0][rtps.HEADER:]) == \
        struct.unpack('<I', frames[0][8:12])[0] == sum(frames[0][rtps.HEADER:])
    with pytest.raises(rtps.FrameError, match='not a Fast DDS TCP frame'):
        rtps.Frames().feed(b'GET / HTTP/1.1\r\n\r\n')
    with pytest.raises(rtps.FrameError, match='a TCP frame of 3 bytes'):
        rtps.Frames().feed(b'RTCP' + struct.pack('<IIH', 3, 0, 0))


def test_a_writer_of_its_role_passes_unchanged_and_its_samples_follow():
    judge = rtps.MemberFilter({'agent2'})
    for f in (rtps.frame(b'bind me', 0),
              message(info_ts(), announcement('rt/agent2/cmd_vel', USER_WRITER)),
              message(info_ts(), data(USER_WRITER, 1)),
              message(announcement('rt/rosout', bytes.fromhex('00000203'), sn=2))):
        assert judge.judge(f) == (f, [])
    assert judge.prefix == PREFIX and not judge.refused and judge.unannounced == 0


def test_a_writer_not_of_its_role_becomes_a_gap_and_its_samples_are_dropped():
    judge = rtps.MemberFilter({'agent3'})
    mine = bytes.fromhex('00000303')
    sn = (1 << 32) + 7
    f = message(info_ts(), announcement('rt/agent2/cmd_vel', USER_WRITER, sn=sn),
                announcement('rt/agent3/cmd_vel', mine, sn=sn + 1))
    out, new = judge.judge(f)
    assert new == ['writer on rt/agent2/cmd_vel']
    # the first announcement is now a GAP for its sequence number; the second is as it was
    gap = rtps.gap(SEDP_READER, rtps.SEDP_PUB_WRITER, sn)
    body = b'RTPS\x02\x03\x01\x0f' + PREFIX + info_ts() + gap + \
        announcement('rt/agent3/cmd_vel', mine, sn=sn + 1)
    assert out == rtps.frame(body, PORT)
    assert struct.unpack_from('<BBHxxxx4siIiII', gap) == (
        rtps.GAP, 1, 28, rtps.SEDP_PUB_WRITER, 1, 7, 1, 8, 0)
    # its samples and heartbeats are dropped, and counted under the same refusal
    assert judge.judge(message(info_ts(), data(USER_WRITER, 1))) == (None, [])
    heartbeat = struct.pack('<BBH', rtps.HEARTBEAT, 1, 28) + b'\0' * 4 + USER_WRITER + \
        struct.pack('<iIiIi', 0, 1, 0, 1, 1)
    kept, new = judge.judge(message(heartbeat, data(mine, 1)))
    assert new == [] and kept == message(data(mine, 1))
    # announced again (a resend): the same GAP again, the refusal known already
    out, new = judge.judge(message(announcement('rt/agent2/cmd_vel', USER_WRITER, sn=sn)))
    assert new == [] and gap in out
    assert judge.refused == {'writer on rt/agent2/cmd_vel': 4}


def test_a_request_for_a_change_is_the_operators_a_read_is_anyones():
    viewer = rtps.MemberFilter({'viewer'})
    change = message(announcement('rq/simulator/set_parametersRequest', USER_WRITER))
    read = message(announcement('rq/simulator/get_parametersRequest', bytes.fromhex(
        '00000403'), sn=2))
    assert viewer.judge(change)[1] == ['writer on rq/simulator/set_parametersRequest']
    assert viewer.judge(read) == (read, [])
    operator = rtps.MemberFilter({'operator'})
    assert operator.judge(change) == (change, [])


def test_no_member_speaks_for_another_participant():
    judge = rtps.MemberFilter({'agent2'})
    assert judge.judge(message(info_ts()))[0] is not None            # PREFIX is its name
    said = 'speaks for another participant'
    # a message under another name, an INFO_SRC to another, an announcement of another's
    assert judge.judge(message(info_ts(), prefix=OTHER)) == (None, [said])
    info_src = struct.pack('<BBH', rtps.INFO_SRC, 1, 20) + b'\0' * 4 + b'\x02\x03\x01\x0f' \
        + OTHER
    assert judge.judge(message(info_src, data(USER_WRITER, 1)))[0] is None
    out, _ = judge.judge(message(announcement('rt/agent2/cmd_vel', USER_WRITER,
                                              prefix=OTHER)))
    assert rtps.gap(SEDP_READER, rtps.SEDP_PUB_WRITER, 1) in out
    # a disposal by key of another's reader (it would cut agent 2 off its measurements)
    key = [(rtps.PID_KEY_HASH, OTHER + bytes.fromhex('00000104'))]
    out, _ = judge.judge(message(data(rtps.SEDP_SUB_WRITER, 5, payload=None, inline=key)))
    assert rtps.gap(b'\0' * 4, rtps.SEDP_SUB_WRITER, 5) in out
    own = [(rtps.PID_KEY_HASH, PREFIX + bytes.fromhex('00000104'))]
    f = message(data(rtps.SEDP_SUB_WRITER, 6, payload=None, inline=own))
    assert judge.judge(f) == (f, [])
    assert judge.refused == {said: 4}


def test_no_discovery_sample_goes_round_the_checks():
    """Fast DDS's SPDP reader takes samples from writers it does not know: a participant's
    announcement sent as another discovery writer's, or from a made-up built-in writer, or
    naming another participant's GUID anywhere, does not reach it."""
    judge = rtps.MemberFilter({'agent2'})
    spdp_reader = rtps.DISCOVERY[rtps.SPDP_WRITER]
    fake = b'\x00\x03\x00\x00' + plist([(rtps.PID_PARTICIPANT_GUID, OTHER + b'\0\0\x01\xc1'),
                                        (rtps.PID_ENDPOINT_GUID, PREFIX + USER_WRITER)])
    out, new = judge.judge(message(data(rtps.SEDP_PUB_WRITER, 4, fake, reader=spdp_reader)))
    assert new == ['a discovery sample for another reader']
    assert out == message(rtps.gap(spdp_reader, rtps.SEDP_PUB_WRITER, 4))
    out, new = judge.judge(message(data(rtps.SEDP_PUB_WRITER, 5, fake, reader=SEDP_READER)))
    assert new == ['speaks for another participant'] and rtps.gap(
        SEDP_READER, rtps.SEDP_PUB_WRITER, 5) in out
    made_up = bytes.fromhex('004000c2')
    assert judge.judge(message(data(made_up, 1, fake, reader=spdp_reader))) == (
        None, ['a built-in writer no participant has'])
    own = b'\x00\x03\x00\x00' + plist([(rtps.PID_PARTICIPANT_GUID, PREFIX + b'\0\0\x01\xc1')])
    f = message(data(rtps.SPDP_WRITER, 1, own, reader=spdp_reader))
    assert judge.judge(f) == (f, [])
    # the type lookup service's writers are a participant's too
    f = message(data(bytes.fromhex('000300c3'), 1))
    assert judge.judge(f) == (f, [])


def raw_announcement(*params, sn=1, oti=16, flags=0x05):
    """A DATA(w) of USER_WRITER, its parameter list as given (``(pid, bytes)``, each value
    padded to 4 bytes), the offset to its inline QoS and its flags as given."""
    padded = [(pid, v + b'\0' * (-len(v) % 4)) for pid, v in params]
    listed = b''.join(struct.pack('<HH', pid, len(v)) + v for pid, v in padded)
    payload = b'\x00\x03\x00\x00' + listed + struct.pack('<HH', 1, 0)
    body = struct.pack('<HH', 0, oti) + SEDP_READER + rtps.SEDP_PUB_WRITER + \
        struct.pack('<iI', 0, sn) + bytes(max(0, oti - 16)) + payload
    return struct.pack('<BBH', rtps.DATA, flags, len(body)) + body


def test_a_sample_is_read_as_fast_dds_reads_it_or_refused():
    """Where Fast DDS 2.14 reads a discovery sample otherwise than a first reading would
    (found by a review against its code), the judge reads it as Fast DDS does or refuses it:
    a topic name with a NUL inside or a short length (Fast DDS reads to the first NUL), a
    parameter twice (Fast DDS keeps the last) or with a flag bit, parameters and
    submessages 4-aligned, the inline QoS at its place, a key payload."""
    guid = (rtps.PID_ENDPOINT_GUID, PREFIX + USER_WRITER)
    cmd = b'rt/agent2/cmd_vel'
    cases = {
        'NUL inside': [guid, (rtps.PID_TOPIC_NAME, struct.pack('<I', 20) + cmd + b'\0x\0\0')],
        'short length': [guid, (rtps.PID_TOPIC_NAME, struct.pack('<I', 4) + cmd + b'\0\0\0')],
        'twice': [guid, (rtps.PID_TOPIC_NAME, cdr_string('rt/agent3/cmd_vel')),
                  (rtps.PID_TOPIC_NAME, cdr_string('rt/agent2/cmd_vel'))],
        'flag bit': [guid, (0x4005, cdr_string('rt/agent3/cmd_vel')),
                     (rtps.PID_TOPIC_NAME, cdr_string('rt/agent2/cmd_vel'))],
    }
    for name, params in cases.items():
        judge = rtps.MemberFilter({'agent3'})
        out, new = judge.judge(message(raw_announcement(*params)))
        assert out == message(rtps.gap(SEDP_READER, rtps.SEDP_PUB_WRITER, 1)), (name, new)
        assert judge.judge(message(data(USER_WRITER, 1)))[0] is None, name
    # a parameter whose length is not a multiple of 4: the next starts 4-aligned
    judge = rtps.MemberFilter({'agent3'})
    vendor = struct.pack('<HH', 0x8001, 1) + b'\x00\x00\x00\x00'
    topic = (rtps.PID_TOPIC_NAME, cdr_string('rt/agent2/cmd_vel'))
    payload = b'\x00\x03\x00\x00' + vendor + plist([guid, topic])
    out, new = judge.judge(message(data(rtps.SEDP_PUB_WRITER, 1, payload, reader=SEDP_READER)))
    assert new == ['writer on rt/agent2/cmd_vel'], new
    # a PAD of length 1: the next submessage starts 4 bytes on, as Fast DDS reads it
    judge = rtps.MemberFilter({'agent3'})
    pad = struct.pack('<BBH', rtps.PAD, 1, 1) + b'\0\0\0\0'
    out, new = judge.judge(message(pad, announcement('rt/agent2/cmd_vel', USER_WRITER)))
    assert new == ['writer on rt/agent2/cmd_vel'], new
    # a vendor's own parameter (Fast DDS's product version, 0x8007) is no type name
    judge = rtps.MemberFilter({'agent3'})
    f = message(raw_announcement(guid, (0x8007, b'\x02\x0e\x05\x00'),
                                 (rtps.PID_TOPIC_NAME, cdr_string('rt/agent3/cmd_vel'))))
    assert judge.judge(f) == (f, [])
    # the inline QoS elsewhere than Fast DDS puts it, a key payload (K flag)
    for raw in (raw_announcement(guid, (rtps.PID_TOPIC_NAME, cdr_string('rt/agent3/cmd_vel')),
                                 oti=20),
                raw_announcement(guid, (rtps.PID_TOPIC_NAME, cdr_string('rt/agent3/cmd_vel')),
                                 flags=0x09)):
        judge = rtps.MemberFilter({'agent3'})
        assert judge.judge(message(raw))[1][0] in ('a discovery sample with its inline QoS out '
                                                   'of place', 'a discovery sample as a key')
    # a key hash in the data naming another participant (Fast DDS takes it for the GUID)
    judge = rtps.MemberFilter({'agent3'})
    out, new = judge.judge(message(raw_announcement(
        (rtps.PID_ENDPOINT_GUID, PREFIX + USER_WRITER),
        (rtps.PID_TOPIC_NAME, cdr_string('rt/agent3/cmd_vel')),
        (rtps.PID_KEY_HASH, OTHER + USER_WRITER))))
    assert new == ['speaks for another participant'], new


#: A bind request as Fast DDS 2.14.5 sent it (a member at 10.231.13.2, captured behind the
#: gate in tests/test_secure.py's set-up): the control header, then the locator it binds.
BIND = bytes.fromhex('d10e36000000000000000000000000000100200000000001000001'
                     '00010f04000000c1bb00000000000000000000000000000ae70d02')


def test_a_bind_request_names_its_locator_and_one_taken_closes_the_connection():
    assert rtps.bind_locator(BIND) == (4, 0xbbc1, bytes(12) + bytes([10, 231, 13, 2]))
    taken = {}

    def bind(locator, who):
        return taken.setdefault(locator, who) is not who and 'locator of CN=robot2' or None
    first = rtps.MemberFilter({'agent2'}, bind=bind)
    second = rtps.MemberFilter({'agent3'}, bind=bind)
    f = rtps.frame(BIND, 0)
    assert first.judge(f) == (f, [])
    assert first.judge(f) == (f, [])                  # the same member again: its own
    with pytest.raises(rtps.FrameError, match='locator of CN=robot2'):
        second.judge(f)
    with pytest.raises(rtps.FrameError, match='without its locator'):
        second.judge(rtps.frame(BIND[:40], 0))


def test_a_name_another_connection_has_closes_the_connection():
    taken = {}

    def claim(prefix, who):
        if prefix in taken:
            return 'GUID prefix of CN=robot2'
        taken[prefix] = who
        return None
    first, second = rtps.MemberFilter({'agent2'}, claim), rtps.MemberFilter({'agent3'}, claim)
    assert first.judge(message(info_ts()))[0] is not None
    with pytest.raises(rtps.FrameError, match='GUID prefix of CN=robot2'):
        second.judge(message(info_ts()))


def test_malformed_or_unannounced_is_dropped_and_counted():
    judge = rtps.MemberFilter({'agent2'})
    assert judge.judge(message(data(USER_WRITER, 1))) == (None, [])  # before its DATA(w)
    assert judge.unannounced == 1
    short = message(struct.pack('<BBH', rtps.DATA, 1, 400) + b'\0' * 20)
    assert judge.judge(short) == (None, ['malformed RTPS message'])
    assert judge.judge(rtps.frame(b'XXXX' + b'\0' * 16, PORT)) == (None, ['not an RTPS message'])
    no_sentinel = data(rtps.SEDP_PUB_WRITER, 2, b'\x00\x03\x00\x00' + struct.pack(
        '<HH', rtps.PID_TOPIC_NAME, 8) + cdr_string('abc'))
    assert judge.judge(message(no_sentinel)) == (None, [])
    assert judge.refused == {'malformed RTPS message': 2, 'not an RTPS message': 1}
