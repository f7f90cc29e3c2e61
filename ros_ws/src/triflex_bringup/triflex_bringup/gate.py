"""The gate of a secure hub: mutual TLS in front of the simulator's Fast DDS participant.

With ``--network secure`` (docs/security.md) the simulator is the hub every other node
connects to.  Fast DDS 2.14's own TLS acceptor sleeps 200 ms on its one I/O thread after
every connection that closes or fails its handshake, and every TLS send of the hub waits
for that thread: ten bare connect-and-close per second from anyone who can reach the port
stop the formation.  So the hub's participant listens on ``127.0.0.1:PORT`` in plain TCP
(triflex_bringup/certs.py writes that profile), and this gate owns ``ADDRESS:PORT`` for each
public IPv4 address of the machine:

* each connection gets its own asyncio task; its TLS handshake (TLS 1.2 or newer, the
  server certificate the hub host's, a client certificate signed by the formation's CA
  required) must end within :data:`HANDSHAKE_TIMEOUT` seconds;
* at most :data:`MAX_PENDING` handshakes are under way at once, and
  :data:`MAX_PENDING_PER_ADDRESS` from one address; a connection beyond them is closed at
  once;
* only after a verified handshake does the gate connect to the hub on loopback and carry
  the bytes both ways (TCP_NODELAY on both legs); when one leg ends it closes the other;
  a member that says nothing in :data:`SILENT_AFTER` seconds after its handshake is
  dropped and logged by name, and its Fast DDS dials again;
* what a member sends the hub is judged by the roles its certificate names
  (:mod:`triflex_bringup.roles`, :class:`triflex_bringup.rtps.MemberFilter`): a writer its
  roles may not have (robot3's certificate announcing ``agent2/cmd_vel``) never reaches the
  hub, nor does a message under another participant's name; each refusal is logged at once,
  naming the certificate, and written to the report file (``--report``) that the
  simulator puts in its diagnostics.

A stranger's connection never reaches Fast DDS.  The gate logs that it listens, each
member it admits, and every :data:`REPORT_PERIOD` seconds with refusals the connections it
refused by reason; its last line gives the totals.

``python -m triflex_bringup.gate --certs HOSTDIR --port PORT [--address IP]... [--fd N]...``
runs it (``scripts/node.sh simulator ... --network secure`` starts it before the simulator,
on sockets it bound itself, passed as ``--fd``, and stops it after); no ROS import.  The
gate listens only once the hub does (seen in ``/proc/net/tcp``, not by connecting): until
then a member's connection is refused, as by a hub not up yet.
"""

from __future__ import annotations

import argparse
import asyncio
import ctypes
import errno
import hashlib
import json
import os
import signal
import socket
import ssl
import struct
import sys
from collections import Counter
from pathlib import Path
from typing import Awaitable, Callable, Dict, List, Optional, Sequence

from triflex_bringup import roles as roles_mod
from triflex_bringup import rtps

__all__ = ['HANDSHAKE_TIMEOUT', 'MAX_PENDING', 'MAX_PENDING_PER_ADDRESS', 'REPORT_PERIOD',
           'HUB_HOST', 'server_context', 'public_addresses', 'bound_sockets', 'hub_listening',
           'refusal_reason', 'peer_roles', 'Gate', 'main']

#: Wall seconds a connection has to complete its TLS handshake.
HANDSHAKE_TIMEOUT = 5.0
#: Handshakes under way at once, in all and from one peer address.
MAX_PENDING = 64
MAX_PENDING_PER_ADDRESS = 8
#: Wall seconds between two lines on the refused connections (none when none were).
REPORT_PERIOD = 10.0
#: Wall seconds between two updates of the report file (``--report``), when it changed.
REPORT_FILE_PERIOD = 1.0
#: Where the hub's Fast DDS participant listens (plain TCP, the gate's port).
HUB_HOST = '127.0.0.1'
#: Wall seconds a member may say nothing after its handshake: Fast DDS's first words (the
#: binding of its connection) come within milliseconds.
SILENT_AFTER = 5.0
#: Wall seconds the gate waits for the hub to take a member's connection.
HUB_CONNECT_TIMEOUT = 2.0
#: Bytes read at once from either leg.
CHUNK = 65536
_IFF_UP, _IFF_LOOPBACK = 0x1, 0x8
_TCP_LISTEN = '0A'
#: Wall seconds between two looks for the hub's listening socket.
HUB_POLL = 0.05


