"""Checking a scenario file before any node starts (no ROS).

A scenario is a ROS 2 parameter file.  rcl reads it when a node starts, and a
node declares only the parameters it knows: a misspelt name is silently
ignored, and a wrong type or a file that is not YAML ends in a traceback in a
node's log.  :func:`validate` reads the file the way rcl does and checks it
against the same specs the nodes declare (:mod:`triflex_core.specs.agent`,
:mod:`triflex_core.specs.simulator`), so every mistake is found before anything starts,
each as one :class:`Problem` with its line:

* YAML syntax (the line of yaml's mark), and what rcl refuses besides:
  aliases, empty values and lists, lists of mixed types or of lists;
* sections: ``/**`` and, for each node (``simulator``, ``agent1`` to
  ``agent<n>``, ``monitor``; ``n`` the formation's ``agents``), ``/**/<node>``,
  ``<node>`` or ``/<node>``; each a mapping with ``ros__parameters``, itself a
  mapping;
* parameter names: a name a node does not declare is refused, with the
  nearest known one (a name in ``/**`` must be one at least one node
  declares); the parameters rclpy declares on every node
  (:data:`RCLPY_SPECS`, and the ``qos_overrides.`` ones) are allowed;
* each value with the spec's own check, so the message is the node's;
* the formation's graph (``agents`` and ``topology``, the same on every node), every
  per-agent array against it, and each agent's law built on it (:mod:`triflex_core.laws`);
* rules across parameters a user can get wrong (:func:`cross_problems`);
* last, the desired shape's stability (:func:`shape_of`), with what to change when it is
  not stable.

Values are read as rcl reads them, not as PyYAML does (``1e5`` is a number,
``~`` and ``1_000`` are strings, ``!!str`` makes a string, an octal ``010`` is
8), and the sections that apply to a node are merged as rclpy merges them:
in the order each section name first appears in the file, a later one
winning (:func:`node_values`).
"""

from __future__ import annotations

import difflib
import math
import re
import sys
from dataclasses import dataclass
from typing import (Any, Callable, Dict, Iterable, Iterator, List, NamedTuple, Optional,
                    Sequence, Tuple)

import yaml

from triflex_core import laws
from triflex_core.control import ParameterError
from triflex_core.formation import Graph
from triflex_core.ring_scale import ANGLE_GAINS, SCALE_GAINS, design
from triflex_core.specs.agent import (AGENT_SPECS, GAIN_NAMES, MAX_AGENTS, ParamSpec, by_name,
                                      coerce, expand_per_agent, link_qos_of, per_agent_problem)
from triflex_core.stability import ShapeError, Verdict, check
from triflex_core.specs.simulator import NODE_SPECS

__all__ = ['Problem', 'Value', 'ParamFile', 'NODES', 'SECTIONS', 'RCLPY_SPECS', 'read',
           'read_text', 'node_values', 'node_kind', 'nodes_of', 'sections_of', 'section_node',
           'validate', 'validate_text', 'cross_problems', 'format_problem', 'Shape',
           'shape_of', 'ALLOW_UNSTABLE']

_SIM, _MON = 'simulator', 'monitor'
#: An agent's node name: agent1 .. agent100, no leading zero.
_AGENT_NODE = re.compile(r'agent([1-9][0-9]*)\Z')


def _agent_number(node: Optional[str]) -> Optional[int]:
    """Return k of the node name ``agent<k>`` (1 .. :data:`MAX_AGENTS`), else None."""
    m = _AGENT_NODE.match(node or '')
    return int(m.group(1)) if m and int(m.group(1)) <= MAX_AGENTS else None


def node_kind(node: str) -> Optional[str]:
    """Return the kind of a node name (the key of ``NODE_SPECS``), or None if triflex has none.

    ``simulator``, ``monitor``, and ``agent`` for ``agent1`` .. ``agent100``.
    """
    if node in (_SIM, _MON):
        return node
    return 'agent' if _agent_number(node) is not None else None


def nodes_of(n: int) -> Tuple[str, ...]:
    """Return the nodes of a formation of ``n`` agents: simulator, agent1 .. agent<n>, monitor."""
    return (_SIM,) + tuple(f'agent{k}' for k in range(1, n + 1)) + (_MON,)


def sections_of(n: int) -> Dict[str, Tuple[str, ...]]:
    """Return every section name a formation of ``n`` agents reads, and the nodes each is for."""
    nodes = nodes_of(n)
    out: Dict[str, Tuple[str, ...]] = {'/**': nodes}
    for node in nodes:
        out.update({f'/**/{node}': (node,), node: (node,), f'/{node}': (node,)})
    return out


def section_node(section: str) -> Optional[str]:
    """Return the node a section name is for (``agent7`` for ``/**/agent7``), or None.

    ``/**`` (every node) is returned as itself; None: not a section triflex reads.
    """
    if section == '/**':
        return section
    for prefix in ('/**/', '/', ''):
        if section.startswith(prefix) and node_kind(section[len(prefix):]) is not None:
            return section[len(prefix):]
    return None


#: The nodes of the paper's formation (three agents) and the kind of each; a formation of
#: ``n`` agents has the nodes :func:`nodes_of` ``(n)``.
NODES: Dict[str, str] = {node: node_kind(node) for node in nodes_of(3)}
#: The section names of the paper's formation and the nodes each applies to
#: (:func:`sections_of` for ``n`` agents; :func:`section_node` for any name).
SECTIONS: Dict[str, Tuple[str, ...]] = sections_of(3)
#: Every section name of the largest formation, for the nearest one to a misspelt name.
_SECTION_NAMES = tuple(sections_of(MAX_AGENTS))
#: Parameters rclpy declares on every node (Jazzy: its time source and its
#: type-description service); a value of another type would stop the node.
RCLPY_SPECS = (
    ParamSpec('use_sim_time', False, '', 'Run on the /clock time (rclpy)'),
    ParamSpec('start_type_description_service', True, '',
              'Start the ~/get_type_description service (rclpy)'),
)
#: Names with this prefix are QoS overrides, declared by rclpy for a topic
#: created with QoS overriding options (none of triflex's is: they change nothing).
QOS_PREFIX = 'qos_overrides.'
PARAMS_KEY = 'ros__parameters'
_SPECS = {kind: {**by_name(specs), **by_name(RCLPY_SPECS)} for kind, specs in NODE_SPECS.items()}
#: Each kind's arrays whose length follows the formation (``ParamSpec.per``).
_PER_SPECS = {kind: tuple(s for s in specs if s.per) for kind, specs in NODE_SPECS.items()}
#: Agent 2's controller in the paper's laws; agents 1 and 3 run eq. 3flex and read none.
_AGENT2_ONLY = ('law', 'c', 'mu1', 'mu2', 'theta_deg')
#: Simulator parameters read in one mode or frame mode only.
_MODE_ONLY = {'rate_hz': ('mode', 'free'), 'command_timeout': ('mode', 'free'),
              'resend_after': ('mode', 'lockstep'), 'lockstep_timeout': ('mode', 'lockstep'),
              'frame_seed': ('frame_mode', 'random'),
              'frame_rotation_deg': ('frame_mode', 'given'),
              'frame_translation': ('frame_mode', 'given')}


class Problem(NamedTuple):
    """One thing wrong with a scenario file.

    Attributes
    ----------
    line : int
        1-based line in the file (0: the file as a whole).
    message : str
        What is wrong, in one line.
    node : str
        The node (or section) it concerns; ``file`` for the file as a whole.
    """

    line: int
    message: str
    node: str = 'file'


