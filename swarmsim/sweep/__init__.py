"""Sweeps and ensembles: many points of a design space, many replicates per point.

:func:`load_sweep` reads a sweep file (:mod:`swarmsim.sweep.spec`), :func:`run_sweep` runs it
on any ``concurrent.futures.Executor`` into a results directory
(:mod:`swarmsim.sweep.store`), resuming an interrupted run, and :func:`sweep` does both from
Python arguments (``swarmsim.sweep(...)``: the package is callable). Point ``p``'s replicates are bit for bit those of ``swarmsim run`` of the
scenario with ``p``'s overrides, the same seed and the same number of replicates.
"""

from __future__ import annotations

import sys
import tempfile
import types
from collections.abc import Mapping, Sequence
from concurrent.futures import Executor
from pathlib import Path
from typing import Any

from swarmsim.sweep.result import PointResult, SweepResult
from swarmsim.sweep.runner import open_executor, run_sweep
from swarmsim.sweep.spec import SweepSpec, load_sweep, make_sweep

__all__ = [
    "PointResult",
    "SweepResult",
    "SweepSpec",
    "load_sweep",
    "make_sweep",
    "open_executor",
    "run_sweep",
    "sweep",
    "sweep_scenario",
]


def sweep_scenario(
    scenario: str | Path,
    grid: Mapping[str, Sequence[Any]] | None = None,
    replicates: int = 100,
    seed: int | None = None,
    *,
    points: Sequence[Mapping[str, Any]] = (),
    model: str = "aggregate",
    executor: Executor | None = None,
    workers: int | None = None,
    reduce: bool = False,
    out: str | Path | None = None,
    steps: int | None = None,
    chunk: int | None = None,
    progress: bool = False,
) -> SweepResult:
    """Run the scenario (a built-in name or a file) at every point of ``grid`` (dotted
    scenario key -> list of values; their cartesian product) and of ``points`` (explicit
    dicts of overrides), ``replicates`` replicates each, root seed ``seed`` (default: the
    scenario's).

    ``executor``: any ``concurrent.futures.Executor`` (a Dask ``Client.get_executor()``
    included); default a local process pool of ``workers`` processes (one per core).
    ``out``: the results directory (default a new temporary directory); an interrupted
    sweep into the same ``out`` resumes. See ``swarmsim sweep --help`` for the rest.
    """
    table: dict[str, Any] = {"scenario": str(scenario), "replicates": replicates, "model": model}
    for key, value in (("seed", seed), ("steps", steps), ("chunk", chunk)):
        if value is not None:
            table[key] = value
    if reduce:
        table["reduce"] = True
    if grid:
        table["grid"] = {k: list(v) for k, v in grid.items()}
    if points:
        table["points"] = [dict(p) for p in points]
    spec = make_sweep(table, "<swarmsim.sweep>")
    target = Path(tempfile.mkdtemp(prefix="swarmsim-sweep-")) if out is None else Path(out)
    return run_sweep(spec, target, executor, workers=workers, progress=progress)


class _CallableModule(types.ModuleType):
    """``swarmsim.sweep`` is this package and, called, :func:`sweep_scenario`: the flat
    API's ``swarmsim.sweep(...)`` and ``swarmsim.sweep.run_sweep(...)`` both work."""

    def __call__(self, *args: Any, **kwargs: Any) -> SweepResult:
        return sweep_scenario(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
#: ``from swarmsim.sweep import sweep`` and the flat API's lazy ``swarmsim.sweep`` give this
#: package itself (callable), so the attribute is the same object however it was reached.
sweep = sys.modules[__name__]
