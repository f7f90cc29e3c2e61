"""What the benchmark needs from the packages, also from revisions older than their layout.

The before/after run (:mod:`tools.benchmark.before_after`) imports the packages of an older
git revision with the current tools.  Those revisions may predate
``triflex_ros.interface`` (the QoS profiles lived in the node modules) and
``triflex_core.timing``; the two functions here find each where the code on the path has it.
"""

from __future__ import annotations

import functools
import importlib.util

__all__ = ['qos', 'percentiles']


def qos():
    """The measurement/command and ground-truth QoS profiles of the code on the path.

    Returns
    -------
    (LINK_QOS, TRUTH_QOS) : tuple of rclpy.qos.QoSProfile
        From ``triflex_ros.interface``, or, in revisions before it (such as
        ``bb8c434``), from ``triflex_agents.agent_node`` and ``triflex_sim.nodes.sim_node``.
    """
    try:
        from triflex_ros.interface import LINK_QOS, TRUTH_QOS
    except ImportError:
        from triflex_agents.agent_node import LINK_QOS
        from triflex_sim.nodes.sim_node import TRUTH_QOS
    return LINK_QOS, TRUTH_QOS


@functools.lru_cache(maxsize=None)
def _timing():
    try:
        from triflex_core import timing
    except ImportError:       # an older revision on the path: this checkout's module
        from tools.paths import WORKSPACE
        path = WORKSPACE / 'src' / 'triflex_core' / 'triflex_core' / 'timing.py'
        spec = importlib.util.spec_from_file_location('_triflex_timing', path)
        timing = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(timing)
    return timing


def percentiles(values, scale: float = 1.0):
    """``triflex_core.timing.percentiles`` (count, p50, p99, max, mean of ``values * scale``)."""
    return _timing().percentiles(values, scale)
