"""The ``[vehicles]`` table of a scenario, validated into a :class:`VehicleConfig`.

Keys (all optional; defaults in brackets, see ``docs/vehicles.md``)::

    mode      = "aggregate" | "physical"                   ["aggregate"]
    dispatch  = "fleet" | "autonomous"                      ["fleet"]  (physical only)
    fleet     = "auto" | integer in [1, MAX_FLEET]          ["auto"]
    speed     = metres per control step, > 0                [10.0]
    capacity  = number > 0 | {input = .., output = ..}      [inf: unbounded]
                (each side a number or a list with one value per PP)
    transit   = "transport" | integer steps | table         ["transport"]
                {model = "fixed", steps = 5}  (or a list per route)
                {model = "route", min = 8, max = 12}        integer range, drawn once per route
                {model = "trip",  min = 8, max = 12}        integer range, drawn per trip
                {model = "trip", distribution = "geometric", min = 2, mean = 10[, max]}
                                                            shifted geometric per trip
                {model = "distance", jitter = 0.1}          layout distance / speed, lognormal jitter
    breakdowns = false | {mtbf = steps >= 1, mttr = steps > 0}              [false]
                 | {rate = failures per step in (0, 1], mttr = steps > 0}
    position_interval = control steps between position samples, >= 0.01       [1.0]

Every error is a :class:`~swarmsim.errors.ScenarioError` naming the file, the dotted key
(``vehicles.capacity.input``), the value and what is allowed.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from swarmsim.errors import ScenarioError
from swarmsim.factory.factory import Factory
from swarmsim.scenario.delay_law import DelayLaw
from swarmsim.scenario.limits import MIN_POSITION_INTERVAL

__all__ = ["DISPATCH", "MODES", "TRANSIT_MODELS", "Breakdowns", "TransitSpec", "VehicleConfig"]

MODES = ("aggregate", "physical")
#: Who decides which idle vehicle serves a route (physical mode): ``fleet``, the routes draw
#: and a central fleet policy repositions idle vehicles (:mod:`~swarmsim.vehicles.fleet`);
#: ``autonomous``, every idle vehicle decides for itself from the broadcast guidance
#: (:mod:`~swarmsim.vehicles.autonomous`).
DISPATCH = ("fleet", "autonomous")
#: ``transport``: the scenario's ``[transport]`` delays; the others as documented above.
TRANSIT_MODELS = ("transport", "fixed", "route", "trip", "distance")
#: Default vehicle speed, metres per control step (one PP spacing of the named layouts).
DEFAULT_SPEED = 10.0
DEFAULT_POSITION_INTERVAL = 1.0
#: Most vehicles a run may have (given or sized automatically): each is a SimPy process of
#: about 1.3 kB (measured: 50,000 idle vehicles add 63 MB), so this bounds the fleet near
#: 1.3 GB per replicate and keeps a typo (or a speed of 1e-9 m/step with layout transits
#: and ``fleet = "auto"``) from hanging the machine.
MAX_FLEET = 1_000_000

_KEYS = (
    "mode",
    "dispatch",
    "fleet",
    "speed",
    "capacity",
    "transit",
    "breakdowns",
    "position_interval",
)
_TRANSIT_KEYS = {
    "fixed": ("model", "steps"),
    "route": ("model", "min", "max"),
    "trip": ("model", "min", "max", "distribution", "mean"),
    "distance": ("model", "jitter"),
    "transport": ("model",),
}


@dataclass(frozen=True)
class TransitSpec:
    """How long a trip takes, in control steps.

    ``model`` is one of :data:`TRANSIT_MODELS`; ``steps`` is ``(M,)`` for ``fixed``;
    ``low``/``high`` the inclusive integer range of ``route`` and ``trip``; ``jitter`` the
    sigma of the lognormal factor of ``distance`` (median 1); ``law`` the per-trip law of
    ``trip`` when the table names a ``distribution`` (None: uniform on ``low..high``).
    """

    model: str = "transport"
    steps: np.ndarray | None = None
    low: int = 0
    high: int = 0
    jitter: float = 0.0
    law: DelayLaw | None = None


@dataclass(frozen=True)
class Breakdowns:
    """Vehicle failures: exponential time between failures (``mtbf``) and to repair (``mttr``),
    both in control steps of calendar time."""

    mtbf: float
    mttr: float

    @property
    def rate(self) -> float:
        """Failures per vehicle per step."""
        return 1.0 / self.mtbf


@dataclass(frozen=True)
class VehicleConfig:
    """A validated ``[vehicles]`` table.

    Attributes
    ----------
    mode:
        ``aggregate`` (the aggregate model in distribution) or ``physical`` (a real floor).
    dispatch:
        ``fleet`` or ``autonomous`` (:data:`DISPATCH`); physical mode only.
    fleet:
        Number of vehicles V, or None for the automatic size (sum over routes of the
        route's largest delay + 1: one vehicle per step a trip can last, per route).
    speed:
        Metres per control step (``transit`` model ``distance`` and its empty travel).
    capacity_input, capacity_output:
        ``(N,)`` buffer capacities in units of material (``inf`` = unbounded); physical only.
    transit:
        The trip-time model.
    breakdowns:
        Failure model, or None; physical mode only.
    position_interval:
        Steps between samples of the vehicle positions (detailed replicates).
    """

    mode: str = "aggregate"
    fleet: int | None = None
    speed: float = DEFAULT_SPEED
    capacity_input: np.ndarray | None = None
    capacity_output: np.ndarray | None = None
    transit: TransitSpec = dataclasses.field(default_factory=TransitSpec)
    breakdowns: Breakdowns | None = None
    position_interval: float = DEFAULT_POSITION_INTERVAL
    dispatch: str = "fleet"

    # ------------------------------------------------------------------ building
    @classmethod
    def from_table(
        cls, table: Mapping[str, Any] | None, *, source: str = "<memory>", factory: Factory
    ) -> VehicleConfig:
        """Validate the raw ``[vehicles]`` table of the scenario read from ``source``."""
        table = dict(table or {})
        v = _Validator(source)
        for key in table:
            if key not in _KEYS:
                v.fail(key, table[key], f"unknown key; allowed keys are {', '.join(_KEYS)}")
        mode = table.get("mode", "aggregate")
        if mode not in MODES:
            v.fail("mode", mode, f"allowed are {', '.join(repr(m) for m in MODES)}")
        dispatch = v.dispatch(table.get("dispatch", "fleet"))
        fleet = v.fleet(table.get("fleet", "auto"))
        speed = v.positive("speed", table.get("speed", DEFAULT_SPEED), "metres per control step")
        cap_in, cap_out = v.capacity(table.get("capacity", math.inf), factory)
        transit = v.transit(table.get("transit", "transport"), factory)
        if mode == "aggregate" and transit.model == "distance":
            v.fail(
                "transit.model",
                "distance",
                'mode = "aggregate" needs integer delays: "transport", "fixed", "route" or "trip"',
            )
        breakdowns = v.breakdowns(table.get("breakdowns", False))
        interval = v.positive(
            "position_interval",
            table.get("position_interval", DEFAULT_POSITION_INTERVAL),
            "control steps between position samples",
        )
        if interval < MIN_POSITION_INTERVAL:  # one row per vehicle per sample
            v.fail(
                "position_interval",
                interval,
                f"control steps between position samples, >= {MIN_POSITION_INTERVAL} "
                "(100 samples a step)",
            )
        if mode == "physical":
            for name, levels in (
                ("input", factory.input_levels),
                ("output", factory.output_levels),
            ):
                bad = np.flatnonzero(levels < 0)
                if bad.size:
                    i = int(bad[0])
                    v.fail(
                        "mode",
                        mode,
                        f"a physical floor has no negative stock, but PP {factory.pp_label(i)} "
                        f"starts with {name} level {float(levels[i]):g}",
                    )
        return cls(mode, fleet, speed, cap_in, cap_out, transit, breakdowns, interval, dispatch)

    def with_overrides(
        self,
        *,
        mode: str | None = None,
        fleet: int | None = None,
        dispatch: str | None = None,
        source: str = "<command line>",
    ) -> VehicleConfig:
        """A copy with ``mode``, ``fleet`` and/or ``dispatch`` replaced (e.g. from the command
        line)."""
        v = _Validator(source)
        out = self
        if dispatch is not None:
            out = dataclasses.replace(out, dispatch=v.dispatch(dispatch))
        if mode is not None:
            if mode not in MODES:
                v.fail("mode", mode, f"allowed are {', '.join(repr(m) for m in MODES)}")
            if mode == "aggregate" and self.transit.model == "distance":
                v.fail("mode", mode, 'transit model "distance" needs mode = "physical"')
            out = dataclasses.replace(out, mode=mode)
        if fleet is not None:
            out = dataclasses.replace(out, fleet=v.fleet(fleet))
        return out

    # ------------------------------------------------------------------ queries
    @property
    def has_capacity(self) -> bool:
        """True when some buffer has a finite capacity."""
        return any(
            c is not None and bool(np.isfinite(c).any())
            for c in (self.capacity_input, self.capacity_output)
        )

    def ignored_in_aggregate(self) -> list[str]:
        """Keys that have no effect in aggregate mode (which has no capacities or failures)."""
        if self.mode != "aggregate":
            return []
        out = []
        if self.has_capacity:
            out.append("capacity")
        if self.breakdowns is not None:
            out.append("breakdowns")
        if self.dispatch != "fleet":
            out.append("dispatch")
        return out

    def to_dict(self) -> dict:
        """JSON-ready description (as used, for ``summary.json``)."""
        t = self.transit
        transit: dict[str, Any] = {"model": t.model}
        if t.model == "fixed":
            transit["steps"] = t.steps.tolist()
        elif t.model in ("route", "trip"):
            transit.update(min=t.low, max=t.high)
            if t.law is not None:
                transit.update(t.law.to_dict())
        elif t.model == "distance":
            transit["jitter"] = t.jitter

        def cap(c: np.ndarray | None) -> list | None:
            return None if c is None else [None if not np.isfinite(x) else float(x) for x in c]

        return {
            "mode": self.mode,
            "dispatch": self.dispatch,
            "fleet": self.fleet if self.fleet is not None else "auto",
            "speed": self.speed,
            "capacity": {"input": cap(self.capacity_input), "output": cap(self.capacity_output)},
            "transit": transit,
            "breakdowns": None
            if self.breakdowns is None
            else {"mtbf": self.breakdowns.mtbf, "mttr": self.breakdowns.mttr},
            "position_interval": self.position_interval,
        }


def _is_number(x: Any) -> bool:
    return isinstance(x, int | float | np.integer | np.floating) and not isinstance(x, bool)


def _is_int(x: Any) -> bool:
    return isinstance(x, int | np.integer) and not isinstance(x, bool)


class _Validator:
    """Checks of single values; every failure raises a ScenarioError under ``vehicles.``."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, value: Any, allowed: str):
        raise ScenarioError(self.source, f"vehicles.{key}", value, allowed)

    def positive(self, key: str, value: Any, what: str) -> float:
        if not _is_number(value) or not math.isfinite(value) or value <= 0:
            self.fail(key, value, f"a finite number > 0 ({what})")
        return float(value)

    def dispatch(self, value: Any) -> str:
        if not isinstance(value, str) or value not in DISPATCH:
            self.fail("dispatch", value, f"allowed are {', '.join(repr(d) for d in DISPATCH)}")
        return value

    def fleet(self, value: Any) -> int | None:
        if value == "auto":
            return None
        if not _is_int(value) or not 1 <= value <= MAX_FLEET:
            self.fail(
                "fleet", value, f'an integer number of vehicles in [1, {MAX_FLEET:,}], or "auto"'
            )
        return int(value)

    def _per_pp(self, key: str, value: Any, n: int) -> np.ndarray:
        if isinstance(value, list):
            if len(value) != n:
                self.fail(key, value, f"a number or a list of {n} numbers, one per PP")
            items = value
        else:
            items = [value] * n
        out = np.empty(n)
        for i, x in enumerate(items):
            if not _is_number(x) or math.isnan(x) or x <= 0:
                self.fail(key, value, "capacities are numbers > 0 (units of material; inf = none)")
            out[i] = float(x)
        return out

    def capacity(self, value: Any, factory: Factory) -> tuple[np.ndarray, np.ndarray]:
        n = factory.n_pp
        if isinstance(value, Mapping):
            for k in value:
                if k not in ("input", "output"):
                    self.fail(f"capacity.{k}", value[k], "allowed keys are input, output")
            sides = {k: (f"capacity.{k}", value.get(k, math.inf)) for k in ("input", "output")}
        else:
            sides = {k: ("capacity", value) for k in ("input", "output")}
        caps = {}
        for side, (key, raw) in sides.items():
            cap = self._per_pp(key, raw, n)
            start = factory.input_levels if side == "input" else factory.output_levels
            bad = np.flatnonzero(cap < start)
            if bad.size:
                i = int(bad[0])
                self.fail(
                    key,
                    raw,
                    f"PP {factory.pp_label(i)} starts with {start[i]:g} units in its {side} "
                    f"buffer; the capacity must be >= the initial level",
                )
            caps[side] = cap
        return caps["input"], caps["output"]

    def _steps(self, key: str, value: Any) -> int:
        if not _is_int(value) or value < 0:
            self.fail(key, value, "an integer number of control steps >= 0")
        return int(value)

    def transit(self, value: Any, factory: Factory) -> TransitSpec:
        m = factory.n_routes
        if value == "transport":
            return TransitSpec("transport")
        if _is_int(value):
            return TransitSpec("fixed", steps=np.full(m, self._steps("transit", value)))
        if not isinstance(value, Mapping):
            self.fail(
                "transit",
                value,
                '"transport", an integer number of steps, or a table with model = '
                + " | ".join(f'"{x}"' for x in TRANSIT_MODELS),
            )
        model = value.get("model")
        if model not in TRANSIT_MODELS:
            self.fail("transit.model", model, f"allowed are {', '.join(TRANSIT_MODELS)}")
        for k in value:
            if k not in _TRANSIT_KEYS[model]:
                self.fail(
                    f"transit.{k}",
                    value[k],
                    f"model {model!r} takes the keys {', '.join(_TRANSIT_KEYS[model])}",
                )
        if model == "transport":
            return TransitSpec("transport")
        if model == "fixed":
            raw = value.get("steps")
            if isinstance(raw, list):
                if len(raw) != m:
                    self.fail("transit.steps", raw, f"an integer or a list of {m}, one per route")
                steps = [self._steps(f"transit.steps[{k + 1}]", x) for k, x in enumerate(raw)]
                return TransitSpec("fixed", steps=np.array(steps, dtype=np.int64))
            return TransitSpec("fixed", steps=np.full(m, self._steps("transit.steps", raw)))
        if model == "trip" and ("distribution" in value or "mean" in value):
            # the law of transport.delay = {per = "trip", ...}, checked the same way
            from swarmsim.scenario.checks import Checker
            from swarmsim.scenario.loader import parse_delay_law

            law = parse_delay_law(Checker(self.source), "vehicles.transit", value)
            return TransitSpec("trip", low=law.low, high=law.high, law=law)
        if model in ("route", "trip"):
            for k in ("min", "max"):
                if k not in value:
                    self.fail(f"transit.{k}", None, f"required for model {model!r}")
            low = self._steps("transit.min", value["min"])
            high = self._steps("transit.max", value["max"])
            if high < low:
                self.fail("transit.max", high, f"an integer >= transit.min = {low}")
            return TransitSpec(model, low=low, high=high)
        jitter = value.get("jitter", 0.0)
        if not _is_number(jitter) or not math.isfinite(jitter) or jitter < 0:
            self.fail(
                "transit.jitter", jitter, "a finite number >= 0 (sigma of the lognormal factor)"
            )
        return TransitSpec("distance", jitter=float(jitter))

    def breakdowns(self, value: Any) -> Breakdowns | None:
        if value is False or value is None:
            return None
        if not isinstance(value, Mapping):
            self.fail("breakdowns", value, "false, or a table {mtbf = steps, mttr = steps}")
        for k in value:
            if k not in ("mtbf", "rate", "mttr"):
                self.fail(f"breakdowns.{k}", value[k], "allowed keys are mtbf or rate, and mttr")
        if ("mtbf" in value) == ("rate" in value):
            self.fail(
                "breakdowns", dict(value), "give exactly one of mtbf (steps) or rate (per step)"
            )
        if "mtbf" in value:
            mtbf = value["mtbf"]
            # At most one failure per vehicle and step on average, as for ``rate``.
            if not _is_number(mtbf) or not math.isfinite(mtbf) or mtbf < 1:
                self.fail(
                    "breakdowns.mtbf",
                    mtbf,
                    "a finite number of steps >= 1 (mean steps between failures; rate <= 1)",
                )
            mtbf = float(mtbf)
        else:
            rate = value["rate"]
            if not _is_number(rate) or not (0 < rate <= 1):
                self.fail(
                    "breakdowns.rate",
                    rate,
                    "a failure rate in (0, 1] failures per vehicle per step",
                )
            mtbf = 1.0 / float(rate)
        if "mttr" not in value:
            self.fail("breakdowns.mttr", None, "required: mean steps to repair, > 0")
        mttr = self.positive("breakdowns.mttr", value["mttr"], "mean steps to repair")
        return Breakdowns(mtbf, mttr)
