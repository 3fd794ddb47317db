"""The result of a run of the aggregate model: levels, material in transit, route signals."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from swarmsim.scenario.model import Scenario
from swarmsim.theory.design import Design
from swarmsim.views import LevelViews, summary_header

__all__ = ["BATCH_ROWS", "AggregateResult", "levels_frame"]

#: Rows of a tidy frame (trajectories, routes) built at a time when it is written in batches:
#: writing one such batch took about 70 MB above the frame's 10 MB (pandas and pyarrow
#: copies), while a frame built whole takes about three times the memory of the levels.
BATCH_ROWS = 500_000


@dataclass(eq=False)
class AggregateResult(LevelViews):
    """Result of :func:`simulate_aggregate`.

    Attributes
    ----------
    scenario, design:
        What was run.
    seed:
        Root seed of the run.
    levels:
        ``(R, T+1, 2N)`` stock levels (units of material); may be a transposed view.
    in_transit:
        ``(R, T+1)`` units dispatched but not yet arrived (negative for virtual -1 units).
    detail:
        Replicate indices (in the ensemble) for which ``u_c`` and ``u_a`` are kept.
    u_c, u_a:
        ``(len(detail), T, M)`` controller outputs and actuator draws of the detailed replicates.
    wall_s:
        Wall time of the simulation, seconds.
    first_replicate:
        Ensemble index of the first replicate (row 0 of ``levels``): a chunk of a larger
        ensemble numbers its replicates ``first_replicate ..`` in its tables.
    """

    scenario: Scenario
    design: Design
    seed: int
    levels: np.ndarray
    in_transit: np.ndarray
    detail: tuple[int, ...]
    u_c: np.ndarray
    u_a: np.ndarray
    route_delays: np.ndarray
    wall_s: float = 0.0
    backend: str = "compiled"
    model: str = field(default="aggregate")
    first_replicate: int = 0

    @property
    def replicates(self) -> int:
        return int(self.levels.shape[0])

    @property
    def replicate_index(self) -> np.ndarray:
        """``(R,)`` ensemble indices of the replicates (from ``first_replicate``)."""
        return np.arange(self.first_replicate, self.first_replicate + self.replicates)

    @property
    def steps(self) -> int:
        return int(self.levels.shape[1] - 1)

    def mass_balance_error(self) -> np.ndarray:
        """``(R, T+1)``: buffers + in transit - (initial + flows + disturbances)."""
        # the metrics' one definition (their sums, so a run's metrics agree with this bitwise)
        from swarmsim.metrics import balance_error, scenario_expected_total

        expected = scenario_expected_total(self.scenario, self.steps)
        return balance_error(self.levels, self.in_transit, expected)

    def trajectories(self) -> pd.DataFrame:
        """Tidy frame: ``replicate, step, pp, buffer, level``."""
        return levels_frame(self.levels, first=self.first_replicate)

    def trajectory_batches(self, rows: int = BATCH_ROWS) -> Iterator[pd.DataFrame]:
        """:meth:`trajectories` in consecutive blocks of about ``rows`` rows, in the same row
        order: whole replicates where one fits, else blocks of steps of one replicate (a
        single replicate of 10^7 steps would otherwise be one frame of 1.2e8 rows)."""
        r, t1, nb = self.levels.shape
        per = rows // (t1 * nb)
        if per >= 1:
            for a in range(0, r, per):
                yield levels_frame(self.levels[a : a + per], first=self.first_replicate + a)
            return
        span = max(1, rows // nb)
        for a in range(r):
            for s0 in range(0, t1, span):
                block = self.levels[a : a + 1, s0 : s0 + span]
                yield levels_frame(block, first=self.first_replicate + a, first_step=s0)

    def routes_frame(self) -> pd.DataFrame:
        """Tidy frame of the detailed replicates: ``replicate, step, route, u_c, u_a``."""
        k, t, m = self.u_c.shape
        return pd.DataFrame(
            {
                "replicate": np.repeat(np.asarray(self.detail, dtype=np.int32), t * m),
                "step": np.tile(np.repeat(np.arange(t, dtype=np.int32), m), k),
                "route": np.tile(np.arange(1, m + 1, dtype=np.int32), k * t),
                "u_c": self.u_c.ravel(),
                "u_a": self.u_a.ravel(),
            }
        )

    def route_batches(self, rows: int = BATCH_ROWS) -> Iterator[pd.DataFrame]:
        """:meth:`routes_frame` in consecutive blocks of about ``rows`` rows (blocks of steps
        of one detailed replicate), in the same row order; the empty frame when no replicate
        is detailed."""
        k, t, m = self.u_c.shape
        if k == 0 or t == 0:
            yield self.routes_frame()
            return
        span = max(1, rows // m)
        for j in range(k):
            for s0 in range(0, t, span):
                s1 = min(t, s0 + span)
                n = (s1 - s0) * m
                yield pd.DataFrame(
                    {
                        "replicate": np.full(n, self.detail[j], dtype=np.int32),
                        "step": np.repeat(np.arange(s0, s1, dtype=np.int32), m),
                        "route": np.tile(np.arange(1, m + 1, dtype=np.int32), s1 - s0),
                        "u_c": self.u_c[j, s0:s1].ravel(),
                        "u_a": self.u_a[j, s0:s1].ravel(),
                    }
                )

    def tables(self) -> dict[str, pd.DataFrame]:
        return {"trajectories": self.trajectories(), "routes": self.routes_frame()}

    def batched_tables(self) -> dict[str, pd.DataFrame | Iterator[pd.DataFrame]]:
        """:meth:`tables` for writing (:func:`swarmsim.io.write_parquet`): the trajectories as
        :meth:`trajectory_batches` and the routes as :meth:`route_batches`, so that writing
        needs memory for one batch, not all."""
        return {"trajectories": self.trajectory_batches(), "routes": self.route_batches()}

    def to_pandas(self) -> pd.DataFrame:
        """The tidy trajectories table, as ``trajectories.parquet`` of ``swarmsim run`` holds it.

        Returns
        -------
        pandas.DataFrame
            Columns ``replicate`` (int32, from 0), ``step`` (int32, control steps ``0..T``),
            ``pp`` (int32, PP ids ``1..N``), ``buffer`` (categorical ``input``/``output``),
            ``level`` (float64, units of material); rows by replicate, step, PP, buffer.
        """
        return self.trajectories()

    def summary(self) -> dict:
        """The content of ``summary.json`` as ``swarmsim run`` writes it.

        Returns
        -------
        dict
            ``scenario``, ``source``, ``model``, ``replicates``, ``seed``, ``steps``, ``wall_s``
            (seconds of simulation), ``design`` (the design block), then ``delay_kind``
            (``delay_range`` and ``delay_law`` for drawn delays), ``mass_balance_max_error`` and
            ``in_transit_final_mean`` (units of material) and ``backend``.
        """
        err = np.abs(self.mass_balance_error()).max()
        tr = self.scenario.transport
        # design.delays holds one delay per route; for per-trip draws that is the upper bound
        # the design was made for, so the range the simulator drew from is reported beside it.
        drawn = (
            {}
            if tr.kind == "fixed"
            else {"delay_range": [int(tr.low), int(tr.high)], "delay_law": tr.law.to_dict()}
        )
        return {
            **summary_header(self),
            "delay_kind": tr.kind,
            **drawn,
            "mass_balance_max_error": float(err),
            "in_transit_final_mean": float(self.in_transit[:, -1].mean()),
            "backend": self.backend,
        }


def levels_frame(levels: np.ndarray, first: int = 0, first_step: int = 0) -> pd.DataFrame:
    """``(R, T+1, 2N)`` levels as the tidy ``trajectories`` frame, replicates numbered from
    ``first`` and steps from ``first_step`` (a block of steps of a longer run).

    Rows are ordered by replicate, step, PP, buffer (input first).
    """
    r, t1, nb = levels.shape
    n = nb // 2
    return pd.DataFrame(
        {
            "replicate": np.repeat(np.arange(first, first + r, dtype=np.int32), t1 * nb),
            "step": np.tile(
                np.repeat(np.arange(first_step, first_step + t1, dtype=np.int32), nb), r
            ),
            "pp": np.tile(np.repeat(np.arange(1, n + 1, dtype=np.int32), 2), r * t1),
            "buffer": pd.Categorical.from_codes(
                np.tile(np.arange(nb) % 2, r * t1), ["input", "output"]
            ),
            "level": np.ascontiguousarray(levels).ravel(),
        }
    )
