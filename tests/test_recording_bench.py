"""The recording benchmark: figures well formed (quick), overhead target met (bench)."""

from __future__ import annotations

import math
import tomllib

import pytest

from swarmsim.recording.bench import OVERHEAD_TARGET, bench_scenario_toml, run_benchmarks
from swarmsim.scenario.loader import parse_scenario

KEYS = {"name", "value", "unit", "target", "ok", "note"}


def test_bench_scenario_is_a_valid_scenario():
    sc = parse_scenario(tomllib.loads(bench_scenario_toml(20, 100, 50)), "<bench>")
    assert sc.factory.n_pp == 20 and sc.steps == 50
    assert sc.vehicles == {"mode": "physical", "fleet": 100}  # default position interval


@pytest.mark.slow
def test_quick_benchmark_figures_are_well_formed():
    figs = run_benchmarks(quick=True)
    assert all(set(f) == KEYS for f in figs)
    by_name = {f["name"]: f for f in figs}
    assert {
        "recording/vehicle_run_s",
        "recording/vehicle_run_with_rerun_s",
        "recording/vehicle_record_s",
        "recording/import_s",
        "recording/synthetic_rrd_MB",
    } <= set(by_name)
    assert all(math.isfinite(f["value"]) for f in figs)
    assert all(f["value"] > 0 for f in figs if f["name"] != "recording/vehicle_overhead_ratio")
    ratio = by_name["recording/vehicle_overhead_ratio"]
    assert ratio["target"] == f"<= {OVERHEAD_TARGET}"
    assert ratio["ok"] is None  # a smoke run at a tenth of the size does not judge the target


@pytest.mark.bench
def test_recording_adds_at_most_half_of_the_vehicle_run_time():
    figs = {f["name"]: f for f in run_benchmarks()}
    ratio = figs["recording/vehicle_overhead_ratio"]
    assert ratio["value"] <= OVERHEAD_TARGET, ratio
    assert ratio["ok"] is True
