"""One triflex node in the foreground: ``scripts/node.sh ROLE [SCENARIO] [options]``.

For a formation whose nodes run on several machines (one line on each,
docs/hosts.md): ROLE is ``simulator``, ``agent 1|2|3`` (or ``agent1``..
``agent3``) or ``monitor``.  Before anything starts, the inputs are checked as
``scripts/run.sh`` checks them (:func:`triflex_bringup.run.check_inputs`: the ROS
variables, the scenario file against the nodes' parameter specs, the
monitor's run folder); each problem is one line on stderr, exit status 2.

Then it prints what the node joins (ROS domain, discovery range, static peers,
Fast DDS profile and its transports) and runs the node (the command line of
:func:`triflex_bringup.processes.node_command`) as its child, in a process group of its own,
until the node ends by itself (its status is returned: the monitor ends at
convergence or ``max_time``) or this process gets SIGINT (Ctrl-C) or SIGTERM:
the signal is passed to the node once, SIGKILL follows after
:data:`triflex_bringup.processes.GRACE` seconds, and the exit status is 130.  The node is
also sent SIGTERM if this process dies (``PR_SET_PDEATHSIG``).

The network set-up (``--network``) is chosen by ``scripts/lib/env.sh`` before
this runs (``TRIFLEX_NETWORK``); this module only reports it.  With ``--network secure``
the simulator, the hub, is started behind its gate (:mod:`triflex_bringup.gate`): the gate's
sockets are bound here and the gate started before the node, in a process group of its own,
with its lines in the node's output; it is stopped (SIGTERM, then SIGKILL) once the node has
ended, and a gate that ends first stops the node (exit status 1).
"""

from __future__ import annotations

import atexit
import ctypes
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import List, Optional, Sequence, Tuple

from triflex_bringup.cli import Parser, say
from triflex_bringup import certs, gate, paths, processes, run
from triflex_core.csvlog import LINK_LOST

__all__ = ['CLOCKS', 'NETWORKS', 'INTERRUPTED', 'REJOIN_AFTER', 'JOIN_WITHIN', 'role_name',
           'transports', 'joined', 'run_node', 'option_problem', 'node_environment', 'main']

#: The clocks an agent or the monitor can run on (``--clock``).
CLOCKS = ('sim', 'wall')
#: The network set-ups of scripts/lib/env.sh (``--network``, ``TRIFLEX_NETWORK``).
NETWORKS = ('local', 'lan', 'peers', 'secure')
#: Exit status after SIGINT or SIGTERM (128 + SIGINT, as ``scripts/run.sh``).
INTERRUPTED = 130
#: Wall seconds without a measurement after which a secure agent leaves and is started
#: again (its ``rejoin_after``): five times its watchdog's default.
REJOIN_AFTER = 5.0
#: Wall seconds without any measurement since its start after which a secure agent leaves and
#: is started again (its ``join_within``): a connection that came up and carried nothing.
JOIN_WITHIN = 30.0
_PR_SET_PDEATHSIG = 1


def role_name(role: str, index: Optional[str] = None) -> str:
    """Return the node's role from ``ROLE [INDEX]``.

    ``agent 2`` and ``agent2`` are ``agent2``; ``relay 2`` (agent 2's commands to a base that
    takes a ``Twist``) is ``relay2``.

    Raises
    ------
    ValueError
        If it names no node of a formation (agents and relays are numbered from 1: that the
        scenario has that agent is checked with it, :func:`size_problem`).
    """
    if role in ('agent', 'relay') and index is not None:
        role = f'{role}{index}'
    elif index is not None:
        raise ValueError(f'only an agent or a relay takes a number, got {role} {index}')
    numbered = role[:5] in ('agent', 'relay') and role[5:].isascii() and role[5:].isdigit() \
        and role[5:] == str(int(role[5:])) and int(role[5:]) >= 1
    if role not in ('simulator', 'monitor') and not numbered:
        raise ValueError(f"no role '{role}': roles are simulator, agent K (or agentK), "
                         'monitor, relay K, K an agent of the scenario (1, 2, ...)')
    return role


