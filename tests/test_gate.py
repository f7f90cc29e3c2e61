"""The secure hub's gate (triflex_bringup/gate.py), in this process, with real TLS.

The gate serves a socket bound to ``127.0.0.2`` (the tests' stand-in for a public address;
:func:`gate.bound_sockets` refuses loopback for the real thing) and carries its members to
an echo server standing in for the hub on ``127.0.0.1`` at the same port.  The clients are
Python's ``ssl`` with the formation's certificates, none, and another CA's, and bare TCP;
each client socket is bound to a source address of its own on loopback (``127.0.0.3``,
...), so the per-address bound on pending handshakes can be seen.
"""

import asyncio
import socket
import ssl
import time

import pytest

from triflex_bringup import certs, gate

pytestmark = pytest.mark.pure

GATE_ADDRESS = '127.0.0.2'
TIMEOUT = 0.5               # s, the handshake timeout of these gates


@pytest.fixture(scope='module')
def pki(tmp_path_factory):
    """The formation's CA with host folders hub and member, another CA's host folder."""
    top = tmp_path_factory.mktemp('gate_pki')
    certs.make_ca(top / 'formation')
    certs.make_ca(top / 'other', 'another CA')
    return {'hub': certs.make_host(top / 'formation', 'hub'),
            'member': certs.make_host(top / 'formation', 'member'),
            'other': certs.make_host(top / 'other', 'intruder'),
            'ca': top / 'formation' / certs.CA_CERT}


def free_port():
    """A TCP port free on 127.0.0.1 and the gate's address now."""
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def tls_client(pki, port, folder, source, payload=b'hello'):
    """Connect from ``source`` with the certificate of ``folder`` (None: none), send
    ``payload``; what came back (bytes), or the exception's name, and the wall time (s)."""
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
                return tls.recv(100), time.monotonic() - t0
    except (OSError, ssl.SSLError) as exc:
        return type(exc).__name__, time.monotonic() - t0


async def echo(reader, writer):
    """The stand-in hub: send back what comes."""
    while data := await reader.read(100):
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
    assert member[0] == b'hello'                            # through the gate and back
    assert none[0] != b'hello' and other[0] != b'hello', (none, other)
    g = run.gate
    assert g.admitted == 1 and g.open == 0 and g.pending == 0
    assert g.refused == {'no certificate': 1, 'unknown CA': 1,
                         'closed during the handshake': 1}, g.refused
    assert any('admitted CN=member from 127.0.0.3' in line for line in run.lines), run.lines
    assert 'in all: admitted 1, refused 3' in run.lines[-1], run.lines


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
    assert member[0] == b'hello' and member[1] < TIMEOUT, member   # not behind the silent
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
    assert early[0] == 'ConnectionRefusedError' and late[0] == b'hello', (early, late)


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
