"""The aggregate benchmark: rows well formed (quick, default suite), targets met (bench)."""

from __future__ import annotations

import math

import pytest

from swarmsim.bench.aggregate import run_benchmarks

KEYS = {"name", "value", "unit", "target", "ok", "note"}


def test_quick_benchmark_rows_are_well_formed():
    rows = run_benchmarks(quick=True)
    assert rows and all(set(r) == KEYS for r in rows)
    assert all(math.isfinite(r["value"]) and r["value"] > 0 for r in rows)
    assert all(r["ok"] is None for r in rows)  # a smoke run judges no target


@pytest.mark.bench
def test_aggregate_targets():
    """Issue 2 item 9: step loop >= 1e8 (case 2-2) and 5e7 (case 2-3) buffer-steps/s at
    R = 10,000; a cycle of 10,000 PPs, R = 10, T = 300 under 5 s and 1 GiB."""
    rows = {r["name"]: r for r in run_benchmarks()}
    judged = [r for r in rows.values() if r["target"] is not None and r["ok"] is not None]
    assert len(judged) >= 4
    assert all(r["ok"] for r in judged), [r for r in judged if not r["ok"]]