def size_problem(role: str, yaml) -> Optional[str]:
    """Why the scenario at ``yaml`` has no ``role`` (an agent beyond its size), or None."""
    if role[:5] not in ('agent', 'relay'):
        return None
    n = processes.formation_size(yaml)
    if int(role[5:]) > n:
        return (f'{role}: the scenario has {n} agents (agent 1 .. {n}); '
                f'its agents parameter sets how many')
    return None


def transports(profile: str) -> str:
    """Describe the transports a Fast DDS XML profile declares, as one phrase.

    The phrase is like 'UDPv4, no shared memory'; the RMW's defaults when no profile is
    given.
    """
    if not profile:
        return "Fast DDS's defaults (shared memory and UDPv4)"
    try:
        text = Path(profile).read_text(encoding='utf-8')
    except OSError as exc:
        return f'(profile unreadable: {exc.strerror})'
    kinds = sorted(set(re.findall(r'<type>\s*(\w+)\s*</type>', text)))
    builtin = not re.search(r'<useBuiltinTransports>\s*false', text)
    where = re.findall(r'<interfaceWhiteList>(.*?)</interfaceWhiteList>', text, re.S)
    addrs = sorted(set(a for w in where for a in re.findall(r'<address>\s*([^<\s]+)', w)))
    phrase = ', '.join(kinds) or 'none of its own'
    if builtin:
        phrase += ' and the built-in ones'
    if 'SHM' not in kinds and not builtin:
        phrase += ', no shared memory'
    if addrs:
        phrase += ' (UDP bound to ' + ', '.join(addrs) + ')'
    return phrase


def joined(role: str, env=None) -> List[str]:
    """Return the lines saying what the node ``role`` joins.

    They are read from ``env`` (default: this process's environment).
    """
    env = os.environ if env is None else env
    profile = env.get('FASTRTPS_DEFAULT_PROFILES_FILE', '')
    shown = profile
    root = env.get('TRIFLEX_ROOT')
    try:        # shown relative to the checkout where the triflex scripts set things up
        shown = str(Path(profile).resolve().relative_to(root)) if profile and root else profile
    except ValueError:
        pass
    return [
        f"[triflex] {role}: network {env.get('TRIFLEX_NETWORK') or 'local'}, ROS_DOMAIN_ID="
        f"{env.get('ROS_DOMAIN_ID', '')}, ROS_AUTOMATIC_DISCOVERY_RANGE="
        f"{env.get('ROS_AUTOMATIC_DISCOVERY_RANGE', '') or '(unset)'}",
        f"[triflex] {role}: ROS_STATIC_PEERS={env.get('ROS_STATIC_PEERS', '') or '(none)'}",
        f"[triflex] {role}: transports {transports(profile)}; profile "
        f"{shown or '(none)'}; RMW {env.get('RMW_IMPLEMENTATION', '') or '(default)'}",
    ]


def _die_with_parent() -> None:          # in the child, before exec
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


def run_node(role: str, scenario: str = 'fig4_triangle', out=None, remaps=(),
             clock: str = 'sim', allow_unstable: bool = False,
             start_timeout: float = 0.0) -> int:
    """Check the inputs, say what ``role`` joins and run it in the foreground.

    Return the exit status (see the module's text: the node's own, 2 refused, 130
    interrupted).  ``remaps`` are ROS remapping rules ``FROM:=TO`` given to the node
    (``--remap agent2/cmd_vel:=/cmd_vel`` drives a robot base: docs/robots.md).
    ``clock`` is the clock of an agent or the monitor: ``sim`` (the simulator's
    ``/clock``) or ``wall`` (real robots, whose drivers stamp in wall time:
    docs/deployment.md).  ``allow_unstable``: start it even if the stability check finds
    the scenario's desired shape not locally exponentially stable.  ``start_timeout``
    (wall s, 0: none): the simulator's or the monitor's start limit (their
    ``start_timeout``): when it passes before the run starts, the node says who or what it
    still waits for and ends with exit status 4.
    """
    problem = option_problem(role, out, remaps, clock, start_timeout)
    if problem:
        say(f'[triflex] error: {problem}', err=True)
        return 2
    checked = run.check_inputs(scenario, 1.0, out, allow_unstable)
    if isinstance(checked, int):
        return checked
    name, yaml = checked
    problem = size_problem(role, yaml)
    if problem:
        say(f'[triflex] error: {problem}', err=True)
        return 2
    made = node_environment(role)
    if made is None:
        return 2
    env, secure, hub_gate = made
    run_dir = None
    if role == 'monitor':
        run_dir = run.claim_run_folder(name, yaml, out)
        if run_dir is None:
            return 2
        env.setdefault('ROS_LOG_DIR', str(run_dir / 'ros_log'))
        yaml = run_dir / 'scenario.yaml'
    argv = processes.node_command(role, yaml, run_dir, sim_time=clock == 'sim')
    for rule in remaps:
        argv += ['-r', rule]
    if start_timeout:
        argv += ['-p', f'start_timeout:={start_timeout:g}']
    if secure and paths.kind(role) == 'agent':
        # A secure member whose connection drops is taken back only as a new process (Fast
        # DDS 2.14.5, docs/security.md): it leaves after REJOIN_AFTER s without a
        # measurement (JOIN_WITHIN s if it never had one), and _foreground starts it again.
        argv += ['-p', f'rejoin_after:={REJOIN_AFTER:g}', '-p', f'join_within:={JOIN_WITHIN:g}']
    if hub_gate is not None:
        # the gate's refusals by role, in the simulator's diagnostics and the summary
        argv += ['-p', f"gate_report:={hub_gate['report']}"]
    _announce(role, name, yaml, env, secure, clock, run_dir)
    return _foreground(role, argv, env, hub_gate)


def option_problem(role: str, out, remaps: Sequence[str], clock: str,
                   start_timeout: float = 0.0) -> Optional[str]:
    """Why the options of ``role`` cannot go together (one line), or None."""
    if start_timeout and paths.kind(role) not in ('simulator', 'monitor'):
        return (f'--start-timeout is for the simulator or the monitor (they wait for the '
                f'formation to start); {role} waits for no start')
    bad = [r for r in remaps if ':=' not in r or r.startswith(':=') or r.endswith(':=')]
    if bad:
        return f'--remap takes FROM:=TO (a ROS remapping), got {bad[0]!r}'
    if clock not in CLOCKS:
        return f"--clock takes {' or '.join(CLOCKS)}, got {clock!r}"
    if clock != 'sim' and paths.kind(role) not in processes.SIM_TIME_KINDS:
        return (f'--clock is for an agent or the monitor; {role} runs on wall and steady time '
                'whatever it is given')
    if out is not None and role != 'monitor':
        return f"--out is the monitor's folder; {role} writes no run"
    return None


def node_environment(role: str) -> Optional[Tuple[dict, List[str], Optional[dict]]]:
    """Return the environment of the node ``role``, the lines on its secure set-up, its gate.

    The environment is this process's, on ``ROS_DOMAIN_ID`` (ROS's own default 0 if unset),
    with the secure set-up of ``role`` when the network is ``secure`` (its Fast DDS profile
    written to a folder removed at exit); the lines say what that secure set-up joins; the
    gate is what a secure hub's gate is started with (:func:`triflex_bringup.certs.secure_env`,
    key ``'gate'``), None for any other node.  Return None (and each problem on stderr) when
    the secure set-up is refused.
    """
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = env.get('ROS_DOMAIN_ID') or '0'
    if env.get('TRIFLEX_NETWORK') != 'secure':     # mutual TLS only (docs/security.md)
        return env, [], None
    changes, lines, problems = certs.secure_env(role, env)
    for line in problems:
        say(f'[triflex] error: {line}', err=True)
    if problems:
        return None
    folder = tempfile.mkdtemp(prefix='triflex-secure-')
    atexit.register(shutil.rmtree, folder, True)
    profile = Path(folder) / f'fastdds_secure_{role}.xml'
    profile.write_text(changes.pop('profile_xml'), encoding='utf-8')
    hub_gate = changes.pop('gate', None)
    if hub_gate is not None:
        hub_gate['report'] = str(Path(folder) / 'gate_report.json')
    env.update(changes, FASTRTPS_DEFAULT_PROFILES_FILE=str(profile))
    return env, lines, hub_gate


def _announce(role: str, name: str, yaml: Path, env: dict, secure: Sequence[str], clock: str,
              run_dir: Optional[Path]) -> None:
    """Say what the node joins: scenario, network (and ``secure``'s lines), clock, run folder."""
    say(f'[triflex] {role}: scenario {name} ({yaml})')
    for line in joined(role, env) + list(secure):
        say(line)
    if paths.kind(role) in processes.SIM_TIME_KINDS:
        say(f'[triflex] {role}: clock ' + ("the simulator's /clock (use_sim_time)"
                                           if clock == 'sim' else
                                           "this machine's wall clock (no simulator)"))
    if run_dir is not None:
        say(f'[triflex] {role}: run folder {run_dir}')


def _foreground(role: str, argv: Sequence[str], env: dict,
                hub_gate: Optional[dict] = None) -> int:
    """Run ``argv`` as the child until it ends, after the hub's gate if ``hub_gate``.

    A child that ends with :data:`~triflex_core.csvlog.LINK_LOST` (an agent whose link to
    the simulator is gone: ``rejoin_after``) is started again, as a new process.

    SIGINT or SIGTERM is passed on to it once (SIGKILL after the grace period); a gate that
    ends before the node stops the node too.  The gate is stopped once the node has ended.
    Return the node's exit status, 130 when interrupted, 2 when the gate cannot start, 1
    when it ended first.
    """
    got: List[int] = []
    handlers = {s: signal.signal(s, lambda signum, _frame: got.append(signum))
                for s in (signal.SIGINT, signal.SIGTERM)}
    gate_proc = None
    try:
        if hub_gate is not None:
            gate_proc = _start_gate(hub_gate, env)
            if gate_proc is None:
                return 2
        while True:
            try:
                child = subprocess.Popen(argv, env=env, stdin=subprocess.DEVNULL,
                                         process_group=0, preexec_fn=_die_with_parent)
            except OSError as exc:
                say(f'[triflex] error: cannot start {role}: {exc} (is ros_ws built?)',
                    err=True)
                return 1
            status, gate_ended = _watch(child, got, gate_proc)
            if status != LINK_LOST or got or gate_ended:
                break
            say(f'[triflex] {role}: its link to the simulator is gone (no measurement for '
                f'{REJOIN_AFTER:g} s; its log says so): starting it again as a new process')
    finally:
        _stop_gate(gate_proc)
        for s, h in handlers.items():
            signal.signal(s, h)
    if got:
        say(f"[triflex] {role}: stopped ({signal.Signals(got[0]).name}; the node's "
            f'status {status})', err=True)
        return INTERRUPTED
    if gate_ended:
        say(f"[triflex] error: {role}: its gate ended (status {gate_proc.returncode}), so "
            f"the node was stopped (the node's status {status})", err=True)
        return 1
    return status if status >= 0 else 128 - status


def _watch(child: subprocess.Popen, got: List[int],
           gate_proc: Optional[subprocess.Popen]) -> Tuple[int, bool]:
    """Wait for ``child`` to end; return its status and whether the gate ended first.

    It is passed the first signal of ``got`` (or SIGTERM when ``gate_proc`` ends first),
    SIGKILL after the grace period.
    """
    sent = gate_ended = False
    deadline = None
    while child.poll() is None:
        if not sent and not gate_ended and gate_proc is not None \
                and gate_proc.poll() is not None:
            gate_ended = True
        if (got or gate_ended) and not sent:
            child.send_signal(got[0] if got else signal.SIGTERM)    # the node's own group
            sent, deadline = True, time.monotonic() + processes.GRACE
        if deadline is not None and time.monotonic() >= deadline:
            child.kill()
        try:
            child.wait(timeout=processes.POLL)
        except subprocess.TimeoutExpired:
            pass
    return child.returncode, gate_ended


