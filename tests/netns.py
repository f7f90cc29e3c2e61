"""Hosts emulated with Linux network namespaces, for the cross-host tests.

The code is :mod:`tools.netns` (the benchmark's cross-host section uses it
too); this module re-exports it under the name the tests import, ``netns``,
and runs its probe as a script: ``python tests/netns.py probe SECONDS [NAME
[EXPECT,...]]`` (see :func:`tools.netns.main`).
"""

import pathlib
import sys

if __name__ == '__main__':          # a script: the repository root holds ``tools``
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from tools.netns import PREFIX, Hosts, available, main, probe  # noqa: E402

__all__ = ['PREFIX', 'available', 'Hosts', 'probe', 'main']

if __name__ == '__main__':
    sys.exit(main())
