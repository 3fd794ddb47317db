"""The time-varying-delays study: quantiles, statuses, the report following its data."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from swarmsim.analysis.studies import time_varying_delays as tv


def test_quantile_and_std_of_the_uniform_integers():
    assert tv.quantile(10, 8, 12) == pytest.approx(3 / 5)
    assert tv.quantile(7, 8, 12) == 0.0
    assert tv.quantile(15, 8, 12) == 1.0
    draws = np.random.default_rng(4).integers(8, 13, 200_000)
    assert tv.delay_std(8, 12) == pytest.approx(draws.std(), rel=0.01)
    assert tv.delay_std(10, 10) == 0.0


def _table(fail_at: tuple[int, int] | None = None) -> pd.DataFrame:
    """Synthetic points: widths 0..2, d_n 0..19; fluctuation grows with the width at d_n =
    mean and falls back at d_n = mean + width; Procedure 1 fails."""
    rows = []
    for w in range(3):
        for dn in range(0, 2 * tv.MEAN):
            if dn == 0:
                fl = 1.0
            elif dn >= tv.MEAN + w:
                fl = 0.06
            else:
                fl = 0.06 + 0.01 * w
            if fail_at == (w, dn):
                fl = 0.5
            rows.append((w, tv.MEAN - w, tv.MEAN + w, dn, fl))
    t = pd.DataFrame(
        rows, columns=["width", "delay_min", "delay_max", "nominal_delay", "fluctuation"]
    )
    t["delay_std"] = [
        tv.delay_std(a, b) for a, b in zip(t["delay_min"], t["delay_max"], strict=True)
    ]
    t["quantile"] = [
        tv.quantile(n, a, b)
        for n, a, b in zip(t["nominal_delay"], t["delay_min"], t["delay_max"], strict=True)
    ]
    t["per"] = "trip"
    t["fluctuation_lo"] = t["fluctuation"] - 0.002
    t["fluctuation_hi"] = t["fluctuation"] + 0.002
    for c in ("spread", "spread_lo", "spread_hi"):
        t[c] = 1.4
    t["settled_fraction"] = 0.5
    t["status"] = tv.statuses(t)
    return t


def test_statuses_against_the_reference():
    t = _table()
    at = t.set_index(["width", "nominal_delay"])["status"]
    assert at[(0, tv.MEAN)] == tv.AS_CONSTANT
    assert at[(2, tv.MEAN)] == tv.DEGRADED
    assert at[(2, tv.MEAN + 2)] == tv.AS_CONSTANT
    assert at[(1, 0)] == tv.FAILS
    with pytest.raises(ValueError, match="no reference point"):
        tv.statuses(t[t["width"] > 0])


def test_summary_finds_the_restoring_nominal_delay():
    s = tv.summary(_table()).set_index("width")
    assert s.loc[0, "status_at_mean"] == tv.AS_CONSTANT
    assert s.loc[2, "restoring_nominal_delay"] == tv.MEAN + 2
    assert s.loc[2, "restoring_quantile"] == pytest.approx(1.0)
    assert s.loc[1, "restoring_quantile"] == pytest.approx(1.0)


def test_report_follows_its_data():
    study = tv.TimeVaryingStudy(_table(), replicates=9, seed=2)
    text = tv.report(study)
    assert "9 replicates" in text
    assert "Procedure 2 does not fail at any point" in text
    assert "degraded from a standard deviation of 0.82 steps" in text
    changed = tv.report(tv.TimeVaryingStudy(_table(fail_at=(2, 5)), replicates=9, seed=2))
    assert "Procedure 2 does not fail" not in changed
    assert "Procedure 2 fails at 1 of" in changed


def test_write_files(tmp_path):
    paths = tv.write(tv.TimeVaryingStudy(_table(), replicates=9, seed=2), tmp_path)
    assert [p.name for p in paths] == ["points.csv", "summary.csv", "delays.png", "report.md"]
    assert len(pd.read_csv(tmp_path / "points.csv")) == len(_table())
    assert (tmp_path / "delays.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_study_runs_its_points_small():
    """A real run on a few points: the constant delay with d_n = mean is the reference and
    Procedure 1 on a constant delay of 10 steps fails (it oscillates)."""
    pts = [tv.DelayPoint(dn, tv.MEAN - w, tv.MEAN + w, "trip") for w in (0, 4) for dn in (0, 10)]
    study = tv.run(replicates=30, seed=1, points=pts, workers=1)
    at = study.table.set_index(["width", "nominal_delay"])["status"]
    assert at[(0, 10)] == tv.AS_CONSTANT
    assert at[(0, 0)] == tv.FAILS
    assert at[(4, 10)] != tv.FAILS


@pytest.mark.slow
def test_study_command_writes_its_files(tmp_path):
    from swarmsim.cli.main import main

    out = tmp_path / "tv"
    argv = ["study", "time-varying-delays", "--replicates", "4", "--out", str(out), "--quiet"]
    assert main(argv) == 0
    assert len(pd.read_csv(out / "points.csv")) == len(tv.default_points())
    assert "## Which nominal delay restores it" in (out / "report.md").read_text()
