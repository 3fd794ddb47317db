"""Trip times of the vehicle level, in control steps.

A trip that departs at floor time ``t + 1/8`` (the dispatch phase of control step ``t``)
with a transit of ``d`` steps arrives at ``t + d + 1/8``: an integer transit ``d`` is exactly
the delay ``d`` of (34) (the unit first shows in ``x(t + d + 1)``). Models
(:class:`~swarmsim.vehicles.config.TransitSpec`):

* ``transport``: the scenario's ``[transport]`` delays (fixed, drawn once per route, or drawn
  anew per trip from the scenario's law, uniform or shifted geometric on ``[min, max]``, by
  the same :meth:`~swarmsim.scenario.delay_law.DelayLaw.draw` as the aggregate model);
* ``fixed``: given steps per route; ``route``: an integer in ``[min, max]`` drawn once per
  route from the scenario seed (the same for every replicate); ``trip``: an integer drawn
  for every trip, uniform on ``[min, max]`` or from a ``distribution = "geometric"`` law
  (``min``, ``mean``, optional ``max``) as in ``[transport]``, by the same ``DelayLaw.draw``;
* ``distance``: ``|pos(s) - pos(d)| / speed`` times a lognormal factor ``exp(sigma Z)``
  (median 1), a real number of steps.

Empty trips (physical mode) use the same model on the same route. Per-trip draws come from
the replicate's ``transit`` stream, in blocks so that the simulator never calls the
generator once per trip.
"""

from __future__ import annotations

import numpy as np

from swarmsim.rng import scenario_stream
from swarmsim.scenario.delay_law import DelayLaw
from swarmsim.scenario.model import Scenario
from swarmsim.vehicles.config import VehicleConfig

__all__ = ["TransitModel", "route_transit_draw"]

#: Numbers drawn at once when a per-trip model refills.
BLOCK = 4096
#: Purpose string of the scenario-level stream for ``transit = {model = "route"}``.
ROUTE_TRANSIT_STREAM = "vehicle-transit"


def route_transit_draw(scenario: Scenario, low: int, high: int) -> np.ndarray:
    """``(M,)`` integer transits drawn once per route (model ``route``), from the scenario seed."""
    rng = scenario_stream(scenario.seed, ROUTE_TRANSIT_STREAM)
    return rng.integers(low, high, size=scenario.factory.n_routes, endpoint=True).astype(np.int64)


class TransitModel:
    """Draws trip times (steps) for one replicate.

    ``fixed_steps`` is ``(M,)`` when every trip of a route takes the same time, else None;
    ``max_steps`` bounds every integer transit per route (None for ``distance``).
    """

    def __init__(
        self, scenario: Scenario, config: VehicleConfig, rng: np.random.Generator, offset: int = 0
    ) -> None:
        spec = config.transit
        tr = scenario.transport
        m = scenario.factory.n_routes
        self._rng = rng
        self._offset = int(offset)
        self._per_trip: DelayLaw | None = None
        self._distance: np.ndarray | None = None
        self._jitter = 0.0
        self.fixed_steps: np.ndarray | None = None
        if spec.model == "transport":
            if tr.kind == "trip":
                self._per_trip = tr.law
            else:
                self.fixed_steps = tr.delays.astype(np.int64)
        elif spec.model == "fixed":
            self.fixed_steps = spec.steps.astype(np.int64)
        elif spec.model == "route":
            self.fixed_steps = route_transit_draw(scenario, spec.low, spec.high)
        elif spec.model == "trip":
            self._per_trip = spec.law or DelayLaw.uniform(spec.low, spec.high)
        else:
            f = scenario.factory
            gap = f.positions[f.route_dest] - f.positions[f.route_source]
            self._distance = np.hypot(gap[:, 0], gap[:, 1]) / config.speed
            self._jitter = spec.jitter
        if self.fixed_steps is not None:
            self.fixed_steps = self.fixed_steps + self._offset
            self._fixed_list = [float(v) for v in self.fixed_steps]
        if self._distance is not None:
            self._dist_list = [float(v) for v in self._distance]
        self._buf: list[float] = []
        self._k = 0
        if self._per_trip is not None:
            self.max_steps = np.full(m, self._per_trip.high + self._offset, dtype=np.int64)
        elif self.fixed_steps is not None:
            self.max_steps = self.fixed_steps.copy()
        else:
            self.max_steps = None
        if self.max_steps is not None and (self.max_steps < 0).any():
            raise ValueError(f"a delay offset of {offset} makes some transit negative")

    def longest(self) -> list[int]:
        """Per route, the longest trip in whole steps (the layout time, rounded up, for
        ``distance``: the jitter is unbounded), for the automatic fleet size."""
        if self.max_steps is not None:
            return [int(v) for v in self.max_steps]
        return [int(np.ceil(v)) for v in self._distance]

    @property
    def integer(self) -> bool:
        """True when every trip time is a whole number of steps."""
        return self._distance is None

    def _refill(self) -> None:
        if self._per_trip is not None:
            vals = self._per_trip.draw(self._rng, BLOCK) + self._offset
        else:
            vals = np.exp(self._jitter * self._rng.standard_normal(BLOCK))
        self._buf = vals.astype(float).tolist()
        self._k = 0

    def trip(self, e: int) -> float:
        """Steps a trip on route ``e`` (0-based, either direction, loaded or empty) takes."""
        if self.fixed_steps is not None:
            return self._fixed_list[e]
        if self._k >= len(self._buf):
            self._refill()
        v = self._buf[self._k]
        self._k += 1
        if self._distance is not None:
            return self._dist_list[e] * v
        return v
