"""The TOML scenario loader: validation errors, defaults, delays, flows and built-in names.

Expected values are written down by hand from the schema (issue 2, item 6) and the state
convention of NOTES.md (x = [x_I^1, x_O^1, x_I^2, x_O^2, ...]), not taken from the loader.
"""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scenario_tables import procedure2_cycle
from scipy import stats

from swarmsim.errors import ScenarioError
from swarmsim.rng import scenario_stream
from swarmsim.scenario import builtin as builtin_mod
from swarmsim.scenario import (
    builtin_names,
    load_scenario,
    parse_scenario,
    resolve_scenario,
)

# ---------------------------------------------------------------------- helpers


def _toml_value(v: Any) -> str:
    """A TOML inline value for the subset used here (tomllib has no writer)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(type(v))


def to_toml(table: dict[str, Any]) -> str:
    """Every key at the top level, tables and arrays of tables inline (valid TOML 1.0)."""
    return "".join(f"{k} = {_toml_value(v)}\n" for k, v in table.items())


def paper_table() -> dict[str, Any]:
    """A valid scenario: the paper's case 2-3, written out by hand."""
    return procedure2_cycle(
        "bad-case",
        "test scenario",
        300,
        [15, 40, 30, 10, 5, 2],
        [27, 25, 2, 15, 30, 17],
        delay=5,
        disturbance=(150, 4, -15.0),
    )


def graph_table(routes: list[list[int]], **factory: Any) -> dict[str, Any]:
    """A valid ``topology = "graph"`` scenario with scalar levels (any N)."""
    t = paper_table()
    t["factory"] = {
        "topology": "graph",
        "routes": routes,
        "production_gain": 0.1,
        "input_levels": 1.0,
        "output_levels": 2.0,
        **factory,
    }
    t["flows"] = []
    t["disturbances"] = []
    return t


def write(tmp_path: Path, table: dict[str, Any], name: str = "bad-scenario.toml") -> Path:
    path = tmp_path / name
    path.write_text(to_toml(table), encoding="utf-8")
    return path


def test_helper_writes_a_valid_scenario(tmp_path):
    """The base of the error table loads, so each error below comes from its one change."""
    s = load_scenario(write(tmp_path, paper_table()))
    assert s.name == "bad-case"
    assert s.steps == 300


# ---------------------------------------------------------------------- error table

Mut = Callable[[dict[str, Any]], None]


def _set(path: str, value: Any) -> Mut:
    """Mutation setting the dotted ``path`` (list items as ``flows.0``) to ``value``."""

    def mutate(t: dict[str, Any]) -> None:
        *parents, last = path.split(".")
        node: Any = t
        for p in parents:
            node = node[int(p)] if isinstance(node, list) else node[p]
        if isinstance(node, list):
            node[int(last)] = value
        else:
            node[last] = value

    return mutate


def _del(path: str) -> Mut:
    def mutate(t: dict[str, Any]) -> None:
        *parents, last = path.split(".")
        node: Any = t
        for p in parents:
            node = node[int(p)] if isinstance(node, list) else node[p]
        del node[last]

    return mutate


def _replace(table: Callable[[], dict[str, Any]]) -> Mut:
    def mutate(t: dict[str, Any]) -> None:
        t.clear()
        t.update(table())

    return mutate


def _both(*muts: Mut) -> Mut:
    def mutate(t: dict[str, Any]) -> None:
        for m in muts:
            m(t)

    return mutate


