"""The scripts of examples/ run to their end (like Mesa's test_examples): each in a fresh
interpreter, with small replicate counts, in an empty working directory, Agg backend."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("*.py"))
#: Small runs: each script takes --replicates (and these extra arguments).
ARGS = {"vehicles_vs_aggregate.py": ["--steps", "80"]}


def _run(script: Path, cwd: Path, replicates: int) -> subprocess.CompletedProcess:
    env = {**os.environ, "MPLBACKEND": "Agg"}
    argv = [
        sys.executable,
        str(script),
        "--replicates",
        str(replicates),
        *ARGS.get(script.name, []),
    ]
    return subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True, timeout=600)


def test_there_are_examples():
    names = {p.name for p in EXAMPLES}
    assert {
        "simulate_and_plot.py",
        "new_factory_from_networkx.py",
        "vehicles_vs_aggregate.py",
    } <= names


@pytest.mark.parametrize("script", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_example_runs(script, tmp_path):
    done = _run(script, tmp_path, replicates=6)
    assert done.returncode == 0, f"{script.name} failed:\n{done.stderr[-3000:]}"
    assert done.stdout.strip(), f"{script.name} printed nothing"


def test_simulate_and_plot_writes_its_figure(tmp_path):
    done = _run(ROOT / "examples" / "simulate_and_plot.py", tmp_path, replicates=4)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "levels.png").stat().st_size > 10_000


def test_the_networkx_example_finds_the_broken_dead_zone(tmp_path):
    """Its design holds and half its dead zone is caught by the check (what it shows)."""
    done = _run(ROOT / "examples" / "new_factory_from_networkx.py", tmp_path, replicates=4)
    assert done.returncode == 0, done.stderr
    assert "no applicable check violated: True" in done.stdout
    assert "with half the dead zone: violated" in done.stdout
