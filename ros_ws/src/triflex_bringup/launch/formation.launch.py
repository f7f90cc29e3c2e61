"""The whole triflex formation under ``ros2 launch``: the graph ``scripts/run.sh`` starts.

    ros2 launch triflex_bringup formation.launch.py scenario:=fig4_triangle out:=DIR
        [bag:=true] [markers:=false] [live:=false] [live_port:=8765] [timeout:=900]
        [one_process:=false] [allow_unstable:=false] [start_timeout:=120]

``scenario`` is a shipped scenario's name or a parameter file's path, checked first as
``scripts/run.sh`` checks it (one line per problem; nothing starts).  ``out`` is a new run
folder (default a fresh ``runs/<scenario>-<time>-<pid>``).  The nodes, their parameters,
their start order (the recorder first, the monitor once the recorder has matched the
formation's publishers) and their stop order (the recorder last) are those of
``scripts/run.sh``, so a lockstep run writes the same ``metrics.csv``; the run folder gets
the same files (``scenario.yaml``, ``<role>.log``, ``ros_log/``, ``metrics.csv``,
``summary.json``, ``bag/``, ``formation.png``), and the summary is printed at the end.
The domain is the environment's ``ROS_DOMAIN_ID`` (ROS's default 0 when unset).  Ctrl-C
stops every node, each with its final report.

``one_process:=true`` runs every node of the run in one process instead, on one executor
(the ``formation`` executable, :mod:`triflex_bringup.one_process`, as ``scripts/run.sh
--one-process``): launch starts that one process, which writes each node's
``<role>.log`` itself, builds the monitor once the recorder has matched the formation
and ends the recorder last; a lockstep run writes the same ``metrics.csv``.
"""

import os
import signal
import time
from pathlib import Path

from launch import LaunchDescription
from launch.actions import (DeclareLaunchArgument, EmitEvent, OpaqueFunction,
                            RegisterEventHandler, TimerAction)
from launch.event_handlers import OnProcessExit, OnProcessIO, OnShutdown
from launch.events import Shutdown, matches_action
from launch.events.process import SignalProcess
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from triflex_bringup import paths, processes, run
from triflex_bringup.cli import say
from triflex_bringup.inputs import LIVE_PORT

ARGUMENTS = (
    ('scenario', 'fig4_triangle', 'a shipped scenario or the path of a parameter file'),
    ('out', '', 'a new run folder (default: a fresh runs/<scenario>-<time>-<pid>)'),
    ('bag', 'true', 'record every topic into <out>/bag (rosbag2, MCAP)'),
    ('markers', 'false', 'publish visualization_msgs/MarkerArray on markers'),
    ('live', 'false', 'serve the run to the Foxglove app (with the markers)'),
    ('live_port', str(LIVE_PORT), 'port of the live view'),
    ('timeout', '900', 'wall seconds to wait for the summary'),
    ('allow_unstable', 'false', 'run a desired shape that is not locally exponentially stable'),
    ('one_process', 'false', 'every node in one process, on one executor (faster)'),
    ('start_timeout', str(run.START_TIMEOUT), 'wall seconds the start may take; then the '
     'simulator names who is missing and the run ends (0: no limit)'),
)


