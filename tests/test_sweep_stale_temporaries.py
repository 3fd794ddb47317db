"""A sweep killed (SIGKILL) while it wrote its manifest or points.csv leaves the writer's
temporary file behind; the sweep started again removes it, so the finished directory holds
what an uninterrupted sweep's holds (issue 10, item 6: nothing half-written survives)."""

from __future__ import annotations

from swarmsim.sweep import load_sweep, run_sweep

SWEEP = """
scenario = "paper/case-2-2"
replicates = 4
seed = 5
steps = 10
[grid]
"control.gain" = [0.5, 0.75]
"""


def _names(root):
    return sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.name != ".lock")


def test_a_resumed_sweep_removes_temporaries_a_killed_one_left(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(SWEEP)
    out = tmp_path / "killed"
    run_sweep(load_sweep(f), out, workers=1)
    clean = _names(out)
    # what atomic_path leaves when its writer is killed before the rename
    (out / ".manifest.json.8ejgytp2.json.tmp").write_text("{half")
    (out / "points" / ".points.csv.x1y2z3.csv.tmp").write_text("point,")
    run_sweep(load_sweep(f), out, workers=1)
    assert _names(out) == clean
    straight = tmp_path / "straight"
    run_sweep(load_sweep(f), straight, workers=1)
    assert _names(straight) == clean
