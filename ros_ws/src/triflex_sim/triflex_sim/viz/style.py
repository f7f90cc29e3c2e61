"""The look shared by every picture of a run: the agents' colours and the matplotlib backend.

Agents 1, 2, 3 are red, green and blue, as in the paper's figures: matplotlib's
``tab:red``, ``tab:green``, ``tab:blue`` for the plots and the animation
(:data:`AGENT_COLOURS`), the same colours as RGBA for the markers (:data:`AGENT_RGBA`).
"""

from __future__ import annotations

from typing import Tuple

__all__ = ['RGBA', 'AGENT_COLOURS', 'AGENT_RGBA', 'THIRD_SIDE_RGBA', 'TARGET_RGBA',
           'TEXT_RGBA', 'pyplot']

RGBA = Tuple[float, float, float, float]
#: Colours of agents 1, 2, 3 (matplotlib names), as in the paper's figures.
AGENT_COLOURS = ('tab:red', 'tab:green', 'tab:blue')
#: The same colours as RGBA (0 to 1), for the markers.
AGENT_RGBA: Tuple[RGBA, ...] = ((0.839, 0.153, 0.157, 1.0), (0.173, 0.627, 0.173, 1.0),
                                (0.122, 0.467, 0.706, 1.0))
#: The uncontrolled third side, the desired shape and the text.
THIRD_SIDE_RGBA: RGBA = (0.6, 0.6, 0.6, 1.0)
TARGET_RGBA: RGBA = (0.2, 0.2, 0.2, 0.5)
TEXT_RGBA: RGBA = (0.1, 0.1, 0.1, 1.0)


def pyplot():
    """Return matplotlib's pyplot on the Agg backend (no display needed)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt
