"""Starting the triflex nodes as processes: the one launcher.

The user's run command (``triflex_bringup/run.py``, which ``scripts/run.sh`` execs), the per-host
command (``triflex_bringup/node.py``), the tests and the benchmark start the simulator, the three
agents and the monitor with this module, each node in a process of its own, on a ROS
domain of their own:

* :func:`node_command` is the command line of a role (``simulator``,
  ``agent<i>``, ``monitor``) with a scenario parameter file,
* :func:`environment` the environment of a run (``ROS_DOMAIN_ID``,
  ``ROS_LOG_DIR``),
* :class:`Graph` the processes of one run: start, kill, restart, discovery
  wait, early-death detection, memory, and stop (SIGTERM, then SIGKILL after
  a grace period, every child reaped),
* :func:`stop_processes` SIGTERM, then SIGKILL, for any processes.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path
from typing import Dict, Iterable, List, Mapping, Optional, Sequence, Tuple

from triflex_bringup import paths

__all__ = ['ROLES', 'roles_of', 'formation_size', 'SIM_TIME_KINDS', 'OUTPUT_KINDS', 'GRACE',
           'POLL', 'LaunchError', 'node_command', 'write_overrides', 'write_plan', 'environment',
           'read_summary', 'stop_processes', 'Graph']


def roles_of(n: int) -> Tuple[str, ...]:
    """Return the roles of a formation of ``n`` agents, in start order (node names too)."""
    return ('simulator',) + tuple(f'agent{i}' for i in range(1, n + 1)) + ('monitor',)


#: The roles of the paper's formation of three agents.
ROLES: Tuple[str, ...] = roles_of(3)
#: Kinds of node (:func:`triflex_bringup.paths.kind`) started on simulated time (``use_sim_time``).
SIM_TIME_KINDS = {'agent', 'monitor'}
#: Kinds of node given the run folder as their ``output_dir`` parameter.
OUTPUT_KINDS = {'monitor', 'recorder'}
#: Wall seconds a process has between SIGTERM and SIGKILL.
GRACE = 5.0
#: Wall seconds between two looks at the processes while a run goes on.
POLL = 0.1


class LaunchError(RuntimeError):
    """A process of the graph could not be started or exited too soon."""


def node_command(role: str, params_files, output_dir=None, sim_time: bool = True) -> List[str]:
    """Return the command line starting ``role`` with the parameter file(s) ``params_files``.

    ``params_files`` is one path or a sequence (a later file wins).

    The node is named after its role (``-r __node:=<role>``); an agent or a relay gets
    ``agent_id`` from its role (``agent2``, ``relay2``), and with the recorder the link QoS
    of the simulator in the files; the kinds in :data:`SIM_TIME_KINDS` (agents, monitor)
    run on simulated time (on wall time with ``sim_time`` false: robots without the
    simulator), those in :data:`OUTPUT_KINDS` (monitor, recorder) write into ``output_dir``
    if given.
    """
    kind = paths.kind(role)
    files = [params_files] if isinstance(params_files, (str, os.PathLike)) else params_files
    argv = [str(paths.executable(role)), '--ros-args', '-r', f'__node:={role}']
    for f in files:
        argv += ['--params-file', str(f)]
    if kind in ('agent', 'relay'):
        if not role[5:].isdigit():
            raise ValueError(f'an {kind} role is {kind}<i>, got {role!r}')
        argv += ['-p', f'agent_id:={int(role[5:])}']
    if kind in SIM_TIME_KINDS:
        argv += ['-p', f'use_sim_time:={"true" if sim_time else "false"}']
    if kind in ('agent', 'recorder', 'relay'):
        # The simulator's: an agent's links connect only then; the recorder's readers of
        # the links are made for it before their publishers appear.
        qos = link_qos(files)
        if qos is not None:
            argv += ['-p', f'link_qos:={qos}']
    if kind in OUTPUT_KINDS and output_dir is not None:
        argv += ['-p', f'output_dir:={output_dir}']
    return argv


def link_qos(params_files) -> Optional[str]:
    """Return the link QoS the simulator of these parameter files uses.

    The link QoS (``reliable`` or ``sensor_data``) comes from the simulator's ``mode`` and
    ``link_qos`` (triflex_core.specs.agent.link_qos_of; a later file wins), and every agent
    must use it too; None if the files do not tell (unreadable, or a value the checks
    refuse: the nodes then refuse it themselves).
    """
    from triflex_core.specs.agent import link_qos_of
    from triflex_core.scenario import node_parameters
    sim = {}
    try:
        for f in params_files:
            sim.update(node_parameters(str(f), 'simulator'))
        return link_qos_of(sim.get('mode', 'lockstep'), sim.get('link_qos', 'auto'))
    except (ValueError, OSError, TypeError):
        return None


def formation_size(params_files) -> int:
    """Return the number of agents (``agents``) the simulator of these files has; 3 if unsaid.

    ``params_files`` is one path or a sequence (a later file wins); a file that cannot be
    read says nothing (the nodes then refuse it themselves).
    """
    from triflex_core.scenario import node_parameters
    files = [params_files] if isinstance(params_files, (str, os.PathLike)) else params_files
    n = 3
    for f in files:
        try:
            value = node_parameters(str(f), 'simulator').get('agents', n)
        except (ValueError, OSError, TypeError):
            continue
        if type(value) is int and value >= 2:
            n = value
    return n


def write_overrides(path, role: str, params: Mapping[str, object]) -> Path:
    """Write ``params`` as a parameter file for the node ``role``; return ``path``.

    The file's section is ``/**/<role>``.

    Given after the scenario's file, it overrides it.  (A ``-p name:=value``
    on the command line would not: rcl takes it as a wildcard assignment,
    and a scenario's ``/**/<role>`` section prevails over wildcards.)
    """
    import yaml
    path = Path(path)
    path.write_text(yaml.safe_dump({f'/**/{role}': {'ros__parameters': dict(params)}},
                                   default_flow_style=None), encoding='utf-8')
    return path


def write_plan(log_dir, params_file, roles: Sequence[str],
               params: Mapping[str, Mapping[str, object]], out=None,
               recorded: Sequence[str] = ()) -> Path:
    """Write the plan of a one-process run (``formation PLAN``); return its path.

    The plan, ``<log_dir>/formation.plan.json``, names the log folder, the ``roles`` in
    start order, each role's ROS arguments (:func:`node_command` with ``params_file`` and,
    when ``params`` has some for it, ``<log_dir>/<role>.params.yaml``) and the topics the
    recorder must have matched before the monitor is built (``recorded``).
    :mod:`triflex_bringup.one_process` reads it.
    """
    log_dir = Path(log_dir)
    argv = {}
    for role in roles:
        files = [params_file]
        if params.get(role):
            files.append(write_overrides(log_dir / f'{role}.params.yaml', role,
                                         params[role]))
        argv[role] = node_command(role, files, out)[1:]
    plan = log_dir / 'formation.plan.json'
    plan.write_text(json.dumps({'log_dir': str(log_dir), 'roles': list(roles),
                                'argv': argv, 'recorded': list(recorded)}, indent=1))
    return plan


def environment(domain_id=None, ros_log_dir=None,
                base: Optional[Mapping[str, str]] = None) -> Dict[str, str]:
    """Return the environment of a run.

    It is ``base`` (default: this process's) with ``ROS_DOMAIN_ID`` (a free one,
    :func:`triflex_ros.domain.free_domain_id`, unless given) and ``ROS_LOG_DIR`` (if given).

    Raises
    ------
    ValueError
        If ``domain_id`` is not a whole number.
    """
    env = dict(os.environ if base is None else base)
    if domain_id is None:
        from triflex_ros.domain import free_domain_id
        domain_id = free_domain_id()
    env['ROS_DOMAIN_ID'] = str(int(domain_id))
    if ros_log_dir is not None:
        env['ROS_LOG_DIR'] = str(ros_log_dir)
    return env


def read_summary(folder) -> Optional[dict]:
    """Return the monitor's ``summary.json`` in ``folder``, or None if not written."""
    try:
        return json.loads((Path(folder) / 'summary.json').read_text(encoding='utf-8'))
    except FileNotFoundError:
        return None


