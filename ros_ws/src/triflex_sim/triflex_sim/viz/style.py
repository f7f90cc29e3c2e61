"""The look shared by every picture of a run: the agents' colours and the matplotlib backend.

Agents 1, 2, 3 are red, green and blue, as in the paper's figures: matplotlib's
``tab:red``, ``tab:green``, ``tab:blue`` for the plots and the animation
(:data:`AGENT_COLOURS`), the same colours as RGBA for the markers (:data:`AGENT_RGBA`).
A formation of more agents takes the rest of matplotlib's ``tab10`` for agents 4 to 9
(orange, purple, brown, pink, olive, cyan: not its grey, the colour of what no agent
holds), then the light half of ``tab20`` in the same order for agents 10 to 18, then hues
a golden angle apart (:func:`agent_rgba`, :func:`agent_colour`): every agent its own colour.
"""

from __future__ import annotations

import colorsys
from typing import Tuple

__all__ = ['RGBA', 'AGENT_COLOURS', 'AGENT_RGBA', 'THIRD_SIDE_RGBA', 'TARGET_RGBA',
           'TEXT_RGBA', 'agent_rgba', 'agent_colour', 'pyplot']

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

#: Agents 4 .. 18: tab10 without red, green, blue and grey, then tab20's light half
#: (``#rrggbb``).
_MORE = ('#ff7f0e', '#9467bd', '#8c564b', '#e377c2', '#bcbd22', '#17becf',
         '#aec7e8', '#ffbb78', '#98df8a', '#ff9896', '#c5b0d5', '#c49c94', '#f7b6d2',
         '#dbdb8d', '#9edae5')
#: Hue step of the agents after those, a fraction of the colour circle (the golden angle).
_GOLDEN = 0.381966011250105


def _check(agent: int) -> int:
    if not isinstance(agent, int) or isinstance(agent, bool) or agent < 1:
        raise ValueError(f'agents are numbered from 1, got {agent!r}')
    return agent


def _hex_rgba(text: str) -> RGBA:
    return tuple(round(int(text[k:k + 2], 16) / 255.0, 3) for k in (1, 3, 5)) + (1.0,)


def agent_rgba(agent: int) -> RGBA:
    """Return agent ``agent``'s colour (1 and up) as RGBA, each in [0, 1].

    Agents 1-3 are :data:`AGENT_RGBA`; every agent gets a colour no other agent has.

    Raises
    ------
    ValueError
        For an id below 1.
    """
    k = _check(agent) - 1
    if k < len(AGENT_RGBA):
        return AGENT_RGBA[k]
    k -= len(AGENT_RGBA)
    if k < len(_MORE):
        return _hex_rgba(_MORE[k])
    k -= len(_MORE)
    hue = (0.1 + k * _GOLDEN) % 1.0
    value = (0.85, 0.65, 0.5)[k % 3]
    return tuple(float(c) for c in colorsys.hsv_to_rgb(hue, 0.75, value)) + (1.0,)


def agent_colour(agent: int) -> str:
    """Return agent ``agent``'s colour (1 and up) for matplotlib.

    The name of :data:`AGENT_COLOURS` for agents 1-3, else ``#rrggbb`` of
    :func:`agent_rgba`.
    """
    k = _check(agent) - 1
    if k < len(AGENT_COLOURS):
        return AGENT_COLOURS[k]
    if k - len(AGENT_COLOURS) < len(_MORE):
        return _MORE[k - len(AGENT_COLOURS)]
    return '#' + ''.join(f'{round(c * 255):02x}' for c in agent_rgba(agent)[:3])


def pyplot():
    """Return matplotlib's pyplot on the Agg backend (no display needed)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt
