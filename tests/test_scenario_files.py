"""The scenario files shipped in ``scenarios/``: every file loads, and the paper's seven
cases say what Table 1 and NOTES.md ("The paper's simulations") say.

The expected settings below are copied by hand from Table 1 of the paper, not from the files.
"""

from __future__ import annotations

from pathlib import Path

import networkx as nx
import numpy as np
import pytest

from swarmsim.scenario import load_scenario, resolve_scenario
from swarmsim.theory.design import design

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
# scenarios/sweeps/ holds sweep files (tests/test_sweep_example.py), not scenarios
ALL_FILES = sorted(
    p for p in SCENARIOS.rglob("*.toml") if p.relative_to(SCENARIOS).parts[0] != "sweeps"
)

# Table 1: law, L, delay (fixed steps, or the range of per-route draws), d_n, passivity.
TABLE_1 = {
    "case-1": ("procedure1", 0.30, 0, None, "strict"),
    "case-2-1": ("consensus", 0.75, 5, None, "passive"),
    "case-2-2": ("procedure1", 0.75, 5, None, "strict"),
    "case-2-3": ("procedure2", 0.75, 5, 5, "strict"),
    "case-3-1": ("consensus", 0.75, (8, 12), None, "passive"),
    "case-3-2": ("procedure1", 0.75, (8, 12), None, "strict"),
    "case-3-3": ("procedure2", 0.75, (8, 12), 12, "strict"),
}
INPUT_0 = [15, 40, 30, 10, 5, 2]
OUTPUT_0 = [27, 25, 2, 15, 30, 17]
CYCLE_6 = [[1, 2], [2, 3], [3, 4], [4, 5], [5, 6], [6, 1]]


def test_the_folder_holds_the_seven_cases_and_the_examples():
    names = {p.relative_to(SCENARIOS).as_posix() for p in ALL_FILES}
    assert {f"paper/{c}.toml" for c in TABLE_1} <= names
    assert {
        "examples/star-fork-join.toml",
        "examples/grid-procedure2.toml",
        "examples/custom-graph.toml",
    } <= names


@pytest.mark.parametrize("path", ALL_FILES, ids=lambda p: p.relative_to(SCENARIOS).as_posix())
def test_every_file_loads(path):
    s = load_scenario(path)
    assert s.steps >= 1
    assert s.description
    assert s.source == str(path)
    d = design(s.factory, s.control)
    assert d.delta.shape == (s.factory.n_routes,)


@pytest.mark.parametrize(
    "path",
    [p for p in ALL_FILES if p.parent.name in ("paper", "examples")],
    ids=lambda p: p.stem,
)
def test_name_matches_the_file_and_header_explains_it(path):
    s = load_scenario(path)
    assert s.name == path.stem
    assert path.read_text(encoding="utf-8").startswith("#")


@pytest.mark.parametrize("case", list(TABLE_1))
def test_paper_case_matches_table_1(case):
    law, gain, delay, d_n, passivity = TABLE_1[case]
    s = load_scenario(SCENARIOS / "paper" / f"{case}.toml")
    f = s.factory
    # Section V: cyclic factory of 6 PPs, h = 0.1, steps 0..300, the initial levels.
    assert s.steps == 300
    assert f.n_pp == 6
    assert f.route_labels() == CYCLE_6
    assert f.h.tolist() == [0.1] * 6
    assert f.input_levels.tolist() == INPUT_0
    assert f.output_levels.tolist() == OUTPUT_0
    # Table 1.
    assert s.control.law == law
    assert s.control.gain == gain
    assert s.control.normalizer == "arctan"
    assert s.control.nominal_delay == d_n
    if isinstance(delay, tuple):
        assert s.transport.kind == "route"
        assert (s.transport.low, s.transport.high) == delay
    else:
        assert s.transport.kind == "fixed"
        assert s.transport.delays.tolist() == [delay] * 6
    # xi_I = 0.05 into I^1 (row 0), xi_O = 0.05 out of O^6 (row 11); zeta = 15 out of O^4
    # (row 7) applied to x(150). Rows by the NOTES.md stacking [I1, O1, I2, O2, ...].
    flow = np.zeros(12)
    flow[0], flow[11] = 0.05, -0.05
    np.testing.assert_array_equal(s.flow_vector(), flow)
    dist = s.disturbance_table()
    assert list(dist) == [150]
    expected = np.zeros(12)
    expected[7] = -15.0
    np.testing.assert_array_equal(dist[150], expected)
    # "Transportation system": only passive without a dead zone, strictly passive with one.
    d = design(f, s.control)
    if passivity == "passive":
        assert d.verdict == "passive only"
        assert (d.delta == 0).all()
    else:
        assert d.verdict == "stable"
        assert (d.delta > 0).all()
    # The verdict is for the design's model: the plant's delays are those it assumes only in
    # case 1 (no delay, no compensator) and case 2-3 (d_n = d = 5).
    assert (d.delay_mismatches() == []) == (case in ("case-1", "case-2-3"))


def test_case_3_delays_are_drawn_once_and_shared():
    delays = {
        c: load_scenario(SCENARIOS / "paper" / f"{c}.toml").transport.delays
        for c in ("case-3-1", "case-3-2", "case-3-3")
    }
    first = delays["case-3-1"]
    assert first.shape == (6,)
    assert ((first >= 8) & (first <= 12)).all()
    assert np.issubdtype(first.dtype, np.integer)
    # The same seed in the three files: the three cases compare laws on one plant.
    for d in delays.values():
        np.testing.assert_array_equal(d, first)
    # Drawn, not constant (at this seed the six draws are not all equal).
    assert len(set(first.tolist())) > 1
    again = load_scenario("paper/case-3-1").transport.delays
    np.testing.assert_array_equal(again, first)
    assert load_scenario("paper/case-3-3").factory.route_delays.tolist() == first.tolist()


def test_case_3_3_nominal_delay_is_the_upper_bound():
    s = load_scenario("paper/case-3-3")
    assert s.control.nominal_delay == s.transport.high == 12
    assert (s.transport.delays <= s.control.nominal_delay).all()


def test_paper_design_numbers():
    """NOTES.md: smallest delta 1.1111 (Procedure 1), 2.1024 (Procedure 2, d_n = 5),
    2.1832 (Procedure 2, d_n = 12) on the paper's cycle with h = 0.1."""
    tol = 1e-4
    for case, expected in (("case-2-2", 1.1111), ("case-2-3", 2.1024), ("case-3-3", 2.1832)):
        s = load_scenario(f"paper/{case}")
        assert abs(design(s.factory, s.control).delta_min - expected) < tol, case


def test_star_example_shares_buffers_in_the_documented_route_order():
    s = load_scenario("examples/star-fork-join")
    assert s.factory.shares_buffers()
    # The order the file's header states.
    assert s.factory.route_labels() == [
        [1, 2],
        [1, 3],
        [1, 4],
        [1, 5],
        [2, 6],
        [3, 6],
        [4, 6],
        [5, 6],
    ]
    d = design(s.factory, s.control)
    # With shared buffers the matrix condition asks for more than the cyclic 2 gamma_m.
    assert d.delta_min > d.network.cyclic_formula + 0.1


def test_grid_example_uses_procedure2_with_the_true_delay():
    s = load_scenario("examples/grid-procedure2")
    assert s.control.law == "procedure2"
    assert s.factory.n_pp == 9
    assert s.transport.delays.tolist() == [4] * s.factory.n_routes
    assert s.control.nominal_delay == 4
    assert s.disturbance_table()[100][2 * 4] == 20.0  # I^5 is row 8


def test_custom_graph_example_is_not_a_cycle_and_has_unequal_delays():
    s = load_scenario("examples/custom-graph")
    f = s.factory
    assert f.route_labels() == [[1, 2], [1, 3], [2, 4], [3, 4], [4, 5]]
    assert f.route_delays.tolist() == [2, 4, 3, 1, 2]
    assert len(set(f.route_delays.tolist())) > 1
    assert not nx.is_strongly_connected(f.to_graph())
    assert f.positions.tolist() == [[0, 10], [15, 18], [15, 2], [28, 10], [40, 10]]
    assert s.control.nominal_delay == (0, 2, 4, 3, 2)
    assert s.control.normalizer == "linear"


def test_resolved_builtin_is_the_repository_file():
    """The built-in (installed package or repository folder) has the repository's content."""
    shipped = resolve_scenario("paper/case-2-3")
    assert shipped.read_bytes() == (SCENARIOS / "paper" / "case-2-3.toml").read_bytes()
