"""report.md and the paper's figures follow the run: change a scenario and they change with it.

Each test changes the built-in scenarios of some cases (another delay and gain, another seed
and so other drawn delays, another disturbance step) and checks the report, the table and the
figures against values computed here from the scenarios, not from the report's code.
"""

from __future__ import annotations

import io
import re
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from swarmsim.aggregate import simulate_aggregate
from swarmsim.analysis import metrics as mt
from swarmsim.analysis.paper import paper_figure, run_paper
from swarmsim.analysis.paper_report import report_markdown
from swarmsim.plotting import DISTURBANCE_GID, DPI, png_bytes
from swarmsim.scenario import load_scenario
from swarmsim.theory import design

REPLICATES = 6


def edited(tmp_path: Path, case: str, **subs: str):
    """The built-in scenario of ``case`` with lines replaced: ``key=regex -> replacement``."""
    text = Path(load_scenario(f"paper/case-{case}").path).read_text()
    for pattern, new in subs.values():
        text, n = re.subn(pattern, new, text, flags=re.M)
        assert n >= 1, pattern
    path = tmp_path / f"case-{case}-edited.toml"
    path.write_text(text)
    return load_scenario(path)


@pytest.fixture(scope="module")
def changed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("scenarios")
    scenarios = {
        # Another delay, nominal delay and gain.
        "2-3": edited(
            tmp,
            "2-3",
            delay=(r"^delay = 5\b", "delay = 3"),
            nominal=(r"^nominal_delay = 5\b", "nominal_delay = 3"),
            gain=(r"^gain = 0\.75\b", "gain = 0.5"),
        ),
        # Another seed: other per-route delays drawn from [8, 12].
        "3-3": edited(tmp, "3-3", seed=(r"^seed = 1\b", "seed = 7")),
        # Another disturbance step.
        "1": edited(tmp, "1", step=(r"^step = 150\b", "step = 120")),
    }
    res = run_paper(
        REPLICATES,
        figures=False,
        check_options={"random_states": 300, "adversarial_starts": 2},
        scenarios=scenarios,
    )
    return res, scenarios, report_markdown(res)


def row(report: str, case: str) -> str:
    return next(x for x in report.splitlines() if x.startswith(f"| {case} |"))


def test_table_follows_another_delay_and_gain(changed):
    res, sc, report = changed
    s = sc["2-3"]
    expected = design(s.factory, s.control, s.transport.delays).delta.max()
    line = row(report, "2-3")
    assert f"delta = {expected:.3g}" in line and "d = 3" in line and "d_n = 3" in line
    assert line.split(" | ")[2] == "0.5"  # the L column
    t1 = res.table1().set_index("case")
    assert t1.loc["2-3", "gain_L"] == 0.5 and t1.loc["2-3", "nominal_delay"] == 3
    # The built-in cases keep theirs.
    assert "d = 5" in row(report, "2-2") and row(report, "2-2").split(" | ")[2] == "0.75"
    # Procedure 2 with d_n = d: the checks certify it by Prop. 9.
    line = next(x for x in report.splitlines() if x.startswith("- case 2-3 ("))
    assert "stability certified by Prop. 9" in line


def test_report_states_the_delays_actually_drawn(changed):
    _, sc, report = changed
    drawn = ", ".join(str(d) for d in sc["3-3"].transport.delays)
    builtin = ", ".join(str(d) for d in load_scenario("paper/case-3-3").transport.delays)
    assert drawn != builtin  # the test's premise: seed 7 draws other delays
    assert f"d per route drawn from 8-12: {drawn}, d_n = 12" in row(report, "3-3")
    assert builtin in row(report, "3-2")
    # No remembered figure of an earlier run.
    for ghost in ("8-11", "1.4-1.5", "2.10", "123.8"):
        assert ghost not in report


def test_report_follows_another_disturbance_step(changed):
    res, _, report = changed
    head = next(x for x in report.splitlines() if x.startswith("Disturbance:"))
    assert "case 1: step 120 (-15 units at PP4 output)" in head
    assert "case 2-1: step 150 (-15 units at PP4 output)" in head
    assert res.cases["1"].disturbance == 120
    assert "recovery after the disturbance" in report  # no common step to name
    # Settling is counted up to step 120 in case 1: every settling step is below it.
    assert (res.cases["1"].per_replicate.settling_step.dropna() < 120).all()


