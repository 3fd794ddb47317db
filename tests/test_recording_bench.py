"""The recording benchmark: figures well formed (quick), overhead target met (bench)."""

from __future__ import annotations

import math

import pytest

from swarmsim.recording.bench import OVERHEAD_TARGET, run_benchmarks

KEYS = {"name", "value", "unit", "target", "ok", "note"}


def test_quick_benchmark_figures_are_well_formed():
    figs = run_benchmarks(quick=True)
    assert all(set(f) == KEYS for f in figs)
    by_name = {f["name"]: f for f in figs}
    assert {"recording/vehicle_record_s", "recording/synthetic_rrd_MB"} <= set(by_name)
    assert all(math.isfinite(f["value"]) and f["value"] > 0 for f in figs)
    ratio = by_name["recording/vehicle_overhead_ratio"]
    assert ratio["target"] == f"<= {OVERHEAD_TARGET}"
    assert ratio["ok"] is None  # a smoke run at a tenth of the size does not judge the target


@pytest.mark.bench
def test_recording_adds_at_most_half_of_the_vehicle_run_time():
    figs = {f["name"]: f for f in run_benchmarks()}
    ratio = figs["recording/vehicle_overhead_ratio"]
    assert ratio["value"] <= OVERHEAD_TARGET, ratio
    assert ratio["ok"] is True
