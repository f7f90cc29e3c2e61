"""Scenario files checked before anything starts (triflex_core.validate), and the checks fuzzed.

Pure (no process, no DDS) but for the last tests, which compare the validator with what
real rclpy nodes read and accept (one rclpy Context on a free domain, no traffic):

* every shipped scenario validates; each kind of mistake gives one problem with its line,
  the node, and the node's own message;
* values are typed as rcl types them, and sections merged as rclpy merges them;
* property-based (hypothesis): every spec's check takes any value and answers None or a
  reason, never raising; the validator takes any text and any YAML mapping and answers
  problems, never raising; a file rcl reads is typed the same by both; a scenario that
  validates is one the five nodes accept.
"""

import math
import os
import string
import sys
import textwrap

import pytest
import yaml
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from triflex_core import scenario
from triflex_core.formation import Graph
from triflex_core.laws import PAPER_LAWS
from triflex_core.specs.agent import AGENT_SPECS, per_agent_problem
from triflex_core.specs.simulator import MONITOR_SPECS, NODE_SPECS, SIM_SPECS
from triflex_core.validate import (NODES, SECTIONS, Problem, format_problem, node_values, read,
                                   read_text, scalar_value, shape_of, validate, validate_text)

from tools import paths

pytestmark = pytest.mark.pure

SHIPPED = sorted(paths.SCENARIOS.glob('*.yaml'))
#: Example counts: the whole file runs in a few seconds (derandomised: the same examples
#: every run; TRIFLEX_FUZZ_EXAMPLES=n with n > 0 draws n fresh ones per test instead).
_FRESH = int(os.environ.get('TRIFLEX_FUZZ_EXAMPLES') or 0)


def examples(n, **kw):
    """Hypothesis settings: ``n`` derandomised examples (or the fresh ones asked for)."""
    return settings(max_examples=_FRESH or n, deadline=None, derandomize=not _FRESH, **kw)


FEW = examples(60)


def base(**sections):
    """The Fig. 4 scenario as data, with ``{section: {name: value}}`` merged in."""
    doc = yaml.safe_load((paths.SCENARIOS / 'fig4_triangle.yaml').read_text())
    for section, params in sections.items():
        doc.setdefault(section, {'ros__parameters': {}})['ros__parameters'].update(params)
    return doc


class _Dumper(yaml.SafeDumper):
    """Writes each list on one line (``[1.0, 2.0]``), as a scenario is written."""


_Dumper.add_representer(list, lambda dumper, data: dumper.represent_sequence(
    'tag:yaml.org,2002:seq', data, flow_style=True))


def text_of(doc):
    """A scenario as data written as a file: in order, each list on one line."""
    return yaml.dump(doc, Dumper=_Dumper, sort_keys=False, width=1000)


def problems_of(doc, launcher=True):
    return validate_text(text_of(doc), launcher)


def one(doc, launcher=True):
    got = problems_of(doc, launcher)
    assert len(got) == 1, got
    return got[0]


#: The shipped scenario that shows the refusal of an unstable shape (docs/formations.md).
REFUSED_ON_PURPOSE = 'chain5_unstable'


@pytest.mark.parametrize('path', SHIPPED, ids=[p.stem for p in SHIPPED])
def test_every_shipped_scenario_validates(path):
    unstable = path.stem == REFUSED_ON_PURPOSE
    assert validate(str(path), allow_unstable=unstable) == []
    assert validate(str(path), launcher=False, allow_unstable=unstable) == []
    if unstable:
        (problem,) = validate(str(path))
        assert 'eigenvalue +0.00519 1/s' in problem.message
        assert 'stable with topology: ring' in problem.message, problem.message


@pytest.mark.parametrize('name, words', [
    ('fig4_triangle', 'locally exponentially stable: slowest rate 0.075 1/s'),
    ('noisy_triangle', 'locally exponentially stable: slowest rate 0.075 1/s'),
    ('flexible', 'the flexible law (eq. 3flex) holds the two distances only'),
    ('fig2_collinear', 'the biased law (eq. 3flexmu) ends collinear'),
    ('fig3_travelling', 'the biased law (eq. 3flexmu) ends collinear'),
    ('bias_drift', 'the flexible law (eq. 3flex) holds the two distances only')])
def test_each_shipped_scenario_gets_the_stability_checks_verdict(name, words):
    shape = shape_of(str(paths.SCENARIOS / f'{name}.yaml'))
    assert words in shape.text, shape.text
    assert (shape.verdict is not None) == ('triangle' in name)


def test_an_unstable_triangle_is_refused_with_its_eigenvalue_unless_allowed():
    """c = -1 at 60 degrees: eq. Je2's slowest eigenvalue is +0.0789 1/s."""
    text = (paths.SCENARIOS / 'fig4_triangle.yaml').read_text().replace('c: 1.0', 'c: -1.0')
    line = text.splitlines().index('    c: -1.0') + 1
    (problem,) = validate_text(text)
    assert problem.line == line and problem.node == 'agent2'
    assert problem.message.startswith('the desired shape is not locally exponentially '
                                      'stable: eigenvalue +0.0789 1/s has real part above 0')
    assert "change agent2's c or theta_deg" in problem.message
    assert '--allow-unstable' in problem.message
    assert validate_text(text, allow_unstable=True) == []
    assert validate_text(text, launcher=False) == [problem]


def test_the_issues_typo_is_one_line_with_its_line_and_the_nearest_name(tmp_path):
    """``theta_degs: 90.0`` for agent 2 ran to the end unnoticed: now refused."""
    text = (paths.SCENARIOS / 'fig4_triangle.yaml').read_text().replace(
        'theta_deg: 60.0', 'theta_degs: 90.0')
    f = tmp_path / 'typo.yaml'
    f.write_text(text)
    line = text.splitlines().index('    theta_degs: 90.0') + 1
    (p,) = validate(str(f))
    assert p == Problem(line, "unknown parameter 'theta_degs' (did you mean 'theta_deg'?): "
                              'agent2 does not read it', 'agent2')
    assert format_problem(str(f), p) == (
        f"{f}:{line}: agent2: unknown parameter 'theta_degs' (did you mean 'theta_deg'?): "
        'agent2 does not read it')


