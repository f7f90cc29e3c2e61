"""Hosts emulated with Linux network namespaces, for the cross-host tests.

The code is :mod:`tools.netns` (the benchmark's cross-host section uses it
too); this module re-exports it under the name the tests import, ``netns``.
The probe runs as a script: ``python tools/netns.py probe SECONDS [NAME
[EXPECT,...]]`` (see :func:`tools.netns.main`).
"""

from tools.netns import PREFIX, Hosts, available, main, probe

__all__ = ['PREFIX', 'available', 'Hosts', 'probe', 'main']
