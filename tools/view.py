"""Viewing a formation that runs elsewhere: the markers node and the live view on a domain.

``scripts/view.sh`` execs ``python tools/view.py [SCENARIO] [--live] [--port P]
[--host H] [--no-markers]``: on ``ROS_DOMAIN_ID`` (which must be set: the domain a run or a replay
printed) it starts the markers node (with the scenario's ``d1``, ``d2`` and the monitor's
``target_angle_deg``, :func:`view_params`) and, with ``--live``, the Foxglove WebSocket
server, then waits for Ctrl-C and stops them.  ``scripts/run.sh --markers`` / ``--live``
start the same nodes inside a run (``tools/run.py``).

Run as a script it imports ``tools`` from the repository root, whatever the working
directory.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import tempfile
import time
from pathlib import Path
from typing import Dict, List, Optional, Sequence

if __name__ == '__main__' and not __package__:
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from tools.launch import POLL, Graph, LaunchError  # noqa: E402

__all__ = ['VIEW_ROLES', 'view_params', 'main']

#: The viewing nodes, in start order.
VIEW_ROLES = ('markers', 'live')


def view_params(scenario) -> Dict[str, Dict[str, object]]:
    """``{'markers': {...}}``: the d1, d2 and target angle of a scenario file for the
    markers node (the monitor's values; ``target_angle_deg`` left out when NaN), as
    :class:`tools.launch.Graph` takes them; empty if the file cannot be read."""
    from triflex_sim.scenario import node_parameters
    try:
        monitor = node_parameters(str(scenario), 'monitor')
    except (OSError, ValueError, TypeError):
        return {}
    values = {k: float(monitor[k]) for k in ('d1', 'd2', 'target_angle_deg')
              if isinstance(monitor.get(k), (int, float)) and not isinstance(monitor[k], bool)
              and math.isfinite(monitor[k])}
    return {'markers': values} if values else {}


def _say(text: str, err: bool = False) -> None:
    print(text, file=sys.stderr if err else sys.stdout, flush=True)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``python tools/view.py [SCENARIO] [--live] [--port P] [--host H] [--no-markers]``."""
    from tools.run import LIVE_PORT, find_scenario
    p = argparse.ArgumentParser(prog='scripts/view.sh', description=(
        'Markers (and the Foxglove live view) for a run or replay on ROS_DOMAIN_ID.'))
    p.add_argument('scenario', nargs='?', default='fig4_triangle',
                   help="the run's scenario: a name, a file, or the run folder "
                   '(its scenario.yaml); gives d1, d2 and the target angle')
    p.add_argument('--live', action='store_true',
                   help='serve a Foxglove WebSocket (ws://127.0.0.1:PORT) as well')
    p.add_argument('--port', type=int, default=LIVE_PORT,
                   help=f'port of the live view ({LIVE_PORT})')
    p.add_argument('--host', default='127.0.0.1', help='address the live view listens on '
                   '(127.0.0.1; 0.0.0.0 for other machines)')
    p.add_argument('--no-markers', action='store_true', help='no markers node')
    args = p.parse_args(argv)
    domain = os.environ.get('ROS_DOMAIN_ID', '')
    if not domain.isdigit():
        _say('[triflex] error: set ROS_DOMAIN_ID to the domain the run or replay printed',
             err=True)
        return 2
    given = Path(args.scenario)
    scenario = given / 'scenario.yaml' if given.is_dir() else None
    if scenario is None:
        found = find_scenario(args.scenario)
        if found is None:
            _say(f'[triflex] error: no scenario {args.scenario!r}', err=True)
            return 2
        scenario = found[1]
    if not 0 <= args.port <= 65535:
        _say(f'[triflex] error: --port takes 0 to 65535, got {args.port}', err=True)
        return 2
    roles: List[str] = [] if args.no_markers else ['markers']
    if args.live:
        roles.append('live')
    if not roles:
        _say('[triflex] error: nothing to start (--no-markers without --live)', err=True)
        return 2
    params = view_params(scenario)
    params['live'] = {'port': args.port, 'host': args.host}
    logs = Path(tempfile.mkdtemp(prefix='triflex-view-'))
    interrupted: List[int] = []
    handlers = {s: signal.signal(s, lambda signum, _frame: interrupted.append(signum))
                for s in (signal.SIGINT, signal.SIGTERM)}
    graph = Graph(scenario, logs, domain_id=int(domain), params=params)
    try:
        for role in roles:
            graph.start(role)
        _say(f'[triflex] on ROS_DOMAIN_ID={domain}: ' + ', '.join(roles) + f' (logs {logs})')
        if 'markers' in roles:
            _say('[triflex] markers: visualization_msgs/MarkerArray on markers, frame world')
        if 'live' in roles:
            _say(f'[triflex] live view: ws://{args.host}:{args.port} (Foxglove: Open connection)')
        _say('[triflex] Ctrl-C stops')
        while not interrupted:
            dead = graph.dead()
            if dead:
                _say(f'[triflex] error: {dead[0]} exited (status '
                     f'{graph.procs[dead[0]].returncode}):\n{graph.tail(dead[0])}', err=True)
                return 1
            time.sleep(POLL)
        return 130
    except LaunchError as exc:
        _say(f'[triflex] error: {exc}', err=True)
        return 1
    finally:
        graph.stop()
        for s, h in handlers.items():
            signal.signal(s, h)


if __name__ == '__main__':
    sys.exit(main())
