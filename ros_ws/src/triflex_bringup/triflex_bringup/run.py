"""The user's run: a scenario to its end, every input checked first.

``scripts/run.sh`` execs this installed command (``ros2 run triflex_bringup run [SCENARIO]
[--timeout S] [--out DIR]``): :func:`check_inputs` checks the scenario file
(:mod:`triflex_core.validate`), the environment and the options before anything starts (one
line per problem, exit 2); :func:`run` makes the run folder, starts the five nodes with
:class:`triflex_bringup.processes.Graph`, watches the monitor's log until it ends, stops every
node and reports: the summary, the bag and ``formation.png``.  :mod:`triflex_bringup.node`
(one node per machine) uses the same checks.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, List, Mapping, Optional, Sequence, Tuple

from triflex_bringup.cli import Parser, say
from triflex_bringup import paths
from triflex_bringup.inputs import (LIVE_PORT, VIEW_ROLES, find_scenario, scenario_names,
                                    view_params)
from triflex_bringup.processes import GRACE, POLL, Graph, LaunchError
from triflex_core.csvlog import OUTPUT_FAILED, START_LIMIT, numbered_index

__all__ = ['START_TIMEOUT', 'positive_seconds', 'DOMAIN_IDS', 'DISCOVERY_RANGES', 'RunRole',
           'EXTRA_ROLES', 'default_extras',
           'recorded_first', 'wait_for_recorder', 'available_rmw',
           'environment_problems',
           'run_folder_problem', 'check_inputs', 'claim_run_folder', 'shape_check',
           'run_params',
           'report_run', 'run',
           'main']


@dataclass(frozen=True)
class RunRole:
    """A node a run starts besides the five of :data:`triflex_bringup.processes.ROLES`.

    Attributes
    ----------
    name : str
        The role (a kind of :data:`triflex_bringup.paths.EXECUTABLES`; the node's name).
    option : str
        The command-line switch: ``--no-<option>`` turns a default role off, ``--<option>``
        turns another on.
    default : bool
        Whether a run starts it unless told not to.
    help : str
        What the switch does, for ``--help``.
    first : bool
        Started (and seen on the graph) before the formation, and stopped after it: a
        node that must not miss a message (the recorder).
    """

    name: str
    option: str
    default: bool
    help: str
    first: bool = False


#: The optional nodes of a run, in start order.  Adding one: its executable in
#: ``tools/paths.EXECUTABLES`` (and ``tools/launch.OUTPUT_KINDS`` / ``SIM_TIME_KINDS`` if it
#: writes into the run folder or runs on simulated time), then a :class:`RunRole` here;
#: the switch, its start, early-death check and stop follow.
EXTRA_ROLES: Tuple[RunRole, ...] = (
    RunRole('recorder', 'bag', True, 'do not record the run into <run>/bag (rosbag2, MCAP)',
            first=True),
    RunRole('markers', 'markers', False, 'publish visualization_msgs/MarkerArray on markers '
            'for RViz2 and Foxglove (docs/viewing.md)'),
    RunRole('live', 'live', False, 'serve the run to the Foxglove app on ws://127.0.0.1:8765, '
            'with the markers (docs/viewing.md)'),
)


def default_extras() -> List[str]:
    """Return the :data:`EXTRA_ROLES` a run starts when not told otherwise."""
    return [r.name for r in EXTRA_ROLES if r.default]


class _Follow:
    """Copy what is appended to a file to a binary stream (``tail -F``)."""

    def __init__(self, path: Path, sink):
        self.path, self.sink, self.fh = path, sink, None

    def pump(self) -> None:
        if self.fh is None:
            try:
                self.fh = open(self.path, 'rb')
            except FileNotFoundError:
                return
        data = self.fh.read()
        if data:
            self.sink.write(data)
            self.sink.flush()

    def close(self) -> None:
        if self.fh is not None:
            self.fh.close()


def _print_summary(s: dict, wall: float) -> None:
    f = s['final']
    if s['converged']:
        verdict = f"converged, within tolerance from t = {s['settling_time']:.2f} s"
    else:
        verdict = f"NOT converged by t = {s['t_end']:.2f} s" + (
            ' (interrupted)' if s.get('interrupted') else '')
    say(f"[triflex] summary of {s['scenario'] or 'run'}: {verdict}")
    if 'shape_error' in f:          # a formation of any size (docs/formations.md)
        links = [v for k, v in f.items() if k[0] == 'e' and k[1:].isdigit()]
        say(f"  {s.get('agents')} agents on a {s.get('topology')}, ended in "
            f"{s.get('outcome')}: shape error {f['shape_error']:.6f} m "
            f"(mirror image {f['mirror_error']:.6f} m)")
        say(f"  final largest |e_k| = {max(map(abs, links)):.6f} m over {len(links)} links, "
            f"speed = {f['speed']:.6f} m/s")
    else:
        say(f"  final e1 = {f['e1']:+.6f} m, e2 = {f['e2']:+.6f} m, "
            f"third side = {f['d3']:.6f} m")
        say(f"  final inter-angle = {f['angle_deg']:+.4f} deg, speed = {f['speed']:.6f} m/s")
    say(f"  {s['samples']} samples over {s['t_end']:.2f} s simulated, {wall:.1f} s wall")
    say(f"  CSV: {s['csv']}")
    if s.get('shape_check'):
        say(f"  shape: {s['shape_check']}")


#: Wall seconds ``scripts/run.sh`` gives the formation to start (``--start-timeout``): on
#: one machine it starts in 1 to 3 s.
START_TIMEOUT = 120.0
#: Wall seconds the drawing of ``formation.png`` may take after the run (:class:`_Picture`).
PICTURE_TIMEOUT = 120.0
#: ROS_DOMAIN_ID values accepted: Fast DDS puts domain d on the UDP ports 7400 + 250 d
#: (discovery multicast) to 7400 + 250 d + 11 + 2 p (participant p's unicast), which must
#: stay below 65536: d = 232 leaves room for 62 participants, d = 233 for none.
DOMAIN_IDS = range(0, 233)
#: The domain ids ROS recommends on Linux: above 101 the ports reach the ephemeral range
#: (32768 and up), where any program's outgoing socket may hold them.
RECOMMENDED_DOMAIN_IDS = range(0, 102)
#: Values of ROS_AUTOMATIC_DISCOVERY_RANGE in ROS 2 Jazzy (rcl; empty means the default).
DISCOVERY_RANGES = ('SUBNET', 'LOCALHOST', 'OFF', 'SYSTEM_DEFAULT')
#: Files that mark a folder as holding a run already (besides ``metrics*.csv``).
RUN_FILES = ('summary.json', 'pids', 'scenario.yaml', 'formation.png', 'ros_log', 'bag') + tuple(
    f'{role}.log' for role in ('simulator', 'monitor') + tuple(r.name for r in EXTRA_ROLES))


def _is_run_file(name: str) -> bool:
    """Tell whether a file named ``name`` belongs to a run (:data:`RUN_FILES`, agent logs)."""
    agent = name.startswith('agent') and name.endswith('.log') and name[5:-4].isdigit()
    return name in RUN_FILES or agent or numbered_index(name, 'metrics') is not None


def available_rmw(env: Optional[Mapping[str, str]] = None) -> Optional[List[str]]:
    """Return the RMW implementations this environment has, sorted; None if it cannot tell.

    An implementation is one listed in an ament index (``share/ament_index/
    resource_index/rmw_typesupport`` under a prefix of ``AMENT_PREFIX_PATH``) whose
    library ``lib<name>.so`` is in that prefix's ``lib`` or on ``LD_LIBRARY_PATH``.
    """
    env = os.environ if env is None else env
    prefixes = [p for p in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    libdirs = [Path(p) / 'lib' for p in prefixes] + [
        Path(p) for p in env.get('LD_LIBRARY_PATH', '').split(os.pathsep) if p]
    listed = set()
    for prefix in prefixes:
        index = Path(prefix) / 'share' / 'ament_index' / 'resource_index' / 'rmw_typesupport'
        try:
            listed.update(f.name for f in index.iterdir() if f.name != 'rmw_implementation')
        except OSError:
            continue
    if not listed:
        return None
    return sorted(n for n in listed if any((d / f'lib{n}.so').exists() for d in libdirs))


def environment_problems(env: Optional[Mapping[str, str]] = None) -> Tuple[List[str], List[str]]:
    """Check the ROS variables of a run; ``(errors, notes)``, one line each.

    ``ROS_DOMAIN_ID`` (empty: a free one is chosen) must be a whole number in
    :data:`DOMAIN_IDS` (a note above 101), ``ROS_AUTOMATIC_DISCOVERY_RANGE`` one of
    :data:`DISCOVERY_RANGES` but OFF (with OFF the five nodes cannot find each other,
    static peers or not), ``RMW_IMPLEMENTATION`` one :func:`available_rmw` finds.
    """
    env = os.environ if env is None else env
    errors, notes = [], []
    domain = env.get('ROS_DOMAIN_ID', '')
    if domain:
        if not re.fullmatch('0|[1-9][0-9]*', domain) or int(domain) not in DOMAIN_IDS:
            errors.append(
                f'ROS_DOMAIN_ID must be a whole number from 0 to {DOMAIN_IDS[-1]}, got '
                f"'{domain}': Fast DDS puts domain d on UDP ports 7400 + 250 d and up, which "
                'must stay below 65536 (unset, a free domain is chosen)')
        elif int(domain) not in RECOMMENDED_DOMAIN_IDS:
            notes.append(f'ROS_DOMAIN_ID={int(domain)} is above {RECOMMENDED_DOMAIN_IDS[-1]}, '
                         "what ROS recommends on Linux: its ports (from "
                         f'{7400 + 250 * int(domain)}) are in the ephemeral range, where '
                         "another program's socket may take them")
    reach = env.get('ROS_AUTOMATIC_DISCOVERY_RANGE', '')
    if reach and reach not in DISCOVERY_RANGES:
        errors.append(f"ROS_AUTOMATIC_DISCOVERY_RANGE must be one of {', '.join(DISCOVERY_RANGES)}"
                      f" (or unset), got '{reach}'")
    elif reach == 'OFF':
        errors.append('ROS_AUTOMATIC_DISCOVERY_RANGE=OFF turns discovery off: the nodes of a '
                      'run could not find each other (LOCALHOST keeps it on this machine)')
    rmw = env.get('RMW_IMPLEMENTATION', '')
    have = available_rmw(env) if rmw else None
    if rmw and have is not None and rmw not in have:
        errors.append(f"RMW_IMPLEMENTATION '{rmw}' is not installed here; available: "
                      + (', '.join(have) or 'none'))
    return errors, notes


def run_folder_problem(folder) -> Optional[str]:
    """Why ``folder`` cannot be a new run's folder (``--out``), or None.

    It may not exist yet (then the nearest existing folder above must be
    writable) or be an empty or unrelated folder; one holding a run already
    (:data:`RUN_FILES`, ``metrics*.csv``) is refused: a run folder holds one run.
    """
    folder = Path(folder)
    if folder.exists():
        if not folder.is_dir():
            return f'--out {folder} is a file, not a folder'
        try:
            names = os.listdir(folder)
        except OSError as exc:
            return f'--out {folder} cannot be read: {exc.strerror}'
        order = ('summary.json', 'metrics', 'scenario.yaml', 'pids')    # the telling ones first
        held = sorted((n for n in names if _is_run_file(n)),
                      key=lambda n: (next((i for i, o in enumerate(order) if n.startswith(o)),
                                          len(order)), n))
        if held:
            return (f'--out {folder} holds a run already ({", ".join(held[:4])}'
                    + (', ...' if len(held) > 4 else '') + '): a run folder holds one run; '
                    'give a new folder, or no --out for a fresh runs/<scenario>-<time>-<pid>')
        if not os.access(folder, os.W_OK | os.X_OK):
            return f'--out {folder} is not writable'
        return None
    above = folder.parent
    while not above.exists() and above != above.parent:
        above = above.parent
    if not above.is_dir():
        return f'--out {folder} cannot be made: {above} is a file'
    if not os.access(above, os.W_OK | os.X_OK):
        return f'--out {folder} cannot be made: {above} is not writable'
    return None


def make_run_folder(run_dir: Path, given: bool) -> Path:
    """Create the run folder (a fresh one for the default) and return it.

    The folder is claimed with the scenario copy's name; OSError if it cannot be made.
    """
    if given:
        run_dir.mkdir(parents=True, exist_ok=True)
        return run_dir
    for n in range(1, 1000):
        candidate = run_dir if n == 1 else run_dir.with_name(f'{run_dir.name}-{n}')
        try:
            candidate.mkdir(parents=True)
            return candidate
        except FileExistsError:
            continue
    raise FileExistsError(f'{run_dir} and the next 998 names exist')


def check_inputs(scenario: str, timeout: float, out=None, allow_unstable: bool = False):
    """Check everything :func:`run` is given before it starts anything.

    Prints each problem on one line (stderr): the timeout, the ROS variables
    (:func:`environment_problems`, whose notes go to stdout), the scenario (found,
    and valid: ``<file>:<line>: <node>: <message>`` per problem, its desired shape
    locally exponentially stable unless ``allow_unstable``) and the run folder
    (:func:`run_folder_problem`).

    Returns
    -------
    tuple or int
        ``(name, path)`` of the scenario when all is well, else 2.
    """
    errors, notes = environment_problems()
    if not (isinstance(timeout, (int, float)) and math.isfinite(timeout) and timeout > 0):
        errors.insert(0, f'--timeout takes a positive number of seconds, got {timeout!r}')
    for note in notes:
        say(f'[triflex] note: {note}')
    found = find_scenario(scenario)
    if found is None:
        errors.append(f"no scenario '{scenario}' (neither a file nor one of: "
                      + ', '.join(scenario_names()) + ')')
    if out:
        problem = run_folder_problem(Path(os.path.abspath(out)))
        if problem:
            errors.append(problem)
    for e in errors:
        say(f'[triflex] error: {e}', err=True)
    if found is None:
        return 2
    from triflex_core.validate import format_problem, validate
    shown = scenario if Path(scenario).is_file() else str(found[1])
    problems = validate(str(found[1]), allow_unstable=allow_unstable)
    for p in problems:
        say(format_problem(shown, p), err=True)
    if problems:
        say(f'[triflex] error: {len(problems)} problem{"s" if len(problems) > 1 else ""} in '
            f'the scenario {shown}; nothing was started (scripts/check.sh FILE checks '
            'a file)', err=True)
    return 2 if errors or problems else found


def run(scenario: str = 'fig4_triangle', timeout: float = 900.0, out=None,
        extras: Optional[Iterable[str]] = None, live_port: Optional[int] = None,
        allow_unstable: bool = False, one_process: bool = False,
        start_timeout: float = 0.0) -> int:
    """Run a scenario as ``scripts/run.sh`` does; the exit status.

    Before anything starts, every input is checked (:func:`check_inputs`): the
    options, the ROS variables of the environment, the scenario file (against
    the nodes' parameter specs, :func:`triflex_core.validate.validate`) and the
    run folder; each problem is one line on stderr, and nothing is created.
    Then it starts the five nodes on ``ROS_DOMAIN_ID`` (this environment's,
    else a free one) in the run folder ``out`` (default, always a new one:
    ``runs/<name>-<time>-<pid>``; a given one must not hold a run already),
    streams the monitor's log until it ends, stops every node, prints the
    summary and draws ``formation.png``.  ``extras`` are the :data:`EXTRA_ROLES` to
    start as well (default :func:`default_extras`: the recorder, whose bag is
    ``<run>/bag``); a ``first`` one is started and seen on the graph before the five
    nodes, and stopped after them.  ``live_port``: the live view's port (default 8765).
    ``allow_unstable``: run a shape the stability check finds unstable (``shape_check``).
    ``one_process``: every node in one process, on one executor
    (:mod:`triflex_bringup.one_process`), each still logging to its own file.
    ``start_timeout`` (wall s, 0: none; the command's default :data:`START_TIMEOUT`): when
    the formation has not started by then, the simulator (or the monitor) says who it still
    waits for and the run ends with status 4.

    Returns
    -------
    int
        0 when the monitor ended normally (else its status), 1 when a node
        exited early, no summary came within ``timeout`` wall seconds or none
        was written, 2 when an input is refused (nothing started), 4 when the start limit
        passed, 130 when interrupted (SIGINT or SIGTERM).
    """
    checked = check_inputs(scenario, timeout, out, allow_unstable)
    if isinstance(checked, int):
        return checked
    name, yaml = checked
    run_dir = claim_run_folder(name, yaml, out)
    if run_dir is None:
        return 2
    roles = [r for r in EXTRA_ROLES if r.name in set(
        default_extras() if extras is None else extras)]
    graph = _run_graph(run_dir, yaml, roles, live_port, shape_check(yaml), start_timeout)
    follow = _Follow(graph.log_path('monitor', 1), sys.stdout.buffer)
    with _Interrupts() as interrupted:
        try:
            _announce(name, yaml, run_dir, graph, roles, live_port)
            status = _run_to_the_end(graph, follow, roles, run_dir, timeout, one_process,
                                     interrupted)
        finally:
            graph.stop()                  # also when something above raised
            follow.close()
    return 130 if interrupted else status


def _run_to_the_end(graph: Graph, follow: _Follow, roles: Sequence[RunRole], run_dir: Path,
                    timeout: float, one_process: bool, interrupted: Sequence[int]) -> int:
    """Start the run's nodes, watch them to the end, stop them and report; the run's status.

    1 when a node could not be started or seen in time (:class:`LaunchError`, TimeoutError).
    """
    t0 = time.monotonic()
    try:
        if one_process:
            _start_together(graph, roles)
        else:
            _start_run(graph, roles, interrupted)
    except (LaunchError, TimeoutError) as exc:
        say(f'[triflex] error: {exc}', err=True)
        return 1
    status = _watch_run(graph, follow, t0, timeout, interrupted,
                        keep=[r.name for r in roles if r.first])
    if interrupted:
        say('[triflex] interrupted: stopping every node', err=True)
    wall = time.monotonic() - t0
    monitor = graph.procs.get('monitor')
    own = monitor.poll() if monitor else None       # its own exit status, before the stop
    picture = _stop_run(graph, roles, None if interrupted else run_dir, own)
    follow.pump()
    return report_run(graph, run_dir, status, own, wall, bool(interrupted), picture)


class _Interrupts(list):
    """The SIGINT and SIGTERM a ``with`` block gets, noted instead of raised.

    SIGINT and SIGTERM are noted (the signal numbers, in order) instead of raised, while in
    a ``with`` block.  Ctrl-C reaches the whole process group: the nodes stop by
    themselves, and the run notes it, stops what is left and says so.
    """

    def __enter__(self) -> '_Interrupts':
        self._handlers = {s: signal.signal(s, lambda signum, _frame: self.append(signum))
                          for s in (signal.SIGINT, signal.SIGTERM)}
        return self

    def __exit__(self, *exc) -> None:
        for s, h in self._handlers.items():
            signal.signal(s, h)


def claim_run_folder(name: str, yaml: Path, out) -> Optional[Path]:
    """Make the run's folder and copy the scenario into it; return the folder.

    The folder is ``out``, else a fresh ``runs/<name>-<time>-<pid>``.  Return None (and the
    reason on stderr) when it cannot be made.
    """
    stamp = time.strftime('%Y%m%d-%H%M%S')
    run_dir = Path(os.path.abspath(out if out else paths.runs_folder()
                                   / f'{name}-{stamp}-{os.getpid()}'))
    try:
        run_dir = make_run_folder(run_dir, bool(out))
        with open(yaml, 'rb') as src, open(run_dir / 'scenario.yaml', 'xb') as dst:
            shutil.copyfileobj(src, dst)        # 'x': the folder is this run's alone
    except FileExistsError:
        say(f'[triflex] error: --out {run_dir} was taken by another run meanwhile', err=True)
        return None
    except OSError as exc:
        say(f'[triflex] error: cannot make the run folder {run_dir}: {exc}', err=True)
        return None
    return run_dir


def shape_check(yaml) -> str:
    """Return the stability check's verdict on a scenario's desired shape, for the summary.

    A shape that is not locally exponentially stable (run with ``--allow-unstable``) is
    marked ``NOT STABLE, run anyway``, and said on stderr.
    """
    from triflex_core.validate import ALLOW_UNSTABLE, shape_of
    shape = shape_of(str(yaml))
    if shape.verdict is None or shape.verdict.stable:
        return shape.text
    say(f'[triflex] warning: the desired shape is {shape.text}; running it anyway '
        f'({ALLOW_UNSTABLE})', err=True)
    return f'NOT STABLE, run anyway ({ALLOW_UNSTABLE}): {shape.text}'


def run_params(yaml: Path, roles: Iterable[str], live_port: Optional[int] = None,
               shape: str = '', start_timeout: float = 0.0) -> dict:
    """Return what a run gives its nodes beside the scenario: role -> parameter -> value.

    The viewing nodes' values from the scenario when ``roles`` has one, the live view's
    ``live_port``, the monitor's ``shape_check`` (``shape``), the start limit: the
    simulator's ``start_timeout``, and the monitor's 5 s later (the simulator, which knows
    who is missing, speaks first).  ``scripts/run.sh`` and ``formation.launch.py`` both.
    """
    params = view_params(yaml) if any(r in VIEW_ROLES for r in roles) else {}
    if live_port is not None:
        params.setdefault('live', {})['port'] = live_port
    params['monitor'] = {'shape_check': shape}
    if start_timeout > 0:
        params['simulator'] = {'start_timeout': start_timeout}
        params['monitor']['start_timeout'] = start_timeout + 5.0
    return params


def _run_graph(run_dir: Path, yaml: Path, roles: Sequence[RunRole],
               live_port: Optional[int], shape: str = '', start_timeout: float = 0.0) -> Graph:
    """Return the processes of a run in ``run_dir``, a :class:`Graph`.

    They run on this environment's ``ROS_DOMAIN_ID`` (else a free one), with
    :func:`run_params`.
    """
    params = run_params(yaml, [r.name for r in roles], live_port, shape, start_timeout)
    return Graph(run_dir / 'scenario.yaml', run_dir, out=run_dir,
                 domain_id=os.environ.get('ROS_DOMAIN_ID') or None,
                 ros_log_dir=run_dir / 'ros_log', pids_file=run_dir / 'pids', params=params)


def _announce(name: str, yaml: Path, run_dir: Path, graph: Graph, roles: Sequence[RunRole],
              live_port: Optional[int]) -> None:
    """Print the run's first lines: scenario, domain and discovery range, folder, live view."""
    say(f'[triflex] scenario {name} ({yaml})')
    say(f'[triflex] ROS_DOMAIN_ID={graph.domain_id} ROS_AUTOMATIC_DISCOVERY_RANGE='
        + graph.env.get('ROS_AUTOMATIC_DISCOVERY_RANGE', ''))
    say(f'[triflex] run folder {run_dir}')
    if any(r.name == 'live' for r in roles):
        port = LIVE_PORT if live_port is None else live_port
        say(f'[triflex] live view: ws://localhost:{port} (the Foxglove app: Open '
            'connection; docs/viewing.md)')


def _start_run(graph: Graph, roles: Sequence[RunRole], interrupted: Sequence[int]) -> None:
    """Start every node at once: the ``first`` roles (the recorder), the formation, the rest.

    With the recorder, the monitor gets ``wait_for_recorder``: it reads ground truth, which
    lets the simulator step, only once the recorder lists metrics and every formation
    topic as matched, so the bag has the run from its first step although the recorder
    starts with the formation (started before it and seen on the graph first, the start
    took about 2 s longer).  None is started once interrupted.  LaunchError or
    TimeoutError when a node dies, or the recorder has not matched the formation within
    60 s.
    """
    first = [r.name for r in roles if r.first]
    recorded = 'recorder' in first
    for role in first + list(graph.roles) + [r.name for r in roles if not r.first]:
        if not interrupted:
            graph.start(role, {'wait_for_recorder': True}
                        if role == 'monitor' and recorded else None)
    if recorded and not interrupted:
        wait_for_recorder(graph, 60.0)


def _start_together(graph: Graph, roles: Sequence[RunRole]) -> None:
    """Start the run's nodes as one process (``--one-process``), the recorder among them.

    The recorder shares the process: kept in one of its own it fell behind a formation
    this fast and lost messages (a bag of ring10 lacked about 300 of each link's), where
    here every message is in the bag and its work is on the step's path instead.  The
    formation's process builds the monitor once the recorder has matched the formation's
    publishers.
    """
    first = [r.name for r in roles if r.first]
    recorded = 'recorder' in first
    graph.start_together(first + list(graph.roles) + [r.name for r in roles if not r.first],
                         {'monitor': {'wait_for_recorder': True}} if recorded else None,
                         recorded_first(graph.agents) if recorded else ())


def _watch_run(graph: Graph, follow: _Follow, t0: float, timeout: float,
               interrupted: Sequence[int], keep: Sequence[str] = ()) -> int:
    """Stream the monitor's log until the run ends; return the run's status.

    The log is streamed until the monitor ends (its status), another node dies (1),
    ``timeout`` wall seconds pass from ``t0`` (monotonic; 1) or the run is interrupted (0).
    Once the monitor has written its summary, every node but the monitor and ``keep``
    (the recorder) is sent SIGTERM: the simulator steps no further while the monitor
    ends (its last messages acknowledged), and what the recorder still has to take stops
    growing.
    """
    summary = graph.out / 'summary.json' if graph.out is not None else None
    ended = False
    while not interrupted:
        follow.pump()
        monitor = graph.procs['monitor']
        if monitor.poll() is not None:
            return monitor.returncode
        if not ended and summary is not None and summary.exists():
            ended = True
            graph.signal([r for r, p in graph.procs.items()      # not the monitor's process
                          if p is not monitor and r not in keep])
        died = [r for r in graph.dead() if r != 'monitor']
        if died and graph.procs[died[0]].returncode == START_LIMIT:
            return _start_limit_passed(graph, died[0])
        if died:
            role = died[0]
            say(f'[triflex] error: {role} exited early (status '
                f'{graph.procs[role].returncode}); its log:\n{graph.tail(role)}', err=True)
            return 1
        if time.monotonic() - t0 >= timeout:
            say(f'[triflex] error: no summary after {timeout:g} s of wall time', err=True)
            return 1
        time.sleep(POLL)
    return 0


def _start_limit_passed(graph: Graph, role: str) -> int:
    """Say why ``role`` ended with :data:`START_LIMIT` (its own line); the status."""
    said = _last_said(graph, role, ('start_timeout of ',))
    say(f'[triflex] error: the run did not start: {role}: '
        + (said or f'exit status {START_LIMIT}'), err=True)
    return START_LIMIT


def _last_said(graph: Graph, role: str, marks: Tuple[str, ...]) -> Optional[str]:
    """Return the last message of ``role``'s log that starts with one of ``marks``, or None.

    A message is a log line past its ``[level] [stamp] [name]: `` head.
    """
    try:
        lines = graph.log(role).splitlines()
    except OSError:
        return None
    for line in reversed(lines):
        message = line.split(']: ', 1)[-1]
        if message.startswith(marks):
            return message
    return None


def _stop_run(graph: Graph, roles: Sequence[RunRole], run_dir: Optional[Path] = None,
              own: Optional[int] = None) -> Optional[_Picture]:
    """Stop every node, the ``first`` roles (the recorder) last; the picture, if drawn.

    They stop last so that they have all the others sent.  As they end (the recorder
    takes what is still queued for it and closes its bag, about 0.5 s), ``formation.png``
    of a run that ended well (``run_dir`` given; ``own`` the monitor's status) starts being
    drawn by a process of its own (:class:`_Picture`, returned; else None), which goes on
    while :func:`report_run` checks the bag.
    """
    last = [r.name for r in roles if r.first and r.name in graph.procs]
    graph.stop(names=[n for n in graph.procs if n not in last])
    graph.signal(last)
    picture = None
    summary = graph.summary() if run_dir is not None else None
    if summary is not None and monitor_failure(graph, own, summary) is None:
        picture = _Picture(summary, run_dir)
    graph.stop()
    return picture


class _Picture:
    """``formation.png`` of a run, drawn by a process of its own (``triflex-plot``).

    It takes the other core while the bag is checked (0.5 s of a Fig. 4 run's end, the
    drawing 0.7 s: docs/performance.md).  :meth:`line` waits for it and returns the line
    :func:`report_run` prints: the picture's path, or a warning with the reason.
    """

    def __init__(self, summary: dict, run_dir: Path):
        try:
            self.proc: Optional[subprocess.Popen] = subprocess.Popen(
                [sys.executable, '-m', 'triflex_sim.viz.plotting', _run_csv(summary, run_dir),
                 '-o', str(run_dir / 'formation.png')], stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            self.failed = ''
        except OSError as exc:
            self.proc, self.failed = None, f'cannot start the drawing: {exc.strerror}'

    def line(self) -> str:
        """Return ``'  picture: PATH'``, or ``'[triflex] warning: no picture (REASON)'``."""
        if self.proc is None:
            return f'[triflex] warning: no picture ({self.failed})'
        try:
            out, err = self.proc.communicate(timeout=PICTURE_TIMEOUT)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.communicate()
            return f'[triflex] warning: no picture (not drawn in {PICTURE_TIMEOUT:g} s)'
        said = out.strip().splitlines()
        if self.proc.returncode == 0 and said:
            return f'  picture: {said[-1]}'
        why = (err.strip().splitlines() or [f'exit status {self.proc.returncode}'])[-1]
        return f"[triflex] warning: no picture ({why.removeprefix('error: ')})"


def report_run(graph: Graph, run_dir: Path, status: int, own: Optional[int], wall: float,
               interrupted: bool, picture: Optional[_Picture] = None) -> int:
    """Print the summary, the bag's line and the picture's; return the run's exit status.

    The exit status is ``status`` (the watch's), made 1 when the monitor wrote no summary
    and it was 0.

    ``graph`` is the run's processes once stopped: a :class:`Graph`, or what the launch
    file keeps of its processes (``out``, ``summary()``, ``returncodes()``, ``log(role)``,
    ``log_path(role)``).  ``own``: the monitor's exit status when it ended by itself.
    ``picture``: the picture :func:`_stop_run` started (its line is printed after the bag's
    check, which runs while it is drawn); without it the picture is drawn here.
    """
    summary = graph.summary()
    failure = None if interrupted else monitor_failure(graph, own, summary)
    if summary is not None:
        _print_summary(summary, wall)
    _say_killed(graph)
    if 'recorder' in graph.returncodes():
        _print_bag(run_dir, graph, summary)
    if picture is not None:
        line = picture.line()
        say(line, err=line.startswith('[triflex] warning'))
    elif summary is not None and not interrupted and failure is None:
        _draw_run(summary, run_dir)
    if failure is not None:
        say(f'[triflex] error: {failure}', err=True)
    elif summary is None and not interrupted:
        say('[triflex] error: the monitor wrote no summary '
            f'(log: {graph.log_path("monitor")})', err=True)
        return status or 1
    return status


def _run_csv(summary: dict, run_dir: Path) -> str:
    """Return the run's CSV: the summary's, else ``metrics.csv`` of its folder."""
    return summary.get('csv') or str(run_dir / 'metrics.csv')


def _say_killed(graph) -> None:
    """Warn of each node the stop had to kill (``graph.killed``): its last words are lost."""
    grace = getattr(graph, 'grace', GRACE)
    for role in sorted(getattr(graph, 'killed', ())):
        say(f'[triflex] warning: {role} did not end within {grace:g} s of SIGTERM and was '
            f'killed: what it had still to send or write is lost (log: '
            f'{graph.log_path(role)})', err=True)


def _draw_run(summary: dict, run_dir: Path) -> None:
    """Draw ``formation.png`` of the run's CSV here; say its line (or a warning why not)."""
    png = run_dir / 'formation.png'
    try:
        from triflex_sim.viz.plotting import plot_run
        line = f'  picture: {plot_run(_run_csv(summary, run_dir), str(png))}'
    except (OSError, ValueError) as exc:
        line = f'[triflex] warning: no picture ({exc})'
    say(line, err=line.startswith('[triflex] warning'))


def recorded_first(n: int) -> Tuple[str, ...]:
    """Return the topics the recorder must have matched in a formation of ``n`` agents.

    :func:`triflex_ros.interface.first_step_topics` of agents 1 .. ``n``, as the recorder
    of a run (in the root namespace) names them.
    """
    # Imported here: triflex_ros.interface loads rclpy, whose rcl exits (status 102) on an
    # RMW_IMPLEMENTATION not installed before check_inputs can refuse it in one line.
    from triflex_ros.interface import first_step_topics
    return tuple(t if t.startswith('/') else '/' + t
                 for t in first_step_topics(range(1, n + 1)))


def wait_for_recorder(graph: Graph, timeout: float, topics: Optional[Sequence[str]] = None
                      ) -> None:
    """Wait until the recorder's log says it matched a publisher on each of ``topics``.

    ``topics`` defaults to :func:`recorded_first` of the graph's formation.

    The log says ``matched <topic>: <n> publishers``.  TimeoutError after ``timeout`` wall
    seconds, LaunchError if the recorder or another node started exits first.
    """
    deadline = time.monotonic() + timeout
    want = set(topics if topics is not None else recorded_first(graph.agents))
    while True:
        text = graph.log('recorder')
        seen = {line.split('matched ', 1)[1].split(':')[0] for line in text.splitlines()
                if 'matched ' in line}
        if want <= seen:
            return
        if graph.procs['recorder'].poll() is not None:
            raise LaunchError(f'the recorder exited with status '
                              f"{graph.procs['recorder'].returncode}:\n{graph.tail('recorder')}")
        monitor = graph.procs.get('monitor')
        if monitor is not None and monitor.poll() is not None:
            return                      # a run so short it has ended: the watch reports it
        died = graph.dead()             # a node the recorder waits for is gone: say so now
        if died:
            raise LaunchError(f'{died[0]} exited early (status '
                              f'{graph.procs[died[0]].returncode}); its log:\n'
                              f'{graph.tail(died[0])}')
        if time.monotonic() >= deadline:
            raise TimeoutError('the recorder has not matched ' + ', '.join(sorted(want - seen))
                               + f' after {timeout:g} s')
        time.sleep(POLL)


def _print_bag(run_dir: Path, graph: Graph, summary: Optional[dict] = None) -> None:
    """Print the bag's line of the summary and warn about what the bag lacks.

    The line says where the bag is, how many messages on how many topics, and its size.  A
    warning names each topic that lacks messages the run sent: steps missing inside
    its recording (:func:`triflex_sim.io.bag.holes`), fewer messages than the node that sent
    them reported at its end (:func:`triflex_sim.io.bag.unrecorded`; so the end of a recording
    too), fewer metrics than the monitor's samples; and a warning names a simulator or an
    agent that ended by itself or by the run's stop but whose final report is not in the bag
    (what it sent last may be missing).
    """
    from triflex_sim.io.bag import bag_info, final_reports, holes, is_bag, scan, unrecorded
    path = run_dir / 'bag'
    if not is_bag(path):
        say(f'[triflex] warning: no bag was written (log: {graph.log_path("recorder")})',
            err=True)
        return
    try:
        info = bag_info(path)
    except (OSError, KeyError, ValueError) as exc:
        say(f'[triflex] warning: the bag {path} cannot be read ({exc})', err=True)
        return
    say(f"  bag: {path} ({info['messages']} messages on {len(info['topics'])} topics, "
        f"{info['bytes'] / 2**20:.1f} MiB, rosbag2 v{info['version']} {info['storage']}; "
        f'scripts/replay.sh {path} plays it)')
    try:
        scanned = scan(path)                # one pass over the bag for both checks
        missing = {t: n for t, n in holes(path, scanned).items() if n}
        reports = final_reports(path, scanned)
        for topic, n in unrecorded(path, reports).items():
            if n:
                missing[topic] = max(n, missing.get(topic, 0))
        reported = {name.rsplit('/', 1)[-1] for name in reports}
    except Exception as exc:            # a bag we cannot read through: say so, no more
        say(f'[triflex] warning: the bag {path} cannot be checked ({exc!r})', err=True)
        return
    metrics = next((t for t in info['topics'] if t.rsplit('/', 1)[-1] == 'metrics'), None)
    if summary and metrics and isinstance(summary.get('samples'), int):
        short = summary['samples'] - info['topics'][metrics]['count']
        if short > 0:
            missing[metrics] = max(short, missing.get(metrics, 0))
    silent = sorted(role for role, code in graph.returncodes().items()
                    if paths.kind(role) in ('simulator', 'agent') and code == 0
                    and role not in reported)
    if silent:
        say('[triflex] warning: the bag has no final report of ' + ', '.join(silent)
            + ' (what it sent last may be missing from the bag)', err=True)
    if missing:
        say('[triflex] warning: the bag lacks messages the run sent (the recorder fell '
            'behind or matched late): '
            + ', '.join(f'{t} {n}' for t, n in sorted(missing.items())), err=True)


def monitor_failure(graph: Graph, status: Optional[int],
                    summary: Optional[dict]) -> Optional[str]:
    """Return why the monitor ended with ``status``, in one line, or None if it ended normally.

    ``status`` is None when the monitor did not end by itself.

    Its output could not be written (status 3,
    :data:`triflex_core.csvlog.OUTPUT_FAILED`): the summary's ``output_error``, else
    the monitor's log line saying so (the summary may not have fitted), else the
    status alone.  It refused to start (status 2): its log line saying why.
    """
    if not status:
        return None
    error = (summary or {}).get('output_error')
    if error:
        return f"the monitor {error['message']}"
    message = _last_said(graph, 'monitor',
                         ('could not write ', 'cannot start: ', 'start_timeout of '))
    if message is not None:
        return f'the monitor {message}'
    if status == OUTPUT_FAILED:
        return (f'the monitor could not write its output in {graph.out} (status {status}; '
                'the folder is full, too large or read-only, and its log says no more)')
    if status == 2:
        return f'the monitor refused to start (status 2; log: {graph.log_path("monitor")})'
    return f'the monitor exited with status {status} (log: {graph.log_path("monitor")})'


def positive_seconds(text: str) -> float:
    """Parse a positive number of seconds (an argparse type); refuse anything else."""
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f'takes a positive number of seconds, got {text!r}')
    return value


def _port(text: str) -> int:
    if not (text.isdigit() and 0 <= int(text) <= 65535):
        raise argparse.ArgumentTypeError(
            f'takes an optional port number, 0 to 65535, got {text!r} (the scenario goes '
            'before --live)')
    return int(text)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``ros2 run triflex_bringup run [SCENARIO] [--timeout S] [--out DIR]``."""
    r = Parser(prog='scripts/run.sh',
               description='Run a triflex scenario, each node in its own process.')
    r.add_argument('scenario', nargs='?', default='fig4_triangle',
                   help='a name from ros_ws/src/triflex_bringup/scenarios or a parameter file')
    r.add_argument('--timeout', type=positive_seconds, default=900.0,
                   help='wall seconds to wait for the summary (default 900)')
    r.add_argument('--out', help='a new run folder, not one holding a run '
                   '(default: a fresh runs/<scenario>-<time>-<pid>)')
    for role in EXTRA_ROLES:
        if role.name == 'live':             # --live [PORT]
            r.add_argument('--live', nargs='?', const=LIVE_PORT, default=None, type=_port,
                           metavar='PORT', help=role.help + f' (or PORT; {LIVE_PORT})')
            continue
        r.add_argument(f'--no-{role.option}' if role.default else f'--{role.option}',
                       dest=role.name, action='store_false' if role.default else 'store_true',
                       default=role.default, help=role.help)
    r.add_argument('--allow-unstable', action='store_true',
                   help='run a desired shape that is not locally exponentially stable (the '
                   'summary says so)')
    r.add_argument('--start-timeout', type=positive_seconds, default=START_TIMEOUT,
                   metavar='S', help='wall seconds the start may take before the run ends, '
                   f'naming who is missing, with status 4 (default {START_TIMEOUT:g})')
    r.add_argument('--one-process', action='store_true',
                   help='run every node in one process, on one executor (faster; the same '
                   'CSV in lockstep)')
    args = r.parse_args(argv)
    live_port, args.live = args.live, args.live is not None
    args.markers = args.markers or args.live        # the live view shows the markers too
    return run(args.scenario, args.timeout, args.out,
               [role.name for role in EXTRA_ROLES if getattr(args, role.name)], live_port,
               args.allow_unstable, args.one_process, args.start_timeout)


if __name__ == '__main__':
    sys.exit(main())
