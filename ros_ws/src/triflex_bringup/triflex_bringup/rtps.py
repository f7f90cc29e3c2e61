"""What a member may send the hub: Fast DDS's TCP frames read and filtered by role.

Behind the gate (:mod:`triflex_bringup.gate`) a member's bytes are plain RTPS in Fast DDS's
TCP framing: a 14-byte header (``RTCP``, the frame's length with the header, a checksum,
the logical port; little-endian from x86 peers) then the body, a control message (logical
port 0) or one RTPS message.  :class:`Frames` cuts the stream into frames;
:class:`MemberFilter` judges each frame of one member's connection:

* **Its name.**  The GUID prefix of the connection's first RTPS message is its participant's
  name; a message under another (the header's, an ``INFO_SRC``'s), or an announcement of a
  participant, writer or reader under another, is dropped: no member speaks for another.
* **Its writers.**  A writer is announced to the hub in a discovery message (SEDP
  ``DATA(w)``) that names its topic.  One the member's roles may not have
  (:func:`triflex_bringup.roles.may_write`) is replaced by a ``GAP`` for its sequence
  number, so the hub never learns of it and the rest of the member's announcements still
  arrive in order; its samples are dropped too, as are those of any writer the member
  never announced.  The hub then takes no sample of it: no command, measurement or
  parameter request.
* **Its binding.**  Of the transport's control messages (logical port 0) a request to bind
  the connection is read for the locator it binds (:func:`bind_locator`), which the caller
  may refuse; the others pass as they are.
* **The rest** (readers, acknowledgements, heartbeats) passes unchanged.

A frame that is changed gets its length and checksum made again (the checksum is Fast
DDS's: the byte sum with end-around carry, ``RTCPMessageManager::addToCRC``).  Each refusal
is counted by what it was (:attr:`MemberFilter.refused`), and each new kind of refusal is
returned once, for the log.  No ROS here: bytes in, bytes out.
"""

from __future__ import annotations

import struct
from collections import Counter
from typing import Callable, Dict, Iterable, List, Optional, Set, Tuple

from triflex_bringup import roles as roles_mod

__all__ = ['HEADER', 'FrameError', 'Frames', 'checksum', 'frame', 'MemberFilter',
           'parameters', 'gap', 'bind_locator']

HEADER = 14
MAGIC = b'RTCP'
#: The largest frame Fast DDS sends over TCP (its 65500-byte message and the header), with
#: room: a longer one is not Fast DDS's.
MAX_FRAME = 1 << 20

# submessage ids (RTPS 2.x, 9.4.5.1.1)
PAD, ACKNACK, HEARTBEAT, GAP, INFO_TS, INFO_SRC = 0x01, 0x06, 0x07, 0x08, 0x09, 0x0c
DATA, DATA_FRAG, HEARTBEAT_FRAG = 0x15, 0x16, 0x13
# built-in writers whose samples name a participant or an endpoint
SPDP_WRITER = bytes.fromhex('000100c2')
SEDP_PUB_WRITER = bytes.fromhex('000003c2')
SEDP_SUB_WRITER = bytes.fromhex('000004c2')
LIVELINESS_WRITER = bytes.fromhex('000200c2')
#: Each discovery writer and the one reader its samples are for (besides "unknown", 0).
DISCOVERY = {SPDP_WRITER: bytes.fromhex('000100c7'), SEDP_PUB_WRITER: bytes.fromhex('000003c7'),
             SEDP_SUB_WRITER: bytes.fromhex('000004c7'),
             LIVELINESS_WRITER: bytes.fromhex('000200c7')}
#: The built-in writers a participant has (RTPS 2.3, 9.3.1.3; the type lookup service's,
#: XTypes 1.3, 7.6.3.3.4); a sample of any other built-in kind is no participant's.
BUILTIN_WRITERS = frozenset(DISCOVERY) | {bytes.fromhex('000002c2'), bytes.fromhex('000300c3'),
                                          bytes.fromhex('000301c3')}
