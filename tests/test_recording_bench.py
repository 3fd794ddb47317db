"""The recording benchmark: figures well formed (quick, slow) and at full size (bench)."""

from __future__ import annotations

import math
import tomllib

import pytest

from swarmsim.bench.recording import bench_scenario_toml, run_benchmarks
from swarmsim.scenario.loader import parse_scenario

KEYS = {"name", "value", "unit", "target", "ok", "note"}

#: Figures the recording suite reports, and the unit of each.
FIGURES = {
    "recording/per_vehicle_step_us": "us",
    "recording/per_buffer_step_us": "us",
    "recording/vehicle_record_s": "s",
    "recording/vehicle_rrd_MB": "MB",
    "recording/import_s": "s",
    "recording/cli_run_s": "s",
    "recording/cli_rerun_added_s": "s",
}


def test_bench_scenario_is_a_valid_scenario():
    sc = parse_scenario(tomllib.loads(bench_scenario_toml(20, 100, 50)), "<bench>")
    assert sc.factory.n_pp == 20 and sc.steps == 50
    assert sc.vehicles == {"mode": "physical", "fleet": 100}


def _check(figs: list[dict]) -> dict[str, dict]:
    assert all(set(f) == KEYS for f in figs)
    by_name = {f["name"]: f for f in figs}
    assert {name: f["unit"] for name, f in by_name.items()} == FIGURES
    assert all(math.isfinite(f["value"]) for f in figs)
    assert all(f["target"] is None and f["ok"] is None for f in figs)  # reported, not judged
    return by_name


@pytest.mark.slow
def test_quick_benchmark_figures_are_well_formed():
    figs = _check(run_benchmarks(quick=True))
    for name in ("vehicle_record_s", "vehicle_rrd_MB", "import_s", "cli_run_s"):
        assert figs[f"recording/{name}"]["value"] > 0


@pytest.mark.bench
def test_recording_costs_per_vehicle_step_and_per_buffer_step():
    """At full size the two rates are positive (more vehicles, more buffers cost more) and
    below 100 us per vehicle-step or buffer-step: a bound far above what is measured
    (docs/rerun.md), that catches a recording turned per-row or quadratic."""
    figs = _check(run_benchmarks())
    for name in ("per_vehicle_step_us", "per_buffer_step_us"):
        assert 0 < figs[f"recording/{name}"]["value"] < 100, figs[f"recording/{name}"]
