"""What the user's commands are given: a scenario by name or path, and what follows from it.

:func:`find_scenario` resolves a name among the installed scenarios
(:data:`triflex_bringup.paths.SCENARIOS`) or a file path; :func:`view_params` reads the
viewing nodes' values from a scenario; :data:`LIVE_PORT` is the live view's default port.
``run``, ``node``, ``view`` and ``check`` share them.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Dict, List, Optional, Tuple

from triflex_bringup import paths
from triflex_core.specs.view import LIVE_SPECS

__all__ = ['scenario_names', 'find_scenario', 'VIEW_ROLES', 'view_params', 'LIVE_PORT']


def scenario_names() -> List[str]:
    """Return the scenarios shipped in :data:`triflex_bringup.paths.SCENARIOS`, sorted."""
    return sorted(p.stem for p in paths.SCENARIOS.glob('*.yaml'))


def find_scenario(scenario: str) -> Optional[Tuple[str, Path]]:
    """Find a scenario by name or by the path of its parameter file.

    Return ``(name, absolute path)`` of a scenario given by name or as the path of
    a parameter file (relative to the working directory), or None.
    """
    given = Path(scenario)
    if given.is_file():
        name = given.name[:-5] if given.name.endswith('.yaml') else given.name
        return name, Path(os.path.abspath(given))
    shipped = paths.SCENARIOS / f'{scenario}.yaml'
    if shipped.is_file():
        return scenario, shipped
    return None


#: The viewing nodes, in start order.
VIEW_ROLES = ('markers', 'live')


def view_params(scenario) -> Dict[str, Dict[str, object]]:
    """Read the viewing nodes' parameters from a scenario file.

    ``{'markers': {...}}``: the d1, d2 and target angle of a scenario file for the
    markers node (the monitor's values; ``target_angle_deg`` left out when NaN), as
    :class:`triflex_bringup.processes.Graph` takes them; empty if the file cannot be read.
    A formation of any size adds its graph (the monitor's ``agents`` and ``topology``, where
    the file sets them) for the markers and ``'live'``, and the monitor's desired shape as
    the markers' ``vertices`` (:func:`triflex_sim.io.runs.scenario_target`: the polygon at
    the size the monitor holds it to).
    """
    from triflex_core.scenario import node_parameters
    try:
        monitor = node_parameters(str(scenario), 'monitor')
    except (OSError, ValueError, TypeError):
        return {}
    values = {k: float(monitor[k]) for k in ('d1', 'd2', 'target_angle_deg')
              if isinstance(monitor.get(k), (int, float)) and not isinstance(monitor[k], bool)
              and math.isfinite(monitor[k])}
    graph = {k: monitor[k] for k in ('agents', 'topology') if k in monitor}
    values.update(graph)
    values.update(_desired_vertices(scenario))
    out = {'markers': values} if values else {}
    if graph:
        out['live'] = dict(graph)
    return out


def _desired_vertices(scenario) -> Dict[str, List[float]]:
    """Return ``{'vertices': x1 y1 .. xn yn}`` of the monitor's target (m), or nothing."""
    from triflex_sim.io.runs import scenario_target
    target = scenario_target(scenario)
    if target is None:
        return {}
    return {'vertices': [float(v) for v in target.shape.ravel()]}


#: The live view's port unless ``--live PORT`` says: the live node's own default
#: (:data:`triflex_core.specs.view.LIVE_SPECS`, Foxglove's 8765).
LIVE_PORT = next(s.default for s in LIVE_SPECS if s.name == 'port')
