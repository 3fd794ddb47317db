"""The flat API (``import swarmsim as ss``): the snippet of issue 11 runs as written and its
results equal the command line's; overrides validate as a file does; imports stay lazy."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pandas as pd
import pytest

import swarmsim as ss
from swarmsim import errors
from swarmsim.cli.main import main
from swarmsim.scenario.builtin import resolve_scenario

HEAVY = ("numpy", "scipy", "pandas", "numba", "matplotlib", "rerun", "xarray", "networkx")


def _python(code: str) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter without a matplotlib backend chosen by the env."""
    env = {k: v for k, v in os.environ.items() if k != "MPLBACKEND"}
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )


@pytest.fixture(scope="module")
def snippet(tmp_path_factory):
    """The snippet of issue 11 section 1, as written, and the same run by `swarmsim run`."""
    sc = ss.load_scenario("paper/case-2-3")
    sc2 = sc.with_overrides({"control.gain": 0.5, "transport.delay": 3, "control.nominal_delay": 3})
    res = ss.simulate(sc, replicates=200, seed=4)
    out = tmp_path_factory.mktemp("cli") / "case-2-3"
    assert main(["run", "paper/case-2-3", "-R", "200", "--seed", "4", "--out", str(out), "-q"]) == 0
    return sc, sc2, res, out


def test_to_pandas_equals_the_commands_trajectories(snippet):
    _, _, res, out = snippet
    pd.testing.assert_frame_equal(res.to_pandas(), pd.read_parquet(out / "trajectories.parquet"))


def test_summary_equals_the_commands_summary_json(snippet):
    _, _, res, out = snippet
    on_disk = json.loads((out / "summary.json").read_text())
    mine = json.loads(json.dumps(res.summary()))  # tuples become lists, as in the file
    # wall_s is the wall time of each run (seconds): a measurement, not a result
    assert on_disk.pop("wall_s") > 0 and mine.pop("wall_s") > 0
    assert mine == on_disk
    assert mine["replicates"] == 200 and mine["seed"] == 4 and mine["model"] == "aggregate"


def test_to_xarray_dims_coords_attrs(snippet):
    sc, _, res, _ = snippet
    da = res.to_xarray()
    assert da.dims == ("replicate", "step", "pp", "buffer")
    assert da.shape == (200, sc.steps + 1, 6, 2)
    assert da.coords["pp"].values.tolist() == [1, 2, 3, 4, 5, 6]
    assert da.coords["buffer"].values.tolist() == ["input", "output"]
    assert da.coords["step"].values[-1] == sc.steps
    for key, value in res.design.to_dict().items():
        assert da.attrs[key] == value
    assert da.attrs["units"] == "units of material"
    # the labelled array holds the same numbers as the tidy frame, at the same labels
    frame = res.to_pandas().set_index(["replicate", "step", "pp", "buffer"])["level"]
    for r, t, pp, b in [(0, 0, 1, "input"), (17, 150, 4, "output"), (199, 300, 6, "input")]:
        assert float(da.sel(replicate=r, step=t, pp=pp, buffer=b)) == frame.loc[(r, t, pp, b)]
    # initial levels of the scenario file at step 0
    np.testing.assert_array_equal(
        da.sel(replicate=3, step=0, buffer="input").values, sc.factory.input_levels
    )


def test_plot_is_the_swarmsim_plot_figure(snippet):
    import matplotlib.image
    from matplotlib.figure import Figure

    _, _, res, out = snippet
    fig = res.plot()
    assert isinstance(fig, Figure)
    assert main(["plot", str(out)]) == 0
    cli = matplotlib.image.imread(out / "levels.png")
    dpi = cli.shape[1] / fig.get_size_inches()[0]
    png = out.parent / "api.png"
    fig.savefig(png, dpi=dpi, format="png")
    mine = matplotlib.image.imread(png)
    assert mine.shape == cli.shape
    np.testing.assert_array_equal(mine, cli)
    with pytest.raises(ValueError, match=r"replicates 0\.\.199"):
        res.plot(replicate=200)


