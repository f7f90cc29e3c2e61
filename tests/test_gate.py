"""The secure hub's gate (triflex_bringup/gate.py), in this process, with real TLS.

The gate serves a socket bound to ``127.0.0.2`` (the tests' stand-in for a public address;
:func:`gate.bound_sockets` refuses loopback for the real thing) and carries its members to
an echo server standing in for the hub on ``127.0.0.1`` at the same port.  The clients are
Python's ``ssl`` with the formation's certificates, none, and another CA's, and bare TCP;
each client socket is bound to a source address of its own on loopback (``127.0.0.3``,
...), so the per-address bound on pending handshakes can be seen.
"""

import asyncio
import json
import socket
import ssl
import time

import pytest

from triflex_bringup import certs, gate, rtps

pytestmark = pytest.mark.pure

GATE_ADDRESS = '127.0.0.2'
TIMEOUT = 0.5               # s, the handshake timeout of these gates
#: What a member sends: one frame of Fast DDS's TCP framing, a control message (logical
#: port 0), which the gate carries as it is whatever the member's roles.
HELLO = rtps.frame(b'hello, hub', 0)


@pytest.fixture(scope='module')
def pki(tmp_path_factory):
    """The formation's CA with host folders hub and member, another CA's host folder."""
    top = tmp_path_factory.mktemp('gate_pki')
    certs.make_ca(top / 'formation')
    certs.make_ca(top / 'other', 'another CA')
    return {'hub': certs.make_host(top / 'formation', 'hub', ['simulator']),
            'member': certs.make_host(top / 'formation', 'member', ['viewer']),
            'robot3': certs.make_host(top / 'formation', 'robot3', ['agent3']),
            'other': certs.make_host(top / 'other', 'intruder', ['agent1']),
            'ca': top / 'formation' / certs.CA_CERT}


def free_port():
    """A TCP port free on 127.0.0.1 and the gate's address now."""
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def tls_client(pki, port, folder, source, payload=None):
    """Connect from ``source`` with the certificate of ``folder`` (None: none), send
    ``payload`` (default :data:`HELLO`); what came back (bytes), or the exception's name, and
    the wall time (s)."""
    payload = HELLO if payload is None else payload
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    ctx.check_hostname = False
    ctx.load_verify_locations(str(pki['ca']))
    if folder is not None:
        ctx.load_cert_chain(str(folder / certs.CERT), str(folder / certs.KEY))
    t0 = time.monotonic()
    try:
        with socket.create_connection((GATE_ADDRESS, port), timeout=3,
                                      source_address=(source, 0)) as raw:
            with ctx.wrap_socket(raw) as tls:
                tls.sendall(payload)
                return tls.recv(65536), time.monotonic() - t0
    except (OSError, ssl.SSLError) as exc:
        return type(exc).__name__, time.monotonic() - t0


async def echo(reader, writer):
    """The stand-in hub: send back what comes."""
    while data := await reader.read(65536):
        writer.write(data)
        await writer.drain()
    writer.close()


class Running:
    """A gate serving on ``GATE_ADDRESS:port`` in this event loop, ``hub`` its echo hub
    (started later with ``hub=False``)."""

    def __init__(self, pki, hub=True, **options):
        self.port = free_port()
        self.lines = []
        self.gate = gate.Gate(gate.server_context(pki['hub']), self.port,
                              handshake_timeout=TIMEOUT, log=self.lines.append, **options)
        self.with_hub = hub

    async def __aenter__(self):
        self.hub = await asyncio.start_server(echo, '127.0.0.1', self.port) \
            if self.with_hub else None
        sock = socket.socket()
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((GATE_ADDRESS, self.port))
        self.stop = asyncio.Event()
        self.task = asyncio.create_task(self.gate.serve([sock], self.stop, report_period=0.2))
        await self.listening()
        return self

    async def listening(self):
        """Wait (at most 2 s) until the gate says it listens, if the hub is up."""
        for _ in range(40):
            if self.hub is None or any('listening on' in line for line in self.lines):
                return
            await asyncio.sleep(0.05)

    async def start_hub(self):
        self.hub = await asyncio.start_server(echo, '127.0.0.1', self.port)
        await self.listening()

    async def __aexit__(self, *exc):
        self.stop.set()
        await self.task
        if self.hub is not None:
            self.hub.close()


def in_thread(fn, *args):
    """Run a blocking client beside the event loop."""
    return asyncio.get_running_loop().run_in_executor(None, fn, *args)


