"""A PP buffer of the physical floor: a level, a capacity and a queue of blocked drops.

The level is this class's own attribute, changed at once by transfers that cannot block
(production, flows, a pick-up from a buffer known to hold the unit, a drop into a buffer with
room and nobody waiting): on a busy floor these are most of the buffer traffic, and a SimPy
event each would double the simulator's event count for no change in behaviour. A vehicle
that finds the buffer full blocks on :meth:`Buffer.put`, which mirrors ``simpy.Container.put``
(an event that succeeds, first come first served, once the amount fits) with SimPy's public
``Environment.event`` only. Nothing ever waits to *get* from a buffer (a pick-up from an empty
buffer is a lost dispatch), so only the put queue is served after the level drops.
"""

from __future__ import annotations

from collections import deque

import simpy

__all__ = ["Buffer"]


class Buffer:
    """A container of material with a capacity (units; ``inf`` = unbounded).

    Attributes
    ----------
    level:
        Units held now (read freely; change it through the methods).
    capacity:
        Most units it can hold.
    put_queue:
        Blocked drops, oldest first: ``(event, amount)``.
    """

    __slots__ = ("capacity", "env", "level", "put_queue")

    def __init__(self, env: simpy.Environment, capacity: float, init: float = 0.0) -> None:
        if not capacity > 0:
            raise ValueError(f"buffer capacity must be > 0, got {capacity!r}")
        if not 0 <= init <= capacity:
            raise ValueError(f"buffer level {init!r} must lie in [0, capacity = {capacity!r}]")
        self.env = env
        self.capacity = float(capacity)
        self.level = float(init)
        self.put_queue: deque[tuple[simpy.Event, float]] = deque()

    def room(self) -> float:
        """Units that fit now, 0 when a vehicle already waits to drop here (it is first in line)."""
        if self.put_queue:
            return 0.0
        return self.capacity - self.level

    def put(self, amount: float) -> simpy.Event:
        """An event that succeeds once ``amount`` has gone in (after every earlier drop)."""
        ev = self.env.event()
        if not self.put_queue and self.capacity - self.level >= amount:
            self.level += amount
            ev.succeed()
        else:
            self.put_queue.append((ev, amount))
        return ev

    def take_now(self, amount: float) -> None:
        """Remove ``amount`` (``0 < amount <= level``) at once and serve waiting drops."""
        self.level -= amount
        queue = self.put_queue
        while queue and self.capacity - self.level >= queue[0][1]:
            ev, got = queue.popleft()
            self.level += got
            ev.succeed()

    def add_now(self, amount: float) -> None:
        """Add ``amount`` (``0 < amount <= room()``) at once."""
        self.level += amount