UNKNOWN_ENTITY = bytes(4)
#: The control message that binds a connection to a member's locator (``TCPCPMKind``).
BIND_REQUEST = b'\xd1'
# parameter ids (9.6.2.2.2)
PID_SENTINEL, PID_TOPIC_NAME, PID_PARTICIPANT_GUID = 0x0001, 0x0005, 0x0050
PID_GROUP_GUID, PID_ENDPOINT_GUID, PID_KEY_HASH = 0x0052, 0x005a, 0x0070
PID_TYPE_NAME, PID_STATUS_INFO = 0x0007, 0x0071
#: Parameters that name a participant or an endpoint by its GUID (a key hash is one).
_GUID_PIDS = frozenset({PID_PARTICIPANT_GUID, PID_GROUP_GUID, PID_ENDPOINT_GUID, PID_KEY_HASH})
#: Parameters a discovery sample may hold once only, and only with their plain id.
_STRICT_PIDS = _GUID_PIDS | {PID_TOPIC_NAME, PID_TYPE_NAME, PID_STATUS_INFO}
#: Submessages that only set the context of those after them (time, source, destination).
_CONTEXT = frozenset({PAD, INFO_TS, INFO_SRC, 0x0d, 0x0e, 0x0f})
#: Where the writer's id sits in a submessage, by kind (after the 4-byte header).
_WRITER_AT = {DATA: 12, DATA_FRAG: 12, HEARTBEAT: 8, GAP: 8, HEARTBEAT_FRAG: 8}


class FrameError(ValueError):
    """The stream is not Fast DDS's TCP framing (the connection is closed)."""


def checksum(body: bytes) -> int:
    """Fast DDS's checksum of a frame's body: the byte sum with end-around carry.

    The carry comes only past 16 MiB of body, beyond :data:`MAX_FRAME`: it is the sum.
    """
    return sum(body) & 0xffffffff


def frame(body: bytes, logical_port: int) -> bytes:
    """Return a frame of ``body`` on ``logical_port``: header (little-endian) and body."""
    return MAGIC + struct.pack('<IIH', HEADER + len(body), checksum(body), logical_port) + body


class Frames:
    """Cut a byte stream into Fast DDS TCP frames (:meth:`feed`)."""

    def __init__(self):
        self._buf = bytearray()

    def feed(self, data: bytes) -> List[bytes]:
        """Take ``data``; return the frames it completes, whole (header and body).

        Raises
        ------
        FrameError
            If the stream does not start a frame with ``RTCP`` or a length is impossible.
        """
        buf = self._buf
        buf += data
        out = []
        while len(buf) >= HEADER:
            if buf[:4] != MAGIC:
                raise FrameError(f'not a Fast DDS TCP frame (starts {bytes(buf[:4])!r})')
            length = int.from_bytes(buf[4:8], 'little')
            if not HEADER <= length <= MAX_FRAME:
                raise FrameError(f'a TCP frame of {length} bytes')
            if len(buf) < length:
                break
            out.append(bytes(buf[:length]))
            del buf[:length]
        return out


def bind_locator(body: bytes) -> tuple:
    """Return the locator a ``BIND_CONNECTION_REQUEST`` binds: ``(kind, port, address)``.

    Read as Fast DDS 2.14 reads it (``RTCPMessageManager::processRTCPMessage``,
    ``ConnectionRequest_t::deserialize``): the 16-byte control header, the payload's
    encapsulation (2 bytes) and length (4), then its CDR: a 4-byte encapsulation (octet
    1, bit 0: little-endian), the protocol version and vendor id (2 octets each), the
    locator's kind and port (4 bytes each) and address (16).

    Raises
    ------
    FrameError
        If the request is too short to hold a locator.
    """
    data = body[22:]
    if len(data) < 32:
        raise FrameError('a bind request without its locator')
    kind, port = struct.unpack_from('<iI' if data[1] & 1 else '>iI', data, 8)
    return kind, port, bytes(data[16:32])


