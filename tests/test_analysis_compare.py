"""Vehicle vs aggregate comparison: one criterion (the mean |difference| of the ensemble means
against a tolerance) decides predicts / departs, in the headline and in every sweep row; the
statistical tests say whether a difference is detectable."""

from __future__ import annotations

import io
import json

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from swarmsim.analysis import sweep as sweep_module
from swarmsim.analysis.compare import (
    PREDICT_TOL,
    bands_figure,
    compare_levels,
    compare_models,
    verdict_of,
)
from swarmsim.analysis.sweep import answer, physical_sweep
from swarmsim.cli.main import main
from swarmsim.plotting import DISTURBANCE_GID, DPI
from swarmsim.scenario import load_scenario
from swarmsim.vehicles import simulate_vehicles


def ensembles(shift: float = 0.0, seed: int = 0):
    rng = np.random.default_rng(seed)
    a = rng.normal(10.0, 1.0, size=(300, 51, 4))
    b = rng.normal(10.0, 1.0, size=(300, 51, 4))
    b[:, 30:, 3] += shift  # PP 2 output from step 30 on
    return a, b


def test_same_distribution_predicts_and_is_not_detectable():
    # KS and SMD tests at family-wise 1% each: a false alarm at this fixed seed has prob < 2%.
    a, b = ensembles()
    cmp = compare_levels("toy", a, b, ks_steps=(10, 30, 50))
    assert cmp.verdict == "predicts" and not cmp.detectable, cmp.reason
    assert cmp.max_smd < 0.5


def test_shifted_buffer_is_detectable_and_located():
    a, b = ensembles(shift=0.6)
    cmp = compare_levels("toy", a, b, ks_steps=(10, 30, 50))
    assert cmp.detectable
    assert cmp.where["pp"] == 2 and cmp.where["buffer"] == "output" and cmp.where["step"] >= 30
    rejected = cmp.ks[cmp.ks.rejected]
    assert set(zip(rejected.pp, rejected.buffer, strict=True)) == {(2, "output")}
    assert cmp.max_smd == pytest.approx(0.6, abs=0.3)


def test_one_criterion_decides_the_verdict():
    # A shift of 2 units in every buffer from step 30 of 0..50: mean |difference| about
    # 2 x 21/51 = 0.82 units, far beyond the noise (sd 1, 300 replicates: about 0.07).
    a, b = ensembles()
    b = b.copy()
    b[:, 30:, :] += 2.0
    mad = float(np.abs(a.mean(axis=0) - b.mean(axis=0)).mean())
    for tol in (0.5 * mad, 0.99 * mad, mad, 2 * mad):
        cmp = compare_levels("toy", a, b, ks_steps=(10, 30, 50), tol=tol)
        assert cmp.verdict == ("predicts" if mad <= tol else "departs")
        assert cmp.verdict == verdict_of(mad, tol) and cmp.to_dict()["tolerance"] == tol
        assert cmp.detectable  # the tests find the shift whatever the tolerance
    assert compare_levels("toy", a, b, ks_steps=(10,)).verdict == "departs"  # default 0.5
    with pytest.raises(ValueError, match="tol"):
        compare_levels("toy", a, b, tol=0)


def test_bands_figure_marks_disturbances_and_states_the_verdict():
    a, b = ensembles()
    cmp = compare_levels("toy", a, b, ks_steps=(10,), disturbance_steps=[20, 40])
    fig = bands_figure(cmp)
    panels = [ax for ax in fig.axes if ax.get_title()]
    assert len(panels) == 4  # one per buffer
    for ax in panels:
        marks = [ln for ln in ax.lines if ln.get_gid() == DISTURBANCE_GID]
        assert sorted(float(ln.get_xdata()[0]) for ln in marks) == [20.0, 40.0]
    title = fig.get_suptitle()
    assert "predicts" in title and f"{cmp.mean_abs_mean_difference:.2f} <= 0.5" in title
    img = Image.open(io.BytesIO(cmp.figure()))
    assert img.info["dpi"] == pytest.approx((DPI, DPI), abs=0.5)


