"""Parameter specs of the viewing nodes, markers and live, as plain data (no ROS).

See :mod:`triflex_core.specs.simulator`.  Kept apart from its :data:`NODE_SPECS`, like
the recorder's: neither node belongs to the formation's scenario; ``scripts/run.sh
--markers`` and ``scripts/view.sh`` start them with the scenario's d1, d2 and the
monitor's ``target_angle_deg`` (the paper's three agents), or its ``agents``, ``topology``
and desired shape (``vertices``, the monitor's target: a formation of any size).  Both read
the graph (``agents``, ``topology``: :func:`triflex_core.specs.agent.graph_specs`).  Every
parameter is fixed once the node runs.
"""

from __future__ import annotations

import math

from triflex_core.control import MAX_DISTANCE
from triflex_core.specs.agent import graph_specs
from triflex_core.specs.simulator import fixed

__all__ = ['MARKERS_SPECS', 'LIVE_SPECS']

MARKERS_SPECS = graph_specs('the markers node') + (
    fixed('vertices', [math.nan], 'm', 'The desired shape x1 y1 .. xn yn (its place and '
          'orientation do not count) against which a formation of any size colours its '
          "links and draws its target; nan: none (the paper's three agents take d1, d2 and "
          'target_angle_deg; any other formation then has grey links and no target)',
          bounds=(-MAX_DISTANCE, MAX_DISTANCE), allow_nan=True, per='xy', broadcast=False),
    fixed('d1', 30.0, 'm', 'Desired length of link z1 (the target triangle, e1)',
          bounds=(0.0, MAX_DISTANCE), open_low=True),
    fixed('d2', 10.0, 'm', 'Desired length of link z2 (the target triangle, e2)',
          bounds=(0.0, MAX_DISTANCE), open_low=True),
    fixed('target_angle_deg', math.nan, 'deg', 'Target angle from z1 to z2 of the target '
          'triangle; nan: the current inter-angle (the flexible laws keep any)',
          bounds=(-180.0, 180.0), allow_nan=True),
    fixed('rate_hz', 10.0, 'Hz', 'MarkerArray messages per wall-clock second (a viewer '
          'needs no more; ground truth comes once per step, up to thousands per second)',
          bounds=(0.1, 100.0)),
    fixed('trail_length', 300, 'points', 'Points of each trail, the oldest dropped first',
          bounds=(2, 100000)),
    fixed('trail_period', 0.1, 's', 'Simulated time between two points of a trail (0: every '
          'sample received)', bounds=(0.0, 3600.0)),
    fixed('error_full_m', 5.0, 'm', 'Distance error from which a link is drawn red (green at '
          '0, yellow at half of it)', bounds=(1e-6, 1e4)),
)

LIVE_SPECS = graph_specs('the live view') + (
    fixed('host', '127.0.0.1', '', 'Address the Foxglove WebSocket server listens on '
          '(0.0.0.0: every interface)'),
    fixed('port', 8765, '', "TCP port of the Foxglove WebSocket server (8765 is Foxglove's "
          'default; 0: any free port, logged)', bounds=(0, 65535)),
    fixed('max_rate_hz', 30.0, 'Hz', 'Messages per wall-clock second forwarded on each topic '
          '(the newest wins; 0: every message)', bounds=(0.0, 10000.0)),
)
