"""Check scenario files before running them: ``scripts/check.sh FILE...``.

``ros2 run triflex_bringup check FILE...`` is the same command.

Each file (a ROS 2 parameter file, or the name of a shipped scenario) is read
as rcl reads it and checked against the parameter specs the nodes declare
(:func:`triflex_core.validate.validate`): one line per problem,
``<file>:<line>: <node>: <message>``, on stderr; ``<file>: ok`` on stdout for
a good one.  Exit status 0 when every file is good, 2 otherwise (the status
``scripts/run.sh`` exits with when it refuses a scenario).

``--by-hand`` leaves out the rules of a ``scripts/run.sh`` run (for nodes
started by hand, say one per robot: see docs/hosts.md).  The rules themselves are
ROS-free (:mod:`triflex_core.validate`).
"""

from __future__ import annotations

import argparse
import sys
from typing import Optional, Sequence


from triflex_bringup.inputs import find_scenario
from triflex_core.validate import format_problem, validate

__all__ = ['check', 'main']


def check(path: str, shown: Optional[str] = None, by_hand: bool = False) -> int:
    """Print the problems of one file (``shown`` as its name); the count."""
    shown = shown or path
    problems = validate(path, launcher=not by_hand)
    for p in problems:
        print(format_problem(shown, p), file=sys.stderr)
    if not problems:
        print(f'{shown}: ok')
    return len(problems)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Check each file given; the exit status (0: all good, 2: a problem)."""
    parser = argparse.ArgumentParser(
        prog='triflex_bringup/check.py',
        description='Check triflex scenario files against the nodes\' parameter specs.')
    parser.add_argument('files', nargs='+', metavar='FILE',
                        help='a ROS 2 parameter file, or the name of a shipped scenario')
    parser.add_argument('--by-hand', action='store_true',
                        help='nodes started by hand: leave out the rules of scripts/run.sh')
    args = parser.parse_args(argv)
    bad = 0
    for f in args.files:
        found = find_scenario(f)           # a file, or the name of a shipped scenario
        bad += check(str(found[1]) if found else f, f, args.by_hand)
    return 2 if bad else 0


if __name__ == '__main__':
    sys.exit(main())
