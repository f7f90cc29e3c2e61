"""Choosing a free ROS_DOMAIN_ID on this machine.

DDS discovery is machine-wide, so concurrent runs (or a user's other ROS
work) must not share a domain.  A domain ``d`` uses the UDP ports
``7400 + 250 d`` to ``7400 + 250 d + 249`` (the RTPS port mapping, DDSI-RTPS
9.6.1.1, default parameters); a domain none of whose ports is bound on this
machine is free.  ``python -m triflex_ros.domain`` prints one.
"""

from __future__ import annotations

import random
from typing import Iterable, Optional, Set

__all__ = ['bound_udp_ports', 'domain_in_use', 'free_domain_id']

#: Domains tried: 0 is everybody's default, and the RTPS ports of a domain above 100
#: reach Linux's ephemeral port range (32768 and up: 7400 + 250 * 101 + 249 = 32899).
CANDIDATES = range(1, 101)


def bound_udp_ports(tables: Iterable[str] = ('/proc/net/udp', '/proc/net/udp6')) -> Set[int]:
    """Local UDP ports bound on this machine (Linux /proc)."""
    ports = set()
    for table in tables:
        try:
            with open(table, encoding='ascii') as fh:
                next(fh, None)
                for line in fh:
                    fields = line.split()
                    if len(fields) > 1:
                        ports.add(int(fields[1].rsplit(':', 1)[1], 16))
        except OSError:
            continue
    return ports


def domain_in_use(domain: int, ports: Optional[Set[int]] = None) -> bool:
    """Whether any RTPS port of ``domain`` is bound."""
    ports = bound_udp_ports() if ports is None else ports
    base = 7400 + 250 * domain
    return any(base <= p < base + 250 for p in ports)


def free_domain_id(rng: Optional[random.Random] = None) -> int:
    """Return a random domain id in 1..100 with no bound RTPS port.

    Raises
    ------
    RuntimeError
        If every candidate is in use.
    """
    rng = rng or random.SystemRandom()
    ports = bound_udp_ports()
    order = list(CANDIDATES)
    rng.shuffle(order)
    for d in order:
        if not domain_in_use(d, ports):
            return d
    raise RuntimeError('no free ROS domain id in 1..100')


if __name__ == '__main__':
    print(free_domain_id())