def _start_gate(hub_gate: dict, env: dict) -> Optional[subprocess.Popen]:
    """Start the hub's gate (:mod:`triflex_bringup.gate`) on sockets bound here.

    They are bound before the node starts, so no member that connects early is refused.
    Return the process, or None (the reason on stderr) if a socket cannot be bound.
    """
    try:
        socks = gate.bound_sockets(hub_gate['addresses'], hub_gate['port'])
    except (OSError, ValueError) as exc:
        say(f'[triflex] error: {exc}', err=True)
        return None
    try:
        argv = [sys.executable, '-m', 'triflex_bringup.gate', '--certs', hub_gate['certs'],
                '--port', str(hub_gate['port']), '--report', hub_gate['report'],
                '--roles', env.get('TRIFLEX_ROLES', 'on')]
        for sock in socks:
            argv += ['--fd', str(sock.fileno())]
        return subprocess.Popen(argv, env=env, stdin=subprocess.DEVNULL, process_group=0,
                                pass_fds=[sock.fileno() for sock in socks],
                                preexec_fn=_die_with_parent)
    except OSError as exc:
        say(f'[triflex] error: cannot start the gate: {exc}', err=True)
        return None
    finally:
        for sock in socks:
            sock.close()


def _stop_gate(gate_proc: Optional[subprocess.Popen]) -> None:
    """Stop the gate (SIGTERM, SIGKILL after the grace period), if it runs."""
    if gate_proc is not None:
        processes.stop_processes([gate_proc])


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``ros2 run triflex_bringup node ROLE [INDEX] [SCENARIO] [--out DIR]`` (see the module)."""
    parser = Parser(prog='scripts/node.sh', description='Run one triflex node.')
    parser.add_argument('role', help='simulator, agent (then its number), agentK, monitor or '
                        'relay')
    parser.add_argument('rest', nargs='*', metavar='[INDEX] [SCENARIO]',
                        help='the agent number (after "agent" or "relay"), then the scenario')
    parser.add_argument('--out', help="the monitor's run folder (new or empty)")
    parser.add_argument('--remap', action='append', default=[], metavar='FROM:=TO',
                        help='a ROS remapping for the node, e.g. agent2/cmd_vel:=/cmd_vel '
                             '(repeatable; docs/robots.md)')
    parser.add_argument('--clock', default='sim',
                        help="an agent's or the monitor's clock: sim (the simulator's /clock, "
                             "the default) or wall (real robots: docs/deployment.md)")
    parser.add_argument('--network', choices=NETWORKS,
                        help='set by scripts/node.sh before the environment (shown here only)')
    parser.add_argument('--peers', help='set by scripts/node.sh (ROS_STATIC_PEERS)')
    parser.add_argument('--domain', help='set by scripts/node.sh (ROS_DOMAIN_ID)')
    parser.add_argument('--certs', help='set by scripts/node.sh (TRIFLEX_CERTS)')
    parser.add_argument('--hub', help='set by scripts/node.sh (TRIFLEX_HUB)')
    parser.add_argument('--listen', help='set by scripts/node.sh (TRIFLEX_LISTEN)')
    parser.add_argument('--allow-unstable', action='store_true',
                        help='run a desired shape that is not locally exponentially stable')
    parser.add_argument('--start-timeout', type=run.positive_seconds, default=0.0, metavar='S',
                        help='simulator or monitor: wall seconds the start may take; then it '
                             'says who is missing and exits with status 4 (default: no limit)')
    args = parser.parse_intermixed_args(argv)
    rest = list(args.rest)
    index = rest.pop(0) if args.role in ('agent', 'relay') and rest else None
    if len(rest) > 1:
        parser.error(f'unexpected arguments: {" ".join(rest[1:])}')
    try:
        role = role_name(args.role, index)
    except ValueError as exc:
        parser.error(str(exc))
    return run_node(role, rest[0] if rest else 'fig4_triangle', args.out, args.remap,
                    args.clock, args.allow_unstable, args.start_timeout)


if __name__ == '__main__':
    sys.exit(main())