def format_problem(path: str, problem: Problem) -> str:
    """Return ``<file>:<line>: <node>: <message>``, the one line printed per problem."""
    return f'{path}:{problem.line}: {problem.node}: {problem.message}'


@dataclass
class Value:
    """A parameter value as rcl reads it, with where it was written.

    Attributes
    ----------
    value : bool, int, float, str or list
        The value, typed by rcl's rules.
    line : int
        Line of the value (1-based).
    section : str
        The section it was given in (``/**/agent2``, say).
    ok : bool
        Whether every node it applies to accepts it.
    """

    value: Any
    line: int
    section: str
    ok: bool = True


class ParamFile:
    """A parameter file as rcl reads it.

    Attributes
    ----------
    entries : dict
        Section name -> ``{parameter name: Value}``, in the order each section
        name first appears (rclpy applies them in this order, a later one
        winning); a section given twice is one entry, a later value winning.
    problems : list of Problem
        What could not be read: syntax, structure, values rcl refuses.
    section_lines : dict
        Section name -> line of its first ``ros__parameters``.
    unreadable : Problem or None
        Why the file could not be read at all (not YAML, say), if so.
    """

    def __init__(self):
        self.entries: Dict[str, Dict[str, Value]] = {}
        self.problems: List[Problem] = []
        self.section_lines: Dict[str, int] = {}
        self.unreadable: Optional[Problem] = None

    def refuse(self, problem: Problem) -> 'ParamFile':
        """Record that the file cannot be read at all; returns self."""
        self.unreadable = problem
        self.problems.append(problem)
        return self


# -- reading as rcl does -------------------------------------------------------------

class _Node:
    """A YAML node with what rcl looks at: kind, raw value, style, explicit tag, line."""

    __slots__ = ('kind', 'value', 'style', 'tag', 'line', 'items')

    def __init__(self, kind, line, value=None, style=None, tag=None):
        self.kind, self.line, self.value, self.style, self.tag = kind, line, value, style, tag
        self.items: list = []


class _Unreadable(Exception):
    def __init__(self, problem: Problem):
        super().__init__(problem.message)
        self.problem = problem


