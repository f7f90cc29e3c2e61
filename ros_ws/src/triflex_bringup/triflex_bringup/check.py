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
from triflex_core.validate import ALLOW_UNSTABLE, format_problem, shape_of, validate

__all__ = ['check', 'main']


def check(path: str, shown: Optional[str] = None, by_hand: bool = False,
          allow_unstable: bool = False) -> int:
    """Print the problems of one file (``shown`` as its name) and return their count.

    A good file gets ``<file>: ok`` and the stability check's verdict on its desired shape
    (:func:`triflex_core.validate.shape_of`).
    """
    shown = shown or path
    problems = validate(path, launcher=not by_hand, allow_unstable=allow_unstable)
    for p in problems:
        print(format_problem(shown, p), file=sys.stderr)
    if not problems:
        print(f'{shown}: ok; shape: {shape_of(path).text}')
    return len(problems)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Check each file given; the exit status (0: all good, 2: a problem)."""
    parser = argparse.ArgumentParser(
        prog='scripts/check.sh',
        description='Check triflex scenario files against the nodes\' parameter specs.')
    parser.add_argument('files', nargs='+', metavar='FILE',
                        help='a ROS 2 parameter file, or the name of a shipped scenario')
    parser.add_argument('--by-hand', action='store_true',
                        help='nodes started by hand: leave out the rules of scripts/run.sh')
    parser.add_argument(ALLOW_UNSTABLE, action='store_true', dest='allow_unstable',
                        help='pass a desired shape that is not locally exponentially stable')
    args = parser.parse_args(argv)
    bad = 0
    for f in args.files:
        found = find_scenario(f)           # a file, or the name of a shipped scenario
        bad += check(str(found[1]) if found else f, f, args.by_hand, args.allow_unstable)
    return 2 if bad else 0


if __name__ == '__main__':
    sys.exit(main())