@pytest.mark.parametrize('text, line, words, node', [
    ('/**:\n  ros__parameters:\n    d1: [30.0\n', 4, 'not YAML', 'file'),
    ('/**:\n  ros__parameters:\n\td1: 30.0\n', 3, "'\\t'", 'file'),
    ('/**:\n  ros__parameters:\n    d1: 30.0\n  d2: 10.0\n', 4, "'d2' is neither a node "
     "name nor 'ros__parameters'", '/**'),
    ('a: &x 1\nb: *x\n', 2, 'alias *x', 'file'),
    ('/**:\n  ros__parameters: {}\n---\n/**:\n  ros__parameters: {}\n', 3, 'second YAML',
     'file'),
    ('- 1\n- 2\n', 1, 'YAML mapping of sections', 'file'),
    ('just words\n', 1, 'YAML mapping of sections', 'file'),
])
def test_a_file_that_is_not_a_parameter_file_is_one_problem_with_its_line(text, line, words,
                                                                          node):
    (p,) = validate_text(text)
    assert p.line == line and words in p.message and p.node == node, p


def test_an_empty_file_is_the_defaults_and_an_unreadable_one_a_problem(tmp_path):
    assert validate_text('') == [] and validate_text('# nothing\n') == []
    (p,) = validate(str(tmp_path / 'missing.yaml'))
    assert p.line == 0 and 'cannot read it' in p.message
    f = tmp_path / 'latin1.yaml'
    f.write_bytes(b'/**:\n  ros__parameters:\n    scenario: caf\xe9\n')
    (p,) = validate(str(f))
    assert p.line == 3 and 'UTF-8' in p.message


@pytest.mark.parametrize('section, nearest', [
    ('/**/agnet2', '/**/agent2'), ('/**/Monitor', '/**/monitor'), ('/*', '/**'),
    ('/agnet3', '/agent3'), ('/**/simulater', '/**/simulator'), ('agent12x', 'agent12')])
def test_an_unknown_section_is_refused_with_the_nearest_known_one(section, nearest):
    p = one(base(**{section: {'d1': 30.0}}))
    assert p.message.startswith(f'section {section!r} is not one triflex reads')
    assert f'did you mean {nearest!r}' in p.message


@pytest.mark.parametrize('section', ['/**/agent0', 'agent07', '/agent101'])
def test_an_agent_section_triflex_never_reads_says_which_agents_there_are(section):
    p = one(base(**{section: {'d1': 30.0}}))
    assert p.message == (f'section {section!r} is not one triflex reads: the agents are '
                         'agent1 .. agent100, with no leading zero'), p


def test_sections_need_ros__parameters_as_a_mapping():
    text = textwrap.dedent('''\
        /**/agent2:
          ros_parameters:
            theta_deg: 90.0
        /**/monitor:
          ros__parameters: 5
        /**/simulator:
          dt: 0.01
        /**/agent1:
        /**/agent3:
          ros__parameters:
        ros__parameters:
          d1: 30.0
        ''')
    got = [(p.line, p.node, p.message) for p in validate_text(text)]
    assert got == [
        (2, 'agent2', "'ros_parameters' is not 'ros__parameters'"),
        (5, 'monitor', "ros__parameters of '/**/monitor' must be a mapping of parameter names "
                       'to values'),
        (7, 'simulator', "'dt' is neither a node name nor 'ros__parameters': parameters go "
                         'under ros__parameters:'),
        (8, 'file', "section '/**/agent1' is empty: its parameters go under ros__parameters:"),
        (10, 'agent3', "ros__parameters of '/**/agent3' is empty"),
        (11, 'file', "ros__parameters needs a node name above it (a section such as '/**:')"),
    ], got


def test_unknown_names_are_refused_with_the_nearest_one_and_whose_they_are():
    doc = base(**{'/**': {'d_1': 30.0}, '/**/agent2': {'dt': 0.01, 'mu_1': 1.0},
                  '/**/monitor': {'expect_angle': 60.0}})
    got = {(p.node, p.message) for p in problems_of(doc)}
    assert got == {
        ('/**', "unknown parameter 'd_1' (did you mean 'd1'?): no node reads it"),
        ('agent2', "unknown parameter 'dt': agent2 does not read it (it is a parameter of the "
                   'simulator)'),
        ('agent2', "unknown parameter 'mu_1' (did you mean 'mu1'?): agent2 does not read it"),
        ('monitor', "unknown parameter 'expect_angle' (did you mean 'expect_angle_deg'?): "
                    'monitor does not read it'),
    }, got


def test_rclpys_own_parameters_are_allowed_by_name_and_type_checked():
    ok = base(**{'/**': {'use_sim_time': True, 'start_type_description_service': False},
                 '/**/agent2': {'qos_overrides./clock.subscription.depth': 5}})
    assert problems_of(ok) == []
    p = one(base(**{'/**/agent2': {'use_sim_time': 'yes please'}}))
    assert p.node == 'agent2' and p.message.startswith("parameter 'use_sim_time' must be a bool")


@pytest.mark.parametrize('section, name, value', [
    ('/**/agent2', 'theta_deg', 200.0), ('/**/agent2', 'law', 'triangel'),
    ('/**/agent2', 'c', 'fast'), ('/**', 'd1', -1.0), ('/**/simulator', 'dt', 0),
    ('/**/simulator', 'initial_positions', [0.0, 1.0, 2.0, 3.0, 4.0, math.inf]),
    ('/**/simulator', 'frame_seed', 1.5), ('/**/monitor', 'expect_e1', math.inf),
    ('/**/simulator', 'mode', 'Lockstep'), ('/**/simulator', 'noise_seed', True)])
def test_a_bad_value_gets_the_message_the_node_would_give(section, name, value):
    """The message is the spec's own check, the one the node logs when it refuses."""
    p = one(base(**{section: {name: value}}))
    kind = 'agent' if 'agent' in section or name == 'd1' else section.split('/')[-1]
    spec = {s.name: s for s in NODE_SPECS[kind]}[name]
    want = spec.check(value)
    assert want is not None and p.message == want, (p, want)


