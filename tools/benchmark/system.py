"""The full system: simulator, three agents and monitor, in one process or as five.

* :func:`lockstep_one_process`: ``formations`` complete formations in this process (each in its
  own namespace, one executor), driven to the monitor's end;
* :func:`lockstep_processes`, :func:`free_running`, :func:`memory`: the five nodes as processes
  of their own (:class:`triflex_bringup.processes.Graph`, as ``scripts/run.sh`` starts them)
  on a copy of Fig. 4's scenario that runs a fixed number of steps (:func:`bench_scenario`).
"""

from __future__ import annotations

import json
import os
import subprocess
import tempfile
import time
from typing import Dict

import yaml

from tools.paths import ROOT, SCENARIOS

__all__ = ['bench_scenario', 'lockstep_one_process', 'lockstep_processes', 'free_running',
           'memory', 'run_summary']

#: The scenario every system measurement runs.
FIG4 = SCENARIOS / 'fig4_triangle.yaml'
#: Wall seconds between two looks at the processes of a run.
POLL = 0.2


def _section(doc: Dict, node: str) -> Dict:
    """The ``ros__parameters`` of ``/**/<node>`` in a parameter file's dict (created if absent)."""
    return doc.setdefault(f'/**/{node}', {}).setdefault('ros__parameters', {})


def _run_length(doc: Dict, steps: int) -> float:
    """Simulated seconds of ``steps`` steps, just short of the last step's time (s)."""
    return steps * float(_section(doc, 'simulator').get('dt', 0.01)) - 1e-9


def bench_scenario(tmp: str, steps: int, mode: str = 'lockstep', rate: float = 100.0,
                   stats: bool = True) -> str:
    """A copy of Fig. 4's scenario in ``tmp`` that the monitor ends after ``steps`` steps.

    Parameters
    ----------
    tmp : str
        Folder for the copy (and the simulator's step timing).
    steps : int
        Steps to run.
    mode : str
        The simulator's ``mode``, ``lockstep`` or ``free``.
    rate : float
        The simulator's ``rate_hz`` in free-running mode, Hz (not set in lockstep).
    stats : bool
        Have the simulator write its step timing to ``<tmp>/stats_<mode>_<rate>.json``.

    Returns
    -------
    str
        The copy's path.
    """
    with open(FIG4, encoding='utf-8') as fh:
        doc = yaml.safe_load(fh)
    sim = _section(doc, 'simulator')
    sim['mode'] = mode
    if mode == 'free':              # read only in free mode: the scenario check refuses it else
        sim['rate_hz'] = float(rate)
    if stats:
        sim['stats_file'] = os.path.join(tmp, f'stats_{mode}_{rate:g}.json')
    _section(doc, 'monitor').update(max_time=_run_length(doc, steps), hold_time=1.0e6,
                                    log_period=0.0)
    path = os.path.join(tmp, f'bench_{mode}_{rate:g}.yaml')
    with open(path, 'w', encoding='utf-8') as fh:
        yaml.safe_dump(doc, fh, sort_keys=False)
    return path


def lockstep_one_process(steps: int, formations: int = 1, kind: str = 'events',
                         scenario: str = str(FIG4), profiler=None) -> Dict:
    """Steps per second of ``formations`` complete formations in one process.

    Each formation runs in its own namespace (``/f0``, ``/f1``... when there are several), all
    on one executor; ``steps`` and the cost per step count the steps of every formation, so
    they are per formation-step.

    Parameters
    ----------
    steps : int
        Steps of each formation (the monitor ends it).
    formations : int
        Formations in the graph.
    kind : str
        Executor, ``single`` or ``events``.
    scenario : str
        The parameter file (an older revision's, in a before/after run).
    profiler : cProfile.Profile, optional
        Enabled for the stepping alone (not the set-up and discovery).

    Returns
    -------
    dict
        ``formations``, ``executor``, ``steps``, ``wall_s`` (s), ``steps_per_s`` (1/s),
        ``us_per_step`` (us).
    """
    import rclpy
    from rclpy.context import Context

    from triflex_ros.domain import free_domain_id
    from triflex_ros.runner import make_executor
    with open(scenario, encoding='utf-8') as fh:
        max_time = _run_length(yaml.safe_load(fh), steps)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=free_domain_id())
    nodes = []
    try:
        ex = make_executor(ctx, kind)
        sims, mons = _formations(ctx, scenario, formations, max_time, nodes)
        nodes += sims + mons
        for n in nodes:
            ex.add_node(n)
        wall, total = _drive_to_end(ex, sims, mons, profiler)
        ex.shutdown(timeout_sec=1.0)
        return {'formations': formations, 'executor': kind, 'steps': total, 'wall_s': wall,
                'steps_per_s': total / wall, 'us_per_step': wall / total * 1e6}
    finally:
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)


def _formations(ctx, scenario: str, formations: int, max_time: float, agents: list):
    """Create the nodes of ``formations`` formations on ``ctx``, from the parameter file.

    The agents are appended to ``agents`` as they are made; returns the simulators and the
    monitors (ended at ``max_time``, simulated s).
    """
    from rclpy.parameter import Parameter

    from triflex_agents.agent_node import AgentNode
    from triflex_sim.nodes.monitor_node import MonitorNode
    from triflex_sim.nodes.sim_node import SimulatorNode
    sims, mons = [], []
    for f in range(formations):
        kw = dict(context=ctx, namespace=f'/f{f}' if formations > 1 else '',
                  cli_args=['--ros-args', '--params-file', scenario, '--log-level', 'warn'])
        sims.append(SimulatorNode(parameter_overrides=[
            Parameter('publish_clock', value=(f == 0))], **kw))
        for i in (1, 2, 3):
            # node names as scripts/run.sh gives them (interface.agent_name; spelt out
            # here so that revisions before triflex_ros.interface run too)
            agents.append(AgentNode(f'agent{i}', parameter_overrides=[
                Parameter('agent_id', value=i), Parameter('use_sim_time', value=True)], **kw))
        mons.append(MonitorNode(parameter_overrides=[
            Parameter('max_time', value=max_time), Parameter('hold_time', value=1e6),
            Parameter('log_period', value=0.0), Parameter('use_sim_time', value=True)],
            **kw))
    return sims, mons


def _drive_to_end(ex, sims, mons, profiler=None):
    """Spin ``ex`` from the simulators' start until every monitor is done.

    Returns the wall time of the stepping (s) and the steps the simulators made in it.
    ``profiler`` (a ``cProfile.Profile``) is enabled for the stepping.
    """
    while not all(s.started for s in sims):
        ex.spin_once(timeout_sec=0.05)
    if profiler is not None:
        profiler.enable()
    t0 = time.perf_counter()
    s0 = sum(s.step for s in sims)
    pending = [m.done for m in mons]
    while pending:                          # the driver loop costs one call a callback
        ex.spin_once(timeout_sec=0.5)
        if pending[0].done():
            pending = [f for f in pending if not f.done()]
    wall = time.perf_counter() - t0
    if profiler is not None:
        profiler.disable()
    total = sum(s.step for s in sims) - s0
    return wall, total


def _graph(params_file: str, tmp: str):
    """The five nodes' processes on a free domain, logging in ``tmp``, output in ``tmp/run``."""
    from triflex_bringup.processes import Graph
    return Graph(params_file, tmp, out=os.path.join(tmp, 'run'))


def _check_alive(graph) -> None:
    """Raise if a node other than the monitor exited by itself (its log tail in the message)."""
    died = [r for r in graph.dead() if r != 'monitor']
    if died:
        raise RuntimeError('; '.join(f'{r} exited early (status {graph.procs[r].returncode}):\n'
                                     f'{graph.tail(r)}' for r in died))


def run_summary(graph, deadline: float, sample=None) -> Dict:
    """Wait for the monitor to end the run (by ``deadline``, monotonic s); its summary.

    ``sample()`` is called at every look at the processes, if given.
    """
    monitor = graph.procs['monitor']
    while monitor.poll() is None:
        _check_alive(graph)
        if time.monotonic() > deadline:
            raise TimeoutError('the monitor did not end the run in time:\n'
                               + graph.tail('monitor'))
        if sample is not None:
            sample()
        time.sleep(POLL)
    summary = graph.summary()
    if summary is None:
        raise RuntimeError(f'the monitor wrote no summary:\n{graph.tail("monitor")}')
    return summary


def lockstep_processes(steps: int, recorder: bool = False) -> Dict:
    """Steps per second of a lockstep run of the five nodes as processes.

    With ``recorder`` the recorder runs too, started as ``scripts/run.sh`` starts it (first,
    matched before the monitor starts), and the result has ``bag``: its messages, bytes and
    the steps missing inside its topics (:func:`triflex_sim.io.bag.holes`).

    Returns
    -------
    dict
        ``steps``, ``wall_s`` (s, the monitor's), ``steps_per_s`` (1/s), ``us_per_step`` (us).
    """
    from triflex_bringup.processes import ROLES
    from triflex_bringup.run import wait_for_recorder
    bag_info = None
    with tempfile.TemporaryDirectory(prefix='triflex-bench-') as tmp:
        graph = _graph(bench_scenario(tmp, steps), tmp)
        try:
            if recorder:
                graph.start('recorder')
                graph.wait_for_discovery(60.0, roles=['recorder'])
                for role in ROLES:
                    if role == 'monitor':
                        wait_for_recorder(graph, 60.0)
                    # as scripts/run.sh starts it: reading ground truth (so letting the
                    # simulator step) once its metrics writer has matched the recorder too
                    graph.start(role, {'wait_for_recorder': True} if role == 'monitor' else None)
            else:
                graph.start_all()
            s = run_summary(graph, time.monotonic() + steps / 50.0 + 120)
        finally:
            graph.stop()
        if recorder:
            from triflex_sim.io.bag import bag_info as info, holes
            path = os.path.join(tmp, 'run', 'bag')
            i = info(path)
            bag_info = {'messages': i['messages'], 'bytes': i['bytes'],
                        'holes': {t: n for t, n in holes(path).items() if n}}
    out = {'steps': s['samples'], 'wall_s': s['wall_s'],
           'steps_per_s': s['samples'] / s['wall_s'],
           'us_per_step': s['wall_s'] / s['samples'] * 1e6}
    if bag_info is not None:
        out['bag'] = bag_info
    return out


