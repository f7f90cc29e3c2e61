"""Parameter specs as plain data: one check per parameter, the same everywhere.

Pure Python, no ROS graph: the specs (triflex_core.specs.agent, .simulator), their check, and
 agreement with the law's own domain (FormationGains).  The descriptors built from them on
real nodes are tested in tests/test_nodes.py.
"""

import math
import subprocess
import sys

import pytest

from triflex_core.control import FormationGains, ParameterError
from triflex_core.formation import Graph
from triflex_core.specs.agent import (AGENT_SPECS, GAIN_NAMES, LIMIT_NAMES, by_name,
                                      expand_per_agent, gains_from, per_agent_problem)
from triflex_core.specs.simulator import MONITOR_SPECS, NODE_SPECS, SIM_SPECS

pytestmark = pytest.mark.pure

AGENT = by_name(AGENT_SPECS)
MONITOR = by_name(MONITOR_SPECS)


def test_every_default_passes_its_own_check_and_names_are_unique():
    for node, specs in NODE_SPECS.items():
        names = [s.name for s in specs]
        assert len(names) == len(set(names)), node
        for s in specs:
            assert s.check(s.default) is None, (node, s.name)


def _law_accepts(name, value):
    values = {s.name: s.default for s in AGENT_SPECS}
    values[name] = value
    try:
        gains_from(values)
    except ParameterError:
        return False
    return True


EDGES = {
    'd1': [0.0, 5e-324, 1e-300, 1.0, 1e4, math.nextafter(1e4, math.inf), -1.0],
    'd2': [0.0, 5e-324, 10.0, 1e4, 1e4 + 1e-9],
    'c': [-100.0, math.nextafter(-100.0, -math.inf), 0.0, 100.0, 100.0 + 1e-12],
    'mu1': [-100.0, -100.1, 100.0, 100.1],
    'mu2': [-100.0, -100.1, 100.0, 100.1],
    'theta_deg': [-180.0, math.nextafter(-180.0, 0.0), -179.0, 0.0, 179.999999,
                  math.nextafter(180.0, 0.0), 180.0, 200.0],
}


@pytest.mark.parametrize('name', sorted(EDGES))
def test_spec_and_the_law_agree_on_every_edge(name):
    """The spec refuses exactly what FormationGains refuses, at the edges of each domain
    (d in (0, 1e4] m, |c|, |mu| <= 100 m/s, theta in (-180, 180) deg) and beyond; NaN and
    inf are refused by both."""
    for value in EDGES[name] + [math.nan, math.inf, -math.inf]:
        assert (AGENT[name].check(value) is None) == _law_accepts(name, value), (name, value)


def test_the_monitor_takes_the_agents_distance_domain():
    for name in ('d1', 'd2'):
        a, m = AGENT[name], MONITOR[name]
        assert (a.bounds, a.open_low, a.open_high) == (m.bounds, m.open_low, m.open_high)
        assert m.check(0.0) is not None and m.check(5e-324) is None


def test_closed_bounds_are_the_same_set_of_doubles():
    lo, hi = AGENT['theta_deg'].closed_bounds()
    assert lo == math.nextafter(-180.0, 0.0) and hi == math.nextafter(180.0, 0.0)
    assert AGENT['d1'].closed_bounds() == (5e-324, 1e4)
    assert AGENT['c'].closed_bounds() == (-100.0, 100.0)


def test_refusals_name_the_parameter_and_what_is_allowed():
    r = AGENT['theta_deg'].check(180.0)
    assert "'theta_deg'" in r and '(-180, 180) deg' in r
    r = AGENT['d1'].check(0.0)
    assert "'d1'" in r and '(0, 10000] m' in r
    assert 'must be a number' in AGENT['c'].check('fast')
    assert 'must be a number' in AGENT['c'].check(True)              # a bool is not a number
    assert 'one of flexible, biased, triangle' in AGENT['law'].check('rigid')
    assert 'an integer' in AGENT['agent_id'].check(2.0)
    sim = by_name(SIM_SPECS)
    assert 'a list of numbers' in sim['initial_positions'].check(1.0)
    assert 'must be finite' in sim['initial_positions'].check([0.0] * 5 + [math.inf])
    # the length of a per-agent array is the graph's to say (per_agent_problem), not check's
    assert sim['initial_positions'].check([1.0, 2.0]) is None