def test_overrides_follow_through_every_derived_field(snippet):
    sc, sc2, _, _ = snippet
    assert sc2.control.gain == 0.5 and sc2.control.nominal_delay == 3
    np.testing.assert_array_equal(sc2.transport.delays, np.full(6, 3))
    # derived from the delays: the factory's route delays and the design
    np.testing.assert_array_equal(sc2.factory.route_delays, np.full(6, 3))
    d2 = ss.design(sc2).to_dict()
    assert d2["delays"] == [3] * 6 and d2["nominal_delay"] == [3] * 6 and d2["gain"] == [0.5] * 6
    assert d2["gamma_m"] != ss.design(sc).to_dict()["gamma_m"]
    # the original is untouched
    assert sc.control.gain == 0.75 and sc.transport.delays.tolist() == [5] * 6
    assert sc2.name == sc.name and sc2.path is None and sc2.source.endswith("(with overrides)")


def test_overrides_equal_the_same_edit_in_the_file(tmp_path):
    """An override gives the scenario that the edited file gives (drawn delays included)."""
    base = resolve_scenario("paper/case-3-2")
    text = base.read_text()
    assert "seed = 1\n" in text and "gain = 0.75" in text
    edited = tmp_path / "edited.toml"
    edited.write_text(text.replace("seed = 1\n", "seed = 9\n").replace("gain = 0.75", "gain = 0.4"))
    from_file = ss.load_scenario(edited)
    over = ss.load_scenario("paper/case-3-2").with_overrides({"seed": 9, "control.gain": 0.4})
    assert over.seed == 9 and over.control.gain == 0.4
    np.testing.assert_array_equal(over.transport.delays, from_file.transport.delays)
    np.testing.assert_array_equal(over.factory.route_delays, from_file.factory.route_delays)
    assert ss.design(over).to_dict() == ss.design(from_file).to_dict()
    # the seed decides the per-route draws: a different seed draws other delays
    assert over.transport.delays.tolist() != ss.load_scenario(base).transport.delays.tolist()


@pytest.mark.parametrize(
    ("overrides", "key", "allowed"),
    [
        ({"control.gain": -1}, "control.gain", "> 0"),
        ({"control.gian": 1}, "control.gian", "unknown key"),
        ({"transport.delay": 2.5}, "transport.delay", "integer"),
        ({"steps": True}, "steps", "integer"),
        ({"flows[1].buffer": "middle"}, "flows[1].buffer", "'input', 'output'"),
        ({"vehicles.fleet": 0}, "vehicles.fleet", "integer number of vehicles"),
        ({"steps.count": 3}, "steps.count", "steps is not a table"),
        ({"disturbances[4].amount": 1.0}, "disturbances[4].amount", "has 1 entry"),
        ({"control..gain": 1}, "control..gain", "dotted key"),
        ({"control.law": "procedure1"}, "control.nominal_delay", "only allowed with law"),
    ],
)
def test_override_errors_name_the_dotted_key(overrides, key, allowed):
    sc = ss.load_scenario("paper/case-2-3")
    with pytest.raises(ss.ScenarioError, match="with overrides") as info:
        sc.with_overrides(overrides)
    assert info.value.key == key
    assert allowed in info.value.allowed
    assert info.value.source.startswith(str(resolve_scenario("paper/case-2-3")))


def test_override_error_is_the_files_error(tmp_path):
    """The message of an override is the one the same line in a file gets."""
    text = resolve_scenario("paper/case-2-3").read_text().replace("gain = 0.75", "gain = -1")
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    with pytest.raises(ss.ScenarioError) as from_file:
        ss.load_scenario(bad)
    with pytest.raises(ss.ScenarioError) as from_override:
        ss.load_scenario("paper/case-2-3").with_overrides({"control.gain": -1})
    assert (from_override.value.key, from_override.value.value, from_override.value.allowed) == (
        from_file.value.key,
        from_file.value.value,
        from_file.value.allowed,
    )