def server_context(certs) -> ssl.SSLContext:
    """Return the gate's TLS server context from host folder ``certs``.

    The hub host's ``key.pem`` and ``cert.pem`` (the members verify them against the CA),
    ``ca.cert.pem`` the only authority a client certificate may come from, one required,
    TLS 1.2 or newer.

    Raises
    ------
    OSError, ssl.SSLError
        If a file is missing or unreadable, or the key is not the certificate's.
    """
    d = Path(certs)
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    ctx.minimum_version = ssl.TLSVersion.TLSv1_2
    ctx.verify_mode = ssl.CERT_REQUIRED
    ctx.load_cert_chain(str(d / 'cert.pem'), str(d / 'key.pem'))
    ctx.load_verify_locations(cafile=str(d / 'ca.cert.pem'))
    return ctx


class _Sockaddr(ctypes.Structure):
    _fields_ = [('family', ctypes.c_ushort), ('data', ctypes.c_ubyte * 14)]


class _Ifaddrs(ctypes.Structure):
    pass


_Ifaddrs._fields_ = [('next', ctypes.POINTER(_Ifaddrs)), ('name', ctypes.c_char_p),
                     ('flags', ctypes.c_uint), ('addr', ctypes.POINTER(_Sockaddr)),
                     ('netmask', ctypes.POINTER(_Sockaddr)), ('ifu', ctypes.POINTER(_Sockaddr)),
                     ('data', ctypes.c_void_p)]


def public_addresses() -> List[str]:
    """Return the IPv4 addresses of this machine's interfaces that are up, loopback aside.

    Read with ``getifaddrs`` (secondary addresses included), as Fast DDS finds the addresses
    a participant listening on every interface announces; sorted, no duplicates.

    Raises
    ------
    OSError
        If ``getifaddrs`` fails.
    """
    libc = ctypes.CDLL(None, use_errno=True)       # this process's C library
    head = ctypes.POINTER(_Ifaddrs)()
    if libc.getifaddrs(ctypes.byref(head)) != 0:
        raise OSError(ctypes.get_errno(), 'getifaddrs failed')
    found = set()
    try:
        node = head
        while node:
            ifa = node.contents
            up = ifa.flags & _IFF_UP and not ifa.flags & _IFF_LOOPBACK
            if up and ifa.addr and ifa.addr.contents.family == socket.AF_INET:
                found.add(socket.inet_ntoa(bytes(ifa.addr.contents.data[2:6])))
            node = ifa.next
    finally:
        libc.freeifaddrs(head)
    return sorted(a for a in found if not a.startswith('127.'))


def bound_sockets(addresses: Sequence[str], port: int) -> List[socket.socket]:
    """Return TCP sockets bound to ``port`` (1 to 65535) of each of ``addresses``.

    They do not listen yet (:meth:`Gate.serve` makes them listen once the hub does): a
    member that connects before is refused, as by a hub not up yet.  Each address is bound
    on its own: a wildcard bind would take ``127.0.0.1:port``, the hub's.

    Raises
    ------
    ValueError
        If there is no address, or one is not IPv4 or is loopback, or ``port`` is no port.
    OSError
        If one cannot be bound (in use, not this machine's); the message names it.
    """
    if not addresses:
        raise ValueError('the gate has no address to listen on (no IPv4 interface up)')
    if not 1 <= int(port) <= 65535:
        raise ValueError(f'the gate listens on a TCP port (1 to 65535), not {port}')
    socks = []
    try:
        for address in addresses:
            socks.append(_bound(address, int(port)))
    except BaseException:
        for s in socks:
            s.close()
        raise
    return socks