# (id, mutation, dotted key in the message, value as the message shows it, a word of "allowed")
ERRORS: list[tuple[str, Mut, str, str, str]] = [
    ("unknown-top", _set("colour", "red"), "colour", "'red'", "unknown key"),
    ("unknown-factory", _set("factory.sise", 6), "factory.sise", "6", "unknown key"),
    ("unknown-control", _set("control.gian", 0.75), "control.gian", "0.75", "unknown key"),
    ("unknown-transport", _set("transport.delays", 5), "transport.delays", "5", "unknown key"),
    ("unknown-flow", _set("flows.0.rat", 0.05), "flows[1].rat", "0.05", "unknown key"),
    (
        "unknown-disturbance",
        _set("disturbances.0.when", 3),
        "disturbances[1].when",
        "3",
        "unknown key",
    ),
    (
        "unknown-delay-range",
        _set("transport.delay", {"min": 8, "max": 12, "per": "route", "median": 10}),
        "transport.delay.median",
        "10",
        "unknown key",
    ),
    (
        "uniform-delay-mean",
        _set("transport.delay", {"min": 8, "max": 12, "per": "trip", "mean": 10}),
        "transport.delay.mean",
        "10",
        'only allowed with distribution = "geometric"',
    ),
    (
        "uniform-delay-no-max",
        _set("transport.delay", {"min": 8, "per": "trip"}),
        "transport.delay.max",
        "<missing>",
        'required with distribution = "uniform"',
    ),
    (
        "delay-distribution-unknown",
        _set("transport.delay", {"min": 8, "max": 12, "per": "trip", "distribution": "pareto"}),
        "transport.delay.distribution",
        "'pareto'",
        "one of 'uniform', 'geometric'",
    ),
    (
        "geometric-no-mean",
        _set("transport.delay", {"min": 2, "per": "trip", "distribution": "geometric"}),
        "transport.delay.mean",
        "<missing>",
        'required with distribution = "geometric"',
    ),
    (
        "geometric-mean-below-min",
        _set("transport.delay", {"min": 5, "mean": 4, "per": "trip", "distribution": "geometric"}),
        "transport.delay.mean",
        "4",
        ">= 5",
    ),
    (
        "geometric-mean-bool",
        _set(
            "transport.delay", {"min": 0, "mean": True, "per": "trip", "distribution": "geometric"}
        ),
        "transport.delay.mean",
        "True",
        "finite number",
    ),
    (
        "geometric-max-at-midpoint",
        _set(
            "transport.delay",
            {"min": 2, "mean": 10, "max": 18, "per": "trip", "distribution": "geometric"},
        ),
        "transport.delay.max",
        "18",
        "an integer above 2 mean - min = 18",
    ),
    (
        "geometric-max-below-min",
        _set(
            "transport.delay",
            {"min": 5, "mean": 5, "max": 4, "per": "trip", "distribution": "geometric"},
        ),
        "transport.delay.max",
        "4",
        ">= transport.delay.min = 5",
    ),
    (
        "geometric-default-max-too-long",
        _set(
            "transport.delay", {"min": 0, "mean": 20000, "per": "trip", "distribution": "geometric"}
        ),
        "transport.delay.mean",
        "20000",
        "give transport.delay.max",
    ),
    ("missing-name", _del("name"), "name", "<missing>", "required"),
    ("missing-gain", _del("control.gain"), "control.gain", "<missing>", "required"),
    ("name-path", _set("name", "a/b"), "name", "'a/b'", "letters"),
    ("steps-string", _set("steps", "300"), "steps", "'300'", "integer"),
    ("steps-zero", _set("steps", 0), "steps", "0", ">= 1"),
    ("steps-float", _set("steps", 300.0), "steps", "300.0", "integer"),
    ("seed-negative", _set("seed", -1), "seed", "-1", ">= 0"),
    ("factory-not-table", _set("factory", 6), "factory", "6", "table"),
    ("topology-unknown", _set("factory.topology", "ring"), "factory.topology", "'ring'", "cycle"),
    ("gain-bool", _set("control.gain", True), "control.gain", "True", "number"),
    ("gain-zero", _set("control.gain", 0.0), "control.gain", "0.0", "> 0"),
    ("gain-nan", _set("control.gain", float("nan")), "control.gain", "nan", "finite"),
    (
        "gain-list-length",
        _set("control.gain", [0.75, 0.75]),
        "control.gain",
        "[0.75, 0.75]",
        "6 values, one per route",
    ),
    ("h-one", _set("factory.production_gain", 1.0), "factory.production_gain", "1.0", "(0, 1)"),
    ("h-zero", _set("factory.production_gain", 0), "factory.production_gain", "0", "(0, 1)"),
    (
        "h-list-item",
        _set("factory.production_gain", [0.1, 0.1, 0.1, 0.1, 0.1, 1.5]),
        "factory.production_gain[6]",
        "1.5",
        "(0, 1)",
    ),
    (
        "h-string",
        _set("factory.production_gain", "0.1"),
        "factory.production_gain",
        "'0.1'",
        "number",
    ),
    (
        "levels-length",
        _set("factory.input_levels", [15, 40, 30, 10, 5]),
        "factory.input_levels",
        "[15, 40, 30, 10, 5]",
        "6 values, one per PP",
    ),
    (
        "levels-inf",
        _set("factory.output_levels", [27, 25, 2, float("inf"), 30, 17]),
        "factory.output_levels[4]",
        "inf",
        "finite",
    ),
    ("size-missing", _del("factory.size"), "factory.size", "<missing>", "required"),
    (
        "star-too-small",
        _both(_set("factory.topology", "star"), _set("factory.size", 2)),
        "factory.size",
        "2",
        ">= 3",
    ),
    (
        "routes-with-cycle",
        _set("factory.routes", [[1, 2], [2, 1]]),
        "factory.routes",
        "[[1, 2], [2, 1]]",
        "graph",
    ),
    ("law-unknown", _set("control.law", "pid"), "control.law", "'pid'", "procedure2"),
    (
        "normalizer-bad",
        _set("control.normalizer", "sigmoid"),
        "control.normalizer",
        "'sigmoid'",
        "arctan",
    ),
    (
        "linear-no-theta-max",
        _set("control.normalizer", "linear"),
        "control.theta_max",
        "<missing>",
        "linear",
    ),
    (
        "linear-theta-max-negative",
        _both(_set("control.normalizer", "linear"), _set("control.theta_max", -2.0)),
        "control.theta_max",
        "-2.0",
        "> 0",
    ),
    ("theta-max-with-arctan", _set("control.theta_max", 3.0), "control.theta_max", "3.0", "linear"),
    ("delta-negative", _set("control.delta", -1.0), "control.delta", "-1.0", ">= 0"),
    ("delta-word", _set("control.delta", "max"), "control.delta", "'max'", '"min"'),
    (
        "delta-with-consensus",
        _both(
            _set("control.law", "consensus"),
            _del("control.nominal_delay"),
            _set("control.delta", 1.0),
        ),
        "control.delta",
        "1.0",
        "no dead zone",
    ),
    (
        "nominal-delay-procedure1",
        _set("control.law", "procedure1"),
        "control.nominal_delay",
        "5",
        "procedure2",
    ),
    (
        "nominal-delay-consensus",
        _set("control.law", "consensus"),
        "control.nominal_delay",
        "5",
        "procedure2",
    ),
    (
        "nominal-delay-float",
        _set("control.nominal_delay", 5.5),
        "control.nominal_delay",
        "5.5",
        "integer",
    ),
    (
        "nominal-delay-length",
        _set("control.nominal_delay", [5, 5, 5]),
        "control.nominal_delay",
        "[5, 5, 5]",
        "one per PP",
    ),
    (
        "trip-needs-nominal-delay",
        _both(
            _del("control.nominal_delay"),
            _set("transport.delay", {"min": 8, "max": 12, "per": "trip"}),
        ),
        "control.nominal_delay",
        "<missing>",
        "trip",
    ),
    ("delay-float", _set("transport.delay", 5.5), "transport.delay", "5.5", "integer"),
    ("delay-negative", _set("transport.delay", -1), "transport.delay", "-1", ">= 0"),
    ("delay-bool", _set("transport.delay", True), "transport.delay", "True", "integer"),
    (
        "delay-list-length",
        _set("transport.delay", [5, 5, 5]),
        "transport.delay",
        "[5, 5, 5]",
        "one per route",
    ),
    (
        "delay-list-item",
        _set("transport.delay", [5, 5, 5, -2, 5, 5]),
        "transport.delay[4]",
        "-2",
        ">= 0",
    ),
    (
        "delay-min-above-max",
        _set("transport.delay", {"min": 12, "max": 8, "per": "route"}),
        "transport.delay.max",
        "8",
        "transport.delay.min = 12",
    ),
    (
        "delay-per-misspelt",
        _set("transport.delay", {"min": 8, "max": 12, "per": "routes"}),
        "transport.delay.per",
        "'routes'",
        "'trip'",
    ),
    (
        "delay-per-missing",
        _set("transport.delay", {"min": 8, "max": 12}),
        "transport.delay.per",
        "<missing>",
        "required",
    ),
    ("flows-not-array", _set("flows", 0.05), "flows", "0.05", "[[flows]]"),
    ("flow-pp-high", _set("flows.1.pp", 7), "flows[2].pp", "7", "1..6"),
    ("flow-pp-zero", _set("flows.0.pp", 0), "flows[1].pp", "0", "1..6"),
    ("flow-buffer", _set("flows.0.buffer", "middle"), "flows[1].buffer", "'middle'", "'output'"),
    ("flow-rate-string", _set("flows.1.rate", "-0.05"), "flows[2].rate", "'-0.05'", "number"),
    ("flow-missing-rate", _del("flows.0.rate"), "flows[1].rate", "<missing>", "required"),
    (
        "disturbance-step-high",
        _set("disturbances.0.step", 301),
        "disturbances[1].step",
        "301",
        "0..300",
    ),
    (
        "disturbance-step-negative",
        _set("disturbances.0.step", -1),
        "disturbances[1].step",
        "-1",
        "0..300",
    ),
    ("disturbance-pp", _set("disturbances.0.pp", 9), "disturbances[1].pp", "9", "1..6"),
    ("vehicles-not-table", _set("vehicles", 3), "vehicles", "3", "table"),
    (
        "graph-self-loop",
        _replace(lambda: graph_table([[1, 2], [2, 2], [2, 1]])),
        "factory.routes[2]",
        "[2, 2]",
        "self-loop",
    ),
    (
        "graph-duplicate-route",
        _replace(lambda: graph_table([[1, 2], [2, 1], [1, 2]])),
        "factory.routes[3]",
        "[1, 2]",
        "factory.routes[1]",
    ),
    (
        "graph-pp-on-no-route",
        _replace(lambda: graph_table([[1, 2], [2, 1]], size=3)),
        "factory.routes",
        "[[1, 2], [2, 1]]",
        "PP 3 is on none",
    ),
    (
        "graph-pp-out-of-range",
        _replace(lambda: graph_table([[1, 2], [2, 4]], size=3)),
        "factory.routes[2]",
        "[2, 4]",
        "1..3",
    ),
    (
        "graph-route-not-pair",
        _replace(lambda: graph_table([[1, 2], [2, 1, 3]])),
        "factory.routes[2]",
        "[2, 1, 3]",
        "pair",
    ),
    (
        "graph-routes-missing",
        _replace(lambda: graph_table([])),
        "factory.routes",
        "[]",
        "non-empty",
    ),
    (
        "graph-positions-length",
        _replace(lambda: graph_table([[1, 2], [2, 1]], positions=[[0, 0]])),
        "factory.positions",
        "[[0, 0]]",
        "one per PP",
    ),
    (
        "graph-position-not-pair",
        _replace(lambda: graph_table([[1, 2], [2, 1]], positions=[[0, 0], [1, 2, 3]])),
        "factory.positions[2]",
        "[1, 2, 3]",
        "[x, y]",
    ),
]


