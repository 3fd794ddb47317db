"""The benchmarks: speed and memory, measured in one run side by side (``swarmsim bench``).

Each suite is one module with ``run_benchmarks(quick: bool) -> list[dict]`` returning rows
made by :func:`bench_row`, registered in :data:`SUITES`. ``swarmsim bench`` runs them and
``pytest -m bench`` judges their targets; the simulation packages hold no benchmark code.
"""

from __future__ import annotations

from typing import Any

__all__ = ["SUITES", "bench_row"]

#: Suite name -> the module that runs it, in the order ``swarmsim bench`` runs them.
SUITES = {
    "aggregate": "swarmsim.bench.aggregate",
    "vehicles": "swarmsim.bench.vehicles",
    "recording": "swarmsim.bench.recording",
    "sweep": "swarmsim.bench.sweep",
    "startup": "swarmsim.bench.startup",
}


def bench_row(
    name: str,
    value: float,
    unit: str,
    target: Any = None,
    ok: bool | None = None,
    note: str = "",
) -> dict[str, Any]:
    """One measured figure: ``ok`` is None when no target is judged (e.g. a ``--quick`` run)."""
    return {
        "name": name,
        "value": float(value),
        "unit": unit,
        "target": target,
        "ok": ok,
        "note": note,
    }