def _bound(address: str, port: int) -> socket.socket:
    """One socket bound to ``address:port`` (see :func:`bound_sockets`)."""
    try:
        packed = socket.inet_aton(address)
    except OSError:
        raise ValueError(f'the gate listens on IPv4 addresses, not {address!r}') from None
    if packed[0] == 127:
        raise ValueError(f'{address} is loopback: the hub itself listens there')
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind((address, port))
    except OSError as exc:
        s.close()
        raise OSError(exc.errno, f'the gate cannot listen on {address}:{port}: '
                                 f'{exc.strerror}') from None
    return s


def hub_listening(port: int, host: str = HUB_HOST, table: str = '/proc/net/tcp') -> bool:
    """Whether a socket of this network namespace listens on ``host:port`` (or any address).

    Read from the kernel's table ``table``, so the hub sees no connection of the gate's
    (Fast DDS keeps a channel for every connection it accepted, closed or not).

    Raises
    ------
    OSError
        If the table cannot be read.
    """
    wanted = {f'{struct.unpack("=I", socket.inet_aton(a))[0]:08X}:{int(port):04X}'
              for a in (host, '0.0.0.0')}
    with open(table, encoding='ascii') as fh:
        next(fh, None)
        for line in fh:
            fields = line.split()
            if len(fields) > 3 and fields[3] == _TCP_LISTEN and fields[1] in wanted:
                return True
    return False


#: OpenSSL's verify codes of a certificate from no authority the gate trusts: unable to get
#: the issuer (2, 20), self-signed (18, 19), unable to verify the leaf's signature (21).
_UNKNOWN_CA = frozenset({2, 18, 19, 20, 21})
#: Words of an OpenSSL reason, and what the log calls them.
_REASONS = (('NO_CERTIFICATE', 'no certificate'), ('PEER_DID_NOT_RETURN', 'no certificate'),
            ('UNKNOWN_CA', 'unknown CA'), ('WRONG_VERSION', 'not TLS'),
            ('HTTP_REQUEST', 'not TLS'), ('UNSUPPORTED_PROTOCOL', 'old TLS or SSL'),
            ('EOF', 'closed during the handshake'))


def refusal_reason(exc: BaseException) -> str:
    """Say in a few words why a handshake failed, from what it raised.

    ``'handshake timeout'``, ``'no certificate'``, ``'unknown CA'`` (self-signed or another
    authority's), ``'expired certificate'``, ``'bad certificate'`` (any other verification
    failure), ``'not TLS'``, ``'old TLS or SSL'``, ``'closed during the handshake'`` (a bare
    connect-and-close included), else ``'TLS error: <reason>'`` or the exception's type.
    """
    if isinstance(exc, TimeoutError) or 'taking longer than' in str(exc):
        return 'handshake timeout'
    if isinstance(exc, ssl.SSLCertVerificationError):
        if exc.verify_code in _UNKNOWN_CA:
            return 'unknown CA'
        return 'expired certificate' if exc.verify_code == 10 else 'bad certificate'
    if isinstance(exc, ssl.SSLError):
        reason = (exc.reason or str(exc)).upper()
        for key, said in _REASONS:
            if key in reason:
                return said
        return f'TLS error: {exc.reason or exc}'
    if isinstance(exc, (ConnectionError, EOFError, asyncio.IncompleteReadError)):
        return 'closed during the handshake'
    if isinstance(exc, OSError) and exc.errno in (errno.ECONNRESET, errno.EPIPE):
        return 'closed during the handshake'
    return type(exc).__name__


def _nodelay(writer: asyncio.StreamWriter) -> None:
    sock = writer.get_extra_info('socket')
    if sock is not None:
        try:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        except OSError:
            pass


def _subject(writer: asyncio.StreamWriter) -> str:
    """Return the peer certificate's common name, as the log shows it."""
    cert = writer.get_extra_info('peercert') or {}
    for rdn in cert.get('subject', ()):
        for key, value in rdn:
            if key == 'commonName':
                return f'CN={value}'
    return 'CN=?'