def test_rcl_refusals_of_lists_and_empty_values_are_problems():
    text = textwrap.dedent('''\
        /**/simulator:
          ros__parameters:
            initial_positions: [-20, 10.0, 0, 0, 5, 12]
            range_bias: []
            frame_rotation_deg: [[0.0], [1.0]]
            dt:
        ''')
    got = [(p.line, p.message) for p in validate_text(text)]
    assert got == [
        (3, "parameter 'initial_positions' mixes integers and numbers; ROS refuses a list of "
            'mixed types (write 1.0, not 1, in a list of numbers)'),
        (4, "parameter 'range_bias' is an empty list: ROS cannot tell its type"),
        (5, "parameter 'frame_rotation_deg': a list may hold only numbers, bools or strings"),
        (6, "parameter 'dt' has no value"),
    ], got
    # all integers is a list of numbers to the node (an integer for a double is accepted)
    assert problems_of(base(**{'/**/simulator': {'initial_positions': [-20, 10, 0, 0, 5, 12]}})
                       ) == []


def test_a_name_given_twice_is_refused():
    text = '/**:\n  ros__parameters:\n    d1: 30.0\n    d1: 20.0\n    d2: 10.0\n'
    (p,) = validate_text(text)
    assert p.line == 4 and "'d1' is given twice here (first at line 3)" in p.message


@pytest.mark.parametrize('text, value', [
    ('1e5', 1e5), ('010', 8), ('08', 8.0), ('0x10', 16), ('+5', 5), ('1.', 1.0), ('.5e1', 5.0),
    ('yes', True), ('Off', False), ('y', True), ('~', '~'), ('1_000', '1_000'),
    ('1e999', '1e999'), ('1e-310', '1e-310'), ('1e-400', '1e-400'), ('0.0e-400', 0.0),
    ('9223372036854775808', 9223372036854775808.0), ('-9223372036854775808', -2**63),
    ('.inf', math.inf), ('-.Inf', -math.inf), ('Infinity', math.inf), ('-.nan', '-.nan'),
    ('0x1p-3', 0.125), ('2001-12-14', '2001-12-14'), ('1e', '1e'), ('0x', '0x')])
def test_scalars_are_typed_as_rcl_types_them(text, value):
    """Measured with rcl (a node's overrides from a file) for each of these: PyYAML types
    ``1e5``, ``~``, ``1_000``, ``010``, ``y`` and dates differently."""
    got = scalar_value(text)
    assert type(got) is type(value) and got == value, (text, got)
    assert scalar_value('5', "'") == '5'
    assert scalar_value('5', None, 'tag:yaml.org,2002:str') == '5'
    assert scalar_value('') is None


def test_sections_merge_in_the_order_their_names_first_appear():
    """As rclpy merges them (measured): a later section wins whatever its kind, a section
    given twice keeps its first place, and ``-p`` overrides land in the ``/**`` entry."""
    text = textwrap.dedent('''\
        /**:
          ros__parameters:
            c: 1.0
        /**/agent2:
          ros__parameters:
            c: 2.0
        /**:
          ros__parameters:
            c: 5.0
        agent2:
          ros__parameters:
            mu1: 3.0
        /agent2:
          ros__parameters:
            mu1: 4.0
        ''')
    pf = read_text(text)
    assert list(pf.entries) == ['/**', '/**/agent2', 'agent2', '/agent2']
    values = {k: v.value for k, v in node_values(pf, 'agent2').items()}
    assert values == {'c': 2.0, 'mu1': 4.0}
    assert {k: v.value for k, v in node_values(pf, 'agent1').items()} == {'c': 5.0}


def test_scenario_values_are_read_the_same_way(tmp_path):
    f = tmp_path / 's.yaml'
    f.write_text('/**/agent2:\n  ros__parameters:\n    c: 2.0\n'
                 '/**:\n  ros__parameters:\n    c: 3.0\n    d1: 1e1\n')
    sc = scenario.load(str(f))
    assert sc.agents[2]['c'] == 3.0 and sc.agents[1]['d1'] == 10.0
    f.write_text('/**: [\n')
    with pytest.raises(ValueError, match='not YAML'):
        scenario.node_parameters(str(f), 'agent2')


# -- rules across parameters ------------------------------------------------------------

def test_the_distances_must_agree_between_the_agents_and_the_monitor():
    p = one(base(**{'/**/monitor': {'d1': 20.0}}))
    assert p.node == 'monitor' and p.message == (
        'd1 differs between the nodes (agent1 .. agent3 30 m (line 3); monitor 20 m (line '
        f'{p.line})): every agent and the monitor need the same d1')


@pytest.mark.parametrize('simulator, agent, words', [
    ({'clock_period': 0.5}, {}, 'not below the max_future 0.5 s (default) of agent1, agent2, '
                                'agent3'),
    ({'clock_period': 0.0, 'dt': 1.0}, {}, '/clock goes out every 1 s'),
])
def test_the_clock_must_tick_faster_than_the_agents_stamp_checks(simulator, agent, words):
    doc = base(**{'/**/simulator': simulator, '/**': agent})
    got = problems_of(doc)
    assert got and all(p.node == 'simulator' for p in got), got
    assert any(words in p.message and 'stalls' in p.message for p in got), got
    # with the check off, or the clock published by someone else (by hand), no problem
    off = dict(agent, max_future=0.0, watchdog_timeout=0.0)
    assert problems_of(base(**{'/**/simulator': simulator, '/**': off})) == []


def test_the_watchdog_runs_on_steady_time_whatever_the_clock_period():
    # the watchdog (1 s) no longer reads /clock: a clock slower than it is no problem
    assert problems_of(base(**{'/**/simulator': {'clock_period': 2.0},
                               '/**': {'max_future': 0.0}})) == []


@pytest.mark.parametrize('simulator, agent, words', [
    ({'link_qos': 'sensor_data'}, None, "lockstep needs link_qos 'reliable'"),
    ({'mode': 'free', 'rate_hz': 100.0}, {'link_qos': 'reliable'},
     "link_qos reliable of agent2, but the simulator's links are sensor_data (mode free"),
    ({}, {'link_qos': 'sensor_data'}, "but the simulator's links are reliable (mode lockstep"),
    ({'mode': 'free', 'rate_hz': 100.0, 'link_qos': 'reliable'}, {'link_qos': 'sensor_data'},
     'link_qos reliable (line'),
])
def test_the_agents_links_must_have_the_simulators_qos(simulator, agent, words):
    sections = {'/**/simulator': simulator}
    if agent is not None:
        sections['/**/agent2'] = agent
    got = problems_of(base(**sections))
    assert len(got) == 1 and words in got[0].message, got
    assert got[0].node == ('simulator' if agent is None else 'agent2')
    # the same QoS at both ends (given, or by the mode) is no problem
    free = {'mode': 'free', 'rate_hz': 100.0}
    for sim, ag in (({}, {'link_qos': 'reliable'}), (free, {'link_qos': 'sensor_data'}),
                    (dict(free, link_qos='reliable'), {'link_qos': 'reliable'}), (free, {})):
        assert problems_of(base(**{'/**/simulator': sim, '/**/agent2': ag})) == [], (sim, ag)