def test_override_values_indices_removal_and_numpy():
    sc = ss.load_scenario("paper/case-2-3")
    # None removes a key: Procedure 1 has no compensator, so nominal_delay must go
    p1 = sc.with_overrides({"control.law": "procedure1", "control.nominal_delay": None})
    assert p1.control.law == "procedure1" and p1.control.nominal_delay is None
    # 1-based indices into lists; NumPy values from a sweep are taken as the file's numbers
    sc3 = sc.with_overrides(
        {"factory.input_levels[2]": np.float64(7.5), "transport.delay": np.int64(4)}
    )
    assert sc3.factory.input_levels[1] == 7.5 and sc3.factory.input_levels[0] == 15
    assert sc3.transport.delays.tolist() == [4] * 6
    # a new table is created as writing it into the file would
    v = sc.with_overrides({"vehicles.mode": "physical", "vehicles.fleet": 12})
    assert v.vehicle_config().mode == "physical" and v.vehicle_config().fleet == 12
    # chained overrides keep one suffix on the source, and compose
    chained = sc3.with_overrides({"control.gain": 0.6})
    assert chained.source.count("(with overrides)") == 1
    assert chained.control.gain == 0.6 and chained.transport.delays.tolist() == [4] * 6


def test_scenario_without_raw_table_refuses_overrides():
    import dataclasses

    sc = dataclasses.replace(ss.load_scenario("paper/case-1"), raw={})
    with pytest.raises(ss.SwarmsimError, match="no raw table"):
        sc.with_overrides({"control.gain": 0.5})


def test_load_scenario_names_paths_and_mappings(tmp_path):
    path = resolve_scenario("examples/star-fork-join")
    assert ss.load_scenario(path).name == ss.load_scenario("examples/star-fork-join").name
    table = {
        "name": "tiny",
        "steps": 20,
        "factory": {"topology": "graph", "routes": [[1, 2], [2, 1]], "production_gain": 0.1},
        "control": {"law": "procedure1", "gain": 0.5},
    }
    sc = ss.load_scenario(table)
    assert sc.factory.n_routes == 2 and sc.source == "<memory>"
    with pytest.raises(ss.ScenarioError, match="built-in names are"):
        ss.load_scenario("paper/no-such-case")
    with pytest.raises(ss.ScenarioError) as info:
        ss.load_scenario({**table, "vehicles": {"fleat": 3}})
    assert info.value.key == "vehicles.fleat"


def test_vehicle_level_equals_the_command(tmp_path):
    res = ss.simulate("paper/case-2-3", replicates=3, seed=2, steps=40, model="vehicle")
    out = tmp_path / "veh"
    argv = ["run", "paper/case-2-3", "--model", "vehicle", "-R", "3", "--seed", "2"]
    assert main([*argv, "--steps", "40", "--out", str(out), "-q"]) == 0
    pd.testing.assert_frame_equal(res.to_pandas(), pd.read_parquet(out / "trajectories.parquet"))
    on_disk = json.loads((out / "summary.json").read_text())
    mine = json.loads(json.dumps(res.summary()))
    for s in (on_disk, mine):
        s.pop("wall_s"), s.pop("wall_s_simulation")
    assert mine == on_disk and mine["model"] == "vehicle"
    da = res.to_xarray()
    assert da.dims == ("replicate", "step", "pp", "buffer") and da.shape == (3, 41, 6, 2)
    assert da.attrs["model"] == "vehicle"


def test_simulate_refuses_bad_arguments():
    with pytest.raises(ValueError, match="model = 'floor'"):
        ss.simulate("paper/case-1", model="floor")
    with pytest.raises(ValueError, match="fleet: apply to model = 'vehicle' only"):
        ss.simulate("paper/case-1", fleet=3)
    with pytest.raises(ValueError, match="seed"):
        ss.simulate("paper/case-1", seed=-1)
    with pytest.raises(ValueError, match="replicates"):
        ss.simulate("paper/case-1", replicates=0)


