"""Hosts emulated with Linux network namespaces: the cross-host tests and benchmark.

:class:`Hosts` (a context manager; root only) makes one namespace per host,
``tfx<run>h<n>``, each with ``lo`` up and one interface ``eth0`` holding the
address ``10.231.<run % 250>.<n>/24``, joined by a veth pair to a bridge
``br0`` in a namespace of the run's own, ``tfx<run>br``.  Nothing is made,
addressed or routed in the machine's own namespace: both ends of each veth
are created straight inside the run's namespaces (``ip -n``), so the
machine's interfaces and routes are never touched.  The run id is this
process's pid (parallel runs do not collide; an address reused by two runs
lives in two separate bridges).  Every namespace of the run id, leftovers of
an earlier process with the same pid included, is removed on entry and on
every exit path (``finally``; the veths go with their namespaces), and so are
those of runs whose process no longer exists.

``multicast=True`` adds the route of 224.0.0.0/4 by ``eth0`` (a LAN with
multicast); with ``False`` the bridge's ports do not flood multicast
(``mcast_flood off``) and there is no such route, so a multicast datagram
reaches no other host.

Used by ``tests/test_hosts.py``, ``tests/test_partitions.py`` (through
``tests/netns.py``, which re-exports this module) and the benchmark's
cross-host section (:mod:`tools.benchmark.hosts`).

Run as a script, ``python tools/netns.py probe SECONDS [NAME [EXPECT,...]]``
prints (JSON) the names of the ROS nodes it
saw on its domain within that time: the tests run it inside a namespace to see
what reaches that host.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from typing import List, Mapping, Optional, Sequence

__all__ = ['PREFIX', 'available', 'Hosts', 'probe', 'main']

PREFIX = 'tfx'


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return _run('ip', *args, check=check)


def _run(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    proc = subprocess.run(list(args), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                          text=True, timeout=20)
    if check and proc.returncode != 0:
        raise OSError(f"{' '.join(args)}: {proc.stderr.strip() or proc.returncode}")
    return proc


def available() -> Optional[str]:
    """None if namespaces can be made here, else why not (the skip reason)."""
    if os.geteuid() != 0:
        return 'network namespaces need root (the tests run as uid %d)' % os.geteuid()
    if shutil.which('ip') is None:
        return 'no ip command (iproute2)'
    name = f'{PREFIX}{os.getpid()}probe'
    try:
        _ip('netns', 'add', name)
    except (OSError, subprocess.SubprocessError) as exc:
        return f'ip netns does not work here: {exc}'
    _ip('netns', 'del', name, check=False)
    return None


class Hosts:
    """``n`` hosts on one emulated Ethernet segment.

    Parameters
    ----------
    n : int
        How many hosts (1 to 200).
    multicast : bool
        Whether multicast works between them (see the module's text).
    run_id : int, optional
        Default: this process's pid.

    Attributes
    ----------
    names : list of str
        The namespace of host 1, 2, ... (index 0 is host 1).
    addresses : list of str
        Their IPv4 addresses.
    """

    def __init__(self, n: int, multicast: bool = True, run_id: Optional[int] = None):
        if not 1 <= n <= 200:
            raise ValueError(f'1 to 200 hosts, not {n}')
        self.run_id = os.getpid() if run_id is None else int(run_id)
        self.prefix = f'{PREFIX}{self.run_id}'
        self.bridge_ns = f'{self.prefix}br'
        self.names = [f'{self.prefix}h{i}' for i in range(1, n + 1)]
        self.addresses = [f'10.231.{self.run_id % 250}.{i}' for i in range(1, n + 1)]
        self.multicast = multicast

    # -- making and removing -------------------------------------------------------

    def leftovers(self) -> List[str]:
        """Namespaces of this run id that exist now."""
        out = _ip('netns', 'list', check=False).stdout
        names = [line.split()[0] for line in out.splitlines() if line.strip()]
        return [m for m in names if m == self.bridge_ns
                or (m.startswith(self.prefix + 'h') and m[len(self.prefix) + 1:].isdigit())]

    @staticmethod
    def orphans() -> List[str]:
        """Namespaces of this module whose run's process is gone (a run killed
        with SIGKILL cannot clean up after itself)."""
        out = _ip('netns', 'list', check=False).stdout
        found = []
        for line in out.splitlines():
            m = re.fullmatch(PREFIX + r'([0-9]+)(br|h[0-9]+)', line.split()[0] if line else '')
            if m and not os.path.exists(f'/proc/{m.group(1)}'):
                found.append(m.group(0))
        return found

    def remove(self) -> None:
        """Delete every namespace of this run id (their veths and bridge go too).

        A process still running in one is killed first, and said on stderr: a namespace
        whose process lives on is not freed, and the process (a node whose host is gone)
        would go on using the machine.
        """
        for name in self.leftovers():
            self._kill_left_in(name)
            _ip('netns', 'del', name, check=False)

    @staticmethod
    def _kill_left_in(name: str) -> None:
        """SIGKILL every process left in namespace ``name``, and say which."""
        listed = _run('ip', 'netns', 'pids', name, check=False)
        pids = [int(p) for p in (listed.stdout or '').split() if p.isdigit()]
        for pid in pids:
            try:
                with open(f'/proc/{pid}/cmdline', 'rb') as fh:
                    what = fh.read().replace(b'\0', b' ').decode(errors='replace')[:200]
                os.kill(pid, signal.SIGKILL)
            except (OSError, ProcessLookupError):
                continue
            print(f'[netns] killed pid {pid}, left in {name}: {what}', file=sys.stderr,
                  flush=True)

    def create(self) -> 'Hosts':
        """Make the namespaces, the bridge and the links (removing leftovers of
        this run id, and of runs whose process is gone, first)."""
        for name in self.orphans():
            _ip('netns', 'del', name, check=False)
        self.remove()
        try:
            _ip('netns', 'add', self.bridge_ns)
            br = ('-n', self.bridge_ns)
            _ip(*br, 'link', 'set', 'lo', 'up')
            _ip(*br, 'link', 'add', 'br0', 'type', 'bridge')
            # Multicast: with snooping on and no querier the bridge floods every
            # multicast frame (learnt groups are not used), to the ports with
            # mcast_flood on only: on for a LAN with multicast, off for one without.
            _ip(*br, 'link', 'set', 'br0', 'type', 'bridge', 'mcast_snooping', '1',
                'mcast_querier', '0')
            _ip(*br, 'link', 'set', 'br0', 'up')
            for i, (ns, addr) in enumerate(zip(self.names, self.addresses), start=1):
                _ip('netns', 'add', ns)
                _ip('-n', ns, 'link', 'set', 'lo', 'up')
                _ip(*br, 'link', 'add', f'v{i}', 'type', 'veth', 'peer', 'name', 'eth0',
                    'netns', ns)
                _ip(*br, 'link', 'set', f'v{i}', 'master', 'br0')
                _ip(*br, 'link', 'set', f'v{i}', 'up')
                _ip('-n', ns, 'addr', 'add', f'{addr}/24', 'dev', 'eth0')
                if not self.multicast:
                    _run('bridge', '-n', self.bridge_ns, 'link', 'set', 'dev', f'v{i}',
                         'mcast_flood', 'off')
                _ip('-n', ns, 'link', 'set', 'eth0', 'up')
                if self.multicast:
                    _ip('-n', ns, 'route', 'add', '224.0.0.0/4', 'dev', 'eth0')
        except BaseException:
            self.remove()
            raise
        return self

    def __enter__(self) -> 'Hosts':
        return self.create()

    def __exit__(self, *exc) -> None:
        self.remove()

    # -- using -------------------------------------------------------------------

    def link(self, host: int, up: bool) -> None:
        """Bring host ``host``'s (1-based) link down or up, at both ends of
        its veth (a cable pulled or plugged back)."""
        state = 'up' if up else 'down'
        _ip('-n', self.names[host - 1], 'link', 'set', 'eth0', state)
        _ip('-n', self.bridge_ns, 'link', 'set', f'v{host}', state)

    def prefix_argv(self, host: int, argv: Sequence[str]) -> List[str]:
        """``argv`` run in host ``host``'s namespace (``ip netns exec``)."""
        return ['ip', 'netns', 'exec', self.names[host - 1], *[str(a) for a in argv]]

    def run(self, host: int, argv: Sequence[str], env: Optional[Mapping[str, str]] = None,
            timeout: float = 60.0) -> subprocess.CompletedProcess:
        """Run ``argv`` in host ``host``'s namespace with ``env``; its result (text)."""
        return subprocess.run(self.prefix_argv(host, argv), env=dict(env or os.environ),
                              stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, timeout=timeout)

    def peers(self) -> str:
        """Every host's address as ``ROS_STATIC_PEERS`` takes them (``a;b;c``)."""
        return ';'.join(self.addresses)


def probe(seconds: float, name: str = 'triflex_probe',
          expect: Sequence[str] = ()) -> List[str]:
    """The names of the other ROS nodes seen on ``ROS_DOMAIN_ID`` within
    ``seconds`` wall seconds (from this process's environment), sorted; the
    probe itself is the node ``name``.  It returns as soon as it has seen
    every name of ``expect`` (if any)."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    seen = set()
    try:
        node = rclpy.create_node(name, context=context, enable_rosout=False,
                                 start_parameter_services=False)
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline and not (expect and set(expect) <= seen):
            seen.update(n for n, _ in node.get_node_names_and_namespaces())
            time.sleep(0.05)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    seen.discard(name)
    return sorted(seen)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``probe SECONDS [NAME [EXPECT,...]]``: run :func:`probe`, print its JSON; exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not (2 <= len(argv) <= 4 and argv[0] == 'probe'):
        sys.exit('usage: python tools/netns.py probe SECONDS [NAME [EXPECT,...]]')
    args = argv[2:]
    expect = args[1].split(',') if len(args) > 1 and args[1] else ()
    print(json.dumps(probe(float(argv[1]), *args[:1], expect=expect)), flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
