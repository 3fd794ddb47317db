"""The result of a vehicle-level run: arrays, tidy tables and the summary figures."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from swarmsim.errors import SwarmsimError
from swarmsim.scenario.model import Scenario
from swarmsim.theory.design import Design
from swarmsim.vehicles.config import VehicleConfig
from swarmsim.vehicles.floor import KINDS, STATES
from swarmsim.vehicles.positions import (
    PositionSamples,
    sample_positions,
    sample_segments,
    segments_frame,
)
from swarmsim.vehicles.replicate import REASONS, ReplicateRun
from swarmsim.views import LevelViews, summary_header

if TYPE_CHECKING:
    # pandas is imported where a frame is built: the vehicle level's pool workers load this
    # module and build none (pandas is 0.2-0.3 s of a worker's start, swarmsim.processes)
    import pandas as pd

__all__ = ["VehicleResult"]

_BUSY = ("loaded", "virtual", "empty", "blocked")


@dataclass(eq=False)
class VehicleResult(LevelViews):
    """Result of :func:`swarmsim.vehicles.simulate_vehicles`.

    Attributes
    ----------
    levels:
        ``(R, T+1, 2N)`` stock levels at every control step (units of material).
    in_transit:
        ``(R, T+1)`` units on vehicles at every control step (a virtual -1 counts -1).
    external:
        ``(R, T+1)`` cumulative exogenous flows and disturbances actually applied up to
        ``x(t)`` (in physical mode a buffer bound may refuse part of them).
    runs:
        The per-replicate records (trips, counts, detail).
    """

    scenario: Scenario
    config: VehicleConfig
    design: Design
    seed: int
    steps: int
    levels: np.ndarray
    in_transit: np.ndarray
    external: np.ndarray
    runs: list[ReplicateRun]
    fleet_requested: int | None = None
    wall_s: float = 0.0
    model: str = "vehicle"

    @property
    def replicates(self) -> int:
        return int(self.levels.shape[0])

    @property
    def replicate_index(self) -> np.ndarray:
        """``(R,)`` ensemble indices of the replicates (a chunk does not start at 0)."""
        return np.array([run.replicate for run in self.runs], dtype=np.int64)

    @property
    def mode(self) -> str:
        return self.config.mode

    def ledger_error(self) -> np.ndarray:
        """``(R, T+1)``: buffers + on vehicles - (initial + applied flows and disturbances)."""
        total = self.levels.sum(axis=2) + self.in_transit
        return total - (self.scenario.factory.x0.sum() + self.external)

    # ------------------------------------------------------------------ tables
    def trajectories(self) -> pd.DataFrame:
        """``replicate, step, pp, buffer, level`` (as the aggregate model writes it)."""
        import pandas as pd

        r, t1, nb = self.levels.shape
        return pd.DataFrame(
            {
                # ensemble indices (a chunk of a larger ensemble does not start at 0)
                "replicate": np.repeat(
                    np.array([run.replicate for run in self.runs], dtype=np.int32), t1 * nb
                ),
                "step": np.tile(np.repeat(np.arange(t1, dtype=np.int32), nb), r),
                "pp": np.tile(np.repeat(np.arange(1, nb // 2 + 1, dtype=np.int32), 2), r * t1),
                "buffer": pd.Categorical.from_codes(
                    np.tile(np.arange(nb) % 2, r * t1), ["input", "output"]
                ),
                "level": self.levels.reshape(-1),
            }
        )

    def trips(self) -> pd.DataFrame:
        """One row per trip and per lost dispatch (see docs/architecture.md)."""
        import pandas as pd

        parts = []
        for run in self.runs:
            tr = run.trips
            n = len(tr["kind"])
            parts.append(
                pd.DataFrame(
                    {
                        "replicate": np.full(n, run.replicate, dtype=np.int32),
                        "vehicle": tr["vehicle"],
                        "route": tr["route"],
                        "origin": tr["origin"],
                        "destination": tr["destination"],
                        "direction": tr["direction"],
                        "kind": pd.Categorical.from_codes(tr["kind"], list(KINDS)),
                        "depart": tr["depart"],
                        "arrive": tr["arrive"],
                        "reason": pd.Categorical.from_codes(tr["reason"], list(REASONS)),
                    }
                )
            )
        return pd.concat(parts, ignore_index=True)

    def _detailed(self) -> list[ReplicateRun]:
        return [r for r in self.runs if r.detail is not None]

    def routes(self) -> pd.DataFrame:
        """Detailed replicates: ``replicate, step, route, u_c, u_a, draw`` (``u_a``: net units
        dispatched, loaded minus virtual / reverse; ``draw``: the actuator's draw)."""
        import pandas as pd

        parts = []
        for run in self._detailed():
            uc = run.detail["u_c"]
            t, m = uc.shape
            parts.append(
                pd.DataFrame(
                    {
                        "replicate": np.full(t * m, run.replicate, dtype=np.int32),
                        "step": np.repeat(np.arange(t, dtype=np.int32), m),
                        "route": np.tile(np.arange(1, m + 1, dtype=np.int32), t),
                        "u_c": uc.ravel(),
                        "u_a": run.detail["u_a"].ravel(),
                        "draw": run.detail["draw"].ravel(),
                    }
                )
            )
        return pd.concat(parts, ignore_index=True) if parts else _empty_routes()

    def positions(self) -> pd.DataFrame:
        """Detailed replicates: vehicle positions every ``position_interval`` steps."""
        import pandas as pd

        parts = []
        times = np.arange(0.0, self.steps + 1e-9, self.config.position_interval)
        for run in self._detailed():
            frame = sample_positions(run.detail["segments"], times)
            frame.insert(0, "replicate", np.full(len(frame), run.replicate, dtype=np.int32))
            parts.append(frame)
        if parts:
            return pd.concat(parts, ignore_index=True)
        return sample_positions([], times).assign(replicate=np.int32(0))

    def segments_table(self) -> pd.DataFrame:
        """Detailed replicates: every vehicle's state segments (``segments.parquet``), from
        which positions can be sampled at any rate afterwards (``swarmsim rerun``)."""
        import pandas as pd

        parts = []
        for run in self._detailed():
            frame = segments_frame(run.detail["segments"])
            frame.insert(0, "replicate", np.full(len(frame), run.replicate, dtype=np.int32))
            parts.append(frame)
        if parts:
            return pd.concat(parts, ignore_index=True)
        empty = segments_frame([])
        empty.insert(0, "replicate", np.array([], dtype=np.int32))
        return empty

    def position_samples(self, replicate: int, times: np.ndarray) -> PositionSamples:
        """Vehicle positions of detailed replicate ``replicate`` at ``times`` (control steps),
        at any rate: the state segments are kept, not samples (e.g. the rerun recording
        samples 4 times a step while ``positions.parquet`` keeps ``position_interval``)."""
        return sample_segments(self.segments(replicate), times)

    def segments(self, replicate: int) -> list[np.ndarray]:
        """The state segments of each vehicle of detailed replicate ``replicate``: ``(S, 8)``
        arrays ``t0, t1, state, route, ax, ay, bx, by`` (see :mod:`~swarmsim.vehicles.positions`)."""
        for run in self._detailed():
            if run.replicate == replicate:
                return run.detail["segments"]
        kept = [run.replicate for run in self._detailed()]
        raise SwarmsimError(
            f"replicate = {replicate}: no vehicle detail kept; detailed replicates: {kept}"
        )

    def events(self) -> pd.DataFrame:
        """Detailed replicates: disturbances, breakdowns, repairs and lost dispatches."""
        import pandas as pd

        rows = [
            (run.replicate, t, k, txt)
            for run in self._detailed()
            for t, k, txt in run.detail["events"]
        ]
        frame = pd.DataFrame(rows, columns=["replicate", "time", "kind", "text"])
        frame["replicate"] = frame["replicate"].astype(np.int32)
        frame["time"] = frame["time"].astype(np.float64)
        return frame

    def tables(self) -> dict[str, pd.DataFrame]:
        return {
            "trajectories": self.trajectories(),
            "trips": self.trips(),
            "positions": self.positions(),
            "segments": self.segments_table(),
            "routes": self.routes(),
            "events": self.events(),
        }

    def to_pandas(self) -> pd.DataFrame:
        """The tidy trajectories table, as ``trajectories.parquet`` of ``swarmsim run --model
        vehicle`` holds it: ``replicate``, ``step`` (control steps), ``pp`` (ids ``1..N``),
        ``buffer`` (``input``/``output``), ``level`` (units of material).

        Returns
        -------
        pandas.DataFrame
        """
        return self.trajectories()

    # ------------------------------------------------------------------ summary
    def summary(self) -> dict:
        """The content of ``summary.json`` as ``swarmsim run --model vehicle`` writes it: the
        run's header (``scenario``, ``source``, ``model``, ``replicates``, ``seed``, ``steps``,
        ``wall_s`` in seconds, ``design``), ``delay_kind`` of the scenario's transport delays
        (``delay_range`` and ``delay_law`` for drawn delays, as the aggregate model's summary),
        then the vehicle figures (means per replicate unless said otherwise)."""
        r, t = self.replicates, self.steps
        counts = {k: int(sum(run.counts[k] for run in self.runs)) for k in self.runs[0].counts}
        fleet = self.runs[0].fleet
        st = {s: float(sum(run.state_time[s] for run in self.runs)) for s in STATES}
        fleet_time = fleet * t * r
        busy = sum(st[s] for s in _BUSY)
        kinds = np.concatenate([run.trips["kind"] for run in self.runs])
        dep = np.concatenate([run.trips["depart"] for run in self.runs])
        arr = np.concatenate([run.trips["arrive"] for run in self.runs])
        carrying = (kinds == KINDS.index("loaded")) | (kinds == KINDS.index("virtual"))
        done = carrying & np.isfinite(arr)
        transit = arr[done] - dep[done]
        lost = counts["lost_empty"] + counts["lost_no_vehicle"]
        moved = np.count_nonzero(carrying)
        shortfall = {
            k: float(sum(run.shortfall.get(k, 0.0) for run in self.runs))
            for k in ("outflow", "inflow", "disturbance")
        }
        err = np.abs(self.ledger_error()).max()
        tr = self.scenario.transport
        drawn = (
            {}
            if tr.kind == "fixed"
            else {"delay_range": [int(tr.low), int(tr.high)], "delay_law": tr.law.to_dict()}
        )
        return {
            **summary_header(self),
            "delay_kind": tr.kind,
            **drawn,
            "mode": self.mode,
            "fleet": int(fleet),
            "fleet_requested": self.fleet_requested,
            "vehicles_config": self.config.to_dict(),
            "ignored_in_aggregate_mode": self.config.ignored_in_aggregate(),
            "dispatch_fired": counts["fired"],
            "dispatched": counts["dispatched"],
            "lost_dispatches": lost,
            "lost_empty": counts["lost_empty"],
            "lost_no_vehicle": counts["lost_no_vehicle"],
            "service_ratio": float(counts["dispatched"] / counts["fired"])
            if counts["fired"]
            else None,
            "transport_rate": float(moved / (r * t)),
            "requested_rate": float(counts["fired"] / (r * t)),
            "trips_loaded": int(np.count_nonzero(kinds == KINDS.index("loaded"))),
            "trips_virtual": int(np.count_nonzero(kinds == KINDS.index("virtual"))),
            "trips_empty": int(np.count_nonzero(kinds == KINDS.index("empty"))),
            "utilisation": float(busy / fleet_time) if fleet_time else None,
            "state_fractions": {
                s: float(v / fleet_time) if fleet_time else None for s, v in st.items()
            },
            "mean_transit": float(transit.mean()) if transit.size else None,
            "p95_transit": float(np.percentile(transit, 95)) if transit.size else None,
            "refused": shortfall,
            "negative_stock_min": float(min(0.0, self.levels.min())),
            "ledger_max_error": float(err),
            "des_events": int(sum(run.des_events for run in self.runs)),
            "wall_s_simulation": self.wall_s,
        }


def _empty_routes() -> pd.DataFrame:
    import pandas as pd

    return pd.DataFrame(
        {
            "replicate": np.array([], dtype=np.int32),
            "step": np.array([], dtype=np.int32),
            "route": np.array([], dtype=np.int32),
            "u_c": np.array([], dtype=float),
            "u_a": np.array([], dtype=float),
            "draw": np.array([], dtype=float),
        }
    )
