"""``mode = "aggregate"``: the vehicle level that *is* the aggregate model in distribution.

* Buffers are signed levels (plain floats): the aggregate model lets stocks go negative.
* Each route has its own pool of vehicles parked at its source PP, sized automatically to
  ``max transit + 1`` (a vehicle dispatched at step ``t`` with transit ``d`` is back for the
  dispatch of step ``t + d + 1``; at most one dispatch per route and step), so a draw is
  never lost. The fleet is the sum of the pools; a requested fleet is ignored.
* A ``+1`` draw: a vehicle takes one unit out of ``O^s`` at once and drops it into ``I^d``
  ``d`` steps later. A ``-1`` draw (the paper's virtual action, eq. 34): ``O^s`` gains one unit
  at once and the vehicle, carrying the *virtual* ``-1`` unit, takes one unit out of ``I^d``
  ``d`` steps later. The return trip is instant (not listed in ``trips``).
* No capacities, no breakdowns, no lost dispatches.
"""

from __future__ import annotations

import math
from collections import deque

from swarmsim.vehicles.floor import IDLE, LOADED, S_LOADED, S_VIRTUAL, VIRTUAL, Floor, VehicleBase

__all__ = ["AggregateFloor"]


class _RouteVehicle(VehicleBase):
    """A vehicle dedicated to one route, parked at the route's source when idle."""

    __slots__ = ("home",)

    def __init__(self, floor: AggregateFloor, vid: int, route: int) -> None:
        super().__init__(floor, vid, floor.src[route])
        self.home = route
        floor.env.process(self._run())

    def _run(self):
        fl = self.floor
        env = fl.env
        lev = fl.lev
        pool = fl.pools[self.home]
        e = self.home
        d_row = 2 * fl.dst[e]
        sx, sy = fl.pos[fl.src[e]]
        dx, dy = fl.pos[fl.dst[e]]
        while True:
            a, dur, row = yield self.wake
            self.wake = env.event()
            now = env.now
            self.set_state(S_LOADED if a > 0 else S_VIRTUAL, now, sx, sy, dx, dy, e + 1)
            if dur > 0:
                yield env.timeout(dur)
            lev[d_row] += a
            fl.carried -= a
            now = env.now
            row[7] = now
            self.set_state(IDLE, now, sx, sy, sx, sy, 0)  # instant return to the source
            pool.append(self)


class AggregateFloor(Floor):
    """See the module docstring."""

    def start_fleet(self) -> None:
        self.lev = list(self.x0)
        sizes = [int(v) + 1 for v in self.transit.max_steps]
        self.pools = [deque() for _ in range(self.m)]
        vehicles = []
        vid = 0
        for e, size in enumerate(sizes):
            for _ in range(size):
                v = _RouteVehicle(self, vid, e)
                self.pools[e].append(v)
                vehicles.append(v)
                vid += 1
        self.vehicles = vehicles
        self.flow_total = sum(self.flow)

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