def peer_roles(writer: asyncio.StreamWriter) -> frozenset:
    """Return the roles the peer certificate names (:mod:`triflex_bringup.roles`)."""
    cert = writer.get_extra_info('peercert') or {}
    return roles_mod.roles_of_uris(v for k, v in cert.get('subjectAltName', ()) if k == 'URI')


def _fingerprint(writer: asyncio.StreamWriter) -> str:
    """Return the SHA-256 of the peer certificate (hex): which certificate, not which name."""
    ssl_object = writer.get_extra_info('ssl_object')
    der = ssl_object.getpeercert(binary_form=True) if ssl_object is not None else None
    return hashlib.sha256(der or b'').hexdigest()


def _named(subject: str, roles) -> str:
    """``'CN=robot3 [agent3]'``: a certificate as the log and the report name it."""
    return f"{subject} [{', '.join(sorted(roles)) or 'no role'}]"


def _reasons(counts: Counter) -> str:
    """``'reason n, reason n'``, by reason."""
    return ', '.join(f'{why} {n}' for why, n in sorted(counts.items()))


async def _pipe(reader: asyncio.StreamReader, writer: asyncio.StreamWriter,
                judge: Optional[Callable[[bytes], bytes]] = None,
                first: Optional[Awaitable[bytes]] = None) -> None:
    """Copy ``reader`` to ``writer`` until either ends, then close ``writer``.

    ``judge`` takes each chunk read and returns what to write (:meth:`Gate._judged`); a
    :class:`~triflex_bringup.rtps.FrameError` it raises ends the copy.  ``first``, if given,
    is awaited for the first chunk in place of a read (:meth:`Gate._first_words`).
    """
    try:
        while True:
            if first is not None:
                data, first = await first, None
            else:
                data = await reader.read(CHUNK)
            if not data:
                break
            if judge is not None:
                data = judge(data)
            if data:
                writer.write(data)
                await writer.drain()
    except (OSError, ssl.SSLError, asyncio.IncompleteReadError, rtps.FrameError):
        pass
    finally:
        writer.close()