def test_check_report_ok_results_and_table():
    bad = ss.check("paper/case-2-1", montecarlo=False, random_states=200)
    assert bad.ok is False and bad.exit_status == 1
    assert "network" in [r.name for r in bad.violated]
    table = bad.to_pandas()
    assert len(table) == len(bad.results) and set(table["verdict"]) >= {"violated"}
    good = ss.check("paper/case-2-3", montecarlo=False, random_states=200, adversarial_starts=2)
    assert good.ok is True and good.exit_status == 0 and not good.violated


def test_compare_returns_a_comparison():
    cmp = ss.compare("paper/case-2-3", replicates=20, steps=60, ks_steps=[30, 60])
    assert isinstance(cmp, ss.Comparison)
    assert cmp.to_dict()["replicates"] == [20, 20]
    assert cmp.predicts == (cmp.mean_abs_mean_difference <= 0.5)
    strict = ss.compare("paper/case-2-3", replicates=20, steps=60, ks_steps=[30], tol=1e-9)
    assert strict.verdict == "departs"  # two ensembles never agree to 1e-9 units
    with pytest.raises(ValueError, match="replicates = 1"):
        ss.compare("paper/case-2-3", replicates=1)


def test_errors_are_importable_from_the_top_level():
    assert ss.ScenarioError is errors.ScenarioError
    assert ss.SwarmsimError is errors.SwarmsimError
    assert ss.FactoryError is errors.FactoryError and ss.DesignError is errors.DesignError
    assert issubclass(ss.RecordingError, ss.SwarmsimError)
    for name in ss.__all__:
        assert getattr(ss, name) is not None
    assert set(ss.__all__) <= set(dir(ss))
    with pytest.raises(AttributeError, match="no attribute 'simulat'"):
        _ = ss.simulat


def test_import_swarmsim_is_lazy():
    """`import swarmsim` and the errors import no heavy library; the first function does."""
    done = _python(
        f"""
        import sys
        import swarmsim as ss
        ss.ScenarioError, ss.SwarmsimError, ss.__version__
        heavy = [m for m in {HEAVY!r} if m in sys.modules]
        assert not heavy, heavy
        ss.load_scenario("paper/case-1")
        assert "numpy" in sys.modules
        assert "rerun" not in sys.modules and "matplotlib" not in sys.modules
        print("ok")
        """
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "ok"


def test_the_library_never_selects_a_matplotlib_backend():
    """Importing the figure modules and running the API leaves the backend unresolved, and
    a backend the user chose stays chosen through res.plot()."""
    done = _python(
        """
        import matplotlib
        import swarmsim as ss
        import swarmsim.plotting, swarmsim.analysis.paper, swarmsim.analysis.compare
        import swarmsim.analysis.sweep
        res = ss.simulate("paper/case-1", replicates=2, steps=20)
        res.summary(), res.to_xarray()
        assert matplotlib.rcParams._get_backend_or_none() is None, matplotlib.get_backend()
        matplotlib.use("svg")
        res.plot()
        assert matplotlib.get_backend() == "svg", matplotlib.get_backend()
        print("ok")
        """
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "ok"


def test_a_chunk_keeps_the_ensembles_replicate_numbers():
    from swarmsim.aggregate import simulate_aggregate

    sc = ss.load_scenario("paper/case-1")
    whole = ss.simulate(sc, replicates=5, seed=3, steps=30).to_xarray()
    chunk = simulate_aggregate(sc, 2, 3, 30, first_replicate=3).to_xarray()
    assert chunk.coords["replicate"].values.tolist() == [3, 4]
    np.testing.assert_array_equal(chunk.values, whole.sel(replicate=[3, 4]).values)
