"""Viewing a formation that runs elsewhere: the markers node and the live view on a domain.

``scripts/view.sh [SCENARIO] [--live] [--port P] [--host H] [--no-markers]`` (``ros2 run
triflex_bringup view``): on ``ROS_DOMAIN_ID`` (which must be set: the domain a run or a
replay printed) it starts the markers node (with the scenario's ``d1``, ``d2`` and the monitor's
``target_angle_deg``, or a formation's ``agents``, ``topology`` and desired shape:
:func:`view_params`) and, with ``--live``, the Foxglove WebSocket server (the topics of
that many agents), then waits for Ctrl-C and stops them.  ``scripts/run.sh --markers`` / ``--live``
start the same nodes inside a run (:mod:`triflex_bringup.run`).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import tempfile
import time
from pathlib import Path
from typing import List, Optional, Sequence

from triflex_bringup.cli import say
from triflex_bringup.inputs import LIVE_PORT, find_scenario, view_params
from triflex_bringup.processes import POLL, Graph, LaunchError

__all__ = ['main']


def _parser() -> argparse.ArgumentParser:
    """Return the command line's parser."""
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
    return p


def _scenario_file(name: str) -> Optional[Path]:
    """Return the scenario file of ``name`` (a run folder or a scenario); None if none (said)."""
    given = Path(name)
    if given.is_dir():
        return given / 'scenario.yaml'
    found = find_scenario(name)
    if found is None:
        say(f'[triflex] error: no scenario {name!r}', err=True)
        return None
    return found[1]


def _roles(args) -> List[str]:
    """Return the nodes to start: ``markers`` unless ``--no-markers``, ``live`` if ``--live``."""
    roles: List[str] = [] if args.no_markers else ['markers']
    if args.live:
        roles.append('live')
    return roles


def _serve(graph: Graph, roles: List[str], args, domain: str, logs: Path,
           interrupted: List[int]) -> int:
    """Start ``roles`` and watch them until interrupted (130) or one dies (1)."""
    for role in roles:
        graph.start(role)
    say(f'[triflex] on ROS_DOMAIN_ID={domain}: ' + ', '.join(roles) + f' (logs {logs})')
    if 'markers' in roles:
        say('[triflex] markers: visualization_msgs/MarkerArray on markers, frame world')
    if 'live' in roles:
        say(f'[triflex] live view: ws://{args.host}:{args.port} (Foxglove: Open connection)')
    say('[triflex] Ctrl-C stops')
    while not interrupted:
        dead = graph.dead()
        if dead:
            say(f'[triflex] error: {dead[0]} exited (status '
                f'{graph.procs[dead[0]].returncode}):\n{graph.tail(dead[0])}', err=True)
            return 1
        time.sleep(POLL)
    return 130


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``scripts/view.sh [SCENARIO] [--live] [--port P] [--host H] [--no-markers]``."""
    args = _parser().parse_args(argv)
    domain = os.environ.get('ROS_DOMAIN_ID', '')
    if not domain.isdigit():
        say('[triflex] error: set ROS_DOMAIN_ID to the domain the run or replay printed',
            err=True)
        return 2
    scenario = _scenario_file(args.scenario)
    if scenario is None:
        return 2
    if not 0 <= args.port <= 65535:
        say(f'[triflex] error: --port takes 0 to 65535, got {args.port}', err=True)
        return 2
    roles = _roles(args)
    if not roles:
        say('[triflex] error: nothing to start (--no-markers without --live)', err=True)
        return 2
    params = view_params(scenario)
    params.setdefault('live', {}).update(port=args.port, host=args.host)
    logs = Path(tempfile.mkdtemp(prefix='triflex-view-'))
    interrupted: List[int] = []
    handlers = {s: signal.signal(s, lambda signum, _frame: interrupted.append(signum))
                for s in (signal.SIGINT, signal.SIGTERM)}
    graph = Graph(scenario, logs, domain_id=int(domain), params=params)
    try:
        return _serve(graph, roles, args, domain, logs, interrupted)
    except LaunchError as exc:
        say(f'[triflex] error: {exc}', err=True)
        return 1
    finally:
        graph.stop()
        for s, h in handlers.items():
            signal.signal(s, h)


if __name__ == '__main__':
    sys.exit(main())