@pytest.mark.parametrize(
    ("mutate", "key", "shown", "allowed"),
    [pytest.param(m, k, v, a, id=i) for i, m, k, v, a in ERRORS],
)
def test_bad_input_names_file_key_value(tmp_path, mutate, key, shown, allowed):
    table = paper_table()
    mutate(table)
    path = write(tmp_path, table)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    err = info.value
    msg = str(err)
    assert str(path) in msg
    assert err.key == key
    assert f"{key} = {shown}" in msg
    assert allowed in msg


def test_toml_syntax_error_names_the_file(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text('name = "x"\nsteps = \n', encoding="utf-8")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert str(path) in str(info.value)
    assert "line 2" in str(info.value)
    assert "TOML" in str(info.value)


def test_scenario_error_is_a_value_error(tmp_path):
    table = paper_table()
    table["steps"] = -3
    with pytest.raises(ValueError, match="steps = -3"):
        load_scenario(write(tmp_path, table))


def test_parse_scenario_uses_the_given_source():
    table = paper_table()
    table["seed"] = "one"
    with pytest.raises(ScenarioError, match=r"^<inline>: seed = 'one'"):
        parse_scenario(table, "<inline>")


# ---------------------------------------------------------------------- positive cases


def minimal_table() -> dict[str, Any]:
    return {
        "name": "minimal",
        "steps": 10,
        "factory": {"topology": "cycle", "size": 3, "production_gain": 0.2},
        "control": {"law": "procedure1", "gain": 0.3},
    }


def test_defaults_of_optional_keys():
    s = parse_scenario(minimal_table(), "<mem>")
    assert s.seed == 0
    assert s.description == ""
    assert s.control.normalizer == "arctan"
    assert s.control.delta == "min"
    assert s.control.nominal_delay is None
    assert s.control.theta_max is None
    assert s.transport.kind == "fixed"
    assert s.transport.delays.tolist() == [0, 0, 0]
    assert s.factory.input_levels.tolist() == [0.0, 0.0, 0.0]
    assert s.factory.output_levels.tolist() == [0.0, 0.0, 0.0]
    assert s.flows == ()
    assert s.disturbances == ()
    assert s.vehicles == {}
    assert s.source == "<mem>"
    assert s.path is None


def test_flows_and_disturbances_land_on_the_right_rows():
    """NOTES.md: x = [I1, O1, I2, O2, I3, O3, I4, O4, I5, O5, I6, O6]."""
    s = parse_scenario(paper_table(), "<mem>")
    expected_flow = np.zeros(12)
    expected_flow[0] = 0.05  # I^1
    expected_flow[11] = -0.05  # O^6
    np.testing.assert_array_equal(s.flow_vector(), expected_flow)
    table = s.disturbance_table()
    assert list(table) == [150]
    expected_dist = np.zeros(12)
    expected_dist[7] = -15.0  # O^4
    np.testing.assert_array_equal(table[150], expected_dist)
    # The model stores 0-based PPs.
    assert [(f.pp, f.buffer) for f in s.flows] == [(0, "input"), (5, "output")]
    assert (s.disturbances[0].pp, s.disturbances[0].step) == (3, 150)


def test_levels_follow_pp_ids():
    s = parse_scenario(paper_table(), "<mem>")
    # x0 in NOTES.md order: I1, O1, I2, O2, ...
    assert s.factory.x0.tolist() == [15, 27, 40, 25, 30, 2, 10, 15, 5, 30, 2, 17]


def test_fixed_delay_list_follows_route_order():
    t = graph_table([[1, 2], [2, 3], [3, 1], [1, 3]])
    t["control"] = {"law": "procedure1", "gain": 0.5}
    t["transport"] = {"delay": [1, 2, 3, 7]}
    s = parse_scenario(t, "<mem>")
    assert s.transport.kind == "fixed"
    # The file's order, not networkx's (which groups edges by source: 1->3 before 2->3).
    assert s.factory.route_labels() == [[1, 2], [2, 3], [3, 1], [1, 3]]
    assert s.factory.route_delays.tolist() == [1, 2, 3, 7]
    np.testing.assert_array_equal(s.transport.delays, s.factory.route_delays)


def test_graph_positions_and_sizes():
    t = graph_table([[1, 2], [2, 3], [3, 1]], positions=[[0, 0], [10, 0], [5, 8.5]])
    s = parse_scenario(t, "<mem>")
    assert s.factory.n_pp == 3
    assert s.factory.pp_ids == (1, 2, 3)
    assert s.factory.positions.tolist() == [[0.0, 0.0], [10.0, 0.0], [5.0, 8.5]]
    assert s.factory.name == "bad-case"


def test_per_route_gain_delta_and_per_pp_nominal_delay():
    t = paper_table()
    t["control"]["gain"] = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]
    t["control"]["delta"] = [3, 3, 3, 3, 3, 3.5]
    t["control"]["nominal_delay"] = [5, 5, 5, 0, 5, 5]
    s = parse_scenario(t, "<mem>")
    assert s.control.gain == (0.1, 0.2, 0.3, 0.4, 0.5, 0.6)
    assert s.control.delta == (3.0, 3.0, 3.0, 3.0, 3.0, 3.5)
    assert s.control.nominal_delay == (5, 5, 5, 0, 5, 5)


