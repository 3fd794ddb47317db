"""``SweepResult.plot`` of a time to an event (settling, recovery) draws the Kaplan-Meier
median with its interval, not the mean, which is NaN wherever a replicate never got there,
and marks the points where more than half never did instead of leaving holes."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pandas as pd
import pytest

from swarmsim.sweep.metrics import ensemble_row
from swarmsim.sweep.result import plot_points

NAN = np.nan
HORIZON = 100
# settling steps of 5 replicates per point (NaN: did not settle by the horizon) and the
# Kaplan-Meier median by hand: the first step at which at most half are still unsettled
SETTLING = {
    0.5: ([5, 6, 7, 8, 9], 7.0),  # all settled: the median is the middle one
    0.75: ([10, 20, 30, NAN, NAN], 30.0),  # S = 0.8, 0.6, 0.4 after 10, 20, 30
    1.0: ([10, NAN, NAN, NAN, NAN], NAN),  # S never reaches 1/2 before the horizon
}


def _points(delays=(3,)) -> pd.DataFrame:
    rows = []
    for delay in delays:
        for p, (gain, (times, _)) in enumerate(SETTLING.items()):
            per = pd.DataFrame(
                {"settling_step": np.asarray(times, float) + delay, "spread_final": [1.0 + p] * 5}
            )
            per.attrs["horizons"] = {"settling_step": HORIZON}
            rows.append({"control.gain": gain, "transport.delay": delay, **ensemble_row(per)})
    return pd.DataFrame(rows)


def _medians(delay):
    return np.array([m + delay for _, m in SETTLING.values()])


def test_the_points_table_holds_nan_means_where_some_never_settled():
    pts = _points()
    assert np.isnan(pts["settling_step_mean"].to_numpy()[1:]).all()
    np.testing.assert_array_equal(pts["settling_step_median"].to_numpy(), _medians(3))


def test_lines_draw_the_median_and_mark_where_it_is_not_reached():
    fig = plot_points(_points(), ["control.gain"], "settling_step")
    (ax,) = fig.axes
    drawn = ax.lines[0]  # the errorbar's data line
    np.testing.assert_array_equal(drawn.get_xdata(), [0.5, 0.75, 1.0])
    np.testing.assert_array_equal(drawn.get_ydata(), _medians(3))
    assert "median" in ax.get_ylabel()
    # an arrow out of the top for each drawn median whose interval is open above
    pts = _points()
    open_top = np.isinf(pts["settling_step_median_ci_high"]) & pts["settling_step_median"].notna()
    arrows = [a for a in ax.texts if getattr(a, "arrow_patch", None) is not None]
    assert open_top.sum() >= 1
    assert sorted(a.xyann[0] for a in arrows) == sorted(pts.loc[open_top, "control.gain"])
    marks = [ln for ln in ax.lines if ln.get_marker() == "^"]
    assert len(marks) == 1 and list(marks[0].get_xdata()) == [1.0]
    assert marks[0].get_color() == "red"
    (text,) = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "median not reached" in text and "never settled" in text


def test_lines_of_an_ordinary_metric_keep_the_mean_and_no_marks():
    fig = plot_points(_points(), ["control.gain"], "spread_final")
    (ax,) = fig.axes
    np.testing.assert_array_equal(ax.lines[0].get_ydata(), [1.0, 2.0, 3.0])
    assert "mean" in ax.get_ylabel() and ax.get_legend() is None
    assert not [ln for ln in ax.lines if ln.get_marker() == "^"]


def test_heatmap_shows_the_median_and_a_marked_cell_where_not_reached():
    fig = plot_points(_points(delays=(3, 5)), ["control.gain", "transport.delay"], "settling_step")
    ax = fig.axes[0]
    grid = ax.images[0].get_array().filled(NAN)
    np.testing.assert_array_equal(grid, np.vstack([_medians(3), _medians(5)]))
    texts = {(t.get_position(), t.get_text()) for t in ax.texts}
    for i in (0, 1):  # the gain 1.0 column, both delays: 1 of 5 settled
        assert ((2, i), "median not\nreached\n(20% settled)") in texts
    # the median's interval from the table, open above (its upper end lies past the run)
    pts = _points(delays=(3,))
    lo, hi = pts.loc[1, ["settling_step_median_ci_low", "settling_step_median_ci_high"]]
    assert np.isinf(hi) and np.isfinite(lo)
    assert ((1, 0), f"33\n[{lo:.3g}, ∞]") in texts
    hatched = [p for p in ax.patches if p.get_hatch() == "//"]
    assert sorted(p.get_xy() for p in hatched) == [(1.5, -0.5), (1.5, 0.5)]
    assert "Kaplan-Meier median" in fig.axes[1].get_ylabel()


@pytest.mark.parametrize("metric", ["settling_step", "spread_final"])
def test_every_point_is_drawn_or_marked(metric):
    pts = _points()
    (ax,) = plot_points(pts, ["control.gain"], metric).axes
    shown = set(ax.lines[0].get_xdata()[np.isfinite(ax.lines[0].get_ydata())])
    shown |= {x for ln in ax.lines if ln.get_marker() == "^" for x in ln.get_xdata()}
    assert shown == set(pts["control.gain"])