def parameters(data: bytes, start: int, little: bool) -> Tuple[List[Tuple[int, bytes]], int]:
    """Return the parameter list at ``data[start:]`` as ``(id, value)`` in order, and its end.

    Read as Fast DDS 2.14 reads it (``ParameterList::readParameterListfromCDRMsg``): the ids
    as they are (no flag masked), each parameter's start 4-aligned after the one before,
    the sentinel of any length.

    Raises
    ------
    ValueError
        If a parameter runs past ``data`` or the sentinel is missing.
    """
    out: List[Tuple[int, bytes]] = []
    fmt = '<HH' if little else '>HH'
    pos = start
    while pos + 4 <= len(data):
        pid, length = struct.unpack_from(fmt, data, pos)
        if pid == PID_SENTINEL:
            return out, pos + 4
        if pos + 4 + length > len(data):
            break
        out.append((pid, data[pos + 4:pos + 4 + length]))
        pos += (4 + length + 3) & ~3
    raise ValueError('a parameter list without its sentinel')


def _one(params: List[Tuple[int, bytes]], pid: int) -> Optional[bytes]:
    """Return the value of ``pid`` (None if absent); ValueError if it is there twice."""
    values = [v for p, v in params if p == pid]
    if len(values) > 1:
        raise ValueError(f'parameter {pid:#06x} twice')
    return values[0] if values else None


def gap(reader: bytes, writer: bytes, sn: int) -> bytes:
    """Return a ``GAP`` (little-endian): writer's sample ``sn`` is not for reader."""
    base = sn + 1
    return struct.pack('<BBH4s4siIiII', GAP, 0x01, 28, reader, writer, sn >> 32,
                       sn & 0xffffffff, base >> 32, base & 0xffffffff, 0)


def _string(value: bytes, little: bool) -> Optional[str]:
    """Return a CDR string parameter's text; None unless written as Fast DDS writes one.

    Its length counts the one NUL that ends it, at most 256 bytes, inside the parameter,
    and no NUL before it (Fast DDS reads a name to its first NUL).
    """
    n = int.from_bytes(value[:4], 'little' if little else 'big')
    if not 1 <= n <= 256 or 4 + n > len(value) or value[3 + n] != 0:
        return None
    text = value[4:3 + n]
    if b'\0' in text:
        return None
    try:
        return text.decode('utf-8')
    except UnicodeDecodeError:
        return None


