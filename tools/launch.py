"""Starting the triflex nodes as processes: the one launcher.

``scripts/run.sh`` (through :func:`main`), the tests and the benchmark
start the simulator, the three agents and the monitor with this module,
each node in a process of its own, on a ROS domain of their own:

* :func:`node_command` is the command line of a role (``simulator``,
  ``agent<i>``, ``monitor``) with a scenario parameter file,
* :func:`environment` the environment of a run (``ROS_DOMAIN_ID``,
  ``ROS_LOG_DIR``),
* :class:`Graph` the processes of one run: start, kill, restart, discovery
  wait, early-death detection, memory, and stop (SIGTERM, then SIGKILL after
  a grace period, every child reaped),
* :func:`run` what a user runs: a scenario to its end, with the monitor's
  log streamed, the summary and a picture.

Run as a script (``python tools/launch.py run [SCENARIO] ...``) it imports
``tools`` from the repository root, whatever the working directory; a
relative scenario path is taken from the working directory.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Dict, Iterable, List, Mapping, Optional, Sequence, Tuple

if __name__ == '__main__' and not __package__:
    # python tools/launch.py: import ``tools`` from the repository root rather
    # than this folder (whose modules would shadow top-level names).
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from tools import paths  # noqa: E402

__all__ = ['ROLES', 'GRACE', 'LaunchError', 'node_command', 'write_overrides', 'environment',
           'stop_processes', 'Graph', 'find_scenario', 'scenario_names', 'DOMAIN_IDS',
           'DISCOVERY_RANGES', 'available_rmw', 'environment_problems', 'run_folder_problem',
           'run', 'main']

#: The roles of one formation, in start order (node names too).
ROLES: Tuple[str, ...] = ('simulator', 'agent1', 'agent2', 'agent3', 'monitor')
#: Wall seconds a process has between SIGTERM and SIGKILL.
GRACE = 5.0
#: Wall seconds between two looks at the processes while a run goes on.
POLL = 0.1


class LaunchError(RuntimeError):
    """A process of the graph could not be started or exited too soon."""


def node_command(role: str, params_files, output_dir=None) -> List[str]:
    """The command line starting ``role`` with the parameter file(s)
    ``params_files`` (one path or a sequence: a later file wins).

    The node is named after its role (``-r __node:=<role>``); an agent gets
    ``agent_id`` from its role and runs on simulated time, the monitor too,
    writing into ``output_dir`` if given.
    """
    kind = paths.kind(role)
    files = [params_files] if isinstance(params_files, (str, os.PathLike)) else params_files
    argv = [str(paths.executable(role)), '--ros-args', '-r', f'__node:={role}']
    for f in files:
        argv += ['--params-file', str(f)]
    if kind == 'agent':
        if not role[5:].isdigit():
            raise ValueError(f'an agent role is agent<i>, got {role!r}')
        argv += ['-p', f'agent_id:={int(role[5:])}', '-p', 'use_sim_time:=true']
    elif kind == 'monitor':
        argv += ['-p', 'use_sim_time:=true']
        if output_dir is not None:
            argv += ['-p', f'output_dir:={output_dir}']
    return argv


def write_overrides(path, role: str, params: Mapping[str, object]) -> Path:
    """Write ``params`` as a parameter file for the node ``role`` (section
    ``/**/<role>``); returns ``path``.

    Given after the scenario's file, it overrides it.  (A ``-p name:=value``
    on the command line would not: rcl takes it as a wildcard assignment,
    and a scenario's ``/**/<role>`` section prevails over wildcards.)
    """
    import yaml
    path = Path(path)
    path.write_text(yaml.safe_dump({f'/**/{role}': {'ros__parameters': dict(params)}},
                                   default_flow_style=None), encoding='utf-8')
    return path


def environment(domain_id=None, ros_log_dir=None,
                base: Optional[Mapping[str, str]] = None) -> Dict[str, str]:
    """The environment of a run: ``base`` (default: this process's) with
    ``ROS_DOMAIN_ID`` (a free one, :func:`triflex_agents.domain.free_domain_id`,
    unless given) and ``ROS_LOG_DIR`` (if given).

    Raises
    ------
    ValueError
        If ``domain_id`` is not a whole number.
    """
    env = dict(os.environ if base is None else base)
    if domain_id is None:
        from triflex_agents.domain import free_domain_id
        domain_id = free_domain_id()
    env['ROS_DOMAIN_ID'] = str(int(domain_id))
    if ros_log_dir is not None:
        env['ROS_LOG_DIR'] = str(ros_log_dir)
    return env


def stop_processes(procs: Iterable[subprocess.Popen], grace: float = GRACE,
                   sig: int = signal.SIGTERM) -> None:
    """Stop ``procs``: ``sig`` to each one still running, SIGKILL to any left
    after ``grace`` wall seconds (one deadline for all), and reap them all."""
    procs = list(procs)
    for p in procs:
        if p.poll() is None:
            try:
                p.send_signal(sig)
            except ProcessLookupError:      # exited between poll and kill
                pass
    deadline = time.monotonic() + grace
    for p in procs:
        try:
            p.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
    for p in procs:
        if p.poll() is None:
            p.kill()
    for p in procs:
        p.wait()


def _read_status_kib(pid: int) -> Optional[Dict[str, int]]:
    try:
        with open(f'/proc/{pid}/status', encoding='ascii') as fh:
            fields = dict(line.split(':', 1) for line in fh if ':' in line)
        return {'rss': int(fields['VmRSS'].split()[0]), 'hwm': int(fields['VmHWM'].split()[0])}
    except (OSError, KeyError, ValueError):
        return None


class Graph:
    """The processes of one triflex run.

    Parameters
    ----------
    params_file : path
        The scenario's ROS 2 parameter file, given to every node.
    log_dir : path
        Where each process logs (stdout and stderr): ``<role>.log``, and
        ``<role>-<n>.log`` for its n-th start (n >= 2).  Created if needed.
    out : path, optional
        The monitor's ``output_dir`` (CSV and ``summary.json``); default
        ``log_dir``.
    domain_id : int, optional
        The ROS domain; default a free one.
    ros_log_dir : path, optional
        ``ROS_LOG_DIR`` of the nodes; default ``<log_dir>/ros_log``.
    env : mapping, optional
        The base environment; default this process's.
    params : mapping, optional
        ``{role: {name: value}}``: values overriding the scenario's at every
        start of that role (see :meth:`start`).
    grace : float
        Wall seconds between SIGTERM and SIGKILL in :meth:`stop`.
    pids_file : path, optional
        If given, emptied now, and each start appends ``<pid> <name>``.

    Attributes
    ----------
    procs : dict
        The latest process of each name (``subprocess.Popen``).
    starts : dict
        How many times each name was started.
    env : dict
        The environment every process gets.
    domain_id : int
        Its ``ROS_DOMAIN_ID``.
    """

    def __init__(self, params_file, log_dir, out=None, domain_id=None, ros_log_dir=None,
                 env: Optional[Mapping[str, str]] = None,
                 params: Optional[Mapping[str, Mapping[str, object]]] = None,
                 grace: float = GRACE, pids_file=None):
        self.params_file = Path(params_file)
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.out = Path(out) if out is not None else self.log_dir
        self.env = environment(domain_id, ros_log_dir if ros_log_dir is not None
                               else self.log_dir / 'ros_log', env)
        self.domain_id = int(self.env['ROS_DOMAIN_ID'])
        self.params = {role: dict(p) for role, p in (params or {}).items()}
        self.grace = grace
        self.pids_file = Path(pids_file) if pids_file is not None else None
        if self.pids_file is not None:
            self.pids_file.write_text('')
        self.procs: Dict[str, subprocess.Popen] = {}
        self.starts: Dict[str, int] = {}
        self._all: List[subprocess.Popen] = []     # every process ever started, to reap
        self._nodes: List[str] = []                # names started as triflex nodes
        self._stopped = set()                      # pids the graph signalled itself

    # -- starting ----------------------------------------------------------------

    def spawn(self, name: str, argv: Sequence[str]) -> subprocess.Popen:
        """Start ``argv`` as the process ``name`` of this graph: its
        environment, its log file, stopped by :meth:`stop` like the nodes.

        Raises
        ------
        LaunchError
            If a process of that name is still running, or ``argv`` cannot
            be executed (ros_ws not built, say).
        """
        old = self.procs.get(name)
        if old is not None and old.poll() is None:
            raise LaunchError(f'{name} is running (pid {old.pid}): stop it before a new start')
        n = self.starts.get(name, 0) + 1
        with open(self.log_path(name, n), 'w', encoding='utf-8') as log:
            try:
                p = subprocess.Popen([str(a) for a in argv], env=self.env,
                                     stdin=subprocess.DEVNULL, stdout=log,
                                     stderr=subprocess.STDOUT)
            except OSError as exc:
                raise LaunchError(f'cannot start {name}: {exc}') from exc
        self.starts[name] = n
        self.procs[name] = p
        self._all.append(p)
        if self.pids_file is not None:
            with open(self.pids_file, 'a', encoding='utf-8') as fh:
                fh.write(f'{p.pid} {name}\n')
        return p

    def start(self, role: str, params: Optional[Mapping[str, object]] = None) -> subprocess.Popen:
        """Start the node ``role`` (see :func:`node_command`).

        ``params`` override the scenario's values for this start, after the
        graph's own ``params`` of that role; they go in a parameter file
        beside the log (``<role>[-<n>].params.yaml``, see
        :func:`write_overrides`).
        """
        files = [self.params_file]
        override = {**self.params.get(role, {}), **(params or {})}
        if override:
            n = self.starts.get(role, 0) + 1
            files.append(write_overrides(
                self.log_dir / (f'{role}.params.yaml' if n == 1 else f'{role}-{n}.params.yaml'),
                role, override))
        p = self.spawn(role, node_command(role, files, self.out))
        if role not in self._nodes:
            self._nodes.append(role)
        return p

    def start_all(self, roles: Iterable[str] = ROLES) -> None:
        """Start every role, in order (default: the five of :data:`ROLES`)."""
        for role in roles:
            self.start(role)

    def kill(self, name: str, sig: int = signal.SIGKILL, timeout: float = 10.0) -> int:
        """Send ``sig`` to the process ``name`` and wait for it; its exit
        status (negative: the signal that ended it).

        Raises
        ------
        subprocess.TimeoutExpired
            If it outlives ``timeout`` wall seconds (it is left running).
        """
        p = self.procs[name]
        self._stopped.add(p.pid)
        if p.poll() is None:
            p.send_signal(sig)
        return p.wait(timeout=timeout)

    def restart(self, role: str, sig: int = signal.SIGTERM,
                params: Optional[Mapping[str, object]] = None) -> subprocess.Popen:
        """Stop ``role`` (``sig``, SIGKILL after the grace period) and start it
        again; the new process logs to the next numbered file."""
        p = self.procs[role]
        self._stopped.add(p.pid)
        stop_processes([p], self.grace, sig)
        return self.start(role, params)

    # -- looking -----------------------------------------------------------------

    def log_path(self, name: str, n: Optional[int] = None) -> Path:
        """The log of the ``n``-th start of ``name`` (default: the latest)."""
        n = n or self.starts.get(name, 1)
        return self.log_dir / (f'{name}.log' if n == 1 else f'{name}-{n}.log')

    def log(self, name: str, n: Optional[int] = None) -> str:
        """The text of :meth:`log_path` (what the process printed so far)."""
        return self.log_path(name, n).read_text(encoding='utf-8', errors='replace')

    def tail(self, name: str, lines: int = 20) -> str:
        """The last ``lines`` lines of the latest log of ``name``."""
        try:
            return '\n'.join(self.log(name).splitlines()[-lines:])
        except FileNotFoundError:
            return f'(no log at {self.log_path(name)})'

    def running(self) -> List[str]:
        """Names whose latest process is running, in start order."""
        return [name for name, p in self.procs.items() if p.poll() is None]

    def dead(self) -> List[str]:
        """Names whose latest process exited without the graph stopping it
        (early deaths; a monitor that finished its run is listed too), in
        start order.  Their exit status is ``procs[name].returncode``."""
        return [name for name, p in self.procs.items()
                if p.poll() is not None and p.pid not in self._stopped]

    def wait(self, name: str, timeout: Optional[float] = None) -> int:
        """Wait for the process ``name`` to exit by itself; its exit status.

        Raises
        ------
        subprocess.TimeoutExpired
            If it is still running after ``timeout`` wall seconds.
        """
        return self.procs[name].wait(timeout=timeout)

    def summary(self) -> Optional[dict]:
        """The monitor's ``summary.json`` in :attr:`out`, or None if not written."""
        try:
            return json.loads((self.out / 'summary.json').read_text(encoding='utf-8'))
        except FileNotFoundError:
            return None

    def rss_kib(self) -> Dict[str, Dict[str, int]]:
        """Resident memory of each running process, from /proc: ``{name:
        {'rss': KiB now, 'hwm': KiB peak}}``."""
        out = {}
        for name, p in self.procs.items():
            if p.poll() is None:
                kib = _read_status_kib(p.pid)
                if kib is not None:
                    out[name] = kib
        return out

    def wait_for_discovery(self, timeout: float = 30.0,
                           roles: Optional[Iterable[str]] = None) -> List[str]:
        """Wait until every running node of the graph (or ``roles``) is
        visible on the graph's domain; the names seen, sorted.

        An observer node in an rclpy Context of its own, on
        :attr:`domain_id`, looks at the ROS graph (with this process's
        discovery settings); it is destroyed before returning.

        Raises
        ------
        LaunchError
            If one of the awaited nodes exits first (its log tail is in the
            message).
        TimeoutError
            If one is still not seen after ``timeout`` wall seconds.
        """
        import rclpy
        from rclpy.context import Context

        want = set(roles) if roles is not None else {r for r in self._nodes if r in self.running()}
        context = Context()
        rclpy.init(context=context, domain_id=self.domain_id)
        try:
            node = rclpy.create_node('triflex_launch_observer', context=context,
                                     enable_rosout=False, start_parameter_services=False)
            try:
                deadline = time.monotonic() + timeout
                while True:
                    seen = {name for name, _ in node.get_node_names_and_namespaces()}
                    if want <= seen:
                        return sorted(want)
                    died = [r for r in self.dead() if r in want]
                    if died:
                        raise LaunchError('; '.join(
                            f'{r} exited with status {self.procs[r].returncode} before it was '
                            f'discovered:\n{self.tail(r)}' for r in died))
                    if time.monotonic() >= deadline:
                        raise TimeoutError(f'not on domain {self.domain_id} after {timeout:g} s: '
                                           + ', '.join(sorted(want - seen)))
                    time.sleep(POLL / 2)     # the observer's graph cache fills in the background
            finally:
                node.destroy_node()
        finally:
            rclpy.try_shutdown(context=context)

    # -- stopping ----------------------------------------------------------------

    def stop(self, grace: Optional[float] = None) -> Dict[str, Optional[int]]:
        """Stop every process the graph started (SIGTERM, SIGKILL after
        ``grace`` wall seconds, default :attr:`grace`) and reap them all; the
        exit status of each name's latest process."""
        self._stopped.update(p.pid for p in self._all)
        stop_processes(self._all, self.grace if grace is None else grace)
        return {name: p.returncode for name, p in self.procs.items()}

    close = stop

    def __enter__(self) -> 'Graph':
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


# -- the user's run --------------------------------------------------------------

def scenario_names() -> List[str]:
    """The scenarios shipped in :data:`tools.paths.SCENARIOS`, sorted."""
    return sorted(p.stem for p in paths.SCENARIOS.glob('*.yaml'))


def find_scenario(scenario: str) -> Optional[Tuple[str, Path]]:
    """``(name, absolute path)`` of a scenario given by name or as the path of
    a parameter file (relative to the working directory), or None."""
    given = Path(scenario)
    if given.is_file():
        name = given.name[:-5] if given.name.endswith('.yaml') else given.name
        return name, Path(os.path.abspath(given))
    shipped = paths.SCENARIOS / f'{scenario}.yaml'
    if shipped.is_file():
        return scenario, shipped
    return None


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


def _say(text: str, err: bool = False) -> None:
    print(text, file=sys.stderr if err else sys.stdout, flush=True)


def _print_summary(s: dict, wall: float) -> None:
    f = s['final']
    if s['converged']:
        verdict = f"converged, within tolerance from t = {s['settling_time']:.2f} s"
    else:
        verdict = f"NOT converged by t = {s['t_end']:.2f} s" + (
            ' (interrupted)' if s.get('interrupted') else '')
    _say(f"[triflex] summary of {s['scenario'] or 'run'}: {verdict}")
    _say(f"  final e1 = {f['e1']:+.6f} m, e2 = {f['e2']:+.6f} m, third side = {f['d3']:.6f} m")
    _say(f"  final inter-angle = {f['angle_deg']:+.4f} deg, speed = {f['speed']:.6f} m/s")
    _say(f"  {s['samples']} samples over {s['t_end']:.2f} s simulated, {wall:.1f} s wall")
    _say(f"  CSV: {s['csv']}")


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
RUN_FILES = ('summary.json', 'pids', 'scenario.yaml', 'formation.png', 'ros_log') + tuple(
    f'{role}.log' for role in ROLES)


def available_rmw(env: Optional[Mapping[str, str]] = None) -> Optional[List[str]]:
    """The RMW implementations this environment has, sorted; None if it cannot tell.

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
        held = sorted((n for n in names if n in RUN_FILES
                       or re.fullmatch(r'metrics(-[0-9]+)?\.csv', n)),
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


def _make_run_folder(run_dir: Path, given: bool) -> Path:
    """Create the run folder (a fresh one for the default) and claim it with the
    scenario copy's name; OSError if it cannot."""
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


def check_inputs(scenario: str, timeout: float, out=None):
    """Check everything :func:`run` is given before it starts anything.

    Prints each problem on one line (stderr): the timeout, the ROS variables
    (:func:`environment_problems`, whose notes go to stdout), the scenario (found,
    and valid: ``<file>:<line>: <node>: <message>`` per problem) and the run folder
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
        _say(f'[triflex] note: {note}')
    found = find_scenario(scenario)
    if found is None:
        errors.append(f"no scenario '{scenario}' (neither a file nor one of: "
                      + ', '.join(scenario_names()) + ')')
    if out:
        problem = run_folder_problem(Path(os.path.abspath(out)))
        if problem:
            errors.append(problem)
    for e in errors:
        _say(f'[triflex] error: {e}', err=True)
    if found is None:
        return 2
    from triflex_sim.validate import format_problem, validate
    shown = scenario if Path(scenario).is_file() else str(found[1])
    problems = validate(str(found[1]))
    for p in problems:
        _say(format_problem(shown, p), err=True)
    if problems:
        _say(f'[triflex] error: {len(problems)} problem{"s" if len(problems) > 1 else ""} in '
             f'the scenario {shown}; nothing was started (python tools/check_scenario.py '
             'FILE checks a file)', err=True)
    return 2 if errors or problems else found


def run(scenario: str = 'fig4_triangle', timeout: float = 900.0, out=None) -> int:
    """Run a scenario as ``scripts/run.sh`` does; the exit status.

    Before anything starts, every input is checked (:func:`check_inputs`): the
    options, the ROS variables of the environment, the scenario file (against
    the nodes' parameter specs, :func:`triflex_sim.validate.validate`) and the
    run folder; each problem is one line on stderr, and nothing is created.
    Then it starts the five nodes on ``ROS_DOMAIN_ID`` (this environment's,
    else a free one) in the run folder ``out`` (default, always a new one:
    ``runs/<name>-<time>-<pid>``; a given one must not hold a run already),
    streams the monitor's log until it ends, stops every node, prints the
    summary and draws ``formation.png``.

    Returns
    -------
    int
        0 when the monitor ended normally (else its status), 1 when a node
        exited early, no summary came within ``timeout`` wall seconds or none
        was written, 2 when an input is refused (nothing started), 130 when
        interrupted (SIGINT or SIGTERM).
    """
    checked = check_inputs(scenario, timeout, out)
    if isinstance(checked, int):
        return checked
    name, yaml = checked
    domain = os.environ.get('ROS_DOMAIN_ID') or None
    stamp = time.strftime('%Y%m%d-%H%M%S')
    run_dir = Path(os.path.abspath(out if out else paths.RUNS / f'{name}-{stamp}-{os.getpid()}'))
    try:
        run_dir = _make_run_folder(run_dir, bool(out))
        with open(yaml, 'rb') as src, open(run_dir / 'scenario.yaml', 'xb') as dst:
            shutil.copyfileobj(src, dst)        # 'x': the folder is this run's alone
    except FileExistsError:
        _say(f'[triflex] error: --out {run_dir} was taken by another run meanwhile', err=True)
        return 2
    except OSError as exc:
        _say(f'[triflex] error: cannot make the run folder {run_dir}: {exc}', err=True)
        return 2

    graph = Graph(run_dir / 'scenario.yaml', run_dir, out=run_dir, domain_id=domain,
                  ros_log_dir=run_dir / 'ros_log', pids_file=run_dir / 'pids')
    follow = _Follow(graph.log_path('monitor', 1), sys.stdout.buffer)
    # Ctrl-C reaches the whole process group: the nodes stop by themselves,
    # and this process notes it, stops what is left and says so.
    interrupted: List[int] = []
    handlers = {s: signal.signal(s, lambda signum, _frame: interrupted.append(signum))
                for s in (signal.SIGINT, signal.SIGTERM)}
    status = 0
    try:
        _say(f'[triflex] scenario {name} ({yaml})')
        _say(f'[triflex] ROS_DOMAIN_ID={graph.domain_id} ROS_AUTOMATIC_DISCOVERY_RANGE='
             + graph.env.get('ROS_AUTOMATIC_DISCOVERY_RANGE', ''))
        _say(f'[triflex] run folder {run_dir}')
        t0 = time.monotonic()
        try:
            for role in ROLES:
                if not interrupted:
                    graph.start(role)
        except LaunchError as exc:
            _say(f'[triflex] error: {exc}', err=True)
            return 1
        monitor = graph.procs.get('monitor')
        while not interrupted:
            follow.pump()
            if monitor.poll() is not None:
                status = monitor.returncode
                break
            died = [r for r in graph.dead() if r != 'monitor']
            if died:
                role = died[0]
                _say(f'[triflex] error: {role} exited early (status '
                     f'{graph.procs[role].returncode}); its log:\n{graph.tail(role)}', err=True)
                status = 1
                break
            if time.monotonic() - t0 >= timeout:
                _say(f'[triflex] error: no summary after {timeout:g} s of wall time', err=True)
                status = 1
                break
            time.sleep(POLL)
        if interrupted:
            _say('[triflex] interrupted: stopping every node', err=True)
        wall = time.monotonic() - t0
        own = monitor.poll()            # the monitor's own exit status, before the stop
        graph.stop()
        follow.pump()
        summary = graph.summary()
        failure = None if interrupted else _monitor_failure(graph, own, summary)
        if summary is not None:
            _print_summary(summary, wall)
            if not interrupted and failure is None:
                png = run_dir / 'formation.png'
                try:
                    from triflex_sim.plotting import plot_run
                    csv_path = summary.get('csv') or str(run_dir / 'metrics.csv')
                    _say(f'  picture: {plot_run(csv_path, str(png))}')
                except (OSError, ValueError) as exc:
                    _say(f'[triflex] warning: no picture ({exc})', err=True)
        if failure is not None:
            _say(f'[triflex] error: {failure}', err=True)
        elif summary is None and not interrupted:
            _say('[triflex] error: the monitor wrote no summary '
                 f'(log: {graph.log_path("monitor")})', err=True)
            status = status or 1
    finally:
        graph.stop()                  # also when something above raised
        follow.close()
        for s, h in handlers.items():
            signal.signal(s, h)
    return 130 if interrupted else status


def _monitor_failure(graph: Graph, status: Optional[int], summary: Optional[dict]
                     ) -> Optional[str]:
    """Why the monitor ended with ``status`` (None: it did not end by itself), on one
    line, or None if it ended normally.

    Its output could not be written (status 3,
    :data:`triflex_sim.csvlog.OUTPUT_FAILED`): the summary's ``output_error``, else
    the monitor's log line saying so (the summary may not have fitted), else the
    status alone.  It refused to start (status 2): its log line saying why.
    """
    from triflex_sim.csvlog import OUTPUT_FAILED
    if not status:
        return None
    error = (summary or {}).get('output_error')
    if error:
        return f"the monitor {error['message']}"
    try:
        lines = graph.log('monitor').splitlines()
    except OSError:
        lines = []
    marks = ('could not write ', 'cannot start: ')
    for line in reversed(lines):
        message = line.split(']: ', 1)[-1]
        if message.startswith(marks):
            return f'the monitor {message}'
    if status == OUTPUT_FAILED:
        return (f'the monitor could not write its output in {graph.out} (status {status}; '
                'the folder is full, too large or read-only, and its log says no more)')
    if status == 2:
        return f'the monitor refused to start (status 2; log: {graph.log_path("monitor")})'
    return f'the monitor exited with status {status} (log: {graph.log_path("monitor")})'


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f'takes a positive number of seconds, got {text!r}')
    return value


class _Parser(argparse.ArgumentParser):
    """An argument parser whose refusal is one line on stderr, exit status 2."""

    def error(self, message):
        self.exit(2, f'[triflex] error: {message} (scripts/run.sh --help lists the options)\n')


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``python tools/launch.py run [SCENARIO] [--timeout S] [--out DIR]``."""
    parser = _Parser(prog='tools/launch.py',
                     description='Start the triflex nodes as processes.')
    commands = parser.add_subparsers(dest='command', required=True)
    r = commands.add_parser('run', help='run a scenario to its end (scripts/run.sh)',
                            description='Run a triflex scenario, each node in its own process.')
    r.add_argument('scenario', nargs='?', default='fig4_triangle',
                   help='a name from ros_ws/src/triflex_sim/scenarios or a parameter file')
    r.add_argument('--timeout', type=_seconds, default=900.0,
                   help='wall seconds to wait for the summary (default 900)')
    r.add_argument('--out', help='a new run folder, not one holding a run '
                   '(default: a fresh runs/<scenario>-<time>-<pid>)')
    args = parser.parse_args(argv)
    return run(args.scenario, args.timeout, args.out)


if __name__ == '__main__':
    sys.exit(main())
