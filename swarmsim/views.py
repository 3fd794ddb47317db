"""What every run result offers, whichever model made it: the summary's header, the stock
levels as a labelled array and the ``swarmsim plot`` figure.

:class:`~swarmsim.aggregate.AggregateResult` and :class:`~swarmsim.vehicles.VehicleResult` call
these, so the two models' results look the same to a user. xarray and matplotlib are imported
only when a DataArray or a figure is asked for.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

if TYPE_CHECKING:
    import xarray
    from matplotlib.figure import Figure

    from swarmsim.scenario.model import Scenario
    from swarmsim.theory.design import Design

__all__ = [
    "LEVEL_UNITS",
    "LevelViews",
    "RunResult",
    "levels_dataarray",
    "levels_figure",
    "summary_header",
]

#: Units of every stock level and amount of material.
LEVEL_UNITS = "units of material"


class RunResult(Protocol):
    """The attributes of a run's result the views read."""

    scenario: Scenario
    design: Design
    seed: int
    levels: np.ndarray
    model: str
    wall_s: float

    @property
    def replicates(self) -> int: ...

    @property
    def steps(self) -> int: ...

    @property
    def replicate_index(self) -> np.ndarray: ...

    def summary(self) -> dict[str, Any]: ...


def late_disturbances(scenario, steps: int) -> list[int]:
    """1-based indices of the scenario's disturbances that fall after step ``steps``: a run
    of ``steps`` steps never applies them."""
    return [k for k, d in enumerate(scenario.disturbances, start=1) if d.step > steps]


def summary_header(result: RunResult) -> dict[str, Any]:
    """The first keys of ``summary.json``: what was run (scenario, model, replicates, seed,
    steps), the wall time of the simulation (seconds) and the design block; plus
    ``disturbances_not_applied`` (1-based) when the run stopped before some of them."""
    sc = result.scenario
    late = late_disturbances(sc, result.steps)
    return {
        "scenario": sc.name,
        "source": sc.source,
        "model": result.model,
        "replicates": result.replicates,
        "seed": int(result.seed),
        "steps": result.steps,
        "wall_s": float(result.wall_s),
        "design": result.design.to_dict(),
        **({"disturbances_not_applied": late} if late else {}),
    }


def levels_dataarray(result: RunResult) -> xarray.DataArray:
    """The ``(R, T+1, 2N)`` levels as a DataArray with dims ``("replicate", "step", "pp",
    "buffer")``: coordinates replicate the ensemble's indices (``result.replicate_index``), step
    ``0..T`` (control steps), pp the PP ids
    ``1..N``, buffer ``"input", "output"``; attrs: the design block (as in ``summary.json``)
    and ``scenario``, ``model``, ``seed``, ``units``."""
    import xarray as xr

    r, t1, nb = result.levels.shape
    n = nb // 2
    attrs = {
        **result.design.to_dict(),
        "scenario": result.scenario.name,
        "model": result.model,
        "seed": int(result.seed),
        "units": LEVEL_UNITS,
    }
    return xr.DataArray(
        np.asarray(result.levels).reshape(r, t1, n, 2),
        dims=("replicate", "step", "pp", "buffer"),
        coords={
            "replicate": np.asarray(result.replicate_index, dtype=np.int64),
            "step": np.arange(t1),
            "pp": np.asarray(result.scenario.factory.pp_ids, dtype=np.int64)[:n],
            "buffer": ["input", "output"],
        },
        name="level",
        attrs=attrs,
    )


def levels_figure(result: RunResult, replicate: int = 0) -> Figure:
    """The figure ``swarmsim plot`` draws of this run's results directory (one realization
    and the ensemble), made by the same function from the same levels and summary."""
    from swarmsim.plotting import figure_of_run

    if not 0 <= replicate < result.replicates:
        raise ValueError(
            f"replicate = {replicate}: this run has replicates 0..{result.replicates - 1}"
        )
    return figure_of_run(
        np.asarray(result.levels),
        result.summary(),
        disturbances=result.scenario.disturbances,
        replicate=replicate,
    )


class LevelViews:
    """The views of the stock levels that a run's result offers whichever model made it,
    mixed into :class:`~swarmsim.aggregate.AggregateResult` and
    :class:`~swarmsim.vehicles.VehicleResult` (each a :class:`RunResult`)."""

    def to_xarray(self: RunResult) -> xarray.DataArray:
        """The stock levels as an ``xarray.DataArray`` (units of material).

        Returns
        -------
        xarray.DataArray
            Dims ``("replicate", "step", "pp", "buffer")`` with coordinates replicate
            (the ensemble's indices, :attr:`replicate_index`), step ``0..T``, pp ``1..N``,
            buffer ``input``/``output``; ``attrs`` hold the design block of
            ``summary.json`` and ``scenario``, ``model``, ``seed``, ``units``.
        """
        return levels_dataarray(self)

    def plot(self: RunResult, replicate: int = 0) -> Figure:
        """The figure ``swarmsim plot`` draws for this run: stock levels (units of material)
        over control steps, replicate ``replicate`` on the left, the ensemble mean with its
        5-95% band on the right, each disturbance marked.

        Parameters
        ----------
        replicate : int
            The realization drawn on the left (default 0), a position in this result
            (``0..R-1``).

        Returns
        -------
        matplotlib.figure.Figure
            A pyplot figure (a notebook shows it; ``plt.close(fig)`` frees it).
        """
        return levels_figure(self, replicate)
