"""Where things are in a triflex checkout: the one place for install paths.

The repository root is found from this file's own location, so nothing
here depends on the working directory or on how ros_ws was installed.
The node executables are the ones colcon installs under ``ros_ws/install``
(``<pkg>/lib/<pkg>/<exe>``, the layout ``ros2 run`` uses).
"""

from __future__ import annotations

from pathlib import Path
from typing import Dict, Tuple

__all__ = ['ROOT', 'WORKSPACE', 'INSTALL', 'SCENARIOS', 'RUNS', 'EXECUTABLES', 'executable',
           'kind']

#: The repository root (the folder holding ``ros_ws``, ``scripts``, ``tools``).
ROOT = Path(__file__).resolve().parents[1]
#: The colcon workspace.
WORKSPACE = ROOT / 'ros_ws'
#: What ``colcon build`` installs.
INSTALL = WORKSPACE / 'install'
#: The scenario parameter files (``<name>.yaml``), in the source tree.
SCENARIOS = WORKSPACE / 'src' / 'triflex_sim' / 'scenarios'
#: Default parent of a run's folder (``scripts/run.sh`` without ``--out``).
RUNS = ROOT / 'runs'

#: Package and executable name of each kind of node.
EXECUTABLES: Dict[str, Tuple[str, str]] = {
    'simulator': ('triflex_sim', 'simulator'),
    'agent': ('triflex_agents', 'agent'),
    'relay': ('triflex_agents', 'relay'),
    'monitor': ('triflex_sim', 'monitor'),
    'recorder': ('triflex_sim', 'recorder'),
    'markers': ('triflex_sim', 'markers'),
    'live': ('triflex_sim', 'live'),
}


def kind(role: str) -> str:
    """The kind of node a role is: ``agent`` for ``agent1``..., ``relay`` for ``relay1``...,
    else the role.

    Raises
    ------
    ValueError
        If the role names no triflex node.
    """
    k = next((p for p in ('agent', 'relay') if role.startswith(p) and role[5:].isdigit()), role)
    if k not in EXECUTABLES:
        raise ValueError(f'no triflex node {role!r}; roles are agent<i>, '
                         + ', '.join(k for k in EXECUTABLES if k != 'agent'))
    return k


def executable(role: str) -> Path:
    """The installed executable of ``role`` (``simulator``, ``agent``,
    ``agent<i>`` or ``monitor``): ``ros_ws/install/<pkg>/lib/<pkg>/<exe>``.

    The path is returned whether or not ros_ws has been built.
    """
    pkg, exe = EXECUTABLES[kind(role)]
    return INSTALL / pkg / 'lib' / pkg / exe