def _compose(text: str) -> Optional[_Node]:
    """Build the tree of the only document in ``text`` from yaml's events.

    Raises
    ------
    _Unreadable
        On a syntax error, an alias, or a second document.
    """
    stack: List[_Node] = []
    root = None
    documents = 0
    try:
        for ev in yaml.parse(text, Loader=yaml.SafeLoader):
            line = ev.start_mark.line + 1 if ev.start_mark is not None else 0
            if isinstance(ev, yaml.DocumentStartEvent):
                documents += 1
                if documents > 1:
                    raise _Unreadable(Problem(line, 'a second YAML document (---): a parameter '
                                                    'file holds one'))
                continue
            if isinstance(ev, yaml.AliasEvent):
                raise _Unreadable(Problem(line, f'alias *{ev.anchor}: ROS does not read YAML '
                                                'aliases; write the value out'))
            if isinstance(ev, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
                stack.pop()
                continue
            if isinstance(ev, yaml.ScalarEvent):
                node = _Node('scalar', line, ev.value, ev.style, ev.tag)
            elif isinstance(ev, yaml.MappingStartEvent):
                node = _Node('map', line)
            elif isinstance(ev, yaml.SequenceStartEvent):
                node = _Node('seq', line)
            else:
                continue
            if stack:
                stack[-1].items.append(node)
            else:
                root = node
            if node.kind != 'scalar':
                stack.append(node)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        what = ' '.join(str(p) for p in (exc.context, exc.problem) if p)
        raise _Unreadable(Problem(mark.line + 1 if mark else 0, f'not YAML: {what}')) from None
    except yaml.YAMLError as exc:
        where = getattr(exc, 'position', None)
        line = text.count('\n', 0, where) + 1 if isinstance(where, int) else 0
        raise _Unreadable(Problem(line, f'not YAML: {exc}'.replace('\n', ' '))) from None
    return root


_TRUE = frozenset('Y y yes Yes YES true True TRUE on On ON'.split())
_FALSE = frozenset('N n no No NO false False FALSE off Off OFF'.split())
_SPACE = '[ \t\n\v\f\r]*'
_INT = re.compile(_SPACE + r'[+-]?(?:0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)\Z')
_DEC = re.compile(_SPACE + r'[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?\Z')
_HEX = re.compile(_SPACE + r'([+-]?)0[xX]((?:[0-9a-fA-F]+\.?[0-9a-fA-F]*|\.[0-9a-fA-F]+)'
                  r'(?:[pP][+-]?[0-9]+)?)\Z')
_SPECIAL = re.compile(_SPACE + r'[+-]?(?:inf|infinity|nan(?:\([0-9A-Za-z_]*\))?)\Z', re.I)
_YAML_SPECIAL = {'.nan': math.nan, '.NaN': math.nan, '.NAN': math.nan}
for _s in ('', '+', '-'):
    for _w in ('.inf', '.Inf', '.INF'):
        _YAML_SPECIAL[_s + _w] = -math.inf if _s == '-' else math.inf
_NO_VALUE = object()


def _strtod(text: str):
    """Return what C's strtod makes of all of ``text`` (glibc), or None (rcl keeps a string)."""
    if _DEC.match(text):
        value = float(text)
        mantissa = re.sub(r'[eE].*', '', text)
        if math.isinf(value) or (value == 0.0 and re.search('[1-9]', mantissa)) or (
                value != 0.0 and abs(value) < sys.float_info.min):
            return None     # ERANGE: overflow or underflow
        return value
    m = _HEX.match(text)
    if m:
        body = m.group(2)
        try:
            value = float.fromhex(body if re.search('[pP]', body) else body + 'p0')
        except (OverflowError, ValueError):
            return None
        if value != 0.0 and abs(value) < sys.float_info.min:
            return None
        return -value if m.group(1) == '-' else value
    if _SPECIAL.match(text):
        t = text.strip().lower()
        if 'inf' in t:
            return -math.inf if t.startswith('-') else math.inf
        return math.nan
    return None


def scalar_value(text: str, style: Optional[str] = None, tag: Optional[str] = None):
    """Return the value rcl gives a scalar: bool, int, float or str.

    Quoted (or ``!!str``) scalars are strings; otherwise rcl's words for true and
    false, then a whole C ``strtol`` (base 0, 64 bits), then a whole ``strtod``
    (and YAML's ``.nan``, ``.inf``), else the text.  An empty plain scalar has no value
    (rcl refuses it); that is returned as None.
    """
    if style in ("'", '"') or tag == 'tag:yaml.org,2002:str':
        return text
    if text == '':
        return None
    if text in _TRUE:
        return True
    if text in _FALSE:
        return False
    if _INT.match(text):
        octal = re.match(_SPACE + r'[+-]?0[0-7]+\Z', text)
        value = int(text.strip(), 8 if octal else 0)
        if -2**63 <= value < 2**63:
            return value
    if text in _YAML_SPECIAL:
        return _YAML_SPECIAL[text]
    value = _strtod(text)
    return text if value is None else value


_KINDS = {bool: 'bools', int: 'integers', float: 'numbers', str: 'strings'}


def _read_value(node: _Node, name: str, problems: List[Problem], where: str):
    if node.kind == 'scalar':
        value = scalar_value(node.value, node.style, node.tag)
        if value is None:
            problems.append(Problem(node.line, f'parameter {name!r} has no value', where))
            return _NO_VALUE
        return value
    if node.kind == 'seq':
        if not node.items:
            problems.append(Problem(node.line, f'parameter {name!r} is an empty list: ROS '
                                               'cannot tell its type', where))
            return _NO_VALUE
        if any(item.kind != 'scalar' for item in node.items):
            problems.append(Problem(node.line, f'parameter {name!r}: a list may hold only '
                                               'numbers, bools or strings', where))
            return _NO_VALUE
        values = [scalar_value(item.value, item.style, item.tag) for item in node.items]
        if any(v is None for v in values):
            problems.append(Problem(node.line, f'parameter {name!r}: an element of the list '
                                               'has no value', where))
            return _NO_VALUE
        kinds = sorted({_KINDS[type(v)] for v in values})
        if len(kinds) > 1:
            hint = ' (write 1.0, not 1, in a list of numbers)' if kinds == [
                'integers', 'numbers'] else ''
            problems.append(Problem(node.line, f'parameter {name!r} mixes {" and ".join(kinds)}; '
                                               f'ROS refuses a list of mixed types{hint}', where))
            return _NO_VALUE
        return values
    problems.append(Problem(node.line, f'parameter {name!r} has no value', where))
    return _NO_VALUE


def _pairs(node: _Node, where: str, problems: List[Problem]):
    """Yield (key text, key line, value node) of a mapping; refuse odd and repeated keys."""
    seen: Dict[str, int] = {}
    items = node.items
    for k, v in zip(items[0::2], items[1::2]):
        if k.kind != 'scalar' or k.value == '':
            problems.append(Problem(k.line, 'a key must be a plain name', where))
            continue
        if k.value in seen:
            problems.append(Problem(k.line, f'{k.value!r} is given twice here (first at line '
                                            f'{seen[k.value]}); the later one would win', where))
        seen.setdefault(k.value, k.line)
        yield k.value, k.line, v


def _near(word: str, words: Iterable[str]) -> str:
    close = difflib.get_close_matches(word, sorted(set(words)), n=1, cutoff=0.6)
    return f' (did you mean {close[0]!r}?)' if close else ''


def _read_params(node: _Node, section: str, ns: str, out: Dict[str, Value], pf: ParamFile):
    where = _label(section)
    for key, key_line, v in _pairs(node, where, pf.problems):
        name = f'{ns}.{key}' if ns else key
        if v.kind == 'map':
            if not v.items:
                pf.problems.append(Problem(key_line, f'parameter {name!r} has no value', where))
            else:
                _read_params(v, section, name, out, pf)
            continue
        value = _read_value(v, name, pf.problems, where)
        if value is not _NO_VALUE:
            out[name] = Value(value, v.line, section)


def _like_params_key(key: str) -> bool:
    return difflib.SequenceMatcher(None, key.lower(), PARAMS_KEY).ratio() > 0.8


def _read_sections(node: _Node, prefix: str, pf: ParamFile) -> bool:
    """Read the node-name level of the file under ``prefix``; whether it held parameters."""
    where = _label(prefix) if prefix else 'file'
    found = False
    for key, key_line, v in _pairs(node, where, pf.problems):
        if key.startswith(PARAMS_KEY):
            found = True
            if not prefix:
                pf.problems.append(Problem(key_line, f'{PARAMS_KEY} needs a node name above '
                                                     "it (a section such as '/**:')"))
            elif key != PARAMS_KEY:
                pf.problems.append(Problem(key_line, f'{key!r} is not {PARAMS_KEY!r}', where))
            elif section_node(prefix) is None:
                pf.problems.append(Problem(key_line, _unknown_section(prefix)))
            elif v.kind != 'map':
                what = ('is empty' if v.kind == 'scalar' and v.value == '' and v.style is None
                        else 'must be a mapping of parameter names to values')
                pf.problems.append(Problem(v.line, f'{PARAMS_KEY} of {prefix!r} {what}', where))
            else:
                pf.section_lines.setdefault(prefix, key_line)
                _read_params(v, prefix, '', pf.entries.setdefault(prefix, {}), pf)
            continue
        name = f'{prefix}/{key}' if prefix else key
        if _like_params_key(key):
            found = True
            pf.problems.append(Problem(key_line, f'{key!r} is not {PARAMS_KEY!r}', where))
        elif v.kind != 'map' or not v.items:
            found = True
            if v.kind == 'scalar' and v.value == '' and v.style is None or v.kind == 'map':
                msg = f'section {name!r} is empty: its parameters go under {PARAMS_KEY}:'
            elif prefix:
                msg = (f'{key!r} is neither a node name nor {PARAMS_KEY!r}: parameters go '
                       f'under {PARAMS_KEY}:')
            else:
                msg = (f'{key!r} is not a section: a scenario maps sections (/**, /**/agent2, '
                       f'...) to {PARAMS_KEY}')
            pf.problems.append(Problem(key_line, msg, where))
        elif _read_sections(v, name, pf):
            found = True
        else:
            found = True
            pf.problems.append(Problem(key_line, f'section {name!r} has no {PARAMS_KEY}',
                                       _label(name)))
    return found


def _unknown_section(section: str) -> str:
    """Say why ``section`` is not one triflex reads, with the nearest one that is."""
    head = f'section {section!r} is not one triflex reads'
    name = section.rsplit('/', 1)[-1]
    if re.match(r'agent[0-9]+\Z', name) and section[:-len(name)] in ('/**/', '/', ''):
        return f'{head}: the agents are agent1 .. agent{MAX_AGENTS}, with no leading zero'
    return head + (_near(section, _SECTION_NAMES) or '; sections are /**, /**/<node>, <node>, '
                   '/<node> for the nodes simulator, agent1 .. agent<n> (n: agents), monitor')


def _label(section: str) -> str:
    """Return the node a section is about (``agent2`` for ``/**/agent2``), or the section."""
    node = section_node(section)
    return node if node not in (None, '/**') else section


def read_text(text: str) -> ParamFile:
    """Read the text of a parameter file as rcl does (see :class:`ParamFile`)."""
    pf = ParamFile()
    try:
        root = _compose(text)
    except _Unreadable as exc:
        return pf.refuse(exc.problem)
    if root is None or (root.kind == 'scalar' and root.value == '' and root.style is None):
        return pf
    if root.kind != 'map':
        pf.problems.append(Problem(root.line, 'a scenario is a YAML mapping of sections '
                                              f'(/**, /**/agent2, ...) to {PARAMS_KEY}'))
        return pf
    _read_sections(root, '', pf)
    return pf


def read(path: str) -> ParamFile:
    """Read the parameter file at ``path`` as rcl does; an unreadable file is a problem."""
    try:
        with open(path, 'rb') as fh:
            data = fh.read()
    except OSError as exc:
        return ParamFile().refuse(Problem(0, f'cannot read it: {exc.strerror or exc}'))
    try:
        text = data.decode('utf-8')
    except UnicodeDecodeError as exc:
        return ParamFile().refuse(Problem(data.count(b'\n', 0, exc.start) + 1,
                                          f'not UTF-8 text (byte {exc.start})'))
    return read_text(text)


def node_values(pf: ParamFile, node: str) -> Dict[str, Value]:
    """Return the values the file gives ``node`` (``agent2``, say), merged as rclpy does."""
    out: Dict[str, Value] = {}
    for section, params in pf.entries.items():
        if section_node(section) in ('/**', node):
            out.update(params)
    return out


# -- checking -----------------------------------------------------------------------

def _known(kind: str, name: str) -> bool:
    return name in _SPECS[kind] or name.startswith(QOS_PREFIX)


def _check_names_and_values(pf: ParamFile, launcher: bool) -> List[Problem]:
    problems = []
    all_names = {n for specs in _SPECS.values() for n in specs}
    for section, params in pf.entries.items():
        node = section_node(section)
        kinds = sorted(NODE_SPECS) if node == '/**' else [node_kind(node)]
        where = _label(section)
        for name, v in params.items():
            known = [k for k in kinds if _known(k, name)]
            if not known:
                if len(kinds) > 1:
                    msg = f'unknown parameter {name!r}{_near(name, all_names)}: no node reads it'
                else:
                    others = [k for k in _SPECS if _known(k, name)]
                    near = _near(name, _SPECS[kinds[0]])
                    msg = (f'unknown parameter {name!r}{near}: {where} does not read it'
                           + (f' (it is a parameter of the {" and ".join(others)})'
                              if others and not near else ''))
                problems.append(Problem(v.line, msg, where))
                v.ok = False
                continue
            reasons = []
            for kind in known:
                spec = _SPECS[kind].get(name)
                reason = spec.check(v.value) if spec is not None else None
                if reason is not None and reason not in reasons:
                    reasons.append(reason)
            for reason in reasons:
                problems.append(Problem(v.line, reason, where))
                v.ok = False
            if v.ok:
                problems.extend(_placement(section, name, v, launcher))
    return problems


def _placement(section: str, name: str, v: Value, launcher: bool) -> List[Problem]:
    """Values that are valid but wrong where they are given."""
    node = section_node(section)
    shared = node == '/**'
    where = _label(section)
    out = []
    if name == 'agent_id':
        if shared:
            out.append(Problem(v.line, "agent_id is each agent's own (1 .. agents, from its node "
                                       'name agent<i>): it cannot be shared in /**', where))
        elif v.value != _agent_number(node):
            out.append(Problem(v.line, f'agent_id {v.value} in a section of {node}: '
                                       f'{node} is agent {_agent_number(node)}', where))
    if launcher and name == 'output_dir':
        out.append(Problem(v.line, 'output_dir is the run folder, which scripts/run.sh sets '
                                   '(--out): a scenario must not', where))
    if launcher and name == 'use_sim_time' and v.value is False and not shared \
            and node != _SIM:
        out.append(Problem(v.line, f'use_sim_time false: scripts/run.sh runs {node} on the '
                                   "simulator's /clock, and on wall time it would drop every "
                                   'measurement as stale', where))
    return out


#: The paper's formation: three agents on a chain.
_PAPER_GRAPH = Graph(3, 'chain')
#: What an agent's law is built from (:func:`triflex_core.laws.build`).
_LAW_INPUTS = GAIN_NAMES + laws.GRAPH_PARAMETERS


def _key(value):
    """Return ``value`` as a key that compares NaN equal to NaN (a list as a tuple)."""
    if isinstance(value, (list, tuple)):
        return tuple(_key(x) for x in value)
    return 'nan' if isinstance(value, float) and math.isnan(value) else value


def _uniform(spec: ParamSpec, value) -> bool:
    """Tell whether a per-agent array holds one value (one x y pair) for every agent."""
    one = 2 if spec.per == 'xy' else 1
    return len(value) >= one and all(_key(x) == _key(y) for x, y in zip(value, value[one:]))


def _fitted(spec: ParamSpec, value, given: bool, graph: Graph):
    """Return a per-agent array at the length of ``graph`` (one-for-all repeated), or None.

    None: it does not suit the graph (:func:`per_agent_problem`).  A default that is one
    value for every agent of the paper's three stands for every agent of any graph.
    """
    if not isinstance(value, (list, tuple)):
        return None
    if not given and per_agent_problem(spec, value, graph) is not None and spec.broadcast \
            and _uniform(spec, value):
        value = list(value[:2 if spec.per == 'xy' else 1])
    try:
        return expand_per_agent((spec,), {spec.name: value}, graph)[spec.name]
    except ParameterError:
        return None


def _names(nodes: Sequence[str]) -> str:
    """Name nodes in order, three or more consecutive agents as ``agent1 .. agent5``."""
    parts: List[str] = []
    run: List[str] = []
    for node in list(nodes) + ['']:
        k = _agent_number(node)
        if k is not None and run and _agent_number(run[-1]) == k - 1:
            run.append(node)
            continue
        parts += [f'{run[0]} .. {run[-1]}'] if len(run) >= 3 else run
        run = [node] if k is not None else []
        if k is None and node:
            parts.append(node)
    return ', '.join(parts)


def _shown(spec: ParamSpec, value) -> str:
    """Return a value as a message shows it, with its unit (a long list cut short)."""
    if isinstance(value, (list, tuple)):
        items = [f'{x:g}' if isinstance(x, float) else str(x) for x in value[:6]]
        text = '[' + ', '.join(items) + (', ...' if len(value) > 6 else '') + ']'
    else:
        text = f'{value:g}' if isinstance(value, float) else str(value)
    return text + (f' {spec.unit}' if spec.unit and not isinstance(value, str) else '')


class _Merged:
    """Each node's merged values over the defaults, for the rules across parameters.

    Attributes
    ----------
    pf : ParamFile
    graph : Graph or None
        The formation's graph (the simulator's ``agents`` and ``topology``), None when those
        are refused or some node's differ (:attr:`graph_problems` says why).
    agents : tuple of str
        ``agent1`` .. ``agent<n>`` (n the simulator's ``agents``, 3 if it is refused).
    values : dict
        Node -> its values given in the file (:func:`node_values`).
    law : str or None
        The formation's law: a law of any size if an agent runs one, else agent 2's; None
        if that is refused.
    paper : bool
        Whether that is one of the paper's laws (:data:`triflex_core.laws.PAPER_LAWS`).
    """

    def __init__(self, pf: ParamFile):
        self.pf = pf
        self.graph: Optional[Graph] = None
        self.graph_problems: List[Problem] = []
        self.values = {n: node_values(pf, n) for n in (_SIM, _MON)}
        n = self.get(_SIM, 'agents') if self.ok(_SIM, 'agents') else 3
        self.agents = tuple(f'agent{k}' for k in range(1, n + 1))
        self.values.update({a: node_values(pf, a) for a in self.agents})
        self._learn_graph()
        held = [self.get(a, 'law') for a in self.agents if self.ok(a, 'law')]
        self.law = next((x for x in held if x in laws.N_AGENT_LAWS),
                        self.get('agent2', 'law') if self.ok('agent2', 'law') else None)
        self.paper = self.law in laws.PAPER_LAWS

    def spec(self, node: str, name: str) -> ParamSpec:
        return _SPECS[node_kind(node)][name]

    def get(self, node: str, name: str):
        """Return the node's value (its default if not given), a per-agent array at length n."""
        v = self.values[node].get(name)
        spec = self.spec(node, name)
        value = coerce(spec, v.value) if v is not None else spec.default
        if spec.per and self.graph is not None:
            fitted = _fitted(spec, value, v is not None, self.graph)
            value = value if fitted is None else fitted
        return value

    def ok(self, node: str, *names: str) -> bool:
        """Tell whether the node's values of ``names`` are accepted (and suit the graph)."""
        for name in names:
            v = self.values[node].get(name)
            spec = self.spec(node, name)
            if v is not None and (not v.ok or spec.check(v.value) is not None):
                return False
            if spec.per and (self.graph is None or _fitted(
                    spec, spec.default if v is None else coerce(spec, v.value),
                    v is not None, self.graph) is None):
                return False
        return True

    def line(self, node: str, name: str) -> Optional[int]:
        v = self.values[node].get(name)
        return v.line if v is not None else None

    def where(self, node: str, name: str) -> str:
        line = self.line(node, name)
        return f' (line {line})' if line else ' (default)'

    def label(self, node: str, name: str) -> str:
        """Return who a problem with the node's ``name`` is for: its section's node, or ``/**``."""
        v = self.values[node].get(name)
        return _label(v.section) if v is not None else node

    def agent_values(self, agent: str) -> Dict[str, Any]:
        """Return every agent parameter's value for ``agent``, per-agent arrays at length n."""
        return {s.name: self.get(agent, s.name) for s in AGENT_SPECS}

    def _learn_graph(self) -> None:
        if not self.ok(_SIM, *laws.GRAPH_PARAMETERS):
            return
        try:
            graph = Graph(self.get(_SIM, 'agents'), self.get(_SIM, 'topology'))
        except ParameterError as exc:
            self.graph_problems.append(Problem(
                _first_line(self.line(_SIM, 'topology'), self.line(_SIM, 'agents')),
                f'{exc}: give agents: 3 or more, or topology: chain',
                self.label(_SIM, 'topology')))
            return
        for name in laws.GRAPH_PARAMETERS:
            self.graph_problems += self._differ_from_simulator(name)
        if not self.graph_problems:
            self.graph = graph

    def _differ_from_simulator(self, name: str) -> List[Problem]:
        """Refuse each node whose ``agents`` (``topology``) is not the simulator's."""
        ref = self.get(_SIM, name)
        groups: Dict[Tuple[Any, Optional[int]], List[str]] = {}
        for node in self.agents + (_MON,):
            if self.ok(node, name) and self.get(node, name) != ref:
                groups.setdefault((self.get(node, name), self.line(node, name)), []).append(node)
        return [Problem(_first_line(line, self.line(_SIM, name)),
                        f'{name} {value} for {_names(nodes)}{self.where(nodes[0], name)}, but '
                        f'{ref} for the simulator{self.where(_SIM, name)}: every node of a '
                        f'formation needs the same {name}; give it once, in /**',
                        self.label(nodes[0], name))
                for (value, line), nodes in groups.items()]


def _first_line(*lines: Optional[int]) -> int:
    return next((ln for ln in lines if ln), 0)


def _graph_agrees(m: _Merged) -> Iterator[Problem]:
    """Check the formation's graph: ``agents`` and ``topology`` the simulator's on every node.

    And a ring of at least three agents; the graph is the simulator's (it builds the world).
    """
    yield from m.graph_problems


def _agents_in_the_formation(m: _Merged) -> Iterator[Problem]:
    """Check that every agent section is for an agent of the formation (agent1 .. agent<n>)."""
    if not m.ok(_SIM, 'agents'):
        return
    n = len(m.agents)
    for section in m.pf.entries:
        node = section_node(section)
        k = _agent_number(node)
        if k is not None and k > n:
            yield Problem(m.pf.section_lines.get(section, 0),
                          f'section {section!r} is for agent{k}, but agents is {n}'
                          f'{m.where(_SIM, "agents")}: the formation has no agent{k}; set '
                          f'agents: {k} or more, or delete the section', node)


_PER_WORDS = {'agent': 'one per agent', 'xy': 'x y of each agent',
              'pair': 'one per measured pair'}


def _arrays_fit(m: _Merged) -> Iterator[Problem]:
    """Check that every per-agent array suits the graph, with the node's own message.

    One value per agent, an x y pair per agent or one per measured (agent, neighbour) pair,
    or one for all where the parameter allows it (:func:`per_agent_problem`); an array left
    at its default needs a default that suits (``initial_positions`` has one for three
    agents only).
    """
    if m.graph is None:
        return
    graph = m.graph
    for node, values in m.values.items():
        for spec in _PER_SPECS[node_kind(node)]:
            v = values.get(spec.name)
            if v is None and not m.ok(node, spec.name):
                yield Problem(_first_line(m.line(_SIM, 'agents'), m.line(_SIM, 'topology')),
                              f'{spec.name} is not given, and its default is for the paper\'s '
                              f'3 agents: give it for the {graph.n} agents on a '
                              f'{graph.topology} ({_PER_WORDS[spec.per]})', node)
            elif v is not None and v.ok and spec.check(v.value) is None:
                reason = per_agent_problem(spec, coerce(spec, v.value), graph)
                if reason is not None:
                    yield Problem(v.line, reason, _label(v.section))


def _formation_values_agree(m: _Merged) -> Iterator[Problem]:
    """Check that the nodes agree on the formation's values.

    With the paper's laws every agent's and the monitor's ``d1`` agree, and ``d2``, and the
    monitor's law is one of the paper's (the same columns); with a law of any size every
    agent's and the monitor's value of each parameter of the law
    (:data:`triflex_core.laws.LAW_PARAMETERS`: ``law``, ``vertices``, ``c``; for
    ``scale_free`` also ``d1``, ``shape_gain``, ``scale_gain``), the monitor's where it
    reads one.
    """
    if m.law is None:
        return
    for name in ('d1', 'd2') if m.paper else laws.LAW_PARAMETERS[m.law]:
        nodes = m.agents + ((_MON,) if name in _SPECS[_MON] else ())
        problem = _disagreement(m, name, nodes)
        if problem is not None:
            yield problem
    if m.paper and m.ok(_MON, 'law') and m.get(_MON, 'law') not in laws.PAPER_LAWS:
        yield Problem(_first_line(m.line(_MON, 'law')),
                      f"the monitor's law is {m.get(_MON, 'law')}, but agent2 runs the paper's "
                      f'{m.law}{m.where("agent2", "law")}: the monitor would measure another '
                      f"formation; give the monitor agent2's law (or none)", _MON)


def _disagreement(m: _Merged, name: str, nodes: Sequence[str]) -> Optional[Problem]:
    """Return the problem of ``nodes`` holding different values of ``name``, or None."""
    if not all(m.ok(n, name) for n in nodes):
        return None
    keys = [_key(m.get(n, name)) for n in nodes]
    if len(set(keys)) < 2:
        return None
    common = max(dict.fromkeys(keys), key=keys.count)
    odd = next(n for n, k in zip(nodes, keys) if k != common)
    groups: Dict[Tuple[Any, str], List[str]] = {}
    for n, k in zip(nodes, keys):
        groups.setdefault((k, m.where(n, name)), []).append(n)
    listing = '; '.join(f'{_names(ns)} {_shown(m.spec(ns[0], name), m.get(ns[0], name))}{where}'
                        for (_, where), ns in groups.items())
    who = 'every agent and the monitor need' if _MON in nodes else 'every agent needs'
    return Problem(_first_line(m.line(odd, name), m.line(nodes[0], name)),
                   f'{name} differs between the nodes ({listing}): {who} the same {name}',
                   m.label(odd, name))


def _agent2_only(m: _Merged) -> Iterator[Problem]:
    """Check that no section of agent 1 or 3 gives what only agent 2 reads.

    With the paper's laws agents 1 and 3 run eq. 3flex whatever their ``law``, ``c``,
    ``mu1``, ``mu2`` and ``theta_deg`` (``/**`` may hold them: agent 2 reads them).  A law
    of any size reads ``law`` and ``c`` on every agent: the rule does not apply.
    """
    if not (m.paper and m.graph == _PAPER_GRAPH):
        return
    for section, params in m.pf.entries.items():
        node = section_node(section)
        if node not in ('agent1', 'agent3'):
            continue
        for name in _AGENT2_ONLY:
            v = params.get(name)
            if v is not None and v.ok:
                yield Problem(v.line, f'{node} runs eq. 3flex whatever its {name}: law, c, '
                                      'mu1, mu2 and theta_deg are for agent2', node)


def _laws_build(m: _Merged) -> Iterator[Problem]:
    """Check that each agent's law runs on the graph with its values.

    :func:`triflex_core.laws.build`, as the agent builds it (agent 2's law, with the
    paper's laws): the paper's laws run three agents on a chain, ``scale_free`` a ring,
    ``distance`` and ``scale_free`` need the ``vertices`` (no two on a link at one place);
    with ``scale_free``, ``d1`` is the size of the polygon: ``|p1 - p2|`` of the vertices,
    to 1e-9 of it.
    """
    if m.graph is None or m.law is None:
        return
    found: Dict[Tuple[str, str, int], List[str]] = {}
    done: Dict[Any, Optional[Tuple[str, str, int]]] = {}
    for a in ('agent2',) if m.paper else m.agents:      # agents 1 and 3 run eq. 3flex
        if not m.ok(a, *_LAW_INPUTS):
            continue
        values = m.agent_values(a)
        key = _key(tuple(values[n] for n in _LAW_INPUTS))
        if key not in done:
            done[key] = _law_problem(m, a, values)
        if done[key] is not None:
            found.setdefault(done[key], []).append(a)
    for (message, label, line), agents in found.items():
        every = len(agents) == len(m.agents) and label not in m.agents
        yield Problem(line, message if every or len(agents) == 1 else
                      f'{_names(agents)}: {message}', label)


def _law_problem(m: _Merged, a: str, values) -> Optional[Tuple[str, str, int]]:
    """Return (message, node, line) of what refuses agent ``a``'s law, or None."""
    try:
        laws.build(values)
    except (ParameterError, ShapeError) as exc:
        reason = str(exc)
        first = reason.split(' ', 1)[0]
        names = ([first] if first in _SPECS['agent'] else []) + ['vertices', 'law', 'agents']
        line = _first_line(*(m.line(a, n) for n in names), m.line(_SIM, 'agents'))
        named = next((n for n in names if m.line(a, n)), 'law')
        return _law_advice(reason, values, m.graph), m.label(a, named), line
    if values['law'] != 'scale_free':
        return None
    v = values['vertices']
    size, d1 = math.hypot(v[0] - v[2], v[1] - v[3]), float(values['d1'])
    if abs(d1 - size) <= 1e-9 * size:
        return None
    exact = f'{size:.12g}' + ('' if any(c in f'{size:.12g}' for c in '.e') else '.0')
    named = 'd1' if m.line(a, 'd1') else 'vertices'
    return (f'd1 is the size: the vertices{m.where(a, "vertices")} give |p1 - p2| = {exact} m, '
            f'not the d1 {d1:g} m{m.where(a, "d1")}; set d1: {exact}', m.label(a, named),
            _first_line(m.line(a, named)))


def _law_advice(reason: str, values, graph: Graph) -> str:
    """Return a refusal of :func:`triflex_core.laws.build` with what to do."""
    law = values['law']
    if law in laws.PAPER_LAWS and graph != _PAPER_GRAPH:
        other = 'distance or scale_free' if graph.topology == 'ring' else 'distance'
        return (f'{reason}: for {graph.n} agents on a {graph.topology} set law: {other}, with '
                'the vertices of the desired shape'
                + (', or topology: chain' if graph.n == 3 else ''))
    if law == 'scale_free' and graph.topology != 'ring':
        return f'{reason}: set topology: ring, or law: distance'
    if 'coincide' in reason:
        return f'{reason}; move one of them'
    return reason


def _below(m: _Merged, name: str, span: float) -> List[str]:
    """Return the agents whose ``name`` is on and not above ``span``, smallest first."""
    hit = [(m.get(a, name), a) for a in m.agents
           if m.ok(a, name) and 0 < m.get(a, name) <= span]
    return [a for _, a in sorted(hit)]


def _clock_within_max_future(m: _Merged) -> Iterator[Problem]:
    """Check that ``/clock`` goes out faster than the agents' ``max_future``.

    ``clock_period`` (a whole number of steps ``dt``, at least one) is below every agent's
    ``max_future`` that is on, when the simulator publishes ``/clock``.
    """
    sim = _SIM
    if not (m.ok(sim, 'publish_clock', 'clock_period', 'dt') and m.get(sim, 'publish_clock')):
        return
    dt = m.get(sim, 'dt')
    period = max(1, int(round(m.get(sim, 'clock_period') / dt))) * dt
    hit = _below(m, 'max_future', period)
    if hit:
        yield Problem(
            _first_line(m.line(sim, 'clock_period'), m.line(hit[0], 'max_future'),
                        m.line(sim, 'dt')),
            f'/clock goes out every {period:g} s (clock_period '
            f'{m.get(sim, "clock_period"):g} s, dt {dt:g} s), not below the max_future '
            f'{m.get(hit[0], "max_future"):g} s{m.where(hit[0], "max_future")} of '
            f'{", ".join(hit)}: the agents would drop measurements stamped ahead of their '
            'clock and a lockstep run stalls', sim)


def _clock_published(m: _Merged) -> Iterator[Problem]:
    """Check that ``/clock`` is published in a run of ``scripts/run.sh``.

    ``publish_clock`` true unless no agent checks ``max_future``.
    """
    sim = _SIM
    if m.ok(sim, 'publish_clock') and not m.get(sim, 'publish_clock'):
        checking = [a for a in m.agents if m.ok(a, 'max_future') and m.get(a, 'max_future') > 0]
        if checking:
            yield Problem(
                _first_line(m.line(sim, 'publish_clock')),
                'publish_clock false, and nothing else publishes /clock in a run of '
                'scripts/run.sh: the agents stay at t = 0 and drop the measurements stamped '
                f'more than max_future ahead ({", ".join(checking)}), so the run stalls',
                sim)


def _delay_within_max_age(m: _Merged) -> Iterator[Problem]:
    """Check that the delay ``delay_steps * dt`` is below every agent's ``max_age`` on."""
    sim = _SIM
    if not (m.ok(sim, 'delay_steps', 'dt') and m.get(sim, 'delay_steps') > 0):
        return
    delay = m.get(sim, 'delay_steps') * m.get(sim, 'dt')
    hit = _below(m, 'max_age', delay)
    if hit:
        yield Problem(
            _first_line(m.line(sim, 'delay_steps'), m.line(hit[0], 'max_age')),
            f'delay_steps {m.get(sim, "delay_steps")} x dt {m.get(sim, "dt"):g} s = '
            f'{delay:g} s is not below the max_age {m.get(hit[0], "max_age"):g} s'
            f'{m.where(hit[0], "max_age")} of {", ".join(hit)}: every measurement would '
            'arrive stale and be dropped', sim)


def _links_connect(m: _Merged) -> Iterator[Problem]:
    """Check that the links' QoS let the agents and the simulator connect.

    Lockstep on ``sensor_data`` links is refused, and every agent's ``link_qos`` given in
    the file is the simulator's (``link_qos_of`` its ``mode`` and ``link_qos``).
    """
    sim = _SIM
    if not m.ok(sim, 'mode', 'link_qos'):
        return
    mode, asked = m.get(sim, 'mode'), m.get(sim, 'link_qos')
    try:
        kind = link_qos_of(mode, asked)
    except ValueError as exc:
        yield Problem(_first_line(m.line(sim, 'link_qos'), m.line(sim, 'mode')),
                      f'{exc}: a lost measurement would stall the step until its '
                      'resend; use link_qos auto or reliable', sim)
        return
    for a in m.agents:
        v = m.values[a].get('link_qos')
        if v is not None and v.ok and v.value != kind:
            yield Problem(
                v.line, f'link_qos {v.value} of {a}, but the simulator\'s links are {kind} '
                        f'(mode {mode}{m.where(sim, "mode")}, link_qos {asked}'
                        f'{m.where(sim, "link_qos")}): a reliable reader and a best-effort '
                        'writer never connect; delete it (scripts/run.sh gives every '
                        "agent the simulator's)", a)


def _read_in_this_mode(m: _Merged) -> Iterator[Problem]:
    """Check that no value is given that the simulator's mode does not read.

    ``rate_hz`` in lockstep, ``frame_rotation_deg`` with random frames, ... (the
    ``mode`` or ``frame_mode`` that reads each).
    """
    sim = _SIM
    for name, (switch, wanted) in _MODE_ONLY.items():
        v = m.values[sim].get(name)
        if v is not None and m.ok(sim, switch) and m.get(sim, switch) != wanted:
            yield Problem(v.line, f'{name} is read only with {switch} {wanted}, and '
                                  f'{switch} is {m.get(sim, switch)}'
                                  f'{m.where(sim, switch)}: set {switch}: {wanted} or '
                                  f'delete {name}', sim)


def _triangle_angle_reachable(m: _Merged) -> Iterator[Problem]:
    """Check that the monitor expects an angle agent 2's triangle law can reach.

    With the triangle law, ``expect_angle_deg`` is in (-180, 180) and, for ``c > 0``
    without range biases (Theorem 1: the angle ends at ``theta_deg``), within
    ``tolerance_angle_deg`` of ``theta_deg``.
    """
    sim, mon = _SIM, _MON
    if not (m.paper and m.graph == _PAPER_GRAPH):
        return
    if not (m.ok('agent2', 'law', 'c', 'theta_deg') and m.ok(sim, 'range_bias')
            and m.ok(mon, 'expect_angle_deg', 'tolerance_angle_deg')
            and m.get('agent2', 'law') == 'triangle'):
        return
    expect = m.get(mon, 'expect_angle_deg')
    theta = m.get('agent2', 'theta_deg')
    line = _first_line(m.line(mon, 'expect_angle_deg'))
    if math.isfinite(expect) and not -180.0 < expect < 180.0:
        yield Problem(line, f'expect_angle_deg {expect:g} deg: the triangle law of '
                            'agent2 holds an angle in the open interval (-180, 180)', mon)
    elif math.isfinite(expect) and m.get('agent2', 'c') > 0 and not any(
            m.get(sim, 'range_bias')):
        diff = abs((expect - theta + 180.0) % 360.0 - 180.0)
        tol = m.get(mon, 'tolerance_angle_deg')
        if diff > tol:
            yield Problem(
                line, f"expect_angle_deg {expect:g} deg is not agent2's theta_deg "
                      f'{theta:g} deg{m.where("agent2", "theta_deg")} within '
                      f'tolerance_angle_deg {tol:g} deg: the triangle law (c > 0) ends at '
                      'theta_deg, so the run could never converge', mon)


def _robots_agree(m: _Merged) -> Iterator[Problem]:
    """Check that each agent commands the robot the simulator gives it.

    Each agent's ``kinematics`` is the simulator's ``robot_models`` entry for it, and a
    unicycle agent's ``lookahead`` its ``robot_lookahead`` (docs/robots.md).
    """
    sim = _SIM
    if not m.ok(sim, 'robot_models', 'robot_lookahead'):
        return
    models, looks = m.get(sim, 'robot_models'), m.get(sim, 'robot_lookahead')
    for k, a in enumerate(m.agents):
        if not m.ok(a, 'kinematics', 'lookahead'):
            continue
        kin, ell = m.get(a, 'kinematics'), float(m.get(a, 'lookahead'))
        if kin != models[k]:
            yield Problem(
                _first_line(m.line(a, 'kinematics'), m.line(sim, 'robot_models')),
                f'{a} has kinematics {kin}{m.where(a, "kinematics")} but the simulator\'s '
                f'robot_models makes it {models[k]}{m.where(sim, "robot_models")}: the '
                'agent would command a robot it is not', a)
        elif kin == 'unicycle' and ell != float(looks[k]):
            yield Problem(
                _first_line(m.line(a, 'lookahead'), m.line(sim, 'robot_lookahead')),
                f'{a} has lookahead {ell:g} m{m.where(a, "lookahead")} but the '
                f'simulator\'s robot_lookahead for it is {float(looks[k]):g} m'
                f'{m.where(sim, "robot_lookahead")}: its turn rate would be for another '
                'point', a)


def _unicycle_values_fit(m: _Merged) -> Iterator[Problem]:
    """Check the values only unicycles read against the robots of the run.

    With a unicycle in the run the monitor's ``headings`` is on; without one,
    ``initial_headings_deg``, ``heading_seed`` and ``sensed_point`` are not given.
    """
    sim, mon = _SIM, _MON
    if not m.ok(sim, 'robot_models', 'robot_lookahead'):
        return
    models = m.get(sim, 'robot_models')
    if 'unicycle' in models and m.ok(mon, 'headings') and not m.get(mon, 'headings'):
        yield Problem(
            _first_line(m.line(mon, 'headings'), m.line(sim, 'robot_models')),
            'a unicycle is in the run (robot_models) but the monitor\'s headings is off'
            f'{m.where(mon, "headings")}: set headings: true so the CSV and the picture '
            'show the headings', mon)
    if 'unicycle' not in models:
        for name in ('initial_headings_deg', 'heading_seed', 'sensed_point'):
            v = m.values[sim].get(name)
            if v is not None:
                yield Problem(v.line, f'{name} is read only for unicycles, and '
                                      'robot_models has none'
                                      f'{m.where(sim, "robot_models")}: make a robot '
                                      f'a unicycle or delete {name}', sim)


def _monitor_exits(m: _Merged) -> Iterator[Problem]:
    """Check that the monitor ends a run of ``scripts/run.sh`` (``exit_on_done``)."""
    mon = _MON
    if m.ok(mon, 'exit_on_done') and not m.get(mon, 'exit_on_done'):
        yield Problem(_first_line(m.line(mon, 'exit_on_done')),
                      'exit_on_done false: scripts/run.sh ends a run when the monitor '
                      'exits, so the run would never end', mon)


def _duration_covers_max_time(m: _Merged) -> Iterator[Problem]:
    """Check that the simulator outlasts the monitor in a run of ``scripts/run.sh``.

    ``duration`` 0 or at least the monitor's ``max_time``.
    """
    sim, mon = _SIM, _MON
    if m.ok(sim, 'duration') and m.ok(mon, 'max_time'):
        duration, max_time = m.get(sim, 'duration'), m.get(mon, 'max_time')
        if 0 < duration < max_time:
            yield Problem(
                _first_line(m.line(sim, 'duration')),
                f'duration {duration:g} s stops the simulator before the monitor\'s '
                f'max_time {max_time:g} s{m.where(mon, "max_time")}: the run would end with '
                '"simulator exited early"; set duration 0 and max_time instead', sim)


#: The rules across parameters and nodes, in the order their problems are listed, each
#: with whether it holds only for a run of ``scripts/run.sh`` (``launcher``: the only
#: simulator on its graph, the run ended by the monitor).
CROSS_RULES: Tuple[Tuple[Callable[[_Merged], Iterator[Problem]], bool], ...] = (
    (_graph_agrees, False),
    (_agents_in_the_formation, False),
    (_arrays_fit, False),
    (_formation_values_agree, False),
    (_agent2_only, False),
    (_laws_build, False),
    (_clock_within_max_future, False),
    (_clock_published, True),
    (_delay_within_max_age, False),
    (_links_connect, False),
    (_read_in_this_mode, False),
    (_triangle_angle_reachable, False),
    (_robots_agree, False),
    (_unicycle_values_fit, False),
    (_monitor_exits, True),
    (_duration_covers_max_time, True),
)


def cross_problems(pf: ParamFile, launcher: bool = True) -> List[Problem]:
    """Check the rules across parameters and nodes a user can get wrong.

    The rules are :data:`CROSS_RULES`, each one function whose text says what it checks;
    with ``launcher`` false (nodes started by hand) the rules of a ``scripts/run.sh`` run
    are left out.
    """
    m = _Merged(pf)
    return list(dict.fromkeys(p for rule, run_only in CROSS_RULES if launcher or not run_only
                              for p in rule(m)))


#: The option that runs a scenario whose desired shape is not stable.
ALLOW_UNSTABLE = '--allow-unstable'


class Shape(NamedTuple):
    """What the stability check says of a scenario's desired shape.

    Attributes
    ----------
    verdict : Verdict or None
        The check's verdict (:func:`triflex_core.stability.check`); None when the laws
        hold no single shape (agent 2's angle is free: the flexible and biased laws) or the
        values cannot be read.
    text : str
        The verdict in one line, or why there is none.
    line : int
        The first line of the law's values in the file (agent 2's ``c`` and ``theta_deg``
        with the paper's laws, agent 1's ``vertices`` and gains with a law of any size),
        else its ``law``'s (0: all defaults).
    advice : str
        When the shape is not stable, what to change, as the check found it (empty else).
    node : str
        Who the shape's values are given for: the node of that line's section (``/**``
        for a shared one), else the agent checked.
    """

    verdict: Optional[Verdict]
    text: str
    line: int
    advice: str = ''
    node: str = 'agent2'


#: Why the laws that hold no single shape are not checked.
_NO_SHAPE = {
    'flexible': 'none to check: the flexible law (eq. 3flex) holds the two distances only, '
                'the angle between the links is free',
    'biased': 'none to check: the biased law (eq. 3flexmu) ends collinear, at rest or '
              'travelling, not in a given shape (scripts/analysis.sh gives its equilibria)',
}
#: The angle gains c (m/s) tried on an unstable distance law, for the advice.
TRY_GAINS = (0.3, 3.0, 10.0)


def _shape(pf: ParamFile) -> Shape:
    m = _Merged(pf)
    agent = 'agent2' if m.paper or m.law is None else 'agent1'
    names = ('c', 'theta_deg') if m.paper else laws.LAW_PARAMETERS.get(m.law, ())
    given = [(ln, n) for n in names if n != 'law' and (ln := m.line(agent, n))]
    line, named = min(given) if given else (m.line(agent, 'law') or 0, 'law')
    node = m.label(agent, named)
    if m.graph is None:
        return Shape(None, 'not checked: the nodes refuse agents or topology, or differ on '
                           'them', line, node=node)
    if m.law is None or not m.ok(agent, *_LAW_INPUTS):
        return Shape(None, f'not checked: {agent} has values the checks refuse', line,
                     node=node)
    if m.law in _NO_SHAPE:
        return Shape(None, _NO_SHAPE[m.law], line, node=node)
    values = m.agent_values(agent)
    try:
        controller = laws.build(values)
        verdict = check(controller)
    except ShapeError as exc:
        return Shape(None, f'no single shape to check: {exc}', line, node=node)
    except ParameterError as exc:
        return Shape(None, f'not checked: {exc}', line, node=node)
    advice = '' if verdict.stable else _advice(values, controller, m.graph)
    return Shape(verdict, verdict.describe(), line, advice, node)


def _advice(values: Dict[str, Any], controller, graph: Graph) -> str:
    """Say what to change so that an unstable shape is stable, as the check finds it."""
    if values['law'] == 'scale_free':
        return _scale_free_advice(controller.ring)
    if values['law'] == 'distance':
        return _distance_advice(values, graph)
    return "change agent2's c or theta_deg"


def _scale_free_advice(ring) -> str:
    """Suggest the scale and angle gains :func:`triflex_core.ring_scale.design` finds."""
    best, verdict = design(ring)
    if not verdict.stable:
        return (f'no scale_gain of {", ".join(f"{g:g}" for g in SCALE_GAINS)} holds it, with '
                f'c {ring.angle_gain:g} nor {" nor ".join(f"{c:g}" for c in ANGLE_GAINS)} '
                'm/s: change the vertices')
    change = f'scale_gain: {best.scale_gain:g}'
    if best.angle_gain != ring.angle_gain:
        change += f' and c: {best.angle_gain:g}'
    return f'the check finds it stable with {change}, at a slowest rate of {verdict.rate:.3g} 1/s'


def _distance_advice(values: Dict[str, Any], graph: Graph) -> str:
    """Suggest the closed ring and the angle gains of :data:`TRY_GAINS` found stable."""
    tries = []
    if graph.topology == 'chain' and graph.n >= 3:
        tries.append(('topology: ring', f'the chain closed, agent{graph.n} and agent1 '
                                        'measuring each other', {'topology': 'ring'}))
    tries += [(f'c: {c:g}', '', {'c': c}) for c in TRY_GAINS if c != float(values['c'])]
    found, failed = [], []
    for words, note, change in tries:
        try:
            verdict = check(laws.build(dict(values, **change)))
        except (ParameterError, ShapeError):
            continue                        # a ring the vertices cannot close: not offered
        if verdict.stable:
            found.append(f'{words}{f" ({note})" if note else ""}, at a slowest rate of '
                         f'{verdict.rate:.3g} 1/s')
        else:
            failed.append(words)
    if not found:
        return ('the check finds it unstable with ' + ' and with '.join(failed) + ' too: '
                if failed else '') + 'change the vertices'
    return ('the check finds it stable with ' + ', or with '.join(found)
            + (f'; not with {" or ".join(failed)}' if failed else ''))


def shape_of(path: str) -> Shape:
    """Check the desired shape of the scenario file at ``path`` for stability."""
    return _shape(read(path))


def _shape_problems(pf: ParamFile) -> List[Problem]:
    shape = _shape(pf)
    if shape.verdict is None or shape.verdict.stable:
        return []
    return [Problem(shape.line, f'the desired shape is {shape.text}: the formation would '
                                f'leave it; {shape.advice} (scripts/check.sh FILE shows the '
                                f'verdict), or run it anyway with {ALLOW_UNSTABLE}', shape.node)]


def _validate(pf: ParamFile, launcher: bool, allow_unstable: bool = False) -> List[Problem]:
    problems = list(pf.problems)
    problems += _check_names_and_values(pf, launcher)
    problems += cross_problems(pf, launcher)
    if not problems and not allow_unstable:
        problems += _shape_problems(pf)
    return sorted(dict.fromkeys(problems), key=lambda p: p.line)


def validate_text(text: str, launcher: bool = True,
                  allow_unstable: bool = False) -> List[Problem]:
    """Every problem of a scenario given as text, by line (see :func:`validate`)."""
    return _validate(read_text(text), launcher, allow_unstable)


def validate(path: str, launcher: bool = True, allow_unstable: bool = False) -> List[Problem]:
    """Every problem of the scenario file at ``path``, by line; empty if it is good.

    Parameters
    ----------
    path : str
        A ROS 2 parameter file.
    launcher : bool
        Also apply the rules of a run of ``scripts/run.sh`` (it sets ``agent_id``,
        ``use_sim_time`` and ``output_dir`` itself, its simulator is the only one on the
        graph, it ends when the monitor exits).  False for nodes started by hand.
    allow_unstable : bool
        Leave out the stability check of the desired shape (:func:`shape_of`), which
        otherwise refuses a shape that is not locally exponentially stable.

    Returns
    -------
    list of Problem
        Never raises for any file content.
    """
    return _validate(read(path), launcher, allow_unstable)
