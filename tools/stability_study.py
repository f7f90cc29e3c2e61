"""The stable share of random desired shapes by size, for chains and rings.

    python -m tools.stability_study [--sizes 4 5 6 7 8 9 10] [--count 500] [--seed 0]
                                    [--runs 0]

For each size ``n`` it draws ``count`` random chains (:func:`triflex_core.studies.shapes.
random_chain`, every interior agent holding its angle with ``c = 1`` m/s), ``count`` random
convex and ``count`` random non-convex polygons held by the ring law (every agent holding
its angle, ``c = 1`` m/s) and as many of each held by the scale-free ring
(:mod:`triflex_core.ring_scale`, its gains designed), checks each with
:func:`triflex_core.stability.check`, and prints
a Markdown table: how many are locally exponentially stable, and the median slowest rate of
the stable ones (1/s).  With ``--runs K`` the first ``K`` shapes of each cell are also run
(:func:`triflex_core.studies.rings.perturbed_run`: the law itself, not its linearisation,
from the desired shape perturbed by 1e-3 of its size, for six time constants of the
slowest mode, at most 1200 s) and the cell says for how many the run agrees with the
verdict: over the run's second half the shape error fell for a stable shape and grew for
an unstable one.
``docs/formations.md`` gives its output.
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import List, Optional, Sequence

import numpy as np

from triflex_core import ring_scale
from triflex_core.formation import Roster, roster_of_polygon
from triflex_core.stability import check
from triflex_core.studies.rings import perturbed_run
from triflex_core.studies.shapes import (random_chain, random_convex_polygon,
                                         random_nonconvex_polygon)


def _chain(n: int, rng) -> Roster:
    d, th = random_chain(n, rng)
    return Roster(n, 'chain', d, th, tuple(0.0 if math.isnan(a) else 1.0 for a in th))


def _rings(draw):
    return lambda n, rng: roster_of_polygon(draw(n, rng), gain=1.0)


def _scale_free(draw):
    return lambda n, rng: ring_scale.design(ring_scale.ring_of_polygon(draw(n, rng)))[0]


KINDS = (('chain', _chain), ('ring, convex', _rings(random_convex_polygon)),
         ('ring, non-convex', _rings(random_nonconvex_polygon)),
         ('scale-free ring, convex', _scale_free(random_convex_polygon)),
         ('scale-free ring, non-convex', _scale_free(random_nonconvex_polygon)))


def agrees(law, verdict, seed: int) -> bool:
    """Tell whether a run from the perturbed shape does what the verdict says."""
    _, middle, end, _ = perturbed_run(law, verdict.rate, seed=seed)
    return end < middle if verdict.stable else end > middle


def cell(make, n: int, count: int, rng, runs: int = 0) -> str:
    """One table cell: stable share, the stable ones' median slowest rate, runs agreeing."""
    laws = [make(n, rng) for _ in range(count)]
    verdicts = [check(law) for law in laws]
    stable = [v.rate for v in verdicts if v.stable]
    median = f'{np.median(stable):.3g}' if stable else '-'
    text = f'{len(stable)}/{count} ({100.0 * len(stable) / count:.1f} %), {median}'
    if runs:
        ok = sum(agrees(law, v, k) for k, (law, v) in enumerate(zip(laws[:runs], verdicts)))
        text += f'; runs agree {ok}/{min(runs, count)}'
    return text


def table(sizes: Sequence[int], count: int, seed: int, runs: int = 0) -> List[str]:
    """Return the Markdown table's lines."""
    rng = np.random.default_rng(seed)
    lines = ['| n | ' + ' | '.join(k for k, _ in KINDS) + ' |',
             '|---|' + '---|' * len(KINDS)]
    for n in sizes:
        lines.append(f'| {n} | ' + ' | '.join(cell(make, n, count, rng, runs) for _, make in KINDS)
                     + ' |')
    return lines


def main(argv: Optional[Sequence[str]] = None) -> int:
    p = argparse.ArgumentParser(prog='python -m tools.stability_study',
                                description=__doc__.split('\n\n')[0])
    p.add_argument('--sizes', type=int, nargs='+', default=[4, 5, 6, 7, 8, 9, 10])
    p.add_argument('--count', type=int, default=500)
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--runs', type=int, default=0,
                   help='also run the first RUNS shapes of each cell from a perturbed start')
    args = p.parse_args(argv)
    print('\n'.join(table(args.sizes, args.count, args.seed, args.runs)))
    return 0


if __name__ == '__main__':
    sys.exit(main())