def _log_time(path: str, text: str) -> float:
    """Wall time (s since the epoch) of the first line of a node's log holding ``text``."""
    with open(path, encoding='utf-8', errors='replace') as fh:
        for line in fh:
            if text in line and line.startswith('['):
                return float(line.split('[', 2)[2].split(']', 1)[0])
    raise RuntimeError(f'no line with {text!r} in {path}')


def run_phases(bag: bool, scenario: str = 'fig4_triangle') -> Dict:
    """One ``scripts/run.sh SCENARIO`` as a user runs it, with its bag or ``--no-bag``.

    Cut into phases by the nodes' log timestamps (wall clock): start, from the command to
    the simulator's ``all agents connected`` (its first step); stepping, to the monitor's
    ``summary``; end, to the command's exit (nodes stopped, the bag closed and checked, the
    picture drawn).

    Returns
    -------
    dict
        ``start_s``, ``stepping_s``, ``end_s``, ``total_s`` (s) and ``samples``.
    """
    with tempfile.TemporaryDirectory(prefix='triflex-bench-') as tmp:
        out = os.path.join(tmp, 'run')
        env = dict(os.environ)
        env.pop('ROS_DOMAIN_ID', None)          # the script picks a free one
        cmd = [str(ROOT / 'scripts' / 'run.sh'), scenario, '--out', out] + \
            ([] if bag else ['--no-bag'])
        t0 = time.time()
        proc = subprocess.run(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              text=True, timeout=900)
        t3 = time.time()
        if proc.returncode != 0:
            raise RuntimeError(f'{" ".join(cmd)} exited with {proc.returncode}:\n'
                               f'{proc.stdout[-3000:]}')
        t1 = _log_time(os.path.join(out, 'simulator.log'), 'all agents connected')
        t2 = _log_time(os.path.join(out, 'monitor.log'), 'summary:')
        with open(os.path.join(out, 'summary.json'), encoding='utf-8') as fh:
            samples = json.load(fh)['samples']
    return {'start_s': t1 - t0, 'stepping_s': t2 - t1, 'end_s': t3 - t2, 'total_s': t3 - t0,
            'samples': samples}


def free_running(rate: float, seconds: float) -> Dict:
    """The five processes free-running at ``rate`` Hz for ``seconds`` of simulated time.

    Returns
    -------
    dict
        The simulator's step timing (achieved ``rate_hz``, ``period_ms``, ``jitter_ms``,
        ``command_age_ms`` percentiles) and ``requested_hz``.
    """
    with tempfile.TemporaryDirectory(prefix='triflex-bench-') as tmp:
        graph = _graph(bench_scenario(tmp, int(rate * seconds), mode='free', rate=rate), tmp)
        try:
            graph.start_all()
            run_summary(graph, time.monotonic() + seconds * 3 + 120)
        finally:
            graph.stop()
        with open(os.path.join(tmp, f'stats_free_{rate:g}.json'), encoding='utf-8') as fh:
            return dict(json.load(fh), requested_hz=rate)


def memory(steps: int, samples: int = 10) -> Dict:
    """Resident memory of each node process through a long lockstep run.

    The run keeps no timing records, so nothing is kept per step by design.  The monitor's CSV
    grows by about the same number of bytes a row: its size says how far the run is.  The
    first sample is taken once 2 % is done (imports and discovery over), then one every
    ``1/samples`` of the run.

    Returns
    -------
    dict
        ``steps`` and ``trace``: per sample, ``rows`` (steps done) and ``rss_kib``
        (``{name: {'rss': KiB, 'hwm': KiB}}``).
    """
    with tempfile.TemporaryDirectory(prefix='triflex-bench-') as tmp:
        graph = _graph(bench_scenario(tmp, steps, stats=False), tmp)
        csv_path = os.path.join(graph.out, 'metrics.csv')
        trace = []
        row_bytes = []

        def sample():
            size = os.path.getsize(csv_path) if os.path.exists(csv_path) else 0
            if not row_bytes and size > 64 * 1024:
                with open(csv_path, encoding='utf-8') as fh:
                    lines = fh.read(64 * 1024).splitlines()[1:-1]
                row_bytes.append(sum(len(x) + 1 for x in lines) / len(lines))
            done = size / row_bytes[0] if row_bytes else 0.0
            if ((not trace and done > 0.02 * steps)
                    or (trace and done > len(trace) * steps / samples)):
                trace.append({'rows': int(done), 'rss_kib': graph.rss_kib()})
        try:
            graph.start_all()
            s = run_summary(graph, time.monotonic() + steps / 50.0 + 300, sample)
        finally:
            graph.stop()
    return {'steps': s['samples'], 'trace': trace}