def test_no_clock_in_a_run_of_the_script_stalls_the_agents():
    doc = base(**{'/**/simulator': {'publish_clock': False}})
    p = one(doc)
    assert p.node == 'simulator' and 'agent1, agent2, agent3' in p.message
    assert problems_of(doc, launcher=False) == []


def test_a_delay_longer_than_max_age_is_refused():
    p = one(base(**{'/**/simulator': {'delay_steps': 100}}))
    assert '= 1 s is not below the max_age 1 s (default) of agent1, agent2, agent3' in p.message
    assert problems_of(base(**{'/**/simulator': {'delay_steps': 99}})) == []


@pytest.mark.parametrize('params, words', [
    ({'rate_hz': 50.0}, 'rate_hz is read only with mode free, and mode is lockstep'),
    ({'mode': 'free', 'lockstep_timeout': 1.0},
     'lockstep_timeout is read only with mode lockstep, and mode is free'),
    ({'frame_rotation_deg': [10.0, 0.0, 0.0]},
     'frame_rotation_deg is read only with frame_mode given, and frame_mode is random'),
    ({'frame_mode': 'identity', 'frame_seed': 3}, 'frame_seed is read only with frame_mode '
                                                  'random'),
])
def test_a_value_the_chosen_mode_does_not_read_is_refused(params, words):
    p = one(base(**{'/**/simulator': params}))
    assert p.node == 'simulator' and words in p.message, p


def test_the_expected_angle_of_the_triangle_law():
    p = one(base(**{'/**/agent2': {'theta_deg': 90.0}}))
    assert p.node == 'monitor' and "expect_angle_deg 60 deg is not agent2's theta_deg 90" \
        in p.message
    p = one(base(**{'/**/monitor': {'expect_angle_deg': 180.0}}))
    assert 'open interval (-180, 180)' in p.message
    # within the tolerance, or biased ranges, or another law: no rule
    assert problems_of(base(**{'/**/monitor': {'expect_angle_deg': 60.05}})) == []
    assert problems_of(base(**{'/**/agent2': {'theta_deg': 90.0}, '/**/simulator': {
        'range_bias': [0.0, 0.3, 0.0, 0.0]}})) == []
    assert problems_of(base(**{'/**/agent2': {'law': 'biased'},
                               '/**/monitor': {'expect_angle_deg': 180.0}})) == []


def test_what_the_launcher_sets_and_agents_1_and_3_ignore_is_refused():
    got = problems_of(base(**{
        '/**/agent1': {'theta_deg': 90.0, 'agent_id': 2},
        '/**/agent3': {'agent_id': 3},
        '/**': {'agent_id': 1},
        '/**/monitor': {'output_dir': '/tmp/x', 'use_sim_time': False, 'exit_on_done': False},
        '/**/simulator': {'duration': 100.0}}))
    words = sorted(p.message.split(':')[0].split('(line ')[0] + (
        '(line ' if '(line ' in p.message.split(':')[0] else '') for p in got)
    assert words == sorted([
        'agent1 runs eq. 3flex whatever its theta_deg', 'agent_id 2 in a section of agent1',
        "agent_id is each agent's own (1 .. agents, from its node name agent<i>)",
        'output_dir is the run folder, which scripts/run.sh sets (--out)',
        'use_sim_time false', 'exit_on_done false',
        "duration 100 s stops the simulator before the monitor's max_time 300 s (line "]), got
    # for nodes started by hand, only what is wrong anywhere remains
    by_hand = problems_of(base(**{'/**/monitor': {'output_dir': '/tmp/x', 'exit_on_done': False,
                                                  'use_sim_time': False},
                                  '/**/simulator': {'duration': 100.0}}), launcher=False)
    assert by_hand == []


# -- formations of any size -------------------------------------------------------------

HEXAGON = [10.0, 0.0, 5.0, 8.66, -5.0, 8.66, -10.0, 0.0, -5.0, -8.66, 5.0, -8.66]
#: |p1 - p2| of the hexagon, m: the size a scale_free ring of it needs as d1.
HEXAGON_SIDE = math.hypot(5.0, 8.66)
#: A 5-agent chain the check finds stable (slowest rate 0.0241 1/s), and one it finds
#: unstable (eigenvalue +0.00816 1/s; the same vertices closed into a ring are stable).
ZIGZAG = [0.0, 0.0, 10.0, 10.0, 20.0, 0.0, 30.0, 10.0, 40.0, 0.0]
SPIRAL = [0.0, 0.0, 20.0, 0.0, 20.0, 20.0, 0.0, 20.0, 0.0, 10.0]


def n_agents(vertices, topology='chain', law='distance', **sections):
    """A formation of ``len(vertices) / 2`` agents holding ``vertices``, as data: the graph
    and the law in ``/**``, the agents started 1 m off their corners."""
    n = len(vertices) // 2
    doc = {'/**': {'ros__parameters': {'agents': n, 'topology': topology, 'law': law,
                                       'vertices': list(vertices), 'c': 1.0}},
           '/**/simulator': {'ros__parameters': {
               'initial_positions': [x + (1.0 if k % 3 == 0 else -0.5)
                                     for k, x in enumerate(vertices)]}},
           '/**/monitor': {'ros__parameters': {'scenario': 'n_agents', 'max_time': 300.0}}}
    for section, params in sections.items():
        doc.setdefault(section, {'ros__parameters': {}})['ros__parameters'].update(params)
    return doc


def test_a_five_agent_chain_the_check_finds_stable_validates(tmp_path):
    doc = n_agents(ZIGZAG)
    assert problems_of(doc) == [] and problems_of(doc, launcher=False) == []
    f = tmp_path / 'zigzag.yaml'
    f.write_text(text_of(doc))
    shape = shape_of(str(f))
    assert shape.verdict.stable and shape.text.startswith(
        'locally exponentially stable: slowest rate 0.0241 1/s'), shape
    assert shape.line == 6 and shape.node == '/**' and shape.advice == ''


