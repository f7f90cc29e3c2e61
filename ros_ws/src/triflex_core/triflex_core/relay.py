"""A stamped command for a base that takes an unstamped one: the relay's logic (no ROS).

An agent publishes ``geometry_msgs/TwistStamped`` (its stamp ties a command to the
measurement it answers, which lockstep needs); many mobile bases take a plain
``geometry_msgs/Twist`` on ``cmd_vel``.  :class:`Relay` decides, for each command that comes
in, whether it goes on, and when the base must be told to stop because commands stopped
coming.  ``triflex_agents.relay_node`` is its ROS adapter.

A command is the six numbers of a twist, ``(vx, vy, vz, wx, wy, wz)`` (m/s, rad/s), in the
agent's body frame.  One with a non-finite number is never passed on: it is dropped and
counted.  Every other goes on unchanged.  When ``timeout`` seconds (steady time) pass after
the last command passed on and that command was not a stop, the relay sends one zero twist:
an agent that died, or whose link to the relay broke, cannot send its own watchdog's stop,
and a base keeps executing the last velocity it was given unless it has a timeout of its
own.  The next command that comes in goes on as usual.
"""

from __future__ import annotations

import math
from typing import Optional, Sequence, Tuple

__all__ = ['ZERO', 'Relay']

#: The stop command: a zero twist.
ZERO: Tuple[float, ...] = (0.0,) * 6


class Relay:
    """Which commands go on to the base, and the stop after a silence.

    Parameters
    ----------
    timeout : float
        Steady seconds after the last command passed on before a zero twist is sent, if that
        command was not already zero; 0 disables.

    Attributes
    ----------
    received, forwarded, dropped_non_finite, timeout_stops : int
        Commands that came in, commands passed on (the stops sent on a timeout not among
        them), commands dropped for a non-finite number, and stops sent on a timeout.
    """

    def __init__(self, timeout: float):
        if not (math.isfinite(timeout) and timeout >= 0.0):
            raise ValueError(f'timeout must be a finite number >= 0 s, got {timeout!r}')
        self.timeout = float(timeout)
        self.received = 0
        self.forwarded = 0
        self.dropped_non_finite = 0
        self.timeout_stops = 0
        self._last: Optional[float] = None     # steady time of the last command passed on
        self._moving = False                   # whether that command was not a stop

    def command(self, twist: Sequence[float], now: float) -> Optional[Tuple[float, ...]]:
        """Take a command that came in at steady time ``now`` (s); what to send, or None."""
        self.received += 1
        values = tuple(float(v) for v in twist)
        if len(values) != 6 or not all(math.isfinite(v) for v in values):
            self.dropped_non_finite += 1
            return None
        self.forwarded += 1
        self._last, self._moving = now, any(v != 0.0 for v in values)
        return values

    def tick(self, now: float) -> Optional[Tuple[float, ...]]:
        """At steady time ``now`` (s): the zero twist if commands stopped coming, else None."""
        if (self.timeout > 0.0 and self._moving and self._last is not None
                and now - self._last >= self.timeout):
            self._moving = False
            self.timeout_stops += 1
            return ZERO
        return None

    def counters(self) -> dict:
        """Return the counters by name, as the node's diagnostics report them."""
        return {'commands received': self.received, 'commands forwarded': self.forwarded,
                'dropped non-finite': self.dropped_non_finite,
                'timeout stops': self.timeout_stops}
