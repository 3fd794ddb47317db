"""``mode = "aggregate"``: the vehicle level that *is* the aggregate model in distribution.

* Buffers are signed levels (plain floats): the aggregate model lets stocks go negative.
* Each route has its own pool of vehicles parked at its source PP, sized automatically to
  ``K (max transit + 1)`` (a vehicle dispatched at step ``t`` with transit ``d`` is back for
  the dispatch of step ``t + d + 1`` at the latest; at most K dispatches per route and step),
  so a draw is never lost. The fleet is the sum of the pools; a requested fleet is ignored.
* The actuator (8) (K = 1): the route's process makes the draw and hands the unit to the
  vehicle at the front of its pool. The swarm actuator (K > 1, docs/theory.md, 9): the K
  vehicles at the front of the pool are the route's *candidates*; each is a SimPy process
  that waits for the route's broadcast guidance ``u_c`` (an event that fires only when
  ``u_c != 0``) and draws for itself: it takes a unit with probability ``|u_c| / K`` in the
  direction ``sign(u_c)``. K independent draws make ``u_a = sign(u_c) Bin(K, |u_c| / K)``.
  A candidate that leaves is replaced at once by the next idle vehicle of the pool, which
  listens from the next step on; a vehicle back from a trip listens again if the route has
  fewer than K candidates, else it queues.
* A ``+1`` draw: a vehicle takes one unit out of ``O^s`` at once and drops it into ``I^d``
  ``d`` steps later. A ``-1`` draw (the paper's virtual action, eq. 34): ``O^s`` gains one unit
  at once and the vehicle, carrying the *virtual* ``-1`` unit, takes one unit out of ``I^d``
  ``d`` steps later. The return trip is instant (not listed in ``trips``).
* No capacities, no breakdowns, no lost dispatches.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from swarmsim.vehicles.floor import IDLE, LOADED, S_LOADED, S_VIRTUAL, VIRTUAL, Floor, VehicleBase

__all__ = ["AggregateFloor", "UniformBlock"]

#: Uniforms drawn at once by :class:`UniformBlock`.
UNIFORM_BLOCK = 4096


class UniformBlock:
    """U[0, 1) draws from one generator, taken ``UNIFORM_BLOCK`` at a time (a vehicle's
    own draw costs a list pop, not a generator call)."""

    __slots__ = ("_buf", "_rng")

    def __init__(self, rng: np.random.Generator) -> None:
        self._rng = rng
        self._buf: list[float] = []

    def __call__(self) -> float:
        if not self._buf:
            self._buf = self._rng.random(UNIFORM_BLOCK).tolist()
        return self._buf.pop()


class _RouteVehicle(VehicleBase):
    """A vehicle dedicated to one route, parked at the route's source when idle."""

    __slots__ = ("home",)

    def __init__(self, floor: AggregateFloor, vid: int, route: int) -> None:
        super().__init__(floor, vid, floor.src[route])
        self.home = route
        floor.env.process(self._run())

    def _run(self):
        fl = self.floor
        pool = fl.pools[self.home]
        while True:
            a, dur, row = yield self.wake
            self.wake = fl.env.event()
            yield from self._trip(a, dur, row)
            pool.append(self)

    def _trip(self, a: int, dur: int, row):
        """Carry ``a`` (+1 a unit, -1 the virtual unit) along the route for ``dur`` steps into
        the destination's input buffer, then stand idle at the source again (the return is
        instant); the arrival step goes into ``row``, the trip's row of the table."""
        fl = self.floor
        env = fl.env
        e = self.home
        sx, sy = fl.pos[fl.src[e]]
        dx, dy = fl.pos[fl.dst[e]]
        self.set_state(S_LOADED if a > 0 else S_VIRTUAL, env.now, sx, sy, dx, dy, e + 1)
        if dur > 0:
            yield env.timeout(dur)
        fl.lev[2 * fl.dst[e]] += a
        fl.carried -= a
        now = env.now
        row[7] = now
        self.set_state(IDLE, now, sx, sy, sx, sy, 0)  # instant return to the source


