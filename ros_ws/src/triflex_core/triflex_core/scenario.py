"""Reading a scenario (a ROS 2 parameter YAML file) without ROS.

The nodes read scenarios through rcl (``--params-file``); tools that need the
same values offline (the reference model, the reproduction script) use
:func:`node_parameters`, which reads the file as rcl does and merges the
sections that apply to a node (``/**``, ``/**/<node>``, ``<node>``,
``/<node>``) as rclpy does: in the order each section name first appears in
the file, a later one winning (:mod:`triflex_core.validate`, which also checks
a file before a run).
"""

from __future__ import annotations

import math
from typing import Any, Dict

from triflex_core import laws
from triflex_core.control import FormationGains
from triflex_core.formation import Graph
from triflex_core.specs.agent import expand_per_agent
from triflex_core.specs.simulator import NODE_SPECS, SIM_SPECS
from triflex_core.validate import node_values, read

__all__ = ['node_parameters', 'ScenarioValues', 'load']

_DEFAULTS = {node: {s.name: s.default for s in specs} for node, specs in NODE_SPECS.items()}


def node_parameters(path: str, node: str) -> Dict[str, Any]:
    """Parameters the file sets for ``node`` (a name such as ``agent2``), typed as rcl types them.

    Raises
    ------
    ValueError
        If the file cannot be read as a parameter file (the first problem says why).
    """
    pf = read(path)
    if pf.unreadable is not None:
        raise ValueError(f'{path}:{pf.unreadable.line}: {pf.unreadable.message}')
    return {name: v.value for name, v in node_values(pf, node).items()}


class ScenarioValues:
    """The values a scenario gives each node, over the nodes' defaults.

    Attributes
    ----------
    simulator, monitor : dict
        Parameters of those nodes.
    agents : dict
        ``{1: {...}, 2: {...}, ...}``, one per agent of the simulator's graph.
    graph : Graph
        Who measures whom (the simulator's ``agents`` and ``topology``); the per-agent
        arrays of :attr:`simulator` hold one entry per agent (one-for-all ones repeated).
    controller
        The law the agents run (:func:`triflex_core.laws.build` of agent 2's values for the
        paper's three agents, else of agent 1's).
    gains : FormationGains or None
        The paper's law: agent 2's controller (agents 1 and 3 use its d1 and d2); None for
        another law.
    """

    def __init__(self, path: str):
        self.path = path
        sim = dict(_DEFAULTS['simulator'], **node_parameters(path, 'simulator'))
        self.graph = Graph(int(sim['agents']), str(sim['topology']))
        self.simulator = expand_per_agent(SIM_SPECS, sim, self.graph)
        self.monitor = dict(_DEFAULTS['monitor'], **node_parameters(path, 'monitor'))
        self.agents = {i: dict(_DEFAULTS['agent'], **node_parameters(path, f'agent{i}'),
                               agent_id=i)
                       for i in self.graph.agents}
        paper = self.agents[1]['law'] in laws.PAPER_LAWS and self.graph.n == 3
        self.controller = laws.build(self.agents[2 if paper else 1])
        self.gains: FormationGains = getattr(self.controller, 'gains', None)

    @property
    def dt(self) -> float:
        return float(self.simulator['dt'])

    @property
    def initial_positions(self):
        return [float(v) for v in self.simulator['initial_positions']]

    @property
    def range_bias(self):
        return [float(v) for v in self.simulator['range_bias']]

    @property
    def noisy(self) -> bool:
        return self.simulator['range_noise_std'] > 0 or self.simulator['bearing_noise_std_deg'] > 0

    @property
    def target_angle_deg(self) -> float:
        return float(self.monitor.get('expect_angle_deg', math.nan))


def load(path: str) -> ScenarioValues:
    """:class:`ScenarioValues` of the file at ``path``."""
    return ScenarioValues(path)
