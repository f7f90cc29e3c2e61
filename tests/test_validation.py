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

from triflex_core.specs.agent import AGENT_SPECS
from triflex_core import scenario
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


def problems_of(doc, launcher=True):
    return validate_text(yaml.safe_dump(doc, sort_keys=False), launcher)


def one(doc, launcher=True):
    got = problems_of(doc, launcher)
    assert len(got) == 1, got
    return got[0]


@pytest.mark.parametrize('path', SHIPPED, ids=[p.stem for p in SHIPPED])
def test_every_shipped_scenario_validates(path):
    assert validate(str(path)) == []
    assert validate(str(path), launcher=False) == []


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
    ('agent4', 'agent3'), ('/**/simulater', '/**/simulator')])
def test_an_unknown_section_is_refused_with_the_nearest_known_one(section, nearest):
    p = one(base(**{section: {'d1': 30.0}}))
    assert p.message.startswith(f'section {section!r} is not one triflex reads')
    assert f'did you mean {nearest!r}' in p.message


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
    ('/**/simulator', 'initial_positions', [0.0, 1.0]), ('/**/simulator', 'frame_seed', 1.5),
    ('/**/monitor', 'expect_e1', math.inf), ('/**/simulator', 'mode', 'Lockstep'),
    ('/**/simulator', 'noise_seed', True)])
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
    assert p.node == 'monitor' and p.message.startswith('d1 differs between the nodes')
    assert 'monitor 20 m' in p.message and 'agent1 30 m' in p.message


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
        "agent_id is each agent's own (1, 2, 3 from its node name agent<i>)",
        'output_dir is the run folder, which scripts/run.sh sets (--out)',
        'use_sim_time false', 'exit_on_done false',
        "duration 100 s stops the simulator before the monitor's max_time 300 s (line "]), got
    # for nodes started by hand, only what is wrong anywhere remains
    by_hand = problems_of(base(**{'/**/monitor': {'output_dir': '/tmp/x', 'exit_on_done': False,
                                                  'use_sim_time': False},
                                  '/**/simulator': {'duration': 100.0}}), launcher=False)
    assert by_hand == []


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
SECTION_NAMES = st.sampled_from(sorted(SECTIONS) + ['/**/agent4', 'agent', '/*'])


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


def _valid_value(spec):
    """A strategy of values the spec's check accepts (normal floats: a subnormal is a
    string to rcl)."""
    kind = spec.type_name.split('_')[0]
    if kind == 'bool':
        element = st.booleans()
    elif kind == 'string':
        element = (st.sampled_from(spec.choices) if spec.choices else st.just('')
                   if spec.name in ('output_dir', 'stats_file') else
                   st.text(string.ascii_lowercase + '_', min_size=2, max_size=10))
    elif kind == 'integer':
        lo, hi = spec.bounds
        element = st.integers(int(lo), int(hi))
    else:
        lo, hi = spec.bounds
        element = st.floats(lo, hi, exclude_min=spec.open_low, exclude_max=spec.open_high).filter(
            lambda x: x == 0.0 or abs(x) >= sys.float_info.min)
        if spec.allow_nan:
            element = element | st.just(math.nan)
    if spec.type_name.endswith('_array'):
        return st.lists(element, min_size=spec.length, max_size=spec.length)
    return element


LAUNCHER_SET = {'agent_id', 'output_dir', 'd1', 'd2'}


def _section(specs, leave_out=()):
    return st.fixed_dictionaries({}, optional={
        s.name: _valid_value(s) for s in specs if s.name not in LAUNCHER_SET | set(leave_out)})


SCENARIOS = st.fixed_dictionaries({
    '/**': st.fixed_dictionaries({'d1': _valid_value(AGENT_SPECS[1]),
                                  'd2': _valid_value(AGENT_SPECS[2])}),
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
