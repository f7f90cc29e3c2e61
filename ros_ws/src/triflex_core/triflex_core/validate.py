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
  ``agent3``, ``monitor``), ``/**/<node>``, ``<node>`` or ``/<node>``; each
  a mapping with ``ros__parameters``, itself a mapping;
* parameter names: a name a node does not declare is refused, with the
  nearest known one (a name in ``/**`` must be one at least one node
  declares); the parameters rclpy declares on every node
  (:data:`RCLPY_SPECS`, and the ``qos_overrides.`` ones) are allowed;
* each value with the spec's own check, so the message is the node's;
* rules across parameters a user can get wrong (:func:`cross_problems`).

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
from typing import Any, Callable, Dict, Iterable, Iterator, List, NamedTuple, Optional, Tuple

import yaml

from triflex_core.control import ParameterError
from triflex_core.formation import roster_of_gains
from triflex_core.specs.agent import GAIN_NAMES, ParamSpec, by_name, gains_from, link_qos_of
from triflex_core.stability import ShapeError, Verdict, check
from triflex_core.specs.simulator import NODE_SPECS

__all__ = ['Problem', 'Value', 'ParamFile', 'NODES', 'SECTIONS', 'RCLPY_SPECS', 'read',
           'read_text', 'node_values', 'validate', 'validate_text', 'cross_problems',
           'format_problem', 'Shape', 'shape_of', 'ALLOW_UNSTABLE']

#: The nodes of a formation and the kind of each (the key of ``NODE_SPECS``).
NODES: Dict[str, str] = {'simulator': 'simulator', 'agent1': 'agent', 'agent2': 'agent',
                         'agent3': 'agent', 'monitor': 'monitor'}
#: Every section name triflex reads, and the nodes each applies to.
SECTIONS: Dict[str, Tuple[str, ...]] = {'/**': tuple(NODES)}
for _n in NODES:
    SECTIONS.update({f'/**/{_n}': (_n,), _n: (_n,), f'/{_n}': (_n,)})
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
#: Agent 2's controller; agents 1 and 3 always run eq. 3flex and read none of these.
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
            elif prefix not in SECTIONS:
                pf.problems.append(Problem(
                    key_line, f'section {prefix!r} is not one triflex reads'
                    + (_near(prefix, SECTIONS) or '; sections are /**, /**/<node>, <node>, '
                       '/<node> for the nodes ' + ', '.join(NODES))))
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


def _label(section: str) -> str:
    """Return the node a section is about (``agent2`` for ``/**/agent2``), or the section."""
    nodes = SECTIONS.get(section)
    return nodes[0] if nodes is not None and len(nodes) == 1 else section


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
        if node in SECTIONS.get(section, ()):
            out.update(params)
    return out


# -- checking -----------------------------------------------------------------------

def _known(kind: str, name: str) -> bool:
    return name in _SPECS[kind] or name.startswith(QOS_PREFIX)


def _check_names_and_values(pf: ParamFile, launcher: bool) -> List[Problem]:
    problems = []
    all_names = {n for specs in _SPECS.values() for n in specs}
    for section, params in pf.entries.items():
        nodes = SECTIONS[section]
        kinds = sorted({NODES[n] for n in nodes})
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
    nodes = SECTIONS[section]
    where = _label(section)
    out = []
    if name == 'agent_id':
        if len(nodes) > 1:
            out.append(Problem(v.line, "agent_id is each agent's own (1, 2, 3 from its node "
                                       'name agent<i>): it cannot be shared in /**', where))
        elif v.value != int(nodes[0][5:]):
            out.append(Problem(v.line, f'agent_id {v.value} in a section of {nodes[0]}: '
                                       f'{nodes[0]} is agent {nodes[0][5:]}', where))
    if name in _AGENT2_ONLY and len(nodes) == 1 and nodes[0] in ('agent1', 'agent3'):
        out.append(Problem(v.line, f'{nodes[0]} runs eq. 3flex whatever its {name}: law, c, '
                                   'mu1, mu2 and theta_deg are for agent2', where))
    if launcher and name == 'output_dir':
        out.append(Problem(v.line, 'output_dir is the run folder, which scripts/run.sh sets '
                                   '(--out): a scenario must not', where))
    if launcher and name == 'use_sim_time' and v.value is False and len(nodes) == 1 \
            and nodes[0] != 'simulator':
        out.append(Problem(v.line, f'use_sim_time false: scripts/run.sh runs {nodes[0]} on the '
                                   "simulator's /clock, and on wall time it would drop every "
                                   'measurement as stale', where))
    return out


class _Merged:
    """Each node's merged values over the defaults, for the rules across parameters."""

    def __init__(self, pf: ParamFile):
        self.values = {n: node_values(pf, n) for n in NODES}

    def get(self, node: str, name: str):
        v = self.values[node].get(name)
        if v is not None:
            return v.value
        return _SPECS[NODES[node]][name].default

    def ok(self, node: str, *names: str) -> bool:
        return all(self.values[node].get(n) is None or self.values[node][n].ok for n in names)

    def line(self, node: str, name: str) -> Optional[int]:
        v = self.values[node].get(name)
        return v.line if v is not None else None

    def where(self, node: str, name: str) -> str:
        line = self.line(node, name)
        return f' (line {line})' if line else ' (default)'


def _first_line(*lines: Optional[int]) -> int:
    return next((ln for ln in lines if ln), 0)


#: The agents whose parameters the rules across nodes compare.
_AGENTS = ('agent1', 'agent2', 'agent3')
_SIM, _MON = 'simulator', 'monitor'


def _distances_agree(m: _Merged) -> Iterator[Problem]:
    """Check that every agent's and the monitor's ``d1`` agree, and ``d2``."""
    for name in ('d1', 'd2'):
        nodes = _AGENTS + (_MON,)
        if not all(m.ok(n, name) for n in nodes):
            continue
        values = [float(m.get(n, name)) for n in nodes]
        if len(set(values)) > 1:
            common = max(set(values), key=values.count)
            odd = next(n for n, x in zip(nodes, values) if x != common)
            listing = ', '.join(f'{n} {x:g} m{m.where(n, name)}' for n, x in zip(nodes, values))
            yield Problem(_first_line(m.line(odd, name), m.line(nodes[0], name)),
                          f'{name} differs between the nodes ({listing}): every agent and '
                          f'the monitor need the same {name}', odd)


def _below(m: _Merged, name: str, span: float) -> List[str]:
    """Return the agents whose ``name`` is on and not above ``span``, smallest first."""
    hit = [(m.get(a, name), a) for a in _AGENTS if m.ok(a, name) and 0 < m.get(a, name) <= span]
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
        checking = [a for a in _AGENTS if m.ok(a, 'max_future') and m.get(a, 'max_future') > 0]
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
    for a in _AGENTS:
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
    for k, a in enumerate(_AGENTS):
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
    (_distances_agree, False),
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
    return [p for rule, run_only in CROSS_RULES if launcher or not run_only for p in rule(m)]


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
        The first line of agent 2's ``c`` and ``theta_deg`` in the file, else its ``law``'s
        (0: all defaults).
    """

    verdict: Optional[Verdict]
    text: str
    line: int


#: Why the laws that hold no single shape are not checked.
_NO_SHAPE = {
    'flexible': 'none to check: the flexible law (eq. 3flex) holds the two distances only, '
                'the angle between the links is free',
    'biased': 'none to check: the biased law (eq. 3flexmu) ends collinear, at rest or '
              'travelling, not in a given shape (scripts/analysis.sh gives its equilibria)',
}


def _shape(pf: ParamFile) -> Shape:
    m = _Merged(pf)
    line = min((ln for ln in (m.line('agent2', n) for n in ('c', 'theta_deg')) if ln),
               default=m.line('agent2', 'law') or 0)
    if not m.ok('agent2', *GAIN_NAMES):
        return Shape(None, 'not checked: agent2 has values the checks refuse', line)
    law = m.get('agent2', 'law')
    if law in _NO_SHAPE:
        return Shape(None, _NO_SHAPE[law], line)
    try:
        roster = roster_of_gains(gains_from({n: m.get('agent2', n) for n in GAIN_NAMES}))
        verdict = check(roster)
    except ShapeError as exc:
        return Shape(None, f'no single shape to check: {exc}', line)
    except ParameterError as exc:
        return Shape(None, f'not checked: {exc}', line)
    return Shape(verdict, verdict.describe(), line)


def shape_of(path: str) -> Shape:
    """Check the desired shape of the scenario file at ``path`` for stability."""
    return _shape(read(path))


def _shape_problems(pf: ParamFile) -> List[Problem]:
    shape = _shape(pf)
    if shape.verdict is None or shape.verdict.stable:
        return []
    return [Problem(shape.line, f'the desired shape is {shape.text}: the formation would '
                                'leave it; change agent2\'s c or theta_deg (scripts/check.sh '
                                f'FILE shows the verdict), or run it anyway with {ALLOW_UNSTABLE}',
                    'agent2')]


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
