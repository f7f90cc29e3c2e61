"""Where rings of any size end from random starts, and how long they take.

    python -m tools.ring_basins [--sizes 4 6 8 10] [--count 200] [--t-end 1500] [--seed 0]

For each size ``n``: the regular n-gon of side 10 m held by the distance ring (``c = 1``
m/s) and by the scale-free ring (its gains designed), from ``count`` random starts (every
agent uniform in the square around the polygon's circle), Euler steps of 0.05 s to
``t-end`` s (:func:`triflex_core.studies.rings.basin_study`).  Prints a Markdown table: how
many ended in the desired shape, in its mirror image, resting elsewhere, or still moving,
and the median and 95th-percentile time to enter the desired band (1 cm RMS) for good.
``docs/formations.md`` gives its output.
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Optional, Sequence

import numpy as np

from triflex_core import ring_scale
from triflex_core.formation import roster_of_polygon
from triflex_core.studies.rings import basin_study


def regular(n: int, side: float = 10.0) -> np.ndarray:
    """Return the vertices of the regular n-gon of side ``side`` m, counter-clockwise."""
    radius = side / (2.0 * math.sin(math.pi / n))
    a = 2.0 * math.pi * np.arange(n) / n
    return np.stack([radius * np.cos(a), radius * np.sin(a)], axis=1)


def laws(n: int):
    """The two rings of the regular n-gon: (name, law)."""
    v = regular(n)
    return (('distance ring', roster_of_polygon(v, gain=1.0)),
            ('scale-free ring', ring_scale.design(ring_scale.ring_of_polygon(v))[0]))


def main(argv: Optional[Sequence[str]] = None) -> int:
    p = argparse.ArgumentParser(prog='python -m tools.ring_basins',
                                description=__doc__.split('\n\n')[0])
    p.add_argument('--sizes', type=int, nargs='+', default=[4, 6, 8, 10])
    p.add_argument('--count', type=int, default=200)
    p.add_argument('--t-end', type=float, default=1500.0)
    p.add_argument('--seed', type=int, default=0)
    args = p.parse_args(argv)
    print('| n | law | desired | mirror | other at rest | moving | median time (s) | '
          '95th pct (s) |')
    print('|---|---|---|---|---|---|---|---|')
    for n in args.sizes:
        for name, law in laws(n):
            s = basin_study(law, count=args.count, seed=args.seed + n, t_end=args.t_end)
            print(f"| {n} | {name} | {s['desired']} | {s['mirror']} | {s['other']} | "
                  f"{s['moving']} | {s['median_time']:.1f} | {s['p95_time']:.1f} |", flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