def test_only_a_member_is_carried_to_the_hub_and_each_refusal_has_its_reason(pki):
    async def main():
        async with Running(pki) as run:
            member = await in_thread(tls_client, pki, run.port, pki['member'], '127.0.0.3')
            none = await in_thread(tls_client, pki, run.port, None, '127.0.0.3')
            other = await in_thread(tls_client, pki, run.port, pki['other'], '127.0.0.3')
            with socket.create_connection((GATE_ADDRESS, run.port)):
                pass                                        # a bare connect-and-close
            await asyncio.sleep(0.2)
            return run, member, none, other

    run, member, none, other = asyncio.run(main())
    assert member[0] == HELLO                            # through the gate and back
    assert none[0] != HELLO and other[0] != HELLO, (none, other)
    g = run.gate
    assert g.admitted == 1 and g.open == 0 and g.pending == 0
    assert g.refused == {'no certificate': 1, 'unknown CA': 1,
                         'closed during the handshake': 1}, g.refused
    assert any('admitted CN=member [viewer] from 127.0.0.3' in line
               for line in run.lines), run.lines
    assert 'in all: admitted 1, refused 3' in run.lines[-1], run.lines


def test_what_a_member_may_not_write_never_reaches_the_hub_and_is_reported_by_name(
        pki, tmp_path):
    from test_roles import BIND, PREFIX, SEDP_READER, USER_WRITER, announcement, message
    report = tmp_path / 'gate_report.json'
    cmd = message(announcement('rt/agent2/cmd_vel', USER_WRITER, sn=3))

    async def main():
        async with Running(pki, report_file=report) as run:
            robot3 = await in_thread(tls_client, pki, run.port, pki['robot3'], '127.0.0.3', cmd)
            await asyncio.sleep(0.1)
            during = json.loads(report.read_text())
            # the same participant's name on a second connection at once: closed
            twin = await in_thread(tls_client, pki, run.port, pki['robot3'], '127.0.0.4',
                                   message(announcement('rt/agent3/cmd_vel', USER_WRITER)))
            # another certificate under robot3's participant name, robot3 away: closed
            other = await in_thread(tls_client, pki, run.port, pki['member'], '127.0.0.6',
                                    message(announcement('rt/rosout', USER_WRITER)))
            bound = await in_thread(tls_client, pki, run.port, pki['robot3'], '127.0.0.7',
                                    rtps.frame(BIND, 0))
            stolen = await in_thread(tls_client, pki, run.port, pki['member'], '127.0.0.8',
                                     rtps.frame(BIND, 0))
            return run, robot3, during, twin, other, bound, stolen

    run, robot3, during, twin, other, bound, stolen = asyncio.run(main())
    # the hub (an echo here) got a GAP in place of the announcement
    assert robot3[0] == message(rtps.gap(SEDP_READER, rtps.SEDP_PUB_WRITER, 3)), robot3
    said = [line for line in run.lines if 'refused from' in line]
    assert said == ['[triflex] gate: refused from CN=robot3 [agent3] at 127.0.0.3: writer on '
                    'rt/agent2/cmd_vel (not its role); the hub never gets it'], run.lines
    assert during['refused'] == [{'who': 'CN=robot3 [agent3]', 'address': '127.0.0.3',
                                  'what': 'writer on rt/agent2/cmd_vel', 'count': 1}], during
    assert json.loads(report.read_text())['refused'] == during['refused']
    assert 'refused by role: 1 messages; CN=robot3 [agent3] at 127.0.0.3: writer on ' \
        'rt/agent2/cmd_vel 1' in run.lines[-1], run.lines[-1]
    # the first connection had closed: its name was free again for the second
    assert twin[0] == message(announcement('rt/agent3/cmd_vel', USER_WRITER)), twin
    assert not any(m.prefix == PREFIX for *_, m in run.gate._members.values())
    # the locator robot3 bound is its own for good too: another certificate binding it is
    # closed
    assert bound[0] == rtps.frame(BIND, 0) and stolen[0] in (b'', 'ConnectionResetError'), (
        bound, stolen)
    assert any('refused CN=member [viewer]: it binds the locator CN=robot3 [agent3] bound'
               in line for line in run.lines), run.lines
    # ... and for good the name of robot3's certificate, not of another
    assert other[0] in (b'', 'ConnectionResetError'), other
    assert any(f'refused CN=member [viewer]: its participant name (GUID prefix {PREFIX.hex()}) '
               "is CN=robot3 [agent3]'s" in line for line in run.lines), run.lines