def test_an_unstable_five_agent_chain_is_refused_with_its_eigenvalue_and_what_holds_it():
    """The check's eigenvalue, and what it finds stable: the chain closed into a ring (the
    distance ring of the same vertices); no angle gain of TRY_GAINS holds the chain."""
    (p,) = problems_of(n_agents(SPIRAL))
    assert (p.line, p.node) == (6, '/**'), p
    assert p.message == (
        'the desired shape is not locally exponentially stable: eigenvalue +0.00816 1/s has '
        'real part above 0: the formation would leave it; the check finds it stable with '
        'topology: ring (the chain closed, agent5 and agent1 measuring each other), at a '
        'slowest rate of 0.129 1/s; not with c: 0.3 or c: 3 or c: 10 (scripts/check.sh FILE '
        'shows the verdict), or run it anyway with --allow-unstable'), p.message
    text = text_of(n_agents(SPIRAL))
    assert validate_text(text, allow_unstable=True) == []
    assert validate_text(text.replace('topology: chain', 'topology: ring')) == []


def test_a_six_agent_distance_ring_and_a_scale_free_ring_validate():
    assert problems_of(n_agents(HEXAGON, 'ring')) == []
    assert problems_of(n_agents(HEXAGON, 'ring', 'scale_free', **{
        '/**': {'d1': HEXAGON_SIDE}})) == []
    # three agents on a ring, or a chain of two, run the distance law too
    assert problems_of(n_agents([0.0, 0.0, 10.0, 0.0, 5.0, 8.0], 'ring')) == []
    assert problems_of(n_agents([0.0, 0.0, 10.0, 0.0])) == []


def test_a_scale_free_ring_needs_d1_the_size_of_its_vertices():
    (p,) = problems_of(n_agents(HEXAGON, 'ring', 'scale_free'))
    assert p == Problem(6, 'd1 is the size: the vertices (line 6) give |p1 - p2| = '
                           '9.99977999758 m, not the d1 30 m (default); set d1: 9.99977999758',
                        '/**'), p
    near = HEXAGON_SIDE * (1.0 + 5e-10)
    assert problems_of(n_agents(HEXAGON, 'ring', 'scale_free', **{'/**': {'d1': near}})) == []
    (p,) = problems_of(n_agents(HEXAGON, 'ring', 'scale_free', **{'/**': {'d1': 10.0}}))
    assert p.line == 8 and 'set d1: 9.99977999758' in p.message


def test_an_unstable_scale_free_ring_is_refused_with_the_gains_the_design_finds():
    (p,) = problems_of(n_agents(HEXAGON, 'ring', 'scale_free', **{
        '/**': {'d1': HEXAGON_SIDE, 'scale_gain': -0.3}}))
    assert p.message.startswith('the desired shape is not locally exponentially stable: '
                                'eigenvalue +0.0762 1/s has real part above 0'), p
    assert 'the check finds it stable with scale_gain: 1, at a slowest rate of 0.0731 1/s' \
        in p.message, p


@pytest.mark.parametrize('section, name, value', [
    ('/**/simulator', 'initial_positions', [0.0] * 6),
    ('/**/simulator', 'robot_models', ['holonomic'] * 3),
    ('/**/simulator', 'range_bias', [0.0] * 4),
    ('/**/simulator', 'robot_lookahead', [0.2, 0.2]),
    ('/**', 'vertices', [0.0, 0.0, 1.0, 1.0]),
    ('/**/monitor', 'vertices', HEXAGON + [1.0, 2.0])])
def test_an_array_of_the_wrong_length_for_the_graph_gets_the_nodes_message(section, name,
                                                                           value):
    doc = n_agents(HEXAGON, 'ring', **{section: {name: value}})
    kind = {'/**/simulator': 'simulator', '/**/monitor': 'monitor'}.get(section, 'agent')
    spec = {s.name: s for s in NODE_SPECS[kind]}[name]
    want = per_agent_problem(spec, value, Graph(6, 'ring'))
    got = problems_of(doc)
    assert want is not None and want in [p.message for p in got], (want, got)
    if name == 'range_bias':
        assert want == ("parameter 'range_bias' needs 12 values for 12 measured pairs of 6 "
                        'agents on a ring or 1 for all, got 4')


def test_one_value_for_all_agents_is_taken_where_the_node_takes_it():
    doc = n_agents(HEXAGON, 'ring', **{'/**/simulator': {
        'robot_models': ['unicycle'], 'robot_lookahead': [0.3], 'range_bias': [0.1]},
        '/**': {'kinematics': 'unicycle', 'lookahead': 0.3}, '/**/monitor': {'headings': True}})
    assert problems_of(doc) == []
    p = one(n_agents(HEXAGON, 'ring', **{'/**': {'vertices': [1.0, 2.0]}}))
    assert p.message == ("parameter 'vertices' needs 12 values for 6 agents (x y each) on a "
                         'ring, got 2')
    # a default for the paper's three agents that is one value for all stands for any n;
    # the paper's initial positions do not
    doc = n_agents(HEXAGON, 'ring')
    del doc['/**/simulator']
    p = one(doc)
    assert p.node == 'simulator' and p.message == (
        "initial_positions is not given, and its default is for the paper's 3 agents: give "
        'it for the 6 agents on a ring (x y of each agent)')


def test_the_nodes_must_agree_on_agents_and_topology():
    (p,) = problems_of(n_agents(ZIGZAG, **{'/**/agent3': {'agents': 6}}))
    assert p == Problem(p.line, 'agents 6 for agent3 (line %d), but 5 for the simulator (line '
                                '3): every node of a formation needs the same agents; give it '
                                'once, in /**' % p.line, 'agent3'), p
    got = problems_of(n_agents(HEXAGON, 'ring', **{'/**/simulator': {'topology': 'chain'}}))
    assert [p.message for p in got] == [
        'topology ring for agent1 .. agent6, monitor (line 4), but chain for the simulator '
        '(line 11): every node of a formation needs the same topology; give it once, in /**']
    p = one(base(**{'/**/simulator': {'agents': 4}}))
    assert p.message.startswith('agents 3 for agent1 .. agent4, monitor (default), but 4 for '
                                'the simulator (line'), p