class MemberFilter:
    """One member connection's judge (see the module's text).

    Parameters
    ----------
    roles : iterable of str
        The roles its certificate names (:func:`triflex_bringup.roles.roles_of_uris`).
    claim : callable, optional
        ``claim(prefix, filter)`` is called with the connection's GUID prefix when it is first
        seen (and this filter), and returns why it may not have it (another connection has
        it), or None.
    bind : callable, optional
        ``bind(locator, filter)`` is called with the locator of each request to bind the
        connection (:func:`bind_locator`), and returns why it may not bind it, or None.

    Attributes
    ----------
    refused : collections.Counter
        Submessages and frames dropped or replaced, by what they were (``'writer on
        rt/agent2/cmd_vel'`` for its announcement and its samples, ``'speaks for another
        participant'``, ...).
    unannounced : int
        Samples and heartbeats dropped from writers not (yet) announced: Fast DDS may send a
        few before its announcement has passed, and sends them again.
    prefix : bytes or None
        The connection's GUID prefix, once seen.
    """

    def __init__(self, roles: Iterable[str],
                 claim: Optional[Callable[[bytes, 'MemberFilter'], Optional[str]]] = None,
                 bind: Optional[Callable[[tuple, 'MemberFilter'], Optional[str]]] = None):
        self.roles = frozenset(roles)
        self._claim, self._bind = claim, bind
        self.prefix: Optional[bytes] = None
        self.refused: Counter = Counter()
        self.unannounced = 0
        self._writers: Set[bytes] = set()       # entity ids of writers it may have
        self._refused: Dict[bytes, str] = {}    # entity ids of writers it may not have

    def judge(self, whole: bytes) -> Tuple[Optional[bytes], List[str]]:
        """Return what to send the hub for frame ``whole`` (None: nothing) and what is new.

        The second item lists the kinds of refusal seen for the first time in this frame.

        Raises
        ------
        FrameError
            If the connection may not have its GUID prefix (the caller closes it).
        """
        port = int.from_bytes(whole[12:14], 'little')
        body = whole[HEADER:]
        if port == 0:                           # a control message of the transport
            if body[:1] == BIND_REQUEST and self._bind is not None:
                why = self._bind(bind_locator(body), self)
                if why:
                    raise FrameError(why)
            return whole, []
        new: List[str] = []
        if len(body) < 20 or body[:4] != b'RTPS':
            return None, self._refuse('not an RTPS message', new)
        prefix = body[8:20]
        if self.prefix is None:
            why = self._claim(prefix, self) if self._claim else None
            if why:
                raise FrameError(why)
            self.prefix = prefix
        elif prefix != self.prefix:
            return None, self._refuse('speaks for another participant', new)
        try:
            kept, changed = self._submessages(body, new)
        except (ValueError, struct.error):
            return None, self._refuse('malformed RTPS message', new)
        if kept is None:
            return None, new
        if not changed:
            return whole, new
        return frame(kept, port), new

    def _submessages(self, body: bytes, new: List[str]) -> Tuple[Optional[bytes], bool]:
        """Return the body with each submessage judged (None: drop it all), and if it changed."""
        parts = [body[:20]]
        changed = carries = False
        pos, end = 20, len(body)
        while pos + 4 <= end:
            sid, flags = body[pos], body[pos + 1]
            length = int.from_bytes(body[pos + 2:pos + 4], 'little' if flags & 1 else 'big')
            if pos + 4 + length > end:
                raise ValueError('a submessage past the message')
            if length == 0 and sid not in (PAD, INFO_TS):
                stop = nxt = end                # the last submessage: to the message's end
            else:                               # the next starts 4-aligned, as Fast DDS reads
                stop, nxt = pos + 4 + length, min(end, pos + 4 + ((length + 3) & ~3))
            sub = body[pos:stop]
            if sid == INFO_SRC and sub[12:24] != self.prefix:
                self._refuse('speaks for another participant', new)
                return None, True
            verdict = self._submessage(sid, flags, sub, new) if sid in _WRITER_AT else sub
            if verdict is sub:
                parts.append(body[pos:nxt])
                carries = carries or sid not in _CONTEXT
            else:
                changed = True
                if verdict:
                    parts.append(verdict)
                    carries = True
            pos = nxt
        if changed and not carries:
            return None, True                   # nothing left but time stamps and addresses
        return b''.join(parts), changed

    def _submessage(self, sid: int, flags: int, sub: bytes, new: List[str]) -> bytes:
        """Return a writer's submessage as kept (``sub``), replaced, or dropped (``b''``)."""
        at = _WRITER_AT[sid]
        writer = sub[at:at + 4]
        if writer[3] & 0xc0 != 0xc0:            # a user writer: known and allowed, or not
            if writer in self._writers:
                return sub
            if writer in self._refused:
                self._refuse(self._refused[writer], new)
            else:
                self.unannounced += 1
            return b''
        if writer not in BUILTIN_WRITERS:
            self._refuse('a built-in writer no participant has', new)
            return b''
        if writer not in DISCOVERY:
            return sub
        reader = sub[at - 4:at]
        if sid == DATA_FRAG:
            what = 'a discovery sample in fragments'
        elif sid != DATA:
            return sub
        elif reader not in (UNKNOWN_ENTITY, DISCOVERY[writer]):
            what = 'a discovery sample for another reader'
        else:
            what = self._discovery(writer, flags, sub)
        if what is None:
            return sub
        self._refuse(what, new)
        if writer == SPDP_WRITER:
            return b''                          # best effort: nothing waits for it
        little = bool(flags & 1)
        high, low = struct.unpack_from('<iI' if little else '>iI', sub, 16)
        return gap(sub[8:12], writer, (high << 32) | low)

    def _discovery(self, writer: bytes, flags: int, sub: bytes) -> Optional[str]:
        """Say what is wrong with a discovery sample (None: nothing); note its writers.

        Strict where Fast DDS is lenient, so that both read the same sample: its inline
        QoS where Fast DDS writes it, no parameter that names an endpoint or a topic twice
        or with a flag bit, every GUID it names (inline or in its data) the member's own,
        and a topic name as Fast DDS writes one.
        """
        little = bool(flags & 1)
        if int.from_bytes(sub[6:8], 'little' if little else 'big') != 16:
            return 'a discovery sample with its inline QoS out of place'
        if flags & 0x08:
            return 'a discovery sample as a key'
        inline, payload_at = parameters(sub, 24, little) if flags & 0x02 else ([], 24)
        if not flags & 0x04:                     # no data: a disposal, by its inline key
            return self._judge_guids(inline, need=PID_KEY_HASH)
        if writer == LIVELINESS_WRITER:
            return self._judge_guids(inline) or (
                None if sub[payload_at + 4:payload_at + 16] == self.prefix
                else 'speaks for another participant')
        scheme = sub[payload_at:payload_at + 2]
        if scheme[1:2] not in (b'\x03', b'\x02'):   # PL_CDR_LE, PL_CDR_BE
            return 'a discovery sample not in PL_CDR'
        params, _ = parameters(sub, payload_at + 4, scheme[1] == 3)
        wrong = self._judge_guids(inline) or self._judge_guids(params)
        if wrong:
            return wrong
        if writer == SPDP_WRITER:
            return None if _one(params, PID_PARTICIPANT_GUID) else 'a participant without its GUID'
        guid = _one(params, PID_ENDPOINT_GUID) or _one(inline, PID_KEY_HASH) \
            or _one(params, PID_KEY_HASH)
        if guid is None:
            return 'an endpoint without its GUID'
        if writer == SEDP_SUB_WRITER:
            return None                         # a reader: reading is open
        topic = _string(_one(params, PID_TOPIC_NAME) or b'', scheme[1] == 3)
        if topic is None:
            return 'a topic name not as Fast DDS writes one'
        entity = guid[12:16]
        if entity in self._refused or not roles_mod.may_write(self.roles, topic):
            self._writers.discard(entity)
            self._refused.setdefault(entity, f'writer on {topic}')
            return self._refused[entity]
        self._writers.add(entity)
        return None

    def _judge_guids(self, params: List[Tuple[int, bytes]],
                     need: Optional[int] = None) -> Optional[str]:
        """Say what is wrong with the GUIDs and names of a parameter list (None: nothing).

        Each parameter that names a participant or an endpoint (or a topic, or a sample's
        state) is there once at most, without a flag bit; each GUID is 16 bytes and the
        member's own; ``need``: a parameter that must be there.
        """
        seen = set()
        for pid, value in params:
            base = pid & 0x3fff                 # a vendor's own ids (0x8000 set) mean else
            if pid < 0x8000 and base in _STRICT_PIDS and pid != base or pid in (0x3f01, 0x3f02):
                return f'a discovery sample with parameter {pid:#06x}'
            if pid in _STRICT_PIDS:
                if pid in seen:
                    return 'a discovery sample naming a parameter twice'
                seen.add(pid)
            if pid in _GUID_PIDS and (len(value) != 16 or value[:12] != self.prefix):
                return 'speaks for another participant'
        if need is not None and need not in seen:
            return 'a disposal without its key'
        return None

    def _refuse(self, what: str, new: List[str]) -> List[str]:
        if what not in self.refused:
            new.append(what)
        self.refused[what] += 1
        return new