def test_unsettled_replicates_are_counted_not_dropped(changed):
    _, sc, report = changed
    s = sc["3-3"]
    levels = simulate_aggregate(s, REPLICATES, detail=()).levels
    never = int(np.isnan(mt.settling_step(levels, mt.SETTLE_TOL, until=150)).sum())
    assert never > 0  # the premise: some replicates of 3-3 never settle before 150
    assert f"- case 3-3: {never} of {REPLICATES} replicates" in report
    cell = row(report, "3-3").split(" | ")[5]
    assert f"{REPLICATES - never} of {REPLICATES} settled" in cell
    if never > REPLICATES / 2:
        assert cell.startswith("not settled")


def test_paper_figure_titles_markers_and_dpi(changed):
    res = changed[0]
    cases = ["3-1", "3-2", "3-3"]
    levels = {
        c: simulate_aggregate(res.cases[c].scenario, 3, steps=200, detail=()).levels for c in cases
    }
    fig = paper_figure("fig11", {c: res.cases[c] for c in cases}, levels)
    axes = np.array(fig.axes).reshape(4, 3)
    for j, c in enumerate(cases):
        s = res.cases[c].scenario
        title = " ".join(axes[0, j].get_title().split())  # wrapped over lines
        drawn = ", ".join(str(d) for d in s.transport.delays)
        law = {"consensus": "consensus law", "procedure1": "Procedure 1"}.get(
            s.control.law, "Procedure 2"
        )
        assert f"case {c}: {law}" in title and drawn in title
        for ax in axes[:, j]:
            marks = [ln for ln in ax.lines if ln.get_gid() == DISTURBANCE_GID]
            assert sorted(float(ln.get_xdata()[0]) for ln in marks) == [
                float(d.step) for d in s.disturbances
            ]
            # Each panel shows one kind of buffer: six lines, one per PP.
            assert len([ln for ln in ax.lines if ln.get_label().startswith("PP")]) == 6
    assert "d_n = 12" in " ".join(axes[0, 2].get_title().split())
    w, h = fig.get_size_inches()
    img = Image.open(io.BytesIO(png_bytes(fig)))
    assert img.size == (round(w * DPI), round(h * DPI))
    assert img.info["dpi"] == pytest.approx((DPI, DPI), abs=0.5)


def test_swarmsim_plot_marks_the_disturbance_and_names_the_design(tmp_path):
    from swarmsim.cli.main import main
    from swarmsim.cli.plot import _title_and_disturbances
    from swarmsim.plotting import figure_levels

    sc = edited(
        tmp_path, "3-3", seed=(r"^seed = 1\b", "seed = 7"), step=(r"^step = 150\b", "step = 90")
    )
    out = tmp_path / "run"
    assert main(["run", str(sc.path), "-R", "3", "--steps", "120", "--out", str(out)]) == 0
    title, disturbances = _title_and_disturbances(out)
    drawn = ", ".join(str(d) for d in sc.transport.delays)
    assert "Procedure 2" in title and drawn in title and "d_n = 12" in title
    assert [d.step for d in disturbances] == [90]
    fig = figure_levels(np.zeros((2, 121, 12)), title=title, disturbances=disturbances)
    for ax in fig.axes:
        marks = [ln for ln in ax.lines if ln.get_gid() == DISTURBANCE_GID]
        assert [float(ln.get_xdata()[0]) for ln in marks] == [90.0]
    # A run shorter than the scenario: the disturbance beyond its end is not marked.
    fig = figure_levels(np.zeros((2, 61, 12)), disturbances=disturbances)
    assert not [ln for ax in fig.axes for ln in ax.lines if ln.get_gid() == DISTURBANCE_GID]
    assert main(["plot", str(out), "--out", str(tmp_path / "levels.png")]) == 0
    img = Image.open(tmp_path / "levels.png")
    assert img.info["dpi"] == pytest.approx((DPI, DPI), abs=0.5)