def test_a_section_for_an_agent_beyond_the_formation_is_refused():
    doc = n_agents(ZIGZAG, **{'/**/agent7': {'c': 2.0}, '/**/agent5': {'c': 1.0}})
    (p,) = problems_of(doc)
    assert p.node == 'agent7' and p.message == (
        "section '/**/agent7' is for agent7, but agents is 5 (line 3): the formation has no "
        'agent7; set agents: 7 or more, or delete the section'), p
    p = one(base(agent4={'c': 1.0}))
    assert p.message.startswith("section 'agent4' is for agent4, but agents is 3 (default)")


@pytest.mark.parametrize('doc, words', [
    (base(**{'/**': {'agents': 5}, '/**/simulator': {'initial_positions': ZIGZAG}}),
     "law 'triangle' runs 3 agents on a chain, not 5 on a chain (the paper's three agents, "
     'agent 2 on eq. 3flexW3): for 5 agents on a chain set law: distance, with the vertices '
     'of the desired shape'),
    (n_agents(ZIGZAG, 'chain', 'scale_free'), "law 'scale_free' runs 3 or more agents on a "
     'ring, not 5 on a chain'),
    (n_agents([0.0, 0.0, 10.0, 0.0, 10.0, 10.0, 0.0, 0.0], 'ring'),
     'vertices 4 and 1 coincide: link z4 has no length; move one of them'),
    (n_agents([0.0, 0.0, 10.0, 0.0], 'ring'), 'a ring has at least 3 agents, got 2: give '
     'agents: 3 or more, or topology: chain'),
    (n_agents(ZIGZAG, law='triangle'), "law 'triangle' runs 3 agents on a chain, not 5"),
])
def test_a_law_the_graph_or_its_values_cannot_run_is_refused_with_the_reason(doc, words):
    got = problems_of(doc)
    assert any(words in p.message for p in got), got


def test_with_a_law_of_any_size_every_agent_and_the_monitor_hold_its_values():
    (p,) = problems_of(n_agents(HEXAGON, 'ring', **{'/**/agent4': {'c': 2.0}}))
    assert p.node == 'agent4' and p.message == (
        'c differs between the nodes (agent1 .. agent3, agent5, agent6 1 m/s (line 7); agent4 '
        '2 m/s (line 17)): every agent needs the same c'), p
    got = problems_of(n_agents(HEXAGON, 'ring', **{'/**/monitor': {'vertices': [0.0] * 12}}))
    assert [p.node for p in got] == ['monitor'] and got[0].message.startswith(
        'vertices differs between the nodes (agent1 .. agent6 [10, 0, 5, 8.66, -5, 8.66, ...] '
        'm (line 6); monitor [0, 0, 0, 0, 0, 0, ...] m (line'), got
    got = problems_of(n_agents(HEXAGON, 'ring', **{'/**/agent2': {'law': 'scale_free'}}))
    assert any(p.message.startswith('law differs between the nodes') for p in got), got
    # the rule that law, c, mu1, mu2, theta_deg are agent 2's is the paper's laws' only
    assert problems_of(n_agents(HEXAGON, 'ring', **{'/**/agent1': {'theta_deg': 90.0}})) == []
    p = one(base(**{'/**/monitor': {'law': 'distance'}}))
    assert p.node == 'monitor' and p.message.startswith(
        "the monitor's law is distance, but agent2 runs the paper's triangle (line")


def test_shape_of_a_scenario_of_any_size(tmp_path):
    f = tmp_path / 'hexagon.yaml'
    f.write_text(text_of(n_agents(HEXAGON, 'ring', 'scale_free', **{
        '/**': {'d1': HEXAGON_SIDE, 'scale_gain': -0.3}})))
    shape = shape_of(str(f))
    assert not shape.verdict.stable and shape.advice.startswith(
        'the check finds it stable with scale_gain: 1'), shape
    f.write_text(text_of(n_agents(ZIGZAG, law='triangle')))
    shape = shape_of(str(f))
    assert shape.verdict is None and shape.text.startswith("not checked: law 'triangle' runs")


# -- property-based ---------------------------------------------------------------------

FLOATS = st.floats(allow_nan=True, allow_infinity=True) | st.sampled_from(
    [math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, -0.0])
INTS = st.integers() | st.sampled_from([2**63, -2**63 - 1, 10**400, -10**400])
SCALARS = st.none() | st.booleans() | INTS | FLOATS | st.text(max_size=20)
JSONISH = st.recursive(SCALARS, lambda inner: st.lists(inner, max_size=8) | st.dictionaries(
    st.text(max_size=8), inner, max_size=5) | st.tuples(inner, inner), max_leaves=20)
ALL_SPECS = [s for specs in NODE_SPECS.values() for s in specs]


@FEW
@given(value=JSONISH, spec=st.sampled_from(ALL_SPECS))
def test_every_check_answers_any_value_with_none_or_a_reason(value, spec):
    reason = spec.check(value)
    assert reason is None or (isinstance(reason, str) and spec.name in reason)
    if reason is None:
        assert spec.check(value) is None       # and the same answer twice


@FEW
@given(text=st.text(max_size=300)
       | st.text(alphabet='/*:-[]{}&!#|> \n\t\'"ros_pamete0.,', max_size=200))
def test_the_validator_answers_any_text_with_problems(text):
    for p in validate_text(text):
        assert isinstance(p, Problem) and isinstance(p.line, int) and p.line >= 0
        assert isinstance(p.message, str) and '\n' not in p.message and p.message


NAMES = st.sampled_from(sorted({s.name for s in ALL_SPECS} | {'use_sim_time', 'x', 'd_1'}))
SECTION_NAMES = st.sampled_from(sorted(SECTIONS) + ['/**/agent4', '/**/agent7', 'agent100',
                                                    'agent101', 'agent', '/*'])


@FEW
@given(doc=st.dictionaries(SECTION_NAMES | st.text(max_size=6), st.dictionaries(
    st.sampled_from(['ros__parameters', 'ros_parameters']) | st.text(max_size=4),
    st.dictionaries(NAMES | st.text(max_size=4), JSONISH, max_size=6) | JSONISH,
    max_size=2), max_size=5))