class Gate:
    """The gate's connections: admission, the hub leg, the counts.

    Parameters
    ----------
    context : ssl.SSLContext
        The server context (:func:`server_context`).
    hub_port : int
        The hub's plain TCP port on :data:`HUB_HOST`.
    handshake_timeout : float
        Wall seconds a handshake may take (default :data:`HANDSHAKE_TIMEOUT`).
    max_pending, max_pending_per_address : int
        Handshakes under way at once, in all and from one address.
    log : callable
        Takes each line of the log (default: print it, flushed).
    hub_host : str
        The hub's address (default :data:`HUB_HOST`).
    check_roles : bool
        Judge what members send by their roles (the default; False carries their bytes
        unread, for the measurement of what the check costs: docs/security.md).
    report_file : path, optional
        Where the refusals by role are written (JSON, :meth:`write_report`).
    silent_after : float
        Wall seconds a member may say nothing after its handshake before it is dropped
        (default :data:`SILENT_AFTER`).

    Attributes
    ----------
    admitted : int
        Connections whose handshake verified, carried to the hub.
    refused : collections.Counter
        Connections refused, by reason (:func:`refusal_reason`, ``'too many handshakes'``,
        ``'hub not listening'``).
    pending : int
        Handshakes under way now.
    open : int
        Members' connections being carried now.
    unannounced : int
        Samples dropped from writers not yet announced, in all connections closed so far.
    silent : int
        Members dropped for saying nothing after their handshake.
    """

    def __init__(self, context: ssl.SSLContext, hub_port: int,
                 handshake_timeout: float = HANDSHAKE_TIMEOUT, max_pending: int = MAX_PENDING,
                 max_pending_per_address: int = MAX_PENDING_PER_ADDRESS,
                 log: Optional[Callable[[str], None]] = None, hub_host: str = HUB_HOST,
                 check_roles: bool = True, report_file=None,
                 silent_after: float = SILENT_AFTER):
        if not handshake_timeout > 0:
            raise ValueError(f'the handshake timeout is a positive time (s), not '
                             f'{handshake_timeout}')
        if max_pending < 1 or max_pending_per_address < 1:
            raise ValueError('the gate takes at least one handshake at once')
        self.context, self.hub_host, self.hub_port = context, hub_host, int(hub_port)
        self.handshake_timeout = float(handshake_timeout)
        self.max_pending, self.max_per_address = int(max_pending), int(max_pending_per_address)
        self.log = log or (lambda line: print(line, flush=True))
        self.admitted, self.refused = 0, Counter()
        self.pending, self.open = 0, 0
        self._pending_by: Dict[str, int] = Counter()
        self._reported: Counter = Counter()
        self.check_roles, self.report_file = bool(check_roles), report_file
        if not silent_after > 0:
            raise ValueError(f'silent_after is a positive time (s), not {silent_after}')
        self.silent_after, self.silent = float(silent_after), 0
        self._members: Dict[int, tuple] = {}      # live connections' (who, address, filter)
        self._closed_by_role: Counter = Counter()
        self.unannounced = 0
        self._owners: Dict[bytes, tuple] = {}     # GUID prefix -> (certificate, name) for good
        self._binds: Dict[tuple, tuple] = {}      # bound locator -> (certificate, name)
        self._report_written: Optional[Counter] = None

    async def handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        """Serve one accepted connection: admit it, verify it, carry it (never raises)."""
        peer = writer.get_extra_info('peername') or ('?', 0)
        try:
            if not await self._handshake(peer[0], writer):
                return
            hub = await self._hub_leg()
            if hub is None:
                self._refuse('hub not listening', writer)
                return
            self.admitted += 1
            self.open += 1
            roles = peer_roles(writer)
            who = _named(_subject(writer), roles)
            self.log(f'[triflex] gate: admitted {who} from {peer[0]}:{peer[1]} '
                     f'({self.open} members connected)')
            identity = _fingerprint(writer)
            member = rtps.MemberFilter(roles, self._claimer(who, identity),
                                       self._binder(who, identity)) \
                if self.check_roles else None
            if member is not None:
                self._members[id(member)] = (who, peer[0], member)
            try:
                first = self._first_words(reader, writer, who, f'{peer[0]}:{peer[1]}')
                await self._carry(reader, writer, *hub, self._judged(member, who, peer[0]),
                                  first)
            finally:
                self.open -= 1
                if member is not None:
                    self._closed(who, peer[0], member)
        except Exception as exc:  # one connection's trouble never ends the gate
            self._refuse(f'error: {type(exc).__name__}', writer)

    def _closed(self, who: str, address: str, member: rtps.MemberFilter) -> None:
        """Keep what a closed connection's filter counted (its GUID prefix is free again)."""
        del self._members[id(member)]
        for what, n in member.refused.items():
            self._closed_by_role[(who, address, what)] += n
        self.unannounced += member.unannounced

    async def _handshake(self, address: str, writer: asyncio.StreamWriter) -> bool:
        """Run the TLS handshake of a connection from ``address`` if there is room for it."""
        if self.pending >= self.max_pending or self._pending_by[address] >= self.max_per_address:
            self._refuse('too many handshakes', writer)
            return False
        self.pending += 1
        self._pending_by[address] += 1
        try:
            # the handshake's own timeout: under asyncio.wait_for (Python 3.11) a refused
            # client certificate was noticed only at the timeout
            await writer.start_tls(self.context, ssl_handshake_timeout=self.handshake_timeout)
            return True
        except Exception as exc:
            self._refuse(refusal_reason(exc), writer)
            return False
        finally:
            self.pending -= 1
            self._pending_by[address] -= 1
            if not self._pending_by[address]:
                del self._pending_by[address]

    async def _hub_leg(self):
        """Return the hub's ``(reader, writer)`` on loopback, None if it does not answer."""
        try:
            return await asyncio.wait_for(
                asyncio.open_connection(self.hub_host, self.hub_port),
                timeout=HUB_CONNECT_TIMEOUT)
        except (OSError, asyncio.TimeoutError):
            return None

    @staticmethod
    async def _carry(reader, writer, hub_reader, hub_writer, judge=None, first=None) -> None:
        """Carry bytes between the member and the hub until either side closes.

        What the member sends goes through ``judge`` (:meth:`_judged`) if given; its first
        chunk comes from ``first`` (:meth:`_first_words`) if given.  When the member's leg
        ends, the hub's is closed, and the member's when the hub's ends.
        """
        _nodelay(writer)
        _nodelay(hub_writer)
        await asyncio.gather(_pipe(reader, hub_writer, judge, first), _pipe(hub_reader, writer))

    async def _first_words(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter,
                           who: str, where: str) -> bytes:
        """Return a member's first bytes after its handshake; b'' if none in :attr:`silent_after`.

        A member's Fast DDS speaks at once (it binds its connection); one that says nothing is
        dropped and logged with its name and how long it was silent, and its Fast DDS dials
        again (whether the hub then takes it was not shown: docs/security.md, Limits).
        """
        try:
            return await asyncio.wait_for(reader.read(CHUNK), timeout=self.silent_after)
        except asyncio.TimeoutError:
            self.silent += 1
            self.log(f'[triflex] gate: dropped {who} from {where}: nothing in '
                     f'{self.silent_after:g} s after its handshake (its Fast DDS dials again)')
            writer.close()
            return b''

    @staticmethod
    def _first_holder(table: dict, key, identity: str, who: str) -> Optional[str]:
        """Return who holds ``key`` of ``table``, None if the certificate ``identity`` does.

        ``identity`` is the certificate's SHA-256; ``key`` is ``who``'s from now on if nobody
        held it.
        """
        owner = table.setdefault(key, (identity, who))
        return None if owner[0] == identity else owner[1]

    def _claimer(self, who: str, identity: str):
        """Return ``claim(prefix, member)`` of member ``who``'s filter.

        A GUID prefix belongs to one connection at a time, and for the gate's life to the
        certificate (``identity``) that first used it: no member takes another's participant
        name, even while that one is away (:class:`~triflex_bringup.rtps.MemberFilter`).
        """
        def claim(prefix: bytes, member: rtps.MemberFilter) -> Optional[str]:
            name = next((w for w, _a, m in self._members.values() if m.prefix == prefix),
                        None) or self._first_holder(self._owners, prefix, identity, who)
            if name is None:
                return None
            self.log(f'[triflex] gate: refused {who}: its participant name (GUID prefix '
                     f'{prefix.hex()}) is {name}\'s; connection closed')
            return f'GUID prefix of {name}'
        return claim

    def _binder(self, who: str, identity: str):
        """Return ``bind(locator, member)`` of member ``who``'s filter.

        The hub keeps the first binding of a locator and sends what is for it there: a
        locator belongs, for the gate's life, to the certificate (``identity``) that first
        bound it, so no member draws another's traffic or blocks its binding.
        """
        def bind(locator: tuple, member: rtps.MemberFilter) -> Optional[str]:
            name = self._first_holder(self._binds, locator, identity, who)
            if name is None:
                return None
            self.log(f'[triflex] gate: refused {who}: it binds the locator {name} bound '
                     '(the hub would send it what is for that member); connection closed')
            return f'locator of {name}'
        return bind

    def _judged(self, member: Optional[rtps.MemberFilter], who: str, address: str):
        """Return the ``judge`` of :func:`_pipe` for one member (None without the role check).

        Its stream is cut into frames, each frame judged, each new refusal logged at once.
        """
        if member is None:
            return None
        frames = rtps.Frames()

        def judge(data: bytes) -> bytes:
            out = []
            try:
                wholes = frames.feed(data)
            except rtps.FrameError as exc:
                self.log(f'[triflex] gate: closed {who} at {address}: {exc}')
                raise
            for whole in wholes:
                kept, new = member.judge(whole)
                if kept is not None:
                    out.append(kept)
                for what in new:
                    why = ' (not its role)' if what.startswith('writer on ') else ''
                    self.log(f'[triflex] gate: refused from {who} at {address}: {what}{why}; '
                             'the hub never gets it')
                if new:
                    self.write_report()
            return b''.join(out)
        return judge

    @property
    def by_role(self) -> Counter:
        """Messages refused by role, by ``(certificate, address, what)``.

        The connections now open and those closed, added up.
        """
        total = Counter(self._closed_by_role)
        for who, address, member in self._members.values():
            for what, n in member.refused.items():
                total[(who, address, what)] += n
        return total

    def write_report(self) -> None:
        """Write the refusals by role to the report file, if there is one and they changed.

        JSON: ``{"refused": [{"who", "address", "what", "count"}, ...], "admitted",
        "open"}``, replaced whole (written beside it, then renamed), so a reader never sees
        half of it.  A failure to write is logged once and never ends the gate.
        """
        if self.report_file is None:
            return
        counts = self.by_role
        state = (counts, self.admitted, self.open)
        if state == self._report_written:
            return
        body = {'refused': [{'who': w, 'address': a, 'what': what, 'count': n}
                            for (w, a, what), n in sorted(counts.items())],
                'admitted': self.admitted, 'open': self.open}
        path = Path(self.report_file)
        try:
            tmp = path.with_name(path.name + '.tmp')
            tmp.write_text(json.dumps(body, indent=1) + '\n', encoding='utf-8')
            os.replace(tmp, path)
            self._report_written = state
        except OSError as exc:
            if self._report_written != 'failed':
                self.log(f'[triflex] gate: cannot write its report {path}: {exc.strerror}')
            self._report_written = 'failed'

    def _refuse(self, reason: str, writer: asyncio.StreamWriter) -> None:
        self.refused[reason] += 1
        transport = writer.transport
        if transport is not None:
            transport.abort()           # no TLS close_notify for a stranger: just the socket

    def report(self, final: bool = False) -> Optional[str]:
        """Return the line on the refusals since the last one (None if none), or the totals.

        ``final``: the line on the totals, even with no refusal (the gate's last line).
        """
        new = self.refused - self._reported
        if not new and not final:
            return None
        self._reported = Counter(self.refused)
        head = 'stopped' if final else f'refused {sum(new.values())} ({_reasons(new)})'
        total = sum(self.refused.values())
        line = (f'[triflex] gate: {head}; in all: admitted {self.admitted}, refused {total}'
                + (f' ({_reasons(self.refused)})' if total else '')
                + (f', dropped silent {self.silent}' if self.silent else '')
                + f'; {self.open} members connected')
        if final and self.check_roles:
            by_role, live = self.by_role, self._members.values()
            line += (f'; refused by role: {sum(by_role.values())} messages'
                     + ''.join(f'; {w} at {a}: {what} {n}'
                               for (w, a, what), n in sorted(by_role.items()))
                     + f'; samples of writers not yet announced dropped: '
                     f'{self.unannounced + sum(m.unannounced for *_, m in live)}')
        return line

    async def serve(self, socks: Sequence[socket.socket], stop: asyncio.Event,
                    report_period: float = REPORT_PERIOD) -> None:
        """Serve the bound sockets ``socks`` once the hub listens, until ``stop`` is set.

        Log that it listens, then the refusals every ``report_period`` s, then the totals;
        the report file is brought up to date every :data:`REPORT_FILE_PERIOD` s.
        """
        where = ', '.join('%s:%d' % s.getsockname()[:2] for s in socks)
        if not await self._hub_up(stop):
            self.log(f'[triflex] gate: stopped before the hub listened on '
                     f'{self.hub_host}:{self.hub_port}; {where} never served')
            return
        servers = [await asyncio.start_server(self.handle, sock=s, limit=CHUNK, backlog=128)
                   for s in socks]
        self.log(f'[triflex] gate: listening on {where} (TLS, mutual: a client certificate of '
                 f'the formation CA, handshake within {self.handshake_timeout:g} s, at most '
                 f'{self.max_pending} at once, {self.max_per_address} per address); members '
                 f'carried to the hub on {self.hub_host}:{self.hub_port} (plain TCP), '
                 + ('what each sends judged by the roles its certificate names'
                    if self.check_roles else 'their roles NOT checked'))
        self.write_report()
        loop = asyncio.get_running_loop()
        next_line = loop.time() + report_period
        try:
            while not stop.is_set():
                try:
                    await asyncio.wait_for(stop.wait(), timeout=min(report_period,
                                                                    REPORT_FILE_PERIOD))
                except asyncio.TimeoutError:
                    self.write_report()
                    if loop.time() >= next_line:
                        next_line += report_period
                        line = self.report()
                        if line:
                            self.log(line)
        finally:
            for server in servers:
                server.close()
            self.write_report()
            self.log(self.report(final=True))

    async def _hub_up(self, stop: asyncio.Event) -> bool:
        """Wait until the hub listens (True) or ``stop`` is set (False)."""
        while not hub_listening(self.hub_port, self.hub_host):
            try:
                await asyncio.wait_for(stop.wait(), timeout=HUB_POLL)
                return False
            except asyncio.TimeoutError:
                pass
        return True


