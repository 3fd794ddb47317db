"""design(): laws, the design block, errors, and property tests over random factories."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmsim.control.spec import ControlSpec
from swarmsim.errors import DesignError
from swarmsim.factory import Factory, cycle, random_factory, star
from swarmsim.theory import design

NOTES_TOL = 1e-4
#: The network condition counts a margin above -MARGIN_TOL as holding.
MARGIN_TOL = 1e-9
KEYS = {"law", "gamma_m", "delta", "delta_min", "margin", "routes", "delays", "verdict"}
PAPER_ROUTES = [[1, 2], [2, 3], [3, 4], [4, 5], [5, 6], [6, 1]]


def gamma44(h: float, d: int) -> float:
    return (3 + np.sqrt(1 + ((1 - 2 * h) ** d - 1) ** 2)) / 4


@pytest.mark.parametrize(
    "law, d_n, gamma, delta_min",
    [
        ("procedure1", None, 0.5556, 1.1111),
        ("procedure2", 5, 1.0512, 2.1024),
        ("procedure2", 12, 1.0916, 2.1832),
    ],
)
def test_paper_design_block(paper_cycle, law, d_n, gamma, delta_min):
    delays = np.full(6, 5 if d_n is None else d_n)
    dsg = design(paper_cycle, ControlSpec(law=law, gain=0.75, nominal_delay=d_n), delays)
    block = json.loads(json.dumps(dsg.to_dict()))
    assert set(block) >= KEYS
    assert block["law"] == law
    assert block["routes"] == PAPER_ROUTES
    assert block["delays"] == delays.tolist()
    assert len(block["gamma_m"]) == 6
    np.testing.assert_allclose(block["gamma_m"], gamma, atol=NOTES_TOL)
    assert block["delta_min"] == pytest.approx(delta_min, abs=NOTES_TOL)
    np.testing.assert_allclose(block["delta"], block["delta_min"])
    assert abs(block["margin"]) <= 1e-12
    assert block["verdict"] == "stable"
    assert block["nominal_delay"] == [0 if d_n is None else d_n] * 6
    assert block["gain"] == [0.75] * 6
    assert all(c["holds"] for c in dsg.certificates())
    json.dumps(dsg.certificates())  # the CLI prints them as JSON
    assert [c["pp"] for c in dsg.certificates()] == [1, 2, 3, 4, 5, 6]
    assert (dsg.compensators[0] is None) == (d_n is None)


def test_delays_reported_as_used(paper_cycle):
    # the plant's delays given to design() are reported, not the graph's (all 0 here)
    dsg = design(paper_cycle, ControlSpec(law="procedure1"), np.array([8, 9, 10, 11, 12, 8]))
    assert dsg.to_dict()["delays"] == [8, 9, 10, 11, 12, 8]
    assert design(paper_cycle, ControlSpec(law="procedure1")).to_dict()["delays"] == [0] * 6


def test_consensus_is_passive_only(paper_cycle):
    dsg = design(paper_cycle, ControlSpec(law="consensus", gain=0.75, delta=3.0))
    assert dsg.verdict == "passive only"
    np.testing.assert_array_equal(dsg.delta, np.zeros(6))
    assert not dsg.controllers.has_dead_zone and not dsg.osp
    # at delta = 0 the margin is -lambda_max(B^T Gamma B) = -2 gamma_m
    assert dsg.margin == pytest.approx(-2 / 1.8, abs=1e-12)
    assert dsg.to_dict()["verdict"] == "passive only"


def test_procedure2_infers_nominal_delay_from_equal_inbound_delays(paper_cycle):
    dsg = design(paper_cycle, ControlSpec(law="procedure2"), np.full(6, 5))
    np.testing.assert_array_equal(dsg.nominal_delay, np.full(6, 5))
    assert dsg.delta_min == pytest.approx(2.1024, abs=NOTES_TOL)


def test_procedure2_unequal_inbound_delays_need_nominal_delay(star4):
    # PP 4 receives 2 -> 4 (delay 2) and 3 -> 4 (delay 3): no single d_n
    delays = np.array([1, 1, 2, 3])
    with pytest.raises(DesignError, match=r"PP 4: inbound routes have different delays"):
        design(star4, ControlSpec(law="procedure2"), delays)
    dsg = design(star4, ControlSpec(law="procedure2", nominal_delay=3), delays)
    assert dsg.verdict == "stable"


def test_route_delays_must_match_routes(paper_cycle):
    with pytest.raises(DesignError, match="6 values"):
        design(paper_cycle, ControlSpec(law="procedure2"), np.array([5, 5]))


def test_pp_without_inbound_route_needs_no_compensator(star4):
    # PP 1 heads the star: it receives nothing, so its inbound delays do not "differ"
    dsg = design(star4, ControlSpec(law="procedure2"), np.array([4, 4, 4, 4]))
    np.testing.assert_array_equal(dsg.nominal_delay, [0, 4, 4, 4])
    assert dsg.compensators[0] is None
    assert dsg.gamma_m[0] == pytest.approx(1 / 1.8, abs=1e-12)


def test_delta_below_minimum_is_violated(paper_cycle):
    dmin = 2 / 1.8
    low = design(paper_cycle, ControlSpec(law="procedure1", delta=1.0))
    assert low.verdict == "violated" and low.margin == pytest.approx(1.0 - dmin, abs=1e-12)
    assert low.delta_min == pytest.approx(dmin, abs=1e-12)
    just = design(paper_cycle, ControlSpec(law="procedure1", delta=dmin - 1e-6))
    assert just.verdict == "violated"
    high = design(paper_cycle, ControlSpec(law="procedure1", delta=1.5))
    assert high.verdict == "stable" and high.margin == pytest.approx(1.5 - dmin, abs=1e-12)
    assert json.loads(json.dumps(low.to_dict()))["verdict"] == "violated"


def test_per_route_delta(paper_cycle):
    delta = (1.2, 1.2, 1.2, 1.0, 1.2, 1.2)
    dsg = design(paper_cycle, ControlSpec(law="procedure1", delta=delta))
    np.testing.assert_array_equal(dsg.delta, delta)
    assert dsg.verdict == "violated"  # route 4 -> 5 is short of 2 gamma_m


def test_star_design_uses_matrix_condition(star4):
    dsg = design(star4, ControlSpec(law="procedure1"))
    g = 1 / 1.8
    assert dsg.delta_min == pytest.approx(3 * g, abs=1e-12)
    assert dsg.to_dict()["cyclic_formula"] == pytest.approx(2 * g, abs=1e-12)
    cyclic = design(star4, ControlSpec(law="procedure1", delta=2 * g))
    assert cyclic.verdict == "violated"


def test_mixed_compensators_per_pp(paper_cycle):
    d_n = (0, 5, 5, 12, 0, 1)
    dsg = design(paper_cycle, ControlSpec(law="procedure2", nominal_delay=d_n))
    expected = [
        1 / 1.8,
        gamma44(0.1, 5),
        gamma44(0.1, 5),
        gamma44(0.1, 12),
        1 / 1.8,
        gamma44(0.1, 1),
    ]
    np.testing.assert_allclose(dsg.gamma_m, expected, atol=1e-12)
    assert [c is not None for c in dsg.compensators] == [False, True, True, True, False, True]
    # on a cycle delta_min = max over routes of gamma^s + gamma^d
    pairs = [expected[i] + expected[(i + 1) % 6] for i in range(6)]
    assert dsg.delta_min == pytest.approx(max(pairs), abs=1e-12)


@pytest.mark.parametrize(
    "spec, match",
    [
        (ControlSpec(law="pid"), "law"),
        (ControlSpec(law="procedure1", delta="max"), "delta"),
        (ControlSpec(law="procedure2", nominal_delay=-1), "nominal_delay"),
        (ControlSpec(law="procedure2", nominal_delay=2.5), r"nominal_delay = 2\.5"),
        (ControlSpec(law="procedure2", nominal_delay=(1, 2)), r"nominal_delay .* 6 values"),
        (ControlSpec(law="procedure1", delta=-0.5), r"delta = -0\.5"),
        (ControlSpec(law="procedure1", delta=float("nan")), "delta"),
        (ControlSpec(law="procedure1", delta=(1.0, 2.0)), r"delta .* 6 values"),
        (ControlSpec(law="procedure1", gain=(0.1, 0.2, 0.3)), r"gain .* 6 values"),
        (ControlSpec(law="procedure1", gain=-0.3), "gain"),
        (ControlSpec(law="procedure1", normalizer="sigmoid"), "sigmoid"),
        (ControlSpec(law="procedure1", normalizer="linear"), "theta_max"),
    ],
)
def test_design_errors(paper_cycle, spec, match):
    with pytest.raises(DesignError, match=match):
        design(paper_cycle, spec)


# ---------------------------------------------------------------- property tests
@st.composite
def random_setups(draw):
    n = draw(st.integers(3, 16))
    seed = draw(st.integers(0, 2**32 - 1))
    h = draw(st.lists(st.floats(0.02, 0.98), min_size=n, max_size=n))
    law = draw(st.sampled_from(["procedure1", "procedure2"]))
    d_n = tuple(draw(st.lists(st.integers(0, 15), min_size=n, max_size=n)))
    return n, seed, h, law, d_n


@settings(max_examples=30, deadline=None)
@given(random_setups())
def test_every_min_design_meets_its_certificate(setup):
    n, seed, h, law, d_n = setup
    f = Factory.from_graph(random_factory(n, seed=seed), h=h, input_levels=0.0, output_levels=0.0)
    spec = ControlSpec(law=law, delta="min", nominal_delay=d_n if law == "procedure2" else None)
    dsg = design(f, spec)
    assert dsg.margin >= -MARGIN_TOL
    assert dsg.network.holds and dsg.verdict == "stable"
    certs = dsg.certificates()
    assert len(certs) == n and all(c["holds"] for c in certs)
    for i, comp in enumerate(dsg.compensators):
        if comp is not None:
            assert comp.certificate().holds
            assert dsg.gamma_m[i] == pytest.approx(gamma44(h[i], d_n[i]), abs=1e-12)
        else:
            assert dsg.gamma_m[i] == pytest.approx(1 / (2 * (1 - h[i])), abs=1e-12)
    # delta_min lies between the largest diagonal entry gamma^s + gamma^d and the
    # largest Gershgorin row sum of B^T Gamma B
    g, s, d = dsg.gamma_m, f.route_source, f.route_dest
    assert dsg.delta_min >= np.max(g[s] + g[d]) - 1e-12
    mat = np.abs(f.B.T @ np.diag(np.repeat(g, 2)) @ f.B)
    assert dsg.delta_min <= np.max(np.asarray(mat.sum(axis=1))) + 1e-12
    # and the check can fail: just below delta_min the design is violated
    low = design(
        f, ControlSpec(law=law, delta=dsg.delta_min * (1 - 1e-6), nominal_delay=spec.nominal_delay)
    )
    assert low.verdict == "violated"
    json.dumps(dsg.to_dict())


@settings(max_examples=30, deadline=None)
@given(st.integers(3, 30), st.integers(0, 2**32 - 1))
def test_same_seed_same_factory_and_design(n, seed):
    a, b = random_factory(n, seed=seed), random_factory(n, seed=seed)
    assert list(a.edges) == list(b.edges)
    assert [a.nodes[v]["pos"] for v in a] == [b.nodes[v]["pos"] for v in b]
    fa = Factory.from_graph(a, h=0.2, input_levels=1.0, output_levels=0.0)
    fb = Factory.from_graph(b, h=0.2, input_levels=1.0, output_levels=0.0)
    spec = ControlSpec(law="procedure2", nominal_delay=4)
    assert design(fa, spec).to_dict() == design(fb, spec).to_dict()


@settings(max_examples=30, deadline=None)
@given(st.integers(3, 12), st.integers(1, 20), st.floats(0.02, 0.98))
def test_star_and_cycle_closed_forms(n, d, h):
    """Cycle: delta_min = 2 gamma_m; star-n: (n - 1) gamma_m (n - 2 routes share O^1)."""
    g = gamma44(h, d)
    spec = ControlSpec(law="procedure2", nominal_delay=d)
    fc = Factory.from_graph(cycle(n), h=h, input_levels=0.0, output_levels=0.0)
    assert design(fc, spec).delta_min == pytest.approx(2 * g, abs=1e-12)
    fs = Factory.from_graph(star(n), h=h, input_levels=0.0, output_levels=0.0)
    assert design(fs, spec).delta_min == pytest.approx(max(2, n - 1) * g, abs=1e-12)


def test_delay_mismatches_name_the_pps_whose_plant_delay_is_not_designed_for(paper_cycle, star4):
    """The verdict judges the design's model; delay_mismatches says where the plant differs."""
    p2 = ControlSpec(law="procedure2", nominal_delay=5)
    assert design(paper_cycle, p2, np.full(6, 5)).delay_mismatches() == []
    off = design(paper_cycle, p2, np.array([5, 5, 7, 5, 5, 5])).delay_mismatches()
    assert off == ["PP 4: designed for delay 5, plant 7"]  # route 3 -> 4 carries delay 7
    p1 = design(paper_cycle, ControlSpec(law="procedure1"), np.full(6, 5))
    assert len(p1.delay_mismatches()) == 6 and p1.to_dict()["delay_mismatch"][0].startswith("PP 1")
    assert design(paper_cycle, ControlSpec(law="procedure1")).delay_mismatches() == []
    # star4: PP 1 has no inbound route and so never mismatches; PP 4 receives delays 1 and 2
    mixed = design(star4, ControlSpec(law="procedure1"), np.array([0, 0, 1, 2]))
    assert mixed.delay_mismatches() == ["PP 4: designed for delay 0, plant [1, 2]"]
