"""The row format every benchmark suite reports (``swarmsim bench``)."""

from __future__ import annotations

from typing import Any

__all__ = ["bench_row"]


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
