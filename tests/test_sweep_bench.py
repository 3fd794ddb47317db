"""The sweep benchmark suite (issue 10, item 8): rows well formed (quick, slow marker),
every target met (bench marker: `swarmsim bench --suite sweep` reports the same rows)."""

from __future__ import annotations

import math

import pytest

from swarmsim.bench.sweep import TARGETS, run_benchmarks

KEYS = {"name", "value", "unit", "target", "ok", "note"}


@pytest.mark.slow
def test_quick_rows_are_well_formed():
    rows = run_benchmarks(quick=True)
    judged = [r for r in rows if r["target"]]
    assert len(judged) == len(TARGETS)
    assert all(set(r) == KEYS for r in rows)
    assert all(math.isfinite(r["value"]) and r["value"] > 0 for r in rows)
    assert all(r["ok"] is None for r in rows)  # quick: shown, not judged
    # the reference row beside the vehicle level's ratio
    assert any("two independent halves" in r["name"] and r["target"] is None for r in rows)


@pytest.mark.bench
def test_sweep_targets():
    """End to end >= 1e8 (full) and 2e8 (reduced) buffer-steps/s, case 2-2, R = 10^4; a
    sweep >= 0.8x one run; vehicle level 2 workers >= 1.7x one; 10^5 reduced < 1 GiB."""
    rows = [r for r in run_benchmarks() if r["target"]]  # not the reference rows
    assert len(rows) == len(TARGETS)
    assert all(r["ok"] is not None for r in rows)
    assert all(r["ok"] for r in rows), [r for r in rows if not r["ok"]]


def test_a_paired_figure_is_the_median_of_the_rounds_ratios():
    """Each round's two commands ran side by side: the figure is the median of the rounds'
    ratios, not the ratio of the two medians (which pairs times from different rounds)."""
    from swarmsim.bench.sweep import _paired

    ones, manys = [1.0, 3.0, 10.0], [1.25, 4.0, 10.0]  # ratios 0.8, 0.75, 1.0
    value, each = _paired(ones, manys)
    assert value == pytest.approx(0.8)
    assert value != pytest.approx(3.0 / 4.0)  # the ratio of the medians
    assert each == "0.80, 0.75, 1.00"
    with pytest.raises(ValueError):
        _paired([1.0, 2.0], [1.0])
