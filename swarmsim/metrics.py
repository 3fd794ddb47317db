"""Per-replicate metrics of stock-level trajectories, from any run (aggregate or vehicle level).

Input is either a tidy trajectories frame (columns ``replicate``, ``step``, ``pp`` 1-based,
``buffer`` "input"|"output", ``level``; docs/architecture.md) or an array of levels of shape
``(R, T+1, 2N)`` in the stacked order ``[x_I^1, x_O^1, x_I^2, ...]``. Levels are in units of
material, time in control steps. This is the simulator's one definition of the metrics (sweeps
and reduced runs report them; the analysis layer's :mod:`swarmsim.analysis.metrics` re-exports
them and adds the ensemble tables).

Every metric is computed by the compiled code of :mod:`swarmsim.metrics_kernel`:
:func:`run_metrics` and :class:`MetricSpec` (a block of replicates at a time, thread-safe, for
streaming runs) in one pass per replicate, the public functions (:func:`spread`, ...) with the
same row helpers, so they agree bit for bit.

Pass the scenario to :func:`run_metrics`: the settling step is counted up to the first
disturbance and the recovery after it, and the consensus value follows the scenario's flows
and disturbances. Without it a disturbance is invisible, and a run that settled, was disturbed
and recovered counts as settling late.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from swarmsim import metrics_kernel as mk

if TYPE_CHECKING:
    from swarmsim.scenario.model import Scenario

__all__ = [
    "FLUCTUATION_WINDOW",
    "METRICS",
    "SETTLE_TOL",
    "TIME_METRICS",
    "MetricSpec",
    "as_levels",
    "balance_error",
    "consensus_value",
    "distance_to_consensus",
    "expected_total",
    "fluctuation",
    "levels_from_frame",
    "mass_balance_error",
    "negative_stock_steps",
    "recovery_steps",
    "run_metrics",
    "scenario_consensus",
    "scenario_expected_total",
    "settling_step",
    "spread",
]

#: Default window of the fluctuation metric, inclusive steps (the paper's last 50 steps).
FLUCTUATION_WINDOW = (250, 300)
#: Default tolerance of settling and recovery: the spread must stay at or below this many
#: units of material. About one dead zone of the paper's designs (delta_min = 1.11 for h = 0.1).
SETTLE_TOL = 1.5

#: The per-replicate metrics of :func:`run_metrics`, with their units.
METRICS = {
    "spread_final": "units of material",
    "spread_window": "units of material",
    "distance_final": "units of material",
    "fluctuation": "units of material",
    "settling_step": "steps",
    "negative_steps": "steps",
}
#: Metrics that are times to an event some replicates never reach (NaN = censored): the
#: ``recovery_<step>`` columns too.
TIME_METRICS = ("settling_step", "recovery_")

_NO_TRANSIT = np.zeros((0, 0))
_NO_EXPECTED = np.zeros(0)


def levels_from_frame(frame: pd.DataFrame) -> np.ndarray:
    """``(R, T+1, 2N)`` levels from a tidy trajectories frame.

    Replicates and steps are taken in sorted order; every (replicate, step, pp, buffer) must be
    present exactly once.
    """
    need = {"replicate", "step", "pp", "buffer", "level"}
    missing = need - set(frame.columns)
    if missing:
        raise ValueError(
            f"trajectories frame lacks columns {sorted(missing)} (has {list(frame.columns)})"
        )
    buf = frame["buffer"].astype(str).to_numpy()
    bad = set(np.unique(buf)) - {"input", "output"}
    if bad:
        raise ValueError(
            f"trajectories frame: buffer = {sorted(bad)[0]!r}: allowed are 'input', 'output'"
        )
    reps = np.unique(frame["replicate"].to_numpy())
    steps = np.unique(frame["step"].to_numpy())
    pps = np.unique(frame["pp"].to_numpy())
    r_idx = np.searchsorted(reps, frame["replicate"].to_numpy())
    t_idx = np.searchsorted(steps, frame["step"].to_numpy())
    row = 2 * np.searchsorted(pps, frame["pp"].to_numpy()) + (buf == "output")
    shape = (reps.size, steps.size, 2 * pps.size)
    if len(frame) != np.prod(shape):
        raise ValueError(
            f"trajectories frame has {len(frame)} rows, expected {int(np.prod(shape))} "
            f"({reps.size} replicates x {steps.size} steps x {2 * pps.size} buffers)"
        )
    out = np.full(shape, np.nan)
    out[r_idx, t_idx, row] = frame["level"].to_numpy(dtype=float)
    if np.isnan(out).any():
        raise ValueError(
            "trajectories frame has duplicate or missing (replicate, step, pp, buffer) rows"
        )
    return out


def as_levels(data: pd.DataFrame | np.ndarray) -> np.ndarray:
    """Levels ``(R, T+1, 2N)`` float64 from a tidy frame or an array (a 2-D array is one
    replicate)."""
    if isinstance(data, pd.DataFrame):
        return levels_from_frame(data)
    arr = np.asarray(data, dtype=float)
    if arr.ndim == 2:
        arr = arr[None]
    if arr.ndim != 3:
        raise ValueError(f"levels must have shape (R, T+1, 2N), got {arr.shape}")
    return arr


def expected_total(
    x0: np.ndarray,
    steps: int,
    flow: np.ndarray | None = None,
    disturbances: Mapping[int, np.ndarray] | None = None,
) -> np.ndarray:
    """``(T+1,)`` material the factory should hold at each step, units of material: the
    initial stock ``sum x0``, plus ``t * sum flow`` (exogenous flows, per step), plus every
    disturbance applied at a step ``<= t`` (``{step: (2N,) amounts}``,
    ``Scenario.disturbance_table()``; one at step 0 counts from the start). Material in transit
    is part of the factory: the mass balance compares buffers + transit with this."""
    t = np.arange(steps + 1, dtype=float)
    total = np.full(steps + 1, float(np.sum(x0)))
    if flow is not None:
        total += t * float(np.sum(flow))
    for step, amount in (disturbances or {}).items():
        if step <= steps:
            total[max(int(step), 0) :] += float(np.sum(amount))
    return total


def scenario_expected_total(scenario: Scenario, steps: int) -> np.ndarray:
    """:func:`expected_total` of ``scenario`` (its initial levels, flows, disturbances)."""
    return expected_total(
        scenario.factory.x0, steps, scenario.flow_vector(), scenario.disturbance_table()
    )


def consensus_value(
    x0: np.ndarray,
    steps: int,
    flow: np.ndarray | None = None,
    disturbances: Mapping[int, np.ndarray] | None = None,
) -> np.ndarray:
    """``(T+1,)`` consensus value: all material in the factory shared evenly among the 2N buffers.

    ``c(t) = (sum x0 + t * sum flow + sum of disturbances applied at steps <= t) / 2N``
    (:func:`expected_total` over 2N); material in transit counts as part of the factory (it
    arrives eventually). ``flow``: ``(2N,)`` units per step; ``disturbances``:
    ``{step: (2N,) amounts}`` (``Scenario.disturbance_table()``).
    """
    x0 = np.asarray(x0, dtype=float)
    return expected_total(x0, steps, flow, disturbances) / x0.size


def scenario_consensus(scenario: Scenario, steps: int) -> np.ndarray:
    """``(steps+1,)`` consensus value of ``scenario`` (its initial levels, flows, disturbances)."""
    return consensus_value(
        scenario.factory.x0, steps, scenario.flow_vector(), scenario.disturbance_table()
    )


def spread(data: pd.DataFrame | np.ndarray) -> np.ndarray:
    """``(R, T+1)`` population standard deviation of the 2N stock levels at each step, units
    of material (two passes, mean then mean squared deviation, as ``numpy.std``)."""
    lv = as_levels(data)
    out = np.empty(lv.shape[:2])
    mk.spread_rows(lv, out)
    return out


def distance_to_consensus(
    data: pd.DataFrame | np.ndarray, consensus: float | np.ndarray | None = None
) -> np.ndarray:
    """``(R, T+1)`` root-mean-square distance of the 2N levels from the consensus value.

    ``consensus``: a number or a ``(T+1,)`` array (see :func:`consensus_value`); default the mean
    of the levels at step 0 of each replicate (the paper's x-bar).
    """
    lv = as_levels(data)
    out = np.empty(lv.shape[:2])
    if consensus is None:
        mk.distance_rows(lv, np.zeros(lv.shape[1]), True, out)
    else:
        c = np.broadcast_to(np.asarray(consensus, dtype=float).reshape(-1), (lv.shape[1],))
        mk.distance_rows(lv, np.ascontiguousarray(c), False, out)
    return out


def fluctuation(
    data: pd.DataFrame | np.ndarray, window: tuple[int, int] = FLUCTUATION_WINDOW
) -> np.ndarray:
    """``(R,)`` temporal standard deviation of each buffer over steps ``window`` (inclusive),
    averaged over the 2N buffers, units of material."""
    lv = as_levels(data)
    lo, hi = window
    if not (0 <= lo < hi < lv.shape[1]):
        raise ValueError(
            f"fluctuation window {window} must satisfy 0 <= start < end <= {lv.shape[1] - 1}"
        )
    out = np.empty(lv.shape[0])
    mk.fluctuation_rows(lv, int(lo), int(hi), out)
    return out


def _first_stay_below(s: np.ndarray, start: int, end: int, tol: float) -> np.ndarray:
    """Per row of ``s``, the first step ``t`` in ``[start, end)`` with ``s[t:end] <= tol``.

    NaN where there is none."""
    out = np.empty(s.shape[0])
    mk.stay_below_rows(s, int(start), int(end), float(tol), out)
    return out


def settling_step(
    data: pd.DataFrame | np.ndarray, tol: float = SETTLE_TOL, until: int | None = None
) -> np.ndarray:
    """``(R,)`` first step from which the spread stays <= ``tol`` up to step ``until`` (exclusive;
    default the end of the run; pass the first disturbance step). NaN when it never settles."""
    s = spread(data)
    end = s.shape[1] if until is None else min(int(until), s.shape[1])
    return _first_stay_below(s, 0, end, tol)


def recovery_steps(
    data: pd.DataFrame | np.ndarray, disturbance_steps: Sequence[int], tol: float = SETTLE_TOL
) -> np.ndarray:
    """``(R, K)`` steps after each disturbance until the spread stays <= ``tol`` until the next
    disturbance (or the end). NaN when it does not recover in that time."""
    s = spread(data)
    ds = sorted(int(d) for d in disturbance_steps)
    out = np.full((s.shape[0], len(ds)), np.nan)
    for k, d in enumerate(ds):
        end = ds[k + 1] if k + 1 < len(ds) else s.shape[1]
        out[:, k] = _first_stay_below(s, d, end, tol) - d
    return out


def negative_stock_steps(data: pd.DataFrame | np.ndarray) -> np.ndarray:
    """``(R,)`` number of steps at which at least one buffer holds a negative level."""
    lv = as_levels(data)
    out = np.empty(lv.shape[0], dtype=np.int64)
    mk.negative_rows(lv, out)
    return out


def balance_error(
    levels: np.ndarray, in_transit: np.ndarray | None, expected: np.ndarray
) -> np.ndarray:
    """``(R, T+1)`` signed mass-balance error: buffers + in transit - ``expected`` (the
    :func:`expected_total`), units of material. ``in_transit`` ``(R, T+1)`` (None: nothing in
    transit)."""
    lv = as_levels(levels)
    shape = lv.shape[:2]
    exp = np.ascontiguousarray(np.broadcast_to(np.asarray(expected, dtype=float), shape[1:]))
    if in_transit is None:
        transit = _NO_TRANSIT
    else:
        transit = np.asarray(in_transit, dtype=float)
        if transit.shape != shape:
            transit = np.ascontiguousarray(np.broadcast_to(transit, shape))
    out = np.empty(shape)
    mk.balance_rows(lv, transit, exp, out)
    return out


def mass_balance_error(
    data: pd.DataFrame | np.ndarray,
    expected_total: np.ndarray,
    in_transit: np.ndarray | None = None,
) -> np.ndarray:
    """``(R,)`` largest ``|buffers + in transit - expected|`` over the steps, units of material.

    ``expected_total``: ``(T+1,)`` initial + flows + disturbances (:func:`expected_total`);
    ``in_transit``: ``(R, T+1)`` material on vehicles / routes (0 when omitted).
    """
    return np.abs(balance_error(as_levels(data), in_transit, expected_total)).max(axis=1)


@dataclass(frozen=True, eq=False)
class MetricSpec:
    """What the per-replicate metrics of runs of ``steps`` steps are measured against, and the
    compiled computation of a block of replicates (:meth:`compute`), for streaming runs: a
    block's metrics go into its own rows of one array (:meth:`empty`), blocks on any threads in
    any order; :meth:`frame` makes the table (the columns of :func:`run_metrics`, then
    ``mass_balance_error`` when ``expected`` is given).

    Attributes
    ----------
    steps:
        T, the last step of the runs.
    disturbance_steps:
        Sorted distinct disturbance steps in ``(0, T]``: settling is counted up to the first,
        recovery after each until the next (or the end).
    consensus:
        The consensus value at step T (units of material), or None: each replicate's mean
        level at step 0.
    expected:
        ``(T+1,)`` :func:`expected_total`, or None: no mass-balance column.
    window:
        The fluctuation window, inclusive steps, clipped to the run.
    tol:
        Settling / recovery tolerance on the spread, units of material.
    """

    steps: int
    disturbance_steps: tuple[int, ...]
    consensus: float | None
    expected: np.ndarray | None
    window: tuple[int, int]
    tol: float

    @classmethod
    def build(
        cls,
        steps: int,
        disturbance_steps: Iterable[int],
        *,
        consensus: float | np.ndarray | None = None,
        expected: np.ndarray | None = None,
        window: tuple[int, int] = FLUCTUATION_WINDOW,
        tol: float = SETTLE_TOL,
    ) -> MetricSpec:
        """The spec of runs of ``steps`` steps. Disturbance steps outside ``(0, T]`` are
        dropped (one at step 0 is part of the initial state); ``consensus``: a number or a
        ``(T+1,)`` array (its last value is used); ``window`` is clipped to the run
        (``(min(start, T-1), min(end, T))``, one step when T = 0)."""
        steps = int(steps)
        if steps < 0:
            raise ValueError(f"steps = {steps}: must be >= 0")
        ds = tuple(sorted({int(d) for d in disturbance_steps if 0 < int(d) <= steps}))
        if not 0 <= int(window[0]) < int(window[1]):
            raise ValueError(
                f"fluctuation window {tuple(window)} must satisfy 0 <= start < end (steps)"
            )
        # clipped, start < end still when T >= 1; (0, 0) when T = 0
        win = (min(int(window[0]), max(steps - 1, 0)), min(int(window[1]), steps))
        last = None
        if consensus is not None:
            last = float(np.asarray(consensus, dtype=float).reshape(-1)[-1])
        exp = None
        if expected is not None:
            exp = np.ascontiguousarray(
                np.broadcast_to(np.asarray(expected, dtype=float), (steps + 1,))
            )
        return cls(steps, ds, last, exp, win, float(tol))

    @classmethod
    def for_scenario(
        cls,
        scenario: Scenario,
        steps: int,
        *,
        mass_balance: bool = True,
        window: tuple[int, int] = FLUCTUATION_WINDOW,
        tol: float = SETTLE_TOL,
    ) -> MetricSpec:
        """The spec of runs of ``scenario`` over ``steps`` steps: its disturbance steps, its
        consensus value and (``mass_balance``) its expected total."""
        total = scenario_expected_total(scenario, steps)
        return cls.build(
            steps,
            [d.step for d in scenario.disturbances],
            consensus=total / np.asarray(scenario.factory.x0).size,
            expected=total if mass_balance else None,
            window=window,
            tol=tol,
        )

    @property
    def columns(self) -> tuple[str, ...]:
        """The metric columns, in the order of :meth:`compute`'s output."""
        rec = tuple(f"recovery_{d}" for d in self.disturbance_steps)
        tail = ("mass_balance_error",) if self.expected is not None else ()
        return (*METRICS, *rec, *tail)

    @property
    def horizons(self) -> dict[str, float]:
        """Each time metric's window length (settling: up to the first disturbance), steps:
        where a NaN value is right-censored."""
        ds = self.disturbance_steps
        end = self.steps + 1
        out = {"settling_step": float(ds[0] if ds else end)}
        for k, d in enumerate(ds):
            out[f"recovery_{d}"] = float((ds[k + 1] if k + 1 < len(ds) else end) - d)
        return out

    def empty(self, replicates: int) -> np.ndarray:
        """An uninitialised ``(replicates, len(columns))`` float64 output array."""
        return np.empty((int(replicates), len(self.columns)))

    def compute(self, levels: np.ndarray, transit: np.ndarray | None, out: np.ndarray) -> None:
        """Every metric of the block ``levels`` ``(b, T+1, 2N)`` (``transit`` ``(b, T+1)``,
        material in transit: needed when ``expected`` is set) into ``out`` ``(b, C)``, row ``i``
        for replicate ``i`` of the block. Compiled; releases the GIL and touches nothing but
        ``out``, so blocks may run on several threads at once."""
        if levels.ndim != 3 or levels.shape[1] != self.steps + 1:
            raise ValueError(
                f"levels of shape {levels.shape}: expected (b, {self.steps + 1}, 2N) "
                f"for runs of {self.steps} steps"
            )
        b, t1 = levels.shape[0], levels.shape[1]
        if out.shape != (b, len(self.columns)):
            raise ValueError(f"out of shape {out.shape}: expected {(b, len(self.columns))}")
        if self.expected is None:
            transit, expected = _NO_TRANSIT, _NO_EXPECTED
        elif transit is None or transit.shape != (b, t1):
            got = None if transit is None else transit.shape
            raise ValueError(f"transit of shape {got}: expected {(b, t1)} (mass balance)")
        else:
            expected = self.expected
        mk.block_metrics(
            levels,
            transit,
            expected,
            0.0 if self.consensus is None else self.consensus,
            self.consensus is None,
            self.window[0],
            self.window[1],
            np.asarray(self.disturbance_steps, dtype=np.int64),
            self.tol,
            out,
        )

    def frame(self, values: np.ndarray, first: int = 0) -> pd.DataFrame:
        """The table of :meth:`compute`'s output ``values``: column ``replicate``
        (``first ..``) then :attr:`columns`; ``attrs["horizons"]`` (:attr:`horizons`) and
        ``attrs["tolerance"]``."""
        cols = {"replicate": np.arange(first, first + values.shape[0])}
        for j, name in enumerate(self.columns):
            cols[name] = values[:, j]
        frame = pd.DataFrame(cols)
        frame.attrs["horizons"] = self.horizons
        frame.attrs["tolerance"] = self.tol
        return frame


def run_metrics(
    data: pd.DataFrame | np.ndarray,
    scenario: Scenario | None = None,
    *,
    disturbance_steps: Iterable[int] | None = None,
    consensus: float | np.ndarray | None = None,
    window: tuple[int, int] = FLUCTUATION_WINDOW,
    tol: float = SETTLE_TOL,
) -> pd.DataFrame:
    """One row per replicate with the metrics of :data:`METRICS` and ``recovery_<step>`` per
    disturbance. ``spread_window`` is the mean spread over the fluctuation window (how far from
    consensus the levels sit), ``fluctuation`` how much each buffer moves in it; the window is
    clipped to the run's length (a run of 0 steps: the one step, fluctuation 0).

    ``scenario`` gives the disturbance steps (settling is counted up to the first, recovery
    after each) and the consensus value; ``disturbance_steps`` / ``consensus`` override it.
    One of ``scenario`` and ``disturbance_steps`` is required (``disturbance_steps=()`` for a
    run known to have none): guessing "no disturbance" made a disturbed run's settling step
    the end of its recovery. NaN in ``settling_step`` / ``recovery_*`` means "not by the end of
    its window" (right-censored); ``frame.attrs["horizons"]`` holds each window's end, steps.
    """
    lv = as_levels(data)
    t_end = lv.shape[1] - 1
    if disturbance_steps is None:
        if scenario is None:
            raise TypeError(
                "run_metrics needs the scenario (run_metrics(levels, scenario)) or "
                "disturbance_steps=[...] (() for a run without disturbances)"
            )
        disturbance_steps = [d.step for d in scenario.disturbances]
    if consensus is None and scenario is not None:
        consensus = scenario_consensus(scenario, t_end)
    spec = MetricSpec.build(t_end, disturbance_steps, consensus=consensus, window=window, tol=tol)
    values = spec.empty(lv.shape[0])
    spec.compute(lv, None, values)
    return spec.frame(values)