def test_the_validator_answers_any_mapping_with_problems(doc):
    text = yaml.safe_dump(doc, allow_unicode=True)
    got = validate_text(text)
    assert all(isinstance(p, Problem) and '\n' not in p.message for p in got)
    assert validate_text(text, launcher=False) is not None


#: The graph of the paper's three agents, the one the nodes of this tree run.
PAPER = Graph(3, 'chain')
#: Graphs of a few sizes: a chain of 2 or more, a ring of 3 or more.
GRAPHS = st.integers(2, 8).map(lambda n: Graph(n, 'chain')) | st.integers(3, 8).map(
    lambda n: Graph(n, 'ring'))


def _per_count(spec, graph):
    """How many values a per-agent array has on ``graph`` (one pair per agent for xy)."""
    return {'agent': graph.n, 'xy': 2 * graph.n, 'pair': len(graph.measured_pairs)}[spec.per]


def _suiting_lengths(spec, graph, one_for_all=True):
    """The lengths of an array that suit ``graph``: one entry (pair) per agent or per
    measured pair, and where the spec broadcasts, one (pair) for all."""
    one = 2 if spec.per == 'xy' else 1
    also = {one} if spec.broadcast and one_for_all else set()
    return sorted({_per_count(spec, graph)} | also)


def _element(spec):
    """A strategy of the elements (or the value) the spec's check accepts."""
    kind = spec.type_name.split('_')[0]
    if kind == 'bool':
        return st.booleans()
    if kind == 'string':
        return (st.sampled_from(spec.choices) if spec.choices else st.just('')
                if spec.name in ('output_dir', 'stats_file') else
                st.text(string.ascii_lowercase + '_', min_size=2, max_size=10))
    lo, hi = spec.bounds
    if kind == 'integer':
        return st.integers(int(lo), int(hi))
    element = st.floats(lo, hi, exclude_min=spec.open_low, exclude_max=spec.open_high).filter(
        lambda x: x == 0.0 or abs(x) >= sys.float_info.min)
    return element | st.just(math.nan) if spec.allow_nan else element


def _valid_value(spec, graph=PAPER, one_for_all=True):
    """A strategy of values the spec's check accepts (normal floats: a subnormal is a
    string to rcl); an array whose length follows the formation at a length that suits
    ``graph`` (``one_for_all``: also one value for all, where the spec allows it)."""
    element = _element(spec)
    if not spec.type_name.endswith('_array'):
        return element
    if spec.per:
        return st.sampled_from(_suiting_lengths(spec, graph, one_for_all)).flatmap(
            lambda n: st.lists(element, min_size=n, max_size=n))
    return st.lists(element, min_size=spec.length or 1, max_size=spec.length or 8)


LAUNCHER_SET = {'agent_id', 'output_dir', 'd1', 'd2'}
#: What the nodes of this tree run: the paper's three agents on a chain, each array at its
#: full length (no one-for-all).
PAPER_ONLY = {'law': st.sampled_from(PAPER_LAWS)}
PAPER_ONLY_LEFT_OUT = ('agents', 'topology')


def _section(specs, leave_out=()):
    return st.fixed_dictionaries({}, optional={
        s.name: PAPER_ONLY[s.name] if s.name in PAPER_ONLY else _valid_value(
            s, PAPER, one_for_all=False)
        for s in specs if s.name not in LAUNCHER_SET | set(leave_out) | set(
            PAPER_ONLY_LEFT_OUT)})


AGENT = {s.name: s for s in AGENT_SPECS}
SCENARIOS = st.fixed_dictionaries({
    '/**': st.fixed_dictionaries({'d1': _valid_value(AGENT['d1']),
                                  'd2': _valid_value(AGENT['d2'])}),
    '/**/simulator': _section(SIM_SPECS),
    '/**/agent1': _section(AGENT_SPECS, ('law', 'c', 'mu1', 'mu2', 'theta_deg')),
    '/**/agent2': _section(AGENT_SPECS),
    '/**/monitor': _section(MONITOR_SPECS),
})


