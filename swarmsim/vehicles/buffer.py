"""A PP buffer of the physical floor: a ``simpy.Container`` with immediate transfers.

Vehicles that find a buffer full wait in the container's ordinary put queue (``yield
buffer.put(1)``) and are served, in order, as room appears. Transfers that cannot block
(production, flows, a pick-up from a buffer known to hold the unit, a drop into a buffer
with room and nobody waiting) change the level at once instead of going through a
``Put``/``Get`` event: on a busy floor these are most of the container traffic, and an event
each would double the simulator's event count for no change in behaviour. Nothing ever
waits to *get* from a buffer (a pick-up from an empty buffer is a lost dispatch), so only the
put queue has to be served after a level drops.
"""

from __future__ import annotations

import simpy

__all__ = ["Buffer"]


class Buffer(simpy.Container):
    """A container of material (units) with a capacity (``inf`` = unbounded)."""

    def room(self) -> float:
        """Units that fit now, 0 when a vehicle already waits to drop here (it is first in line)."""
        if self.put_queue:
            return 0.0
        return self._capacity - self._level

    def take_now(self, amount: float) -> None:
        """Remove ``amount`` (``0 < amount <= level``) at once and serve waiting drops."""
        self._level -= amount
        if self.put_queue:
            self._trigger_put(None)

    def add_now(self, amount: float) -> None:
        """Add ``amount`` (``0 < amount <= room()``) at once."""
        self._level += amount