def silent_member(pki, port, seconds):
    """A member that completes its handshake, then says nothing: when the gate closed it (s
    after the handshake; None if it did not within ``seconds``)."""
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    ctx.check_hostname = False
    ctx.load_verify_locations(str(pki['ca']))
    ctx.load_cert_chain(str(pki['robot3'] / certs.CERT), str(pki['robot3'] / certs.KEY))
    with socket.create_connection((GATE_ADDRESS, port), timeout=seconds,
                                  source_address=('127.0.0.5', 0)) as raw:
        with ctx.wrap_socket(raw) as tls:
            t0 = time.monotonic()
            try:
                tls.recv(1)             # b'' (or a reset) once the gate closes it
            except socket.timeout:
                return None
            except OSError:
                pass
            return time.monotonic() - t0


def test_a_member_silent_after_its_handshake_is_dropped_by_name(pki):
    async def main():
        async with Running(pki, silent_after=0.3) as run:
            closed = await in_thread(silent_member, pki, run.port, 3.0)
            speaks = await in_thread(tls_client, pki, run.port, pki['member'], '127.0.0.3')
            return run, closed, speaks

    run, closed, speaks = asyncio.run(main())
    assert closed is not None and 0.25 < closed < 1.5, closed
    assert speaks[0] == HELLO                     # a member that speaks at once is carried
    said = [line for line in run.lines if 'gate: dropped' in line]
    assert len(said) == 1 and 'dropped CN=robot3 [agent3] from 127.0.0.5:' in said[0] and \
        'nothing in 0.3 s after its handshake' in said[0], run.lines
    assert run.gate.silent == 1 and 'dropped silent 1' in run.lines[-1], run.lines[-1]


def test_silent_handshakers_time_out_are_bounded_and_hold_up_no_member(pki):
    async def main():
        async with Running(pki, max_pending=6, max_pending_per_address=4) as run:
            silent = [socket.create_connection((GATE_ADDRESS, run.port),
                                               source_address=('127.0.0.3', 0))
                      for _ in range(6)]
            await asyncio.sleep(0.1)
            member = await in_thread(tls_client, pki, run.port, pki['member'], '127.0.0.4')
            pending = run.gate.pending
            await asyncio.sleep(TIMEOUT + 0.3)
            for s in silent:
                s.close()
            return run, member, pending

    run, member, pending = asyncio.run(main())
    assert member[0] == HELLO and member[1] < TIMEOUT, member   # not behind the silent
    assert pending == 4                     # four of one address at once: two turned away
    assert run.gate.refused == {'too many handshakes': 2, 'handshake timeout': 4}, \
        run.gate.refused
    assert run.gate.pending == 0


def test_the_gate_listens_only_once_the_hub_does(pki):
    async def main():
        async with Running(pki, hub=False) as run:
            early = await in_thread(tls_client, pki, run.port, pki['member'], '127.0.0.3')
            await run.start_hub()
            late = await in_thread(tls_client, pki, run.port, pki['member'], '127.0.0.3')
            return early, late

    early, late = asyncio.run(main())
    assert early[0] == 'ConnectionRefusedError' and late[0] == HELLO, (early, late)


def test_what_the_gate_refuses_to_start_with(pki, tmp_path):
    with pytest.raises(ValueError, match='loopback'):
        gate.bound_sockets(['127.0.0.1'], 9350)
    with pytest.raises(ValueError, match='no address'):
        gate.bound_sockets([], 9350)
    with pytest.raises(ValueError, match='IPv4'):
        gate.bound_sockets(['robot1'], 9350)
    with pytest.raises(ValueError, match='TCP port'):
        gate.bound_sockets(['10.0.0.1'], 70000)
    with pytest.raises(OSError, match='cannot listen on 192.0.2.250:9350'):
        gate.bound_sockets(['192.0.2.250'], 9350)               # not this machine's
    with pytest.raises(ValueError, match='handshake timeout'):
        gate.Gate(gate.server_context(pki['hub']), 9350, handshake_timeout=0)
    with pytest.raises(FileNotFoundError):
        gate.server_context(tmp_path)
    assert all(not a.startswith('127.') for a in gate.public_addresses())


def test_the_hub_is_seen_listening_in_the_kernels_table(tmp_path):
    table = tmp_path / 'tcp'
    head = '  sl  local_address rem_address   st tx_queue rx_queue\n'
    # 127.0.0.1:9350 listening (0A), 10.0.0.1:9351 listening, 127.0.0.1:9352 established
    table.write_text(head + '   0: 0100007F:2486 00000000:0000 0A 0\n'
                            '   1: 0100000A:2487 00000000:0000 0A 0\n'
                            '   2: 0100007F:2488 0100007F:9999 01 0\n')
    assert gate.hub_listening(9350, table=str(table))
    assert not gate.hub_listening(9351, table=str(table))
    assert not gate.hub_listening(9352, table=str(table))
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        port = s.getsockname()[1]
        assert not gate.hub_listening(port)
        s.listen()
        assert gate.hub_listening(port)
