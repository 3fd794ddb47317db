"""Vehicle vs aggregate comparison: agrees on the same distribution, departs when it should."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from swarmsim.analysis.compare import compare_levels, compare_models
from swarmsim.analysis.sweep import answer, physical_sweep
from swarmsim.cli.main import main
from swarmsim.scenario import load_scenario
from swarmsim.vehicles import simulate_vehicles


def ensembles(shift: float = 0.0, seed: int = 0):
    rng = np.random.default_rng(seed)
    a = rng.normal(10.0, 1.0, size=(300, 51, 4))
    b = rng.normal(10.0, 1.0, size=(300, 51, 4))
    b[:, 30:, 3] += shift  # PP 2 output from step 30 on
    return a, b


def test_same_distribution_agrees():
    # KS and SMD tests at family-wise 1% each: a false alarm at this fixed seed has prob < 2%.
    a, b = ensembles()
    cmp = compare_levels("toy", a, b, ks_steps=(10, 30, 50))
    assert cmp.verdict == "agrees", cmp.reason
    assert cmp.max_smd < 0.5


def test_shifted_buffer_departs_and_is_located():
    a, b = ensembles(shift=0.6)
    cmp = compare_levels("toy", a, b, ks_steps=(10, 30, 50))
    assert cmp.verdict == "departs"
    assert cmp.where["pp"] == 2 and cmp.where["buffer"] == "output" and cmp.where["step"] >= 30
    rejected = cmp.ks[cmp.ks.rejected]
    assert set(zip(rejected.pp, rejected.buffer, strict=True)) == {(2, "output")}
    assert cmp.max_smd == pytest.approx(0.6, abs=0.3)


def test_aggregate_mode_agrees_with_the_aggregate_model():
    sc = load_scenario("paper/case-2-3")
    cmp = compare_models(sc, 100, mode="aggregate")
    assert cmp.verdict == "agrees", cmp.reason


def test_delay_one_step_off_departs():
    sc = load_scenario("paper/case-2-3")

    def off_by_one(*args, **kw):
        return simulate_vehicles(*args, _delay_offset=1, **kw)

    cmp = compare_models(sc, 100, mode="aggregate", simulate_vehicles=off_by_one)
    assert cmp.verdict == "departs", cmp.reason


def test_physical_floor_departs_and_small_fleets_lose_dispatches():
    sc = load_scenario("paper/case-2-3")
    table = physical_sweep(sc, 12, variants=[("baseline", "auto", {}), ("fleet", 3, {"fleet": 3})])
    noise, base, small = (
        table[table.factor == f].iloc[0] for f in ("noise floor", "baseline", "fleet")
    )
    assert small.lost_dispatches_per_replicate > base.lost_dispatches_per_replicate
    assert small.utilisation > base.utilisation
    assert small.max_abs_mean_difference > base.max_abs_mean_difference
    # Three vehicles for six routes cannot carry what the aggregate model moves: the model stops
    # predicting the floor, far above what sampling alone gives.
    assert small.predicts == "no" and noise.predicts == "yes"
    assert small.mean_abs_mean_difference > 4 * noise.mean_abs_mean_difference
    assert "fleet: stops predicting at 3" in " ".join(answer(table))


def test_answer_names_the_first_value_beyond_the_tolerance():
    rows = [
        ("noise floor", "aggregate vs aggregate", 0.05),
        ("baseline", "floor", 0.2),
        ("fleet", "12", 0.4),
        ("fleet", "6", 0.6),
        ("fleet", "3", 2.0),
        ("capacity", "25 units", 0.3),
    ]
    table = pd.DataFrame(
        [
            {
                "factor": f,
                "value": v,
                "mean_abs_mean_difference": m,
                "predicts": "yes" if m <= 0.5 else "no",
            }
            for f, v, m in rows
        ]
    )
    text = answer(table, 0.5)
    assert "baseline (floor): the aggregate model predicts the floor" in text[1]
    assert "fleet: stops predicting at 6 (mean |difference| 0.60 units > 0.5)" in text
    assert any(t.startswith("capacity: predicts at every value tried") for t in text)
    # A noise floor above half the tolerance is flagged.
    table.loc[0, "mean_abs_mean_difference"] = 0.3
    assert "use more replicates" in " ".join(answer(table, 0.5))


def test_cli_compare_writes_outputs(tmp_path, capsys):
    out = tmp_path / "cmp"
    assert (
        main(
            [
                "compare",
                "paper/case-1",
                "--replicates",
                "60",
                "--mode",
                "aggregate",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    summary = json.loads((out / "compare.json").read_text())
    assert summary["verdict"] in ("agrees", "departs") and summary["ks_tests"] == 36
    assert (out / "compare.png").read_bytes()[:4] == b"\x89PNG"
    assert "vehicle level (aggregate)" in capsys.readouterr().out
    assert main(["compare", "paper/case-1", "--ks-steps", "a,b", "--out", str(out)]) == 2
    assert main(["compare", "paper/case-1", "--ks-steps", "50,999", "--out", str(out)]) == 2
    assert "step 999 is beyond the run" in capsys.readouterr().err
