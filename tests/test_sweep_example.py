"""The shipped example sweep (scenarios/sweeps/gain-deadzone.toml) and `swarmsim plot DIR`."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from swarmsim.cli.main import main
from swarmsim.scenario import builtin_names
from swarmsim.sweep import load_sweep, make_sweep, run_sweep
from swarmsim.sweep.spec import resolve_sweep

NAME = "sweeps/gain-deadzone"


def test_the_example_is_found_by_name_and_is_not_a_scenario():
    assert resolve_sweep(NAME).name == "gain-deadzone.toml"
    assert not any(n.startswith("sweeps/") for n in builtin_names())


def test_the_example_spans_both_procedures_and_dead_zones_from_a_quarter_to_twice_the_bound():
    spec = load_sweep(NAME)
    assert spec.keys == ("control.law", "control.gain", "control.delta")
    assert len(spec.points) == 70
    from swarmsim.theory.design import design

    for law in ("procedure1", "procedure2"):
        pts = [p for p in spec.points if p.overrides["control.law"] == law]
        sc = pts[0].scenario
        dmin = design(sc.factory, sc.control, sc.transport.delays).delta_min
        factors = sorted({p.overrides["control.delta"] / dmin for p in pts})
        assert factors[0] == pytest.approx(0.25, abs=1e-5)
        assert factors[-1] == pytest.approx(2.0, abs=1e-5)
        for p in pts:  # (47) holds exactly from the factor 1 on
            s = p.scenario
            verdict = design(s.factory, s.control, s.transport.delays).verdict
            holds = p.overrides["control.delta"] >= dmin
            assert (verdict != "violated") == holds, p.overrides


def test_a_small_version_of_the_example_runs_and_plots(tmp_path, capsys):
    table = tomllib.loads(resolve_sweep(NAME).read_text())
    for g in table["grid"]:
        g["control.gain"] = g["control.gain"][1:3]
        g["control.delta"] = g["control.delta"][2:5]  # 0.75, 1, 1.25 delta_min
    table.update(replicates=6, steps=80, chunk=3)
    spec = make_sweep(table, str(tmp_path / "small.toml"))
    res = run_sweep(spec, tmp_path / "out", workers=1)
    assert res.ok and len(res.points) == 12
    assert set(res.points["design_verdict"]) == {"violated", "stable"}
    assert np.isfinite(res.points["fluctuation_mean"]).all()
    assert main(["plot", str(tmp_path / "out")]) == 0
    png = tmp_path / "out" / "sweep.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert str(png) in capsys.readouterr().out
    fig = res.plot("spread_final", "control.gain", "control.delta")
    assert len(fig.axes) == 4  # a panel per procedure, each with its colour bar
    assert "dmin" in fig.axes[0].get_yticklabels()[0].get_text()
    assert fig.axes[0].get_xticklabels()[0].get_text() == "0.5"
