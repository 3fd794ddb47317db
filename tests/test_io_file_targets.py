"""A file given to a command (plot --out, rerun --out, run --rerun, bench --json) never
overwrites a file of a results directory: refused in one line, exit 2, before the work."""

from __future__ import annotations

import json
import types

import pytest

from swarmsim.cli.main import main

RUN = ["run", "paper/case-1", "-R", "2", "--steps", "6", "-q"]
#: What `swarmsim run` writes into its results directory (aggregate model).
RUN_FILES = ("summary.json", "trajectories.parquet", "routes.parquet", "scenario.toml")


def _listing(d):
    return {p.name: p.read_bytes() for p in sorted(d.iterdir()) if p.is_file()}


@pytest.fixture
def results(tmp_path):
    out = tmp_path / "r"
    assert main([*RUN, "--out", str(out)]) == 0
    return out


def _refused(capsys, option: str, name: str) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert f"{option} = " in err and name in err and "name another file" in err
    return err


@pytest.mark.parametrize("name", [*RUN_FILES, ".swarmsim.json"])
def test_plot_never_overwrites_a_file_of_the_run(results, capsys, name):
    before = _listing(results)
    assert main(["plot", str(results), "--out", str(results / name)]) == 2
    _refused(capsys, "--out", name)
    assert _listing(results) == before


def test_plot_may_write_its_figure_or_a_new_name_into_the_results(results, capsys):
    assert main(["plot", str(results)]) == 0  # DIR/levels.png, the default
    assert main(["plot", str(results), "--out", str(results / "levels.png")]) == 0  # again
    assert main(["plot", str(results), "--out", str(results / "mine.png")]) == 0
    assert (results / "mine.png").read_bytes()[:4] == b"\x89PNG"


def test_plot_refuses_a_directory_as_its_file(results, capsys):
    assert main(["plot", str(results), "--out", str(results)]) == 2
    assert "is a directory; name a file" in capsys.readouterr().err


def test_files_of_other_commands_and_of_older_results_are_protected_too(tmp_path, results, capsys):
    paper = tmp_path / "paper"  # a paper directory written before manifests existed
    paper.mkdir()
    (paper / "report.md").write_text("# report")
    (paper / "table1.csv").write_text("case\n1\n")
    assert main(["plot", str(results), "--out", str(paper / "table1.csv")]) == 2
    _refused(capsys, "--out", "table1.csv")
    assert (paper / "table1.csv").read_text() == "case\n1\n"
    sweep = tmp_path / "sweep"  # a sweep's directory: its manifest has a fingerprint
    sweep.mkdir()
    (sweep / "manifest.json").write_text(json.dumps({"fingerprint": "abc", "points": {}}))
    (sweep / "points.csv").write_text("point\n0\n")
    for name in ("points.csv", "manifest.json"):
        for drawn in (results, sweep):  # a run's figure, or the sweep's own map
            assert main(["plot", str(drawn), "--out", str(sweep / name)]) == 2
            _refused(capsys, "--out", name)
    assert (sweep / "points.csv").read_text() == "point\n0\n"


def test_rerun_never_overwrites_another_directorys_results(tmp_path, results, capsys):
    other = tmp_path / "other"
    assert main([*RUN, "--out", str(other)]) == 0
    before = _listing(other)
    assert main(["rerun", str(results), "--out", str(other / "summary.json"), "-q"]) == 2
    _refused(capsys, "--out", "summary.json")
    assert _listing(other) == before


def test_run_rerun_never_overwrites_another_directorys_results(tmp_path, results, capsys):
    before = _listing(results)
    new = tmp_path / "new"
    rrd = results / "trajectories.parquet"
    assert main([*RUN, "--out", str(new), "--rerun", str(rrd)]) == 2
    _refused(capsys, "--rerun", "trajectories.parquet")
    assert _listing(results) == before and not new.exists()  # refused before the run


def test_bench_json_never_overwrites_results_and_is_refused_before_the_work(
    results, monkeypatch, capsys
):
    ran = []
    fake = types.SimpleNamespace(run_benchmarks=lambda quick: ran.append(quick) or [])
    import importlib

    real = importlib.import_module

    def suites(name, *args):  # the benchmark suites only (swarmsim.bench.SUITES)
        return fake if name == "swarmsim.bench.aggregate" else real(name, *args)

    monkeypatch.setattr(importlib, "import_module", suites)
    before = _listing(results)
    target = results / "summary.json"
    assert main(["bench", "--suite", "aggregate", "--quick", "--json", str(target)]) == 2
    _refused(capsys, "--json", "summary.json")
    assert _listing(results) == before and ran == []
    assert (
        main(["bench", "--suite", "aggregate", "--quick", "--json", str(results / "b.json")]) == 0
    )
    assert ran == [True]