def test_linear_normalizer_and_consensus():
    t = paper_table()
    t["control"] = {"law": "consensus", "normalizer": "linear", "theta_max": 2.5, "gain": 0.75}
    s = parse_scenario(t, "<mem>")
    assert s.control.law == "consensus"
    assert s.control.theta_max == 2.5
    assert s.control.delta == 0.0


def test_trip_delays():
    t = paper_table()
    t["transport"] = {"delay": {"min": 3, "max": 9, "per": "trip"}}
    s = parse_scenario(t, "<mem>")
    assert s.transport.kind == "trip"
    assert (s.transport.low, s.transport.high) == (3, 9)
    assert s.transport.delays.tolist() == [9] * 6  # the nominal upper bound
    assert s.factory.route_delays.tolist() == [9] * 6
    assert s.transport.max_delay == 9


def _route_table(seed: int, size: int, low: int = 8, high: int = 12) -> dict[str, Any]:
    t = minimal_table()
    t["seed"] = seed
    t["factory"]["size"] = size
    t["transport"] = {"delay": {"min": low, "max": high, "per": "route"}}
    return t


def test_route_delays_drawn_once_from_the_scenario_stream():
    a = parse_scenario(_route_table(1, 6), "<mem>")
    b = parse_scenario(_route_table(1, 6), "<mem>")
    assert a.transport.kind == "route"
    assert (a.transport.low, a.transport.high) == (8, 12)
    assert a.transport.delays.dtype.kind == "i"
    np.testing.assert_array_equal(a.transport.delays, b.transport.delays)
    np.testing.assert_array_equal(a.factory.route_delays, a.transport.delays)
    # The documented contract: scenario_stream(seed, "route-delays"), inclusive integers.
    expected = scenario_stream(1, "route-delays").integers(8, 12, size=6, endpoint=True)
    np.testing.assert_array_equal(a.transport.delays, expected)