def test_aggregate_mode_predicts_the_aggregate_model():
    sc = load_scenario("paper/case-2-3")
    cmp = compare_models(sc, 100, mode="aggregate")
    assert cmp.verdict == "predicts" and not cmp.detectable, cmp.reason


def test_delay_one_step_off_is_detectable():
    sc = load_scenario("paper/case-2-3")

    def off_by_one(*args, **kw):
        return simulate_vehicles(*args, _delay_offset=1, **kw)

    cmp = compare_models(sc, 100, mode="aggregate", simulate_vehicles=off_by_one)
    assert cmp.detectable, cmp.reason
    assert "a detectable difference" in cmp.reason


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


def test_sweep_baseline_row_is_the_headline_comparison():
    sc = load_scenario("paper/case-2-3")
    head = compare_models(sc, 10, mode="physical")
    table = physical_sweep(
        sc, 6, variants=[("baseline", "own floor", {}), ("fleet", 3, {"fleet": 3})], baseline=head
    )
    base = table[table.factor == "baseline"].iloc[0]
    assert base.predicts == ("yes" if head.verdict == "predicts" else "no")
    assert base.mean_abs_mean_difference == head.mean_abs_mean_difference
    assert base.replicates == 10 and (table[table.factor != "baseline"].replicates == 6).all()
    assert base.fleet == head.extra["vehicle_summary"]["fleet"]
    # Every row uses the one criterion.
    for _, r in table.iterrows():
        assert r.predicts == ("yes" if r.mean_abs_mean_difference <= PREDICT_TOL else "no")
    with pytest.raises(ValueError, match="tol"):
        physical_sweep(sc, 6, variants=[], baseline=head, tol=1.0)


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
    assert summary["verdict"] in ("predicts", "departs") and summary["ks_tests"] == 36
    assert summary["verdict"] == verdict_of(summary["mean_abs_mean_difference"], 0.5)
    assert not (out / "sweep.csv").exists()  # the sweep is physical mode's
    assert (out / "compare.png").read_bytes()[:4] == b"\x89PNG"
    assert "vehicle level (aggregate)" in capsys.readouterr().out
    assert main(["compare", "paper/case-1", "--ks-steps", "a,b", "--out", str(out)]) == 2
    assert main(["compare", "paper/case-1", "--ks-steps", "50,999", "--out", str(out)]) == 2
    assert "step 999 is beyond the run" in capsys.readouterr().err


def test_cli_compare_physical_headline_and_sweep_baseline_agree(tmp_path, monkeypatch, capsys):
    # Two variants instead of the default dozen keep the test short; the CLI path is the same.
    monkeypatch.setattr(
        sweep_module,
        "default_sweep",
        lambda scenario, fleet: [("baseline", f"fleet {fleet}", {}), ("fleet", 3, {"fleet": 3})],
    )
    out = tmp_path / "cmp"
    args = ["compare", "paper/case-2-3", "-R", "4", "--sweep-replicates", "2", "--mode", "physical"]
    for tol in ("0.5", "0.01"):  # 0.01: below the noise, so the verdict is departs
        assert main([*args, "--tolerance", tol, "--out", str(out / tol)]) == 0
        summary = json.loads((out / tol / "compare.json").read_text())
        sweep = pd.read_csv(out / tol / "sweep.csv")
        base = sweep[sweep.factor == "baseline"].iloc[0]
        assert summary["tolerance"] == float(tol)
        assert (base.predicts == "yes") == (summary["verdict"] == "predicts")
        assert base.mean_abs_mean_difference == pytest.approx(
            summary["mean_abs_mean_difference"], rel=1e-12
        )
        assert (out / tol / "sweep.png").is_file()
    assert summary["verdict"] == "departs"
    out_text = capsys.readouterr().out
    assert "the vehicle (physical) departs from the aggregate model" in out_text
