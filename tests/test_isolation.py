"""DDS traffic of a run stays on this machine, seen packet by packet.

While a free-running formation (five node processes, the default set-up:
discovery on localhost and triflex's Fast DDS profile) runs on its own
domain ``d``, a packet socket (AF_PACKET, ETH_P_ALL: every interface, both
directions; root or CAP_NET_RAW) captures every UDP datagram whose source or
destination port is one of the domain's RTPS ports, ``7400 + 250 d`` to
``7400 + 250 d + 249`` (DDSI-RTPS 9.6.1.1, default port mapping; see
triflex_ros.domain).  A kernel filter passes only those, so unrelated
traffic on the machine neither counts nor fills the socket's buffer.

Loopback must carry many of them (the capture works: some 1000 a second
here) and none may leave by another interface, while every DDS socket of the
domain is bound to 127.0.0.1.  Datagrams arriving on another interface are
counted and printed but not failed on: they are another host's (the run's
would need one of its own to have left first).
"""

import ctypes
import os
import pathlib
import socket
import struct
import threading
import time
from collections import Counter

import pytest

from scenarios import FREE_TRIANGLE
from test_processes import Graph, last_t, wait_for

pytestmark = [pytest.mark.processes, pytest.mark.timeout(180)]

ETH_P_ALL, ETH_P_IP, ETH_P_IPV6 = 0x0003, 0x0800, 0x86DD
PACKET_OUTGOING = 4                  # linux/if_packet.h: sent by this host
SOL_PACKET, PACKET_STATISTICS = 263, 6
SO_ATTACH_FILTER, SO_RCVBUFFORCE = 26, 33
UDP = 17


def domain_ports(domain):
    """The RTPS ports of ``domain`` that only DDS listens on: the range
    minus the ephemeral ports (for d = 101 the range reaches 32899, and an
    unrelated socket may send from 32768 up)."""
    base = 7400 + 250 * domain
    try:
        eph_low = int(pathlib.Path('/proc/sys/net/ipv4/ip_local_port_range').read_text()
                      .split()[0])
    except (OSError, ValueError, IndexError):
        eph_low = 32768
    high = base + 249 if base + 249 < eph_low else eph_low - 1
    assert high - base >= 100, (base, eph_low)      # the participants' ports are kept
    return base, high


def _domain_sockets(domain):
    """Local addresses (hex, as in /proc/net/udp*) of the UDP sockets bound
    to a port of ``domain``."""
    base = 7400 + 250 * domain
    found = []
    for table in ('/proc/net/udp', '/proc/net/udp6'):
        for line in pathlib.Path(table).read_text().splitlines()[1:]:
            addr, port = line.split()[1].rsplit(':', 1)
            if base <= int(port, 16) < base + 250:
                found.append(addr)
    return found


def bpf_udp_ports(low, high, snap=96):
    """A classic BPF program (linux/filter.h) for a SOCK_DGRAM packet socket,
    which sees each packet from its network header: keep ``snap`` bytes of
    an IPv4 (first fragment) or IPv6 UDP datagram with a port in
    ``[low, high]``, drop the rest."""
    skf_ad_protocol = 0xFFFFF000               # SKF_AD_OFF + SKF_AD_PROTOCOL: the ethertype
    return [                                   # (code, jt, jf, k); jt/jf skip that many
        (0x28, 0, 0, skf_ad_protocol),         # 0: ldh ethertype
        (0x15, 0, 6, ETH_P_IP),                # 1: IPv4? else to 8
        (0x30, 0, 0, 9),                       # 2: ldb [9], IPv4 protocol
        (0x15, 0, 15, UDP),                    # 3: not UDP: drop
        (0x28, 0, 0, 6),                       # 4: ldh [6], flags and fragment offset
        (0x45, 13, 0, 0x1FFF),                 # 5: a later fragment (no UDP header): drop
        (0xB1, 0, 0, 0),                       # 6: ldxb 4*([0]&0xf), X = IPv4 header length
        (0x05, 0, 0, 4),                       # 7: ja 12
        (0x15, 0, 10, ETH_P_IPV6),             # 8: IPv6? else drop
        (0x30, 0, 0, 6),                       # 9: ldb [6], next header
        (0x15, 0, 8, UDP),                     # 10: not UDP: drop
        (0x01, 0, 0, 40),                      # 11: ldx #40, X = IPv6 header length
        (0x48, 0, 0, 0),                       # 12: ldh [x+0], source port
        (0x35, 0, 1, low),                     # 13: < low: to 15
        (0x25, 0, 3, high),                    # 14: <= high: accept
        (0x48, 0, 0, 2),                       # 15: ldh [x+2], destination port
        (0x35, 0, 2, low),                     # 16: < low: drop
        (0x25, 1, 0, high),                    # 17: > high: drop, else accept
        (0x06, 0, 0, snap),                    # 18: accept, keeping snap bytes
        (0x06, 0, 0, 0),                       # 19: drop
    ]


