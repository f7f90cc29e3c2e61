"""Reading a clock on a node's per-message path without building a ``Time``.

``Clock.now()`` in rclpy (Jazzy) takes the clock's handle in a ``with`` block and wraps
the reading in a ``rclpy.time.Time``, whose constructor checks its arguments: about
10 us a call here, against about 2 us for the handle's own ``get_now()``
(``docs/performance.md``, "Reading the clock").  An agent reads the node's clock (the
simulated one under ``use_sim_time``) and a steady clock for every measurement; these
readers give the same nanoseconds.
"""

from __future__ import annotations

from typing import Callable

from rclpy.clock import Clock

__all__ = ['ns_reader']


def ns_reader(clock: Clock) -> Callable[[], int]:
    """Return a function that reads ``clock``'s time now, in ns, as ``clock.now()`` would.

    Parameters
    ----------
    clock : rclpy.clock.Clock
        Any rclpy clock (ROS time with or without ``use_sim_time``, system, steady).  The
        reader follows it: a ROS clock switched to simulated time reads simulated time.

    Returns
    -------
    callable
        ``read() -> int``: the clock's time now, ns (as ``clock.now().nanoseconds``).  Read
        it from one thread at a time, as a node's callbacks are; the clock must outlive it.
    """
    get_now = clock.handle.get_now
    return lambda: get_now().nanoseconds