def test_route_delays_are_uniform_on_the_inclusive_range():
    """Chi-square test of 5,000 routes against uniform on {8..12}; false-alarm rate 1e-3."""
    s = parse_scenario(_route_table(2024, 5000), "<mem>")
    counts = np.bincount(s.transport.delays - 8, minlength=5)
    assert s.transport.delays.min() == 8 and s.transport.delays.max() == 12
    assert counts.size == 5
    chi2 = float(((counts - 1000.0) ** 2 / 1000.0).sum())
    assert chi2 < stats.chi2.ppf(1 - 1e-3, df=4)


def test_route_delays_depend_on_the_seed_and_can_be_degenerate():
    a = parse_scenario(_route_table(1, 200), "<mem>").transport.delays
    b = parse_scenario(_route_table(2, 200), "<mem>").transport.delays
    assert not np.array_equal(a, b)
    same = parse_scenario(_route_table(1, 20, 4, 4), "<mem>").transport.delays
    assert same.tolist() == [4] * 20


def test_random_topology_is_seeded_from_the_scenario_seed():
    def routes(seed: int) -> list[list[int]]:
        t = minimal_table()
        t["seed"] = seed
        t["factory"] = {"topology": "random", "size": 12, "production_gain": 0.1}
        return parse_scenario(t, "<mem>").factory.route_labels()

    assert routes(5) == routes(5)
    assert routes(5) != routes(6)


def test_vehicles_table_is_kept_raw_and_copied():
    t = paper_table()
    t["vehicles"] = {
        "fleet": 12,
        "speed_m_per_step": 2.5,
        "depots": [{"pp": 1}],
        "anything": "goes",
    }
    s = parse_scenario(t, "<mem>")
    t["vehicles"]["depots"][0]["pp"] = 99
    assert s.vehicles == {
        "fleet": 12,
        "speed_m_per_step": 2.5,
        "depots": [{"pp": 1}],
        "anything": "goes",
    }


def test_parse_does_not_modify_its_input():
    t = paper_table()
    before = copy.deepcopy(t)
    parse_scenario(t, "<mem>")
    assert t == before


# ---------------------------------------------------------------------- built-in names

PAPER_NAMES = [f"paper/case-{c}" for c in ("1", "2-1", "2-2", "2-3", "3-1", "3-2", "3-3")]
EXAMPLE_NAMES = ["examples/custom-graph", "examples/grid-procedure2", "examples/star-fork-join"]


def test_builtin_names_list_the_shipped_files():
    names = builtin_names()
    assert set(PAPER_NAMES + EXAMPLE_NAMES) <= set(names)
    assert names == sorted(names)


@pytest.mark.parametrize("name", ["paper/case-2-3", "paper/case-2-3.toml", "/paper/case-2-3"])
def test_resolve_builtin_name(name):
    path = resolve_scenario(name)
    assert path.is_file()
    assert path.as_posix().endswith("paper/case-2-3.toml")


def test_resolve_file_path_wins(tmp_path, monkeypatch):
    own = tmp_path / "paper" / "case-2-3.toml"
    own.parent.mkdir()
    own.write_text(to_toml(paper_table()), encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    # A relative path that exists is the user's own file, not the built-in of that name.
    assert resolve_scenario("paper/case-2-3.toml") == Path("paper/case-2-3.toml")
    assert load_scenario("paper/case-2-3.toml").name == "bad-case"
    assert resolve_scenario(own) == own


def test_load_by_name_equals_load_by_path():
    by_name = load_scenario("paper/case-3-3")
    by_path = load_scenario(resolve_scenario("paper/case-3-3"))
    assert by_name.name == by_path.name == "case-3-3"
    np.testing.assert_array_equal(by_name.transport.delays, by_path.transport.delays)
    assert by_name.path == by_path.path


def test_unknown_name_lists_the_builtins():
    with pytest.raises(ScenarioError) as info:
        resolve_scenario("paper/case-9")
    msg = str(info.value)
    assert "'paper/case-9'" in msg
    assert "paper/case-2-3" in msg


def _fake_tree(root: Path) -> None:
    (root / "demo").mkdir(parents=True)
    (root / "demo" / "one.toml").write_text(to_toml(minimal_table()), encoding="utf-8")


def test_installed_package_is_preferred(tmp_path, monkeypatch):
    """When ``swarmsim._scenarios`` is installed, its folder holds the built-ins."""
    _fake_tree(tmp_path)

    def files(package: str):
        assert package == "swarmsim._scenarios"
        return tmp_path

    monkeypatch.setattr(builtin_mod.importlib.resources, "files", files)
    assert builtin_names() == ["demo/one"]
    assert resolve_scenario("demo/one") == tmp_path / "demo" / "one.toml"


def test_namespace_package_folder_is_found(tmp_path, monkeypatch):
    """A namespace package gives a MultiplexedPath-like object with the real folders."""
    _fake_tree(tmp_path)

    class Multiplexed:
        _paths = (tmp_path,)

    monkeypatch.setattr(builtin_mod.importlib.resources, "files", lambda package: Multiplexed())
    assert builtin_names() == ["demo/one"]


def test_repository_folder_is_the_fallback(tmp_path, monkeypatch):
    """Without the package (an editable install that does not map it), the folder next to
    the source tree is used."""
    _fake_tree(tmp_path)

    def files(package: str):
        raise ModuleNotFoundError(package)

    monkeypatch.setattr(builtin_mod.importlib.resources, "files", files)
    monkeypatch.setattr(builtin_mod, "_repo_folder", lambda: tmp_path)
    assert builtin_mod.builtin_root() == tmp_path
    assert builtin_names() == ["demo/one"]
    monkeypatch.setattr(builtin_mod, "_repo_folder", lambda: tmp_path / "absent")
    assert builtin_mod.builtin_root() is None
    assert builtin_names() == []
    with pytest.raises(ScenarioError, match="none installed"):
        resolve_scenario("demo/one")


REPO = Path(__file__).resolve().parents[1]


@pytest.mark.skipif(
    Path(builtin_mod.__file__).resolve().parents[2] != REPO,
    reason="swarmsim is not imported from this checkout",
)
def test_repository_folder_path_is_right():
    assert builtin_mod._repo_folder() == REPO / "scenarios"


# ---------------------------------------------------------------------- property-based


@st.composite
def graph_scenarios(draw):
    """A valid ``topology = "graph"`` table: a spanning cycle in random order (so every PP
    is on a route) plus distinct random chords, per-route delays and random flows."""
    n = draw(st.integers(2, 8))
    order = draw(st.permutations(list(range(1, n + 1))))
    routes = [[order[k], order[(k + 1) % n]] for k in range(n)]
    extra = draw(
        st.lists(
            st.tuples(st.integers(1, n), st.integers(1, n)).filter(lambda p: p[0] != p[1]),
            max_size=6,
        )
    )
    for s, d in extra:
        if [s, d] not in routes:
            routes.append([s, d])
    routes = draw(st.permutations(routes))
    delays = draw(st.lists(st.integers(0, 20), min_size=len(routes), max_size=len(routes)))
    flows = draw(
        st.lists(
            st.fixed_dictionaries(
                {
                    "pp": st.integers(1, n),
                    "buffer": st.sampled_from(["input", "output"]),
                    "rate": st.floats(-1, 1, allow_nan=False),
                }
            ),
            max_size=4,
        )
    )
    table = graph_table([list(r) for r in routes])
    table["control"] = {"law": "procedure1", "gain": 0.5}
    table["transport"] = {"delay": delays}
    table["flows"] = flows
    return table


@settings(max_examples=60, deadline=None)
@given(graph_scenarios())
def test_graph_scenarios_round_trip(table):
    s = parse_scenario(table, "<hyp>")
    routes = table["factory"]["routes"]
    assert s.factory.route_labels() == routes
    assert s.factory.route_delays.tolist() == table["transport"]["delay"]
    expected = np.zeros(2 * s.factory.n_pp)
    for fl in table["flows"]:
        expected[2 * (fl["pp"] - 1) + (0 if fl["buffer"] == "input" else 1)] += fl["rate"]
    np.testing.assert_allclose(s.flow_vector(), expected, rtol=0, atol=1e-12)


def _leaves(node: Any, prefix: tuple = ()) -> list[tuple]:
    if isinstance(node, dict):
        return [p for k, v in node.items() for p in _leaves(v, (*prefix, k))] + [prefix]
    if isinstance(node, list):
        return [p for i, v in enumerate(node) for p in _leaves(v, (*prefix, i))] + [prefix]
    return [prefix]


JUNK = st.one_of(
    st.booleans(),
    st.integers(-5, 400),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
    st.lists(st.integers(-2, 14), max_size=7),
    st.dictionaries(st.sampled_from(["min", "max", "per", "x"]), st.integers(-1, 13), max_size=4),
)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_any_corruption_loads_or_raises_a_scenario_error(data):
    """Fuzz: one leaf replaced or deleted never escapes as another exception type."""
    table = paper_table()
    paths = [p for p in _leaves(table) if p]
    path = data.draw(st.sampled_from(paths))
    parent: Any = table
    for k in path[:-1]:
        parent = parent[k]
    if data.draw(st.booleans()) and isinstance(parent, dict):
        del parent[path[-1]]
    else:
        parent[path[-1]] = data.draw(JUNK)
    try:
        parse_scenario(table, "<fuzz>")
    except ScenarioError as exc:
        assert str(exc).startswith("<fuzz>: ")
        assert exc.key