class Capture(threading.Thread):
    """UDP datagrams to or from ``ports`` on every interface, in a thread.

    ``seen`` counts them by (interface, outgoing, source port, destination
    port); ``stats()`` is the kernel's (packets, drops) for the socket."""

    def __init__(self, ports):
        super().__init__(daemon=True)
        self.ports = ports
        self.seen = Counter()
        self._lock = threading.Lock()
        self._done = threading.Event()
        self.sock = socket.socket(socket.AF_PACKET, socket.SOCK_DGRAM, socket.htons(ETH_P_ALL))
        try:                                   # above rmem_max: needs CAP_NET_ADMIN
            self.sock.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, 16 << 20)
        except PermissionError:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 16 << 20)
        prog = bpf_udp_ports(*ports)
        code = b''.join(struct.pack('HBBI', *ins) for ins in prog)    # struct sock_filter
        self._filter = ctypes.create_string_buffer(code)                   # kept alive
        fprog = struct.pack('HL', len(prog), ctypes.addressof(self._filter))  # sock_fprog
        self.sock.setsockopt(socket.SOL_SOCKET, SO_ATTACH_FILTER, fprog)
        # Packets queued before the filter was attached are not filtered: drain them.
        self.sock.setblocking(False)
        while True:
            try:
                self.sock.recv(1)
            except BlockingIOError:
                break
        self.stats()
        self.sock.settimeout(0.1)

    @staticmethod
    def udp_ports(proto, data):
        """(source, destination) port of an IPv4 or IPv6 UDP packet, else None."""
        if proto == ETH_P_IP and len(data) >= 20 and data[9] == UDP \
                and not struct.unpack_from('!H', data, 6)[0] & 0x1FFF:
            off = (data[0] & 0x0F) * 4
        elif proto == ETH_P_IPV6 and len(data) >= 48 and data[6] == UDP:
            off = 40
        else:
            return None
        return struct.unpack_from('!HH', data, off) if len(data) >= off + 4 else None

    def run(self):
        low, high = self.ports
        while not self._done.is_set():
            try:
                data, (ifname, proto, pkttype, *_) = self.sock.recvfrom(256)
            except socket.timeout:
                continue
            ports = self.udp_ports(proto, data)
            if ports and any(low <= p <= high for p in ports):
                with self._lock:
                    self.seen[(ifname, pkttype == PACKET_OUTGOING) + ports] += 1

    def stats(self):
        return struct.unpack('II', self.sock.getsockopt(SOL_PACKET, PACKET_STATISTICS, 8))

    def stop(self):
        self._done.set()
        self.join(timeout=5)
        drops = self.stats()[1]
        self.sock.close()
        return drops

    def counts(self):
        with self._lock:
            return dict(self.seen)

    def count(self, lo, outgoing=None, exclude=()):
        """Datagrams seen on loopback (``lo``) or on the other interfaces, sent
        or received or both (``outgoing`` None), but those with ports in ``exclude``."""
        return sum(n for (ifname, out, *ports), n in self.counts().items()
                   if (ifname == 'lo') == lo and outgoing in (None, out)
                   and tuple(ports) not in exclude)

    def saw(self, ports):
        return any(tuple(k[2:]) == ports for k in self.counts())


def probe(family, address, dport):
    """Send one datagram to ``address:dport``; its (source, destination) ports."""
    with socket.socket(family, socket.SOCK_DGRAM) as s:
        s.sendto(b'triflex capture probe', (address, dport))
        return s.getsockname()[1], dport


def open_capture(ports):
    """A :class:`Capture`, or skip the test saying why there cannot be one."""
    if not hasattr(socket, 'AF_PACKET'):
        pytest.skip('no AF_PACKET sockets on this system (Linux only)')
    try:
        return Capture(ports)
    except PermissionError as exc:
        pytest.skip(f'capturing packets needs root or CAP_NET_RAW ({exc})')


def test_dds_traffic_stays_on_this_machine(tmp_path):
    """No datagram of the run's domain leaves by an interface but loopback
    (and many go by loopback) in its first 10 s, and every DDS socket of the
    domain is bound to 127.0.0.1, with the default environment: discovery
    LOCALHOST, triflex's Fast DDS profile."""
    assert os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE') == 'LOCALHOST'
    assert os.environ.get('FASTRTPS_DEFAULT_PROFILES_FILE', '').endswith('fastdds_localhost.xml')
    graph = Graph(tmp_path, FREE_TRIANGLE)
    domain = int(graph.env['ROS_DOMAIN_ID'])
    ports = domain_ports(domain)
    cap = open_capture(ports)
    cap.start()
    try:
        # The capture itself: a datagram to an unused port of the domain is seen
        # on loopback, through the kernel filter and the decoder (IPv6 where there is ::1).
        probes = {probe(socket.AF_INET, '127.0.0.1', ports[1])}
        if socket.has_ipv6:
            try:
                probes.add(probe(socket.AF_INET6, '::1', ports[1]))
            except OSError:
                pass
        assert wait_for(lambda: all(cap.saw(p) for p in probes), 5), (probes, cap.counts())
        graph.start_all()
        t0 = time.monotonic()
        csv_path = graph.out / 'metrics.csv'
        assert wait_for(lambda: last_t(csv_path) >= 3.0, 60), graph.log('simulator')
        socks = _domain_sockets(domain)
        assert len(socks) >= 10
        assert set(socks) == {'0100007F'}, socks                # 127.0.0.1, little-endian hex
        wait_for(lambda: time.monotonic() - t0 > 10.0, 15)       # let the capture run on
    finally:
        graph.close()
        drops = cap.stop()
    lo = cap.count(lo=True, exclude=probes)
    out = cap.count(lo=False, outgoing=True)
    inbound = cap.count(lo=False, outgoing=False)
    print(f'domain {domain} (UDP ports {ports[0]}..{ports[1]}): {lo} datagrams on lo, {out} sent '
          f'and {inbound} received on other interfaces in {time.monotonic() - t0:.1f} s; '
          f'{drops} dropped by the capture')
    assert drops == 0                      # the capture saw every packet the filter passed
    assert lo >= 100, cap.counts()         # the run's own traffic is seen (positive control)
    assert out == 0, {k: n for k, n in cap.counts().items() if k[0] != 'lo'}
