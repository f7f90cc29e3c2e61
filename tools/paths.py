"""Where things are in the triflex checkout, for the developer tools and the tests.

The installed parts (scenarios, executables) are found by :mod:`triflex_bringup.paths`;
this is the source tree: the repository root from this file's own location.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ['ROOT', 'WORKSPACE', 'SOURCES', 'SCENARIOS', 'DOCS', 'RUNS']

#: The repository root (the folder holding ``ros_ws``, ``scripts``, ``tools``).
ROOT = Path(__file__).resolve().parents[1]
#: The colcon workspace.
WORKSPACE = ROOT / 'ros_ws'
#: Its packages' sources.
SOURCES = WORKSPACE / 'src'
#: The scenario parameter files in the source tree (what colcon installs).
SCENARIOS = SOURCES / 'triflex_bringup' / 'scenarios'
#: The documentation.
DOCS = ROOT / 'docs'
#: The checkout's run folders (``scripts/run.sh`` without ``--out``).
RUNS = ROOT / 'runs'