def _repair(doc):
    """Make a drawn scenario meet the rules across parameters (most of the time)."""
    sim, agent2, mon = doc['/**/simulator'], doc['/**/agent2'], doc['/**/monitor']
    defaults = {s.name: s.default for s in SIM_SPECS}
    get = lambda name: sim.get(name, defaults[name])                       # noqa: E731
    for name, (switch, wanted) in {'rate_hz': ('mode', 'free'),
                                   'command_timeout': ('mode', 'free'),
                                   'resend_after': ('mode', 'lockstep'),
                                   'lockstep_timeout': ('mode', 'lockstep'),
                                   'frame_seed': ('frame_mode', 'random'),
                                   'frame_rotation_deg': ('frame_mode', 'given'),
                                   'frame_translation': ('frame_mode', 'given')}.items():
        if get(switch) != wanted:
            sim.pop(name, None)
    clock = max(1, round(get('clock_period') / get('dt'))) * get('dt')
    delay = get('delay_steps') * get('dt')
    agent_defaults = {s.name: s.default for s in AGENT_SPECS}
    for section in ('/**/agent1', doc.get('/**/agent3') and '/**/agent3', '/**/agent2'):
        agent = doc.setdefault(section or '/**/agent3', {})
        value = lambda name: agent.get(name, agent_defaults[name])          # noqa: E731
        for name, span in (('max_future', clock if get('publish_clock') else math.inf),
                           ('watchdog_timeout', clock), ('max_age', delay)):
            if value(name) <= span:
                agent[name] = 0.0
    if agent2.get('law', 'triangle') == 'triangle' and not math.isnan(
            mon.get('expect_angle_deg', math.nan)):
        mon['expect_angle_deg'] = agent2.get('theta_deg', 60.0)
    if 0 < get('duration') < mon.get('max_time', 300.0):
        sim['duration'] = 0.0
    mon.pop('exit_on_done', None)
    models, looks = get('robot_models'), get('robot_lookahead')
    models, looks = (list(v) * (3 // len(v)) for v in (models, looks))   # one for all: 3
    for k, section in enumerate(('/**/agent1', '/**/agent2', '/**/agent3')):
        agent = doc.setdefault(section, {})
        agent['kinematics'] = models[k]
        if models[k] == 'unicycle':
            agent['lookahead'] = looks[k]
    if 'unicycle' in models:
        mon['headings'] = True
    else:
        for name in ('initial_headings_deg', 'heading_seed', 'sensed_point'):
            sim.pop(name, None)
    return doc


#: Every array whose length follows the formation, with the section that gives it.
PER_ARRAYS = [(f'/**/{kind}' if kind != 'agent' else '/**/agent1', s)
              for kind, specs in NODE_SPECS.items() for s in specs if s.per]


def _length_problems(problems):
    """The problems that say an array's length does not suit the graph."""
    return [p for p in problems if ' values for ' in p.message and ', got ' in p.message]


@FEW
@given(graph=GRAPHS, data=st.data())
def test_arrays_of_lengths_that_suit_the_graph_are_taken(graph, data):
    """Each per-agent array at a length that suits the graph (one entry per agent or per
    measured pair, or one for all where the node takes that): no length problem."""
    doc = {'/**': {'ros__parameters': {'agents': graph.n, 'topology': graph.topology}}}
    for section, spec in PER_ARRAYS:
        if data.draw(st.booleans(), label=f'give {spec.name} in {section}'):
            value = data.draw(_valid_value(spec, graph), label=f'{section} {spec.name}')
            doc.setdefault(section, {'ros__parameters': {}})['ros__parameters'][
                spec.name] = value
    assert _length_problems(problems_of(doc)) == []


@FEW
@given(graph=GRAPHS, where=st.sampled_from(PER_ARRAYS), length=st.integers(1, 40),
       data=st.data())
def test_arrays_of_lengths_that_do_not_suit_the_graph_are_refused(graph, where, length,
                                                                  data):
    """Each per-agent array at any other length: refused, with the node's own message
    (:func:`per_agent_problem`), on the array's line."""
    section, spec = where
    value = data.draw(st.lists(_element(spec), min_size=length, max_size=length))
    reason = per_agent_problem(spec, value, graph)
    assume(reason is not None)
    assert length not in _suiting_lengths(spec, graph)
    doc = {'/**': {'ros__parameters': {'agents': graph.n, 'topology': graph.topology}},
           section: {'ros__parameters': {spec.name: value}}}
    got = _length_problems(problems_of(doc))
    assert [(p.line, p.message) for p in got] == [(7, reason)], (got, reason)


def _start_nodes(ctx, path, tmp_path):
    """Build the five nodes on ``path`` as the launcher starts them; the value of every
    parameter of each, by node name; destroy them."""
    from rclpy.parameter import Parameter

    from triflex_agents.agent_node import AgentNode
    from triflex_sim.nodes.monitor_node import MonitorNode
    from triflex_sim.nodes.sim_node import SimulatorNode
    kw = dict(context=ctx, cli_args=['--ros-args', '--params-file', str(path)])
    sim_time = Parameter('use_sim_time', value=True)
    nodes = []
    try:
        nodes.append(SimulatorNode(**kw))
        for i in (1, 2, 3):
            nodes.append(AgentNode(f'agent{i}', parameter_overrides=[
                Parameter('agent_id', value=i), sim_time], **kw))
        nodes.append(MonitorNode(parameter_overrides=[
            Parameter('output_dir', value=str(tmp_path / 'out')), sim_time], **kw))
        return {n.get_name(): {name: p.value for name, p in n._parameters.items()}
                for n in nodes}
    finally:
        for n in nodes:
            n.destroy_node()


def _same(a, b):
    if isinstance(a, (list, tuple)) or isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b or (a != a and b != b)


@pytest.mark.graph
def test_a_scenario_that_validates_is_one_the_nodes_accept(ros_context, tmp_path):
    """Random scenarios of valid values, made to meet the rules across parameters; each
    that validates is started as the launcher starts it, in this process: no node refuses
    it (StartupError), and each node holds the values the validator read for it."""
    counts = {'valid': 0, 'refused': 0}
    path = tmp_path / 'scenario.yaml'

    @examples(15, suppress_health_check=[HealthCheck.too_slow])
    @given(doc=SCENARIOS.map(_repair))
    def check(doc):
        data = {k: {'ros__parameters': v} for k, v in doc.items() if v}
        path.write_text(yaml.safe_dump(data))
        problems = validate(str(path))
        counts['refused' if problems else 'valid'] += 1
        assume(not problems)
        held = _start_nodes(ros_context, path, tmp_path)
        assert sorted(held) == sorted(NODES)
        pf = read(str(path))
        for node in NODES:
            for name, v in node_values(pf, node).items():
                if v.section == '/**' and name not in held[node]:
                    continue            # shared, and this node does not declare it
                assert _same(held[node][name], v.value), (node, name, v.value)

    check()
    print(f'scenarios started: {counts["valid"]}, refused by a rule: {counts["refused"]}')
    assert counts['valid'] >= 10


RCL_SCALARS = st.text(alphabet='0123456789xXeEpP.+-_aAbBfFnNiItTyYoO~', min_size=1,
                      max_size=8).filter(lambda t: t[0] not in '-~' or len(t) > 1)


@pytest.mark.graph
def test_values_are_typed_as_rcl_types_them(ros_context, tmp_path):
    """Random scalars, each read by rcl (a node's parameter overrides from the file) and by
    the validator: the same type and value."""
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    path = tmp_path / 'scalars.yaml'
    compared = []

    @examples(25)
    @given(texts=st.lists(RCL_SCALARS, min_size=1, max_size=40))
    def check(texts):
        body = ''.join(f'    p{i}: {t}\n' for i, t in enumerate(texts))
        text = '/**:\n  ros__parameters:\n' + body
        pf = read_text(text)
        assume(not pf.problems)
        path.write_text(text)
        node = Node('scalars', context=ros_context,
                    cli_args=['--ros-args', '--params-file', str(path)])
        try:
            got = node._parameter_overrides
        finally:
            node.destroy_node()
        for i, t in enumerate(texts):
            mine = pf.entries['/**'][f'p{i}'].value
            theirs = got[f'p{i}']
            types = {bool: Parameter.Type.BOOL, int: Parameter.Type.INTEGER,
                     float: Parameter.Type.DOUBLE, str: Parameter.Type.STRING}
            assert types[type(mine)] == theirs.type_, (t, mine, theirs.value)
            assert mine == theirs.value or (mine != mine and theirs.value != theirs.value), t
            compared.append(t)

    check()
    print(f'{len(compared)} scalars compared with rcl')
    assert len(compared) >= 100