class Formation:
    """One run under launch: its folder, its nodes, their exit status, and the report.

    It offers what :func:`triflex_bringup.run.report_run` reads of a run's processes
    (``out``, ``summary()``, ``returncodes()``, ``log(role)``, ``log_path(role)``).
    """

    def __init__(self, run_dir: Path, roles, params, agents: int = 3,
                 one_process: bool = False):
        self.out = run_dir
        self.one_process = one_process
        self.roles = list(roles)                # start order; the recorder first if any
        self.agents = agents
        self.params = params
        self.nodes = {}                         # role -> its Node action
        self.codes = {}                         # role -> exit status (None: running)
        self.matched = set()                    # topics the recorder has matched
        self.started_at = time.monotonic()
        self.monitor_status = None
        self.stopping = False
        self.interrupted = False
        self.reported = False
        self.wall = 0.0

    # -- what report_run reads ---------------------------------------------------------

    def summary(self):
        return processes.read_summary(self.out)

    def returncodes(self):
        return dict(self.codes)

    def log_path(self, role, n=None):
        return self.out / f'{role}.log'

    def log(self, role, n=None):
        return self.log_path(role).read_text(encoding='utf-8', errors='replace')

    # -- starting ----------------------------------------------------------------------

    def files(self, role):
        """Return ``role``'s parameter files: the scenario, then its overrides if any."""
        files = [self.out / 'scenario.yaml']
        if self.params.get(role):
            files.append(processes.write_overrides(self.out / f'{role}.params.yaml', role,
                                                   self.params[role]))
        return files

    def node(self, role):
        """Return the Node action of ``role`` and its event handlers.

        The action has the command line of ``scripts/run.sh``; the handlers log its output
        to ``<role>.log`` and note its exit.
        """
        argv = processes.node_command(role, self.files(role), self.out)
        package, executable = paths.EXECUTABLES[paths.kind(role)]
        action = Node(package=package, executable=executable, name=role, exec_name=role,
                      ros_arguments=argv[4:], output='screen',
                      additional_env={'ROS_LOG_DIR': str(self.out / 'ros_log')})
        self.nodes[role] = action
        self.codes[role] = None
        log = open(self.log_path(role), 'ab')

        def write(event):
            log.write(event.text)
            log.flush()

        handlers = [OnProcessIO(target_action=action, on_stdout=write, on_stderr=write),
                    OnProcessExit(target_action=action,
                                  on_exit=lambda event, context: self.exited(role, event))]
        if role == 'recorder':
            handlers.append(OnProcessIO(target_action=action,
                                        on_stderr=self.recorder_said,
                                        on_stdout=self.recorder_said))
        return [RegisterEventHandler(h) for h in handlers] + [action]

    def together(self):
        """Return the action of the one process of every node, and its exit handler.

        The plan (:func:`triflex_bringup.processes.write_plan`) has the roles in start
        order with the command lines of :meth:`node`; the process logs each node to
        ``<role>.log`` itself.  Every role's exit status is the process's.
        """
        recorded = run.recorded_first(self.agents) if 'recorder' in self.roles else ()
        plan = processes.write_plan(self.out, self.out / 'scenario.yaml', self.roles,
                                    self.params, self.out, recorded)
        action = Node(package='triflex_bringup', executable='formation',
                      arguments=[str(plan)], output='screen',
                      additional_env={'ROS_LOG_DIR': str(self.out / 'ros_log')})
        for role in self.roles:
            self.nodes[role] = action
            self.codes[role] = None
        return [RegisterEventHandler(OnProcessExit(
            target_action=action,
            on_exit=lambda event, context: self.ended_together(event))), action]

    def first_actions(self):
        """Return the actions that start the run.

        The one process of every node (``one_process``); else the recorder alone when the
        run has one (the rest follow its lines), else every node in start order.
        """
        if self.one_process:
            return self.together()
        if 'recorder' in self.roles:
            return self.node('recorder')
        return [a for role in self.roles for a in self.node(role)]

    def recorder_said(self, event):
        """Start the rest of the run as the recorder's lines tell.

        Start the formation once the recorder records, and the monitor and the viewers
        once it has matched every publisher of :func:`run.recorded_first`.
        """
        text = event.text.decode('utf-8', 'replace')
        actions = []
        if 'recording to ' in text and 'simulator' not in self.nodes:
            actions += [a for role in processes.roles_of(self.agents) if role != 'monitor'
                        for a in self.node(role)]
        for line in text.splitlines():
            if 'matched ' in line:
                self.matched.add(line.split('matched ', 1)[1].split(':')[0])
        if set(run.recorded_first(self.agents)) <= self.matched and 'monitor' not in self.nodes:
            actions += [a for role in self.roles if role not in self.nodes
                        for a in self.node(role)]
        return actions or None

    # -- stopping ----------------------------------------------------------------------

    def exited(self, role, event):
        """Note ``role``'s exit, and stop and report the run when it is time.

        Stop the rest in ``scripts/run.sh``'s order once the monitor ends (or a node dies
        early), and report once every node has ended.
        """
        self.codes[role] = event.returncode
        actions = []
        if not self.stopping and not self.interrupted:
            if role == 'monitor':
                self.monitor_status = event.returncode
            else:
                say(f'[triflex] error: {role} exited early (status {event.returncode}); its '
                    f'log: {self.log_path(role)}', err=True)
            self.stopping = True
            self.wall = time.monotonic() - self.started_at
            actions += self.signal(r for r in self.running() if r != 'recorder')
        if self.stopping and self.running() == ['recorder']:
            actions += self.signal(['recorder'])    # last: it has all the others sent
        if not self.running():
            self.report()
            actions.append(EmitEvent(event=Shutdown(reason='the run has ended')))
        return actions

    def ended_together(self, event):
        """Report the run and shut launch down: the one process of every node has ended."""
        if not self.interrupted:
            self.monitor_status = event.returncode
            self.wall = time.monotonic() - self.started_at
        self.stopping = True
        for role in self.roles:
            self.codes[role] = event.returncode
        self.report()
        return [EmitEvent(event=Shutdown(reason='the run has ended'))]

    def running(self):
        return [r for r in self.nodes if self.codes.get(r) is None]

    def signal(self, roles):
        return [EmitEvent(event=SignalProcess(signal_number=signal.SIGTERM,
                                              process_matcher=matches_action(self.nodes[r])))
                for r in roles]

    def shutting_down(self, event, context):
        """Ctrl-C (or the timeout): launch stops every node itself."""
        if not self.stopping:
            self.interrupted = True
            self.wall = time.monotonic() - self.started_at

    def report(self):
        """Print the summary of :func:`triflex_bringup.run.report_run`, once."""
        if self.reported:
            return
        self.reported = True
        status = self.monitor_status if self.monitor_status is not None else 1
        run.report_run(self, self.out, status, self.monitor_status,
                       self.wall, self.interrupted)