def stop_processes(procs: Iterable[subprocess.Popen], grace: float = GRACE,
                   sig: int = signal.SIGTERM) -> List[subprocess.Popen]:
    """Stop ``procs`` and reap them all; return those that had to be killed.

    Send ``sig`` to each one still running, then SIGKILL to any left after ``grace`` wall
    seconds (one deadline for all).
    """
    procs = list(procs)
    for p in procs:
        _send(p, sig)
    deadline = time.monotonic() + grace
    for p in procs:
        try:
            p.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
    killed = [p for p in procs if p.poll() is None]
    for p in killed:
        p.kill()
    for p in procs:
        p.wait()
    return killed


def _send(p: subprocess.Popen, sig: int) -> None:
    """Send ``sig`` to ``p`` if it still runs."""
    if p.poll() is None:
        try:
            p.send_signal(sig)
        except ProcessLookupError:      # exited between poll and kill
            pass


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
    killed : set
        Names of the processes :meth:`stop` had to kill, SIGKILL after the grace period
        (``scripts/run.sh`` warns of each).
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
        #: The formation's size (``agents``) and roles in start order (:func:`roles_of`).
        self.agents = formation_size(self.params_file)
        self.roles = roles_of(self.agents)
        self.starts: Dict[str, int] = {}
        self._all: List[subprocess.Popen] = []     # every process ever started, to reap
        self._nodes: List[str] = []                # names started as triflex nodes
        self._stopped = set()                      # pids the graph signalled itself
        #: Names of processes :meth:`stop` had to kill (SIGKILL after the grace period).
        self.killed = set()

    # -- starting ----------------------------------------------------------------

    def spawn(self, name: str, argv: Sequence[str]) -> subprocess.Popen:
        """Start ``argv`` as the process ``name`` of this graph.

        The process gets the graph's environment and its own log file, and is stopped by
        :meth:`stop` like the nodes.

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

    def start_together(self, roles: Sequence[str],
                       params: Optional[Mapping[str, Mapping[str, object]]] = None,
                       recorded: Sequence[str] = ()) -> subprocess.Popen:
        """Start ``roles`` as one process: every node on one executor (``--one-process``).

        Each node gets the command line :meth:`start` would give its own process (with the
        graph's ``params`` and ``params`` of its role), written with the order to a plan
        (``formation.plan.json`` beside the logs) for :mod:`triflex_bringup.one_process`;
        each node still logs to ``<role>.log``.  ``recorded``: the topics the recorder must
        have matched before the monitor is built.  Every role's entry in :attr:`procs` is
        the one process, so stopping, watching and the exit status work as for separate
        ones.
        """
        params = {role: {**self.params.get(role, {}), **((params or {}).get(role, {}))}
                  for role in roles}
        plan = write_plan(self.log_dir, self.params_file, roles, params, self.out, recorded)
        for role in roles:
            self.starts[role] = self.starts.get(role, 0) + 1
        p = self.spawn('formation', [paths.executable('formation'), plan])
        for role in roles:
            self.procs[role] = p
            if role not in self._nodes:
                self._nodes.append(role)
        return p

    def start_all(self, roles: Optional[Iterable[str]] = None) -> None:
        """Start every role, in order (default: the formation's, :attr:`roles`)."""
        for role in (self.roles if roles is None else roles):
            self.start(role)

    def kill(self, name: str, sig: int = signal.SIGKILL, timeout: float = 10.0) -> int:
        """Send ``sig`` to the process ``name`` and wait for it.

        Return its exit status (negative: the signal that ended it).

        Raises
        ------
        subprocess.TimeoutExpired
            If it outlives ``timeout`` wall seconds (it is left running).
        """
        p = self.procs[name]
        self._stopped.add(p.pid)
        _send(p, sig)
        return p.wait(timeout=timeout)

    def restart(self, role: str, sig: int = signal.SIGTERM,
                params: Optional[Mapping[str, object]] = None) -> subprocess.Popen:
        """Stop ``role`` and start it again.

        ``role`` is sent ``sig``, then SIGKILL after the grace period; the new process logs to
        the next numbered file.
        """
        p = self.procs[role]
        self._stopped.add(p.pid)
        stop_processes([p], self.grace, sig)
        return self.start(role, params)

    # -- looking -----------------------------------------------------------------

    def log_path(self, name: str, n: Optional[int] = None) -> Path:
        """Return the log of the ``n``-th start of ``name`` (default: the latest)."""
        n = n or self.starts.get(name, 1)
        return self.log_dir / (f'{name}.log' if n == 1 else f'{name}-{n}.log')

    def log(self, name: str, n: Optional[int] = None) -> str:
        """Return the text of :meth:`log_path` (what the process printed so far)."""
        return self.log_path(name, n).read_text(encoding='utf-8', errors='replace')

    def tail(self, name: str, lines: int = 20) -> str:
        """Return the last ``lines`` lines of the latest log of ``name``."""
        try:
            return '\n'.join(self.log(name).splitlines()[-lines:])
        except FileNotFoundError:
            return f'(no log at {self.log_path(name)})'

    def running(self) -> List[str]:
        """Names whose latest process is running, in start order."""
        return [name for name, p in self.procs.items() if p.poll() is None]

    def dead(self) -> List[str]:
        """List the names whose latest process exited without the graph stopping it.

        These are early deaths (a monitor that finished its run is listed too), in start
        order.  Their exit status is ``procs[name].returncode``.
        """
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
        """Return the monitor's ``summary.json`` in :attr:`out`, or None if not written."""
        return read_summary(self.out)

    def returncodes(self) -> Dict[str, Optional[int]]:
        """Return the exit status of the latest process of each name (None: still running)."""
        return {name: p.poll() for name, p in self.procs.items()}

    def rss_kib(self) -> Dict[str, Dict[str, int]]:
        """Return the resident memory of each running process, from /proc.

        The result is ``{name: {'rss': KiB now, 'hwm': KiB peak}}``.
        """
        out = {}
        for name, p in self.procs.items():
            if p.poll() is None:
                kib = _read_status_kib(p.pid)
                if kib is not None:
                    out[name] = kib
        return out

    def wait_for_discovery(self, timeout: float = 30.0,
                           roles: Optional[Iterable[str]] = None) -> List[str]:
        """Wait until the graph's running nodes are discovered; return their names.

        Every running node of the graph (or ``roles``) must be visible on the graph's domain;
        the names seen are returned sorted.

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

    def stop(self, grace: Optional[float] = None,
             names: Optional[Iterable[str]] = None) -> Dict[str, Optional[int]]:
        """Stop every process the graph started (or only the latest of each of ``names``).

        Send SIGTERM, SIGKILL after ``grace`` wall seconds (default :attr:`grace`), and reap
        them.  Return the exit status of each name's latest process (None: still running).
        """
        procs = self._all if names is None else [self.procs[n] for n in names
                                                 if n in self.procs]
        self._stopped.update(p.pid for p in procs)
        gone = stop_processes(procs, self.grace if grace is None else grace)
        self.killed.update(name for name, p in self.procs.items() if p in gone)
        return {name: p.poll() for name, p in self.procs.items()}

    close = stop

    def signal(self, names: Iterable[str], sig: int = signal.SIGTERM) -> None:
        """Send ``sig`` to the latest process of each of ``names`` still running; no wait.

        They count as stopped by the graph (not in :meth:`dead`); :meth:`stop` reaps them.
        """
        for name in names:
            p = self.procs.get(name)
            if p is not None and p.poll() is None:
                self._stopped.add(p.pid)
                _send(p, sig)

    def __enter__(self) -> 'Graph':
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
