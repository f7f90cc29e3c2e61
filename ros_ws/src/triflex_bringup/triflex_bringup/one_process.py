"""Every node of a run in one process, on one executor: ``scripts/run.sh --one-process``.

ROS 2 runs many nodes in one process (composition); the PyPI Jazzy wheels have no
``rclcpp_components`` container, so this is its Python form for triflex: the nodes of a run
(simulator, agents, monitor, and the recorder and viewers when the run has them) built in
one rclpy context, added to one executor (rclpy's EventsExecutor) and spun by one
``spin_once`` loop.  Each node is built with exactly the command line
:func:`triflex_bringup.processes.node_command` would give its own process (its name, the
scenario's parameter files, ``agent_id``, ``use_sim_time``, ``link_qos``,
``output_dir``), so a lockstep run writes the same CSV bytes as separate processes; the
messages between them still go through DDS (intra-process delivery is not used), only
without a process boundary.

The plan comes from :meth:`triflex_bringup.processes.Graph.start_together` as a JSON file
(``formation.plan.json`` in the log folder): the log folder, and the roles in start order,
each with its ROS arguments.  The steps:

1. each node's log lines go to ``<log folder>/<role>.log``, as with one process per node
   (the lines are told apart by the logger's name; a line of no node goes to
   ``formation.log``), so ``scripts/run.sh`` follows the monitor and reports each node as
   it does for separate processes;
2. the simulator and agents (and a recorder, when the plan has one); once the recorder has
   matched their publishers (``recorded``: read from the recorder's latched
   ``recorder/matched``, so the recorder may be in this process or its own), the monitor
   and the viewers: a bag of the run then holds every message, as
   :func:`triflex_bringup.run.wait_for_recorder` ensures across processes.
   ``scripts/run.sh --one-process`` runs the recorder here too: in a process of its own
   it fell behind this fast a formation and lost messages (its readers are as deep as
   the links' writers), where here its work sits on the step's path instead (ring10:
   18.8 s of wall time with the bag, 2.7 s without);
3. spin until the monitor ends (``finished``) or SIGINT/SIGTERM;
4. end the nodes as their own processes end them: last diagnostics, a flush of their
   reliable writers, destruction; the recorder last, after draining what is still queued
   for it, which closes its bag.

Exit status: the monitor's (0; 3 when its output could not be written, 4 when its start
limit passed), 2 when a node refuses its parameters (logged in that node's log: ``cannot
start: ...``), 1 when the recorder does not match the formation within 60 s.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Dict, List, Optional, Sequence

__all__ = ['NODE_CLASSES', 'LogRouter', 'Together', 'main', 'RECORDER_WAIT']

#: How long the recorder may take to match the formation's publishers, wall s.
RECORDER_WAIT = 60.0

#: The class of each kind of node, ``module:Class``, imported when first used.
NODE_CLASSES = {
    'simulator': 'triflex_sim.nodes.sim_node:SimulatorNode',
    'agent': 'triflex_agents.agent_node:AgentNode',
    'monitor': 'triflex_sim.nodes.monitor_node:MonitorNode',
    'recorder': 'triflex_sim.nodes.recorder_node:RecorderNode',
    'markers': 'triflex_sim.nodes.markers_node:MarkersNode',
    'live': 'triflex_sim.nodes.live_node:LiveNode',
}
#: The roles built once the recorder has matched the formation (when there is one).
AFTER_RECORDER = ('monitor', 'markers', 'live')


def node_class(kind: str):
    """Return the node class of a kind of node (:data:`NODE_CLASSES`)."""
    import importlib
    module, name = NODE_CLASSES[kind].split(':')
    return getattr(importlib.import_module(module), name)


class LogRouter:
    """Send this process's stdout and stderr, line by line, to each node's own log file.

    A line ``[LEVEL] [stamp] [name]: ...`` (rcutils' format) goes to ``<name>.log`` when
    ``name`` (its last dot-separated part: a namespace is dropped) is one of ``roles``, a
    line that continues a message to the file of the line before it, any other line to
    ``formation.log``.  A pipe takes the place of file descriptors 1 and 2, read by a
    thread; :meth:`close` writes what is left.
    """

    def __init__(self, folder: Path, roles: Sequence[str]):
        self.files = {role: open(folder / f'{role}.log', 'ab', buffering=0) for role in roles}
        self.files[''] = open(folder / 'formation.log', 'ab', buffering=0)
        self._last = ''
        read, write = os.pipe()
        self._saved = [os.dup(1), os.dup(2)]
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(write, 1)
        os.dup2(write, 2)
        os.close(write)
        self._read = os.fdopen(read, 'rb', buffering=0)
        self._thread = threading.Thread(target=self._pump, name='log-router', daemon=True)
        self._thread.start()

    def role_of(self, line: bytes) -> str:
        """Return whose log ``line`` belongs in ('' for the process's own)."""
        parts = line.split(b'] [', 2)
        if len(parts) == 3 and line.startswith(b'['):
            name = parts[2].split(b']', 1)[0].decode('utf-8', 'replace').rsplit('.', 1)[-1]
            return name if name in self.files else ''
        return self._last if not line.startswith(b'[') else ''

    def _pump(self) -> None:
        for line in self._read:
            self._last = self.role_of(line)
            self.files[self._last].write(line)

    def close(self) -> None:
        """Put stdout and stderr back, let the thread write the rest, close the files."""
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(self._saved[0], 1)
        os.dup2(self._saved[1], 2)
        self._thread.join(timeout=2.0)
        for fh in self.files.values():
            fh.close()


class Together:
    """The nodes of one plan on one executor (see the module docstring).

    Attributes
    ----------
    nodes : dict
        Role -> its node, in the order built.
    status : int
        The exit status so far.
    """

    def __init__(self, plan: dict, stop: threading.Event):
        import rclpy
        from triflex_ros.runner import make_executor
        self.plan, self.stop = plan, stop
        self.nodes: Dict[str, object] = {}
        self.status = 0
        self.executor = make_executor()
        self._rclpy = rclpy

    def build(self, roles: Sequence[str]) -> bool:
        """Build and add the nodes of ``roles``; False (status 2) when one refuses."""
        from triflex_bringup.paths import kind
        from triflex_core.control import ParameterError
        from triflex_ros.params import StartupError
        for role in roles:
            argv = self.plan['argv'][role]
            try:
                node = node_class(kind(role))(cli_args=argv)
            except (StartupError, ParameterError) as exc:
                self._rclpy.logging.get_logger(role).fatal(f'cannot start: {exc}')
                self.status = 2
                return False
            self.nodes[role] = node
            self.executor.add_node(node)
        return True

    def spin_until(self, done, timeout: float = float('inf')) -> bool:
        """Spin until ``done()`` holds, SIGINT/SIGTERM, or ``timeout`` wall s; ``done()``."""
        from triflex_sim.nodes.recorder_node import record_once
        deadline = time.monotonic() + timeout
        recorder = self.nodes.get('recorder')
        while not done() and not self.stop.is_set() and time.monotonic() < deadline:
            if recorder is not None:        # its batches written as its own loop writes them
                record_once(recorder, self.executor)
            else:
                self.executor.spin_once(timeout_sec=0.1)
        return done()

    def watch_recorder(self):
        """Return a test of whether the recorder has matched every ``recorded`` topic.

        The recorder lists what its readers matched on ``recorder/matched`` (latched); the
        simulator's node reads it here until then.
        """
        from std_msgs.msg import String
        from triflex_ros.interface import LATCHED_QOS, RECORDER_MATCHED
        seen = set()
        node = self.nodes['simulator']
        sub = node.create_subscription(String, RECORDER_MATCHED,
                                       lambda msg: seen.update(msg.data.splitlines()),
                                       LATCHED_QOS)
        want = set(self.plan['recorded'])

        def matched() -> bool:
            if want <= seen:
                node.destroy_subscription(sub)
                want.clear()
                return True
            return not want
        return matched

    def end(self) -> None:
        """End every node as its own process would, the recorder last after a drain.

        Each node publishes its last diagnostics and has its reliable writers acknowledged,
        and leaves the executor (so the simulator steps no further, as when its own process
        gets SIGTERM); the recorder then takes what is still queued for it, every node
        still alive (no queued callback meets a destroyed one); then all are destroyed,
        the recorder last, which closes its bag.
        """
        from triflex_ros.runner import finish_node
        from triflex_sim.nodes.recorder_node import drain
        order = [r for r in self.nodes if r != 'recorder'] + (
            ['recorder'] if 'recorder' in self.nodes else [])
        for role in order:
            node = self.nodes[role]
            finish_node(node)
            if role != 'recorder':
                self.executor.remove_node(node)
        if 'recorder' in self.nodes:
            drain(self.nodes['recorder'], self.executor)
            self.executor.remove_node(self.nodes['recorder'])
        for role in order:
            self.nodes[role].destroy_node()


def _run(plan: dict, stop: threading.Event) -> int:
    """Build, spin and end the plan's nodes; the exit status."""
    together = Together(plan, stop)
    try:
        roles = plan['roles']
        first = [r for r in roles if r not in AFTER_RECORDER]
        if not together.build(first):
            return together.status
        if plan['recorded'] and not together.spin_until(
                together.watch_recorder(), RECORDER_WAIT) and not stop.is_set():
            import rclpy
            rclpy.logging.get_logger('recorder').error(
                f'the recorder matched no publisher of every formation topic within '
                f'{RECORDER_WAIT:g} s: not starting the monitor')
            return 1
        if not together.build([r for r in roles if r in AFTER_RECORDER]):
            return together.status
        monitor = together.nodes.get('monitor')
        if monitor is not None:
            together.spin_until(monitor.finished.done)
            if monitor.output_error is not None:
                together.status = 3
            elif monitor.exit_status:           # its start limit passed (4)
                together.status = monitor.exit_status
        else:
            together.spin_until(lambda: False)
        return together.status
    finally:
        together.end()


def main(argv: Optional[List[str]] = None) -> int:
    """Run the nodes of ``PLAN.json`` in this process: ``formation PLAN.json`` (the module)."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from rclpy.utilities import remove_ros_args
    # ``ros2 launch`` and ``ros2 run`` may add ``--ros-args``: each node has its own.
    args = remove_ros_args(['formation'] + list(sys.argv[1:] if argv is None else argv))[1:]
    if len(args) != 1:
        print('usage: formation PLAN.json (written by scripts/run.sh --one-process)',
              file=sys.stderr)
        return 2
    plan = json.loads(Path(args[0]).read_text())
    router = LogRouter(Path(plan['log_dir']), plan['roles'])
    stop = threading.Event()
    previous = {s: signal.signal(s, lambda *_: stop.set())
                for s in (signal.SIGINT, signal.SIGTERM)}
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    try:
        return _run(plan, stop)
    finally:
        rclpy.try_shutdown()
        for s, h in previous.items():
            signal.signal(s, h)
        router.close()


if __name__ == '__main__':
    sys.exit(main())
