"""Where the installed parts of triflex are: the one place for install paths.

Everything is found through the ament index of the sourced workspace (what ``ros2 run``
and ``ros2 launch`` use), so nothing here depends on the working directory or on where the
source tree is: the node executables are ``<prefix>/lib/<pkg>/<exe>``, the scenarios and
configs are in ``<prefix>/share/triflex_bringup``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Dict, Tuple

from ament_index_python.packages import get_package_prefix, get_package_share_directory

__all__ = ['SHARE', 'SCENARIOS', 'CONFIG', 'LAUNCH', 'runs_folder', 'EXECUTABLES',
           'executable', 'command', 'kind']

#: The installed share folder of triflex_bringup.
SHARE = Path(get_package_share_directory('triflex_bringup'))
#: The scenario parameter files (``<name>.yaml``) as installed.
SCENARIOS = SHARE / 'scenarios'
#: The RViz and Foxglove configurations.
CONFIG = SHARE / 'config'
#: The launch files.
LAUNCH = SHARE / 'launch'


def runs_folder() -> Path:
    """Return the default parent of a run's folder (``scripts/run.sh`` without ``--out``).

    ``$TRIFLEX_ROOT/runs`` when the triflex scripts set up the environment (the checkout's
    ``runs/``), else ``runs`` in the working directory.
    """
    root = os.environ.get('TRIFLEX_ROOT')
    return Path(root) / 'runs' if root else Path(os.path.abspath('runs'))


#: Package and executable name of each kind of node.
EXECUTABLES: Dict[str, Tuple[str, str]] = {
    'simulator': ('triflex_sim', 'simulator'),
    'agent': ('triflex_agents', 'agent'),
    'relay': ('triflex_agents', 'relay'),
    'monitor': ('triflex_sim', 'monitor'),
    'recorder': ('triflex_sim', 'recorder'),
    'markers': ('triflex_sim', 'markers'),
    'live': ('triflex_sim', 'live'),
    'formation': ('triflex_bringup', 'formation'),
}


def kind(role: str) -> str:
    """Return the kind of node a role is.

    ``agent`` for ``agent1``..., ``relay`` for ``relay1``..., else the role.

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
    """Return the installed executable of a role's node.

    The executable of ``role`` (``simulator``, ``agent``, ``agent<i>``, ``monitor``...):
    ``<prefix>/lib/<pkg>/<exe>``, as ``ros2 run`` finds it.

    Raises
    ------
    ament_index_python.packages.PackageNotFoundError
        If the package is not installed in the sourced workspace.
    """
    pkg, exe = EXECUTABLES[kind(role)]
    return Path(get_package_prefix(pkg)) / 'lib' / pkg / exe


def command(name: str) -> Path:
    """Return the installed user command ``name`` of triflex_bringup.

    The command (``run``, ``node``, ``replay``, ``view``, ``check``, ``certs``, ``plot``) is what
    ``ros2 run triflex_bringup <name>`` runs.
    """
    return Path(get_package_prefix('triflex_bringup')) / 'lib' / 'triflex_bringup' / name