def test_a_per_agent_arrays_length_follows_the_graph():
    sim = by_name(SIM_SPECS)
    paper, ring5 = Graph(3, 'chain'), Graph(5, 'ring')
    assert per_agent_problem(sim['initial_positions'], [1.0, 2.0], paper) == (
        "parameter 'initial_positions' needs 6 values for 3 agents (x y each) on a chain, got 2")
    assert per_agent_problem(sim['initial_positions'], [0.0] * 10, ring5) is None
    # a ring of five measures ten (agent, neighbour) pairs; one bias may stand for all
    assert per_agent_problem(sim['range_bias'], [0.0] * 10, ring5) is None
    assert per_agent_problem(sim['range_bias'], [0.1], ring5) is None
    assert per_agent_problem(sim['range_bias'], [0.0] * 4, ring5) == (
        "parameter 'range_bias' needs 10 values for 10 measured pairs of 5 agents on a ring or "
        '1 for all, got 4')
    assert per_agent_problem(sim['frame_translation'], [1.0, 2.0], ring5) is None
    # the vertices are each agent's own: no one-for-all, but nan alone means not given
    assert per_agent_problem(AGENT['vertices'], [math.nan], ring5) is None
    assert 'needs 10 values' in per_agent_problem(AGENT['vertices'], [1.0, 2.0], ring5)
    assert per_agent_problem(sim['dt'], 0.01, ring5) is None             # not per agent
    assert expand_per_agent(SIM_SPECS, {'robot_models': ['unicycle'], 'dt': 0.01,
                                        'frame_translation': [1.0, 2.0]}, ring5) == {
        'robot_models': ['unicycle'] * 5, 'dt': 0.01, 'frame_translation': [1.0, 2.0] * 5}
    with pytest.raises(ParameterError, match="'robot_lookahead' needs 5 values"):
        expand_per_agent(SIM_SPECS, {'robot_lookahead': [0.2] * 3}, ring5)
    assert sim['range_bias'].range_text() == (
        '[-1000, 1000] m; one per measured (agent, neighbour) pair or one for all')
    assert AGENT['vertices'].range_text().endswith('or nan for none; x y of each agent')


def test_an_integer_is_that_number_for_a_floating_point_parameter():
    assert AGENT['theta_deg'].check(90) is None
    assert by_name(SIM_SPECS)['initial_positions'].check([0, 1, 2, 3, 4, 5]) is None
    assert AGENT['d1'].check(0) is not None                          # and still range-checked


def test_read_only_marks_what_is_fixed_at_run_time():
    """The agents' gains and speed limits change live; their id, kinematics, look-ahead
    and timeouts, and every simulator and monitor parameter, are fixed once the node runs."""
    assert {s.name for s in AGENT_SPECS if not s.read_only} == set(GAIN_NAMES + LIMIT_NAMES)
    assert all(s.read_only for s in SIM_SPECS + MONITOR_SPECS)


def test_gains_from_the_defaults_is_the_default_law():
    assert gains_from({s.name: s.default for s in AGENT_SPECS}) == FormationGains()


@pytest.mark.processes
def test_specs_and_scenario_import_without_rclpy():
    code = ('import sys, triflex_core.specs.agent, triflex_core.specs.simulator, '
            'triflex_core.scenario; '
            'bad = [m for m in sys.modules if m.split(".")[0] in ("rclpy", "rcl_interfaces")]; '
            'assert not bad, bad')
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, proc.stderr