def _formation(context):
    """Check the inputs, claim the run folder and start the run (an OpaqueFunction)."""
    given = {name: LaunchConfiguration(name).perform(context) for name, _, _ in ARGUMENTS}
    flags = {k: given[k].strip().lower() in ('true', '1', 'yes') for k in
             ('bag', 'markers', 'live', 'allow_unstable', 'one_process')}
    timeout = float(given['timeout'])
    start_timeout = float(given['start_timeout'])
    checked = run.check_inputs(given['scenario'], timeout, given['out'] or None,
                               flags['allow_unstable'])
    if isinstance(checked, int):
        raise RuntimeError(f"the scenario {given['scenario']!r} or an input was refused "
                           '(the lines above); nothing was started')
    name, yaml = checked
    run_dir = run.claim_run_folder(name, yaml, given['out'] or None)
    if run_dir is None:
        raise RuntimeError('no run folder (the line above); nothing was started')
    extras = ['recorder'] if flags['bag'] else []
    extras += ['markers'] if flags['markers'] or flags['live'] else []
    extras += ['live'] if flags['live'] else []
    params = run.run_params(yaml, extras, int(given['live_port']) if flags['live'] else None,
                            run.shape_check(yaml), start_timeout)
    if flags['bag']:
        params['monitor']['wait_for_recorder'] = True
    agents = processes.formation_size(yaml)
    roles = [r for r in extras if r == 'recorder'] + list(processes.roles_of(agents)) + [
        r for r in extras if r != 'recorder']
    formation = Formation(run_dir, roles, params, agents, flags['one_process'])
    say(f'[triflex] scenario {name} ({yaml})')
    say(f"[triflex] ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')} "
        f"ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE', '')}")
    say(f'[triflex] run folder {run_dir}')
    return [RegisterEventHandler(OnShutdown(on_shutdown=formation.shutting_down)),
            TimerAction(period=timeout, actions=[OpaqueFunction(
                function=lambda _context: say(f'[triflex] error: no summary after {timeout:g} '
                                              's of wall time', err=True)),
                EmitEvent(event=Shutdown(reason='timeout'))]),
            *formation.first_actions()]


def generate_launch_description():
    return LaunchDescription([DeclareLaunchArgument(name, default_value=default,
                                                    description=text)
                              for name, default, text in ARGUMENTS]
                             + [OpaqueFunction(function=_formation)])