async def _run(args, socks: List[socket.socket]) -> int:
    """Serve until SIGTERM or SIGINT (exit status 0)."""
    gate = Gate(server_context(args.certs), args.hub_port or args.port,
                handshake_timeout=args.handshake_timeout, max_pending=args.max_pending,
                max_pending_per_address=args.max_pending_per_address,
                check_roles=args.roles == 'on', report_file=args.report,
                silent_after=args.silent_after)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    await gate.serve(socks, stop, args.report_period)
    return 0


def _sockets(args) -> List[socket.socket]:
    """Return the gate's sockets: those passed as ``--fd``, else bound on ``--address``."""
    if args.fd:
        return [socket.socket(fileno=fd) for fd in args.fd]
    return bound_sockets(args.address or public_addresses(), args.port)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``python -m triflex_bringup.gate --certs HOSTDIR --port PORT ...`` (see the module)."""
    parser = argparse.ArgumentParser(prog='python -m triflex_bringup.gate',
                                     description="A secure hub's mutual-TLS gate.")
    parser.add_argument('--certs', required=True, help="the hub host's certificate folder")
    parser.add_argument('--port', type=int, required=True, help='the TCP port of the gate')
    parser.add_argument('--hub-port', type=int, help='the hub on 127.0.0.1 (default --port)')
    parser.add_argument('--address', action='append', default=[],
                        help='an IPv4 address to listen on (repeatable; default every '
                             "interface's, loopback aside)")
    parser.add_argument('--fd', action='append', type=int, default=[],
                        help='a listening socket passed by the parent (repeatable)')
    parser.add_argument('--handshake-timeout', type=float, default=HANDSHAKE_TIMEOUT)
    parser.add_argument('--max-pending', type=int, default=MAX_PENDING)
    parser.add_argument('--max-pending-per-address', type=int,
                        default=MAX_PENDING_PER_ADDRESS)
    parser.add_argument('--report-period', type=float, default=REPORT_PERIOD)
    parser.add_argument('--silent-after', type=float, default=SILENT_AFTER)
    parser.add_argument('--report', help='a file the refusals by role are written to (JSON)')
    parser.add_argument('--roles', choices=('on', 'off'), default='on',
                        help="judge what members send by their certificates' roles (off: "
                             'for the measurement of its cost only)')
    args = parser.parse_args(argv)
    try:
        socks = _sockets(args)
        return asyncio.run(_run(args, socks))
    except (OSError, ValueError, ssl.SSLError) as exc:
        print(f'[triflex] error: gate: {exc}', file=sys.stderr, flush=True)
        return 2


if __name__ == '__main__':
    sys.exit(main())