class _Candidate(_RouteVehicle):
    """A vehicle of a swarm route (K > 1): while it is one of the route's K candidates it
    draws for itself at every broadcast of the route's guidance (its trips are a route
    vehicle's)."""

    __slots__ = ()

    def _run(self):
        fl = self.floor
        env = fl.env
        e = self.home
        k = fl.swarm
        draw = fl.own_draw
        bcast, listening, queued = fl.bcast, fl.listening, fl.queued[e]
        listen = listening[e] < k
        if listen:
            listening[e] += 1
        else:
            queued.append(self)
        while True:
            if not listen:  # queued: wait until a candidate leaves
                yield self.wake
                self.wake = env.event()
            listen = True
            u = yield bcast[e]
            if draw() * k >= abs(u):  # |u_c| / K missed: stay a candidate
                continue
            a = 1 if u > 0.0 else -1
            # Leave the candidates; the next queued vehicle takes the place for the next step.
            if queued:
                queued.popleft().wake.succeed()
            else:
                listening[e] -= 1
            dur, row = fl.take(e, a, self.id)
            yield from self._trip(a, dur, row)
            listen = listening[e] < k
            if listen:
                listening[e] += 1
            else:
                queued.append(self)


class AggregateFloor(Floor):
    """See the module docstring."""

    def start_fleet(self) -> None:
        self.lev = list(self.x0)
        k = self.swarm
        sizes = [k * (int(v) + 1) for v in self.transit.max_steps]
        self.pools = [deque() for _ in range(self.m)]
        vehicles: list[VehicleBase] = []
        vid = 0
        if k > 1:
            self.own_draw = UniformBlock(self.rng["vehicles"])
            self.bcast = [self.env.event() for _ in range(self.m)]
            self.listening = [0] * self.m  # candidates per route (K whenever a route draws)
            self.queued: list[deque] = [deque() for _ in range(self.m)]
            self.guided = self._broadcast
        for e, size in enumerate(sizes):
            for _ in range(size):
                if k > 1:
                    v = _Candidate(self, vid, e)
                else:
                    v = _RouteVehicle(self, vid, e)
                    self.pools[e].append(v)
                vehicles.append(v)
                vid += 1
        self.vehicles = vehicles
        self.flow_total = sum(self.flow)
        self._h = np.array(self.h)
        self._flow = np.array(self.flow)

    def _broadcast(self, e: int, u: float) -> None:
        """Route ``e``'s non-zero guidance ``u`` reaches its K candidates."""
        if self.listening[e] != self.swarm:  # pragma: no cover - the pools are sized for it
            raise RuntimeError(
                f"route {e + 1}: {self.listening[e]} candidates of K = {self.swarm} listening"
            )
        ev, self.bcast[e] = self.bcast[e], self.env.event()
        ev.succeed(u)

    def take(self, e: int, a: int, vid: int) -> tuple[float, list]:
        """A candidate of route ``e`` drew ``a``: book the dispatch; return (transit, trip row)."""
        dur = self.transit.trip(e)
        self.counts["fired"] += 1
        self.lev[2 * self.src[e] + 1] -= a
        self.carried += a
        self.net_dispatched(e, a)
        if self.detailed:
            self.rt_draw[self.t, e] += a
        row = [
            vid,
            e + 1,
            self.src[e] + 1,
            self.dst[e] + 1,
            a,
            LOADED if a > 0 else VIRTUAL,
            self.env.now,
            math.nan,
            "",
        ]
        self.trips.append(row)
        return dur, row

    def level(self, row: int) -> float:
        return self.lev[row]

    def snapshot(self) -> list[float]:
        return self.lev

    def disturb(self, row: int, amount: float) -> float:
        self.lev[row] += amount
        return amount

    def produce(self, i: int, xi: float, xo: float) -> None:
        p = self.h[i] * (xi - xo)
        lev, flow = self.lev, self.flow
        lev[2 * i] = xi - p + flow[2 * i]
        lev[2 * i + 1] = xo + p + flow[2 * i + 1]
        if i == 0:
            self.external += self.flow_total

    def produce_all(self, x: list[float]) -> None:
        """:meth:`produce` for every PP at once, on arrays, with the same arithmetic."""
        lev = np.array(x)
        p = self._h * (lev[0::2] - lev[1::2])
        lev[0::2] -= p
        lev[1::2] += p
        lev += self._flow
        self.lev[:] = lev.tolist()  # in place: the vehicles hold this list
        self.external += self.flow_total

    def dispatch(self, e: int, a: int) -> None:
        pool = self.pools[e]
        if not pool:  # pragma: no cover - the pools are sized so that this cannot happen
            raise RuntimeError(f"route {e + 1}: no vehicle left in an automatically sized pool")
        v = pool.popleft()
        dur = self.transit.trip(e)
        self.lev[2 * self.src[e] + 1] -= a
        self.carried += a
        self.net_dispatched(e, a)
        row = [
            v.id,
            e + 1,
            self.src[e] + 1,
            self.dst[e] + 1,
            a,
            LOADED if a > 0 else VIRTUAL,
            self.env.now,
            math.nan,
            "",
        ]
        self.trips.append(row)
        v.wake.succeed((a, dur, row))
