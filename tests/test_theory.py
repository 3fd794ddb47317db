"""Design theory: gamma_m, the local KYP certificate, the delay compensator of Prop. 8 and
its certificate, and the network condition (47) as a matrix inequality."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import swarmsim.theory.network as network
from swarmsim.factory import Factory, cycle, grid, random_factory, star
from swarmsim.theory import (
    CompensatorCertificate,
    DelayCompensator,
    gamma_m_delay,
    gamma_m_no_delay,
    local_certificate,
    network_condition,
)
from swarmsim.theory.compensator import GAMMA_TOL, PSD_TOL, RESIDUAL_TOL
from swarmsim.theory.network import network_matrix

#: Tolerance of the checked numbers of NOTES.md (they are given to 4 decimals).
NOTES_TOL = 1e-4
#: Rounding tolerance for identities that hold exactly in exact arithmetic.
EXACT_TOL = 1e-12
B_I = np.array([[1.0, 0.0], [0.0, 0.0]])
B_O = np.array([[0.0, 0.0], [0.0, 1.0]])


def a_local(h: float) -> np.ndarray:
    return np.array([[1 - h, h], [h, 1 - h]])


def make(graph, h=0.1) -> Factory:
    return Factory.from_graph(graph, h=h, input_levels=0.0, output_levels=0.0)


# ---------------------------------------------------------------- gamma_m
def test_gamma_m_without_delay():
    assert gamma_m_no_delay(0.1) == pytest.approx(0.5556, abs=NOTES_TOL)
    assert gamma_m_no_delay(0.1) == pytest.approx(1 / 1.8, abs=EXACT_TOL)
    np.testing.assert_allclose(gamma_m_no_delay(np.array([0.5, 0.75])), [1.0, 2.0])


@pytest.mark.parametrize(
    "h, d, expected",
    [
        (0.1, 1, 1.0050),
        (0.1, 2, 1.0157),
        (0.1, 5, 1.0512),
        (0.1, 12, 1.0916),
        (0.3, 1, 1.0415),
        (0.3, 5, 1.1017),
        (0.3, 12, 1.1036),
    ],
)
def test_gamma_m_with_delay_matches_notes(h, d, expected):
    assert gamma_m_delay(h, d) == pytest.approx(expected, abs=NOTES_TOL)
    comp = DelayCompensator(h, d)
    assert comp.gamma_m == pytest.approx(expected, abs=NOTES_TOL)
    assert comp.certificate().gamma_from_eig == pytest.approx(expected, abs=NOTES_TOL)


# ---------------------------------------------------------------- local KYP (Procedure 1)
@pytest.mark.parametrize("h", [0.05, 0.1, 0.3, 0.5, 0.9])
def test_local_certificate_holds_at_gamma_m_and_fails_below(h):
    gm = 1 / (2 * (1 - h))
    at = local_certificate(h)
    assert at.holds and at.gamma == pytest.approx(gm) and at.gamma_m == pytest.approx(gm)
    # x along [1, 1] is a fixed point of A^i: the KYP matrix is always singular
    assert abs(at.max_eig_kyp) <= 1e-9
    assert local_certificate(h, gm * 1.01).holds
    below = local_certificate(h, gm * (1 - 1e-6))
    assert not below.holds and below.max_eig_kyp > 0
    assert json.loads(json.dumps(below.to_dict()))["holds"] is False


@pytest.mark.parametrize("h", [0.1, 0.3, 0.7])
def test_local_dissipation_inequality_directly(h):
    """V(Ax+u) - V(x) <= gamma u.u + x.u (V = x.x / 2) at gamma_m for random (x, u);
    the hand-derived witness x = [1, -1], u = -(2 - 2h) [1, -1] makes it an equality
    at gamma_m and violates it below."""
    gm = gamma_m_no_delay(h)
    a = a_local(h)
    rng = np.random.default_rng(3)
    x, u = rng.normal(size=(2, 10_000, 2))
    nxt = x @ a.T + u
    lhs = 0.5 * (nxt**2).sum(1) - 0.5 * (x**2).sum(1)
    rhs = gm * (u**2).sum(1) + (x * u).sum(1)
    assert np.all(lhs <= rhs + 1e-12)
    xw = np.array([1.0, -1.0])
    uw = -(2 - 2 * h) * xw
    lhs_w = 0.5 * np.sum((a @ xw + uw) ** 2) - 0.5 * xw @ xw
    assert lhs_w == pytest.approx(gm * uw @ uw + xw @ uw, abs=EXACT_TOL)
    g = gm * (1 - 1e-6)
    assert lhs_w > g * uw @ uw + xw @ uw


# ---------------------------------------------------------------- Prop. 8 matrices
def test_compensator_matrices_by_hand_d1():
    comp = DelayCompensator(0.1, 1)
    # xbar = [x_I, x_O, u_I(t-1), u_O(t-1)]
    np.testing.assert_array_equal(
        comp.A_bar,
        [[0.9, 0.1, 1, 0], [0.1, 0.9, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0]],
    )
    np.testing.assert_array_equal(comp.B_bar, [[0, 0], [0, 1], [1, 0], [0, 1]])
    # (40): Omega_12 = A B_I, Omega_21 = B_I A
    np.testing.assert_allclose(
        comp.Omega,
        [[1, 0, 0.9, 0], [0, 1, 0.1, 0], [0.9, 0.1, 1, 0], [0, 0, 0, 1]],
        atol=EXACT_TOL,
    )
    # (41): C_1 = B_O A + B_I A A, C_2 = B_I A B_I
    np.testing.assert_allclose(comp.C_bar, [[0.82, 0.18, 0.9, 0], [0.1, 0.9, 0, 0]], atol=EXACT_TOL)
    # B_bar^T Omega B_bar = [[1, 0.1], [0.1, 2]]: lambda_max / 2 = (3 + sqrt(1.04)) / 4
    kb = comp.B_bar.T @ comp.Omega @ comp.B_bar
    np.testing.assert_allclose(kb, [[1, 0.1], [0.1, 2]], atol=EXACT_TOL)
    assert comp.certificate().gamma_from_eig == pytest.approx((3 + math.sqrt(1.04)) / 4)


def test_compensator_shift_structure_d3():
    comp = DelayCompensator(0.2, 3)
    assert comp.size == 8
    ab, bb = comp.A_bar, comp.B_bar
    np.testing.assert_array_equal(ab[0:2, 0:2], a_local(0.2))
    np.testing.assert_array_equal(ab[0:2, 2:4], B_I)  # z_3 = u(t-3) enters I
    np.testing.assert_array_equal(ab[2:4, 4:6], np.eye(2))  # z_3(t+1) = z_2(t)
    np.testing.assert_array_equal(ab[4:6, 6:8], np.eye(2))  # z_2(t+1) = z_1(t)
    np.testing.assert_array_equal(ab[6:8], 0)  # z_1(t+1) = u(t), from B_bar
    assert np.count_nonzero(ab) == 4 + 1 + 2 + 2
    np.testing.assert_array_equal(bb, np.vstack([B_O, np.zeros((4, 2)), np.eye(2)]))


@pytest.mark.parametrize("h, d", [(0.1, 1), (0.1, 5), (0.3, 12), (0.9, 4)])
def test_augmented_system_reproduces_delayed_dynamics(h, d):
    """Simulate (34) with an explicit input history and (39) side by side."""
    comp = DelayCompensator(h, d)
    a = a_local(h)
    rng = np.random.default_rng(100 + d)
    steps = 40
    u = rng.integers(-3, 4, size=(steps, 2)).astype(float)
    x = np.array([5.0, 2.0])
    xbar = np.concatenate([x, np.zeros(2 * d)])
    for t in range(steps):
        u_delayed = u[t - d] if t >= d else np.zeros(2)
        hist = np.array([u[k] if k >= 0 else np.zeros(2) for k in range(t - d, t)])
        # compensator output (41-a) from local data equals Cbar xbar
        np.testing.assert_allclose(comp.output(x, hist), comp.C_bar @ xbar, atol=1e-12)
        np.testing.assert_allclose(xbar[2:].reshape(d, 2), hist, atol=0)
        x = a @ x + B_O @ u[t] + B_I @ u_delayed
        xbar = comp.A_bar @ xbar + comp.B_bar @ u[t]
        np.testing.assert_allclose(xbar[:2], x, atol=1e-12)


def test_compensator_output_is_vectorized():
    comp = DelayCompensator(0.1, 5)
    rng = np.random.default_rng(0)
    x, hist = rng.normal(size=(7, 2)), rng.normal(size=(7, 5, 2))
    y = comp.output(x, hist)
    assert y.shape == (7, 2)
    for r in range(7):
        np.testing.assert_allclose(y[r], comp.C_bar @ np.concatenate([x[r], hist[r].ravel()]))


@pytest.mark.parametrize("h, d", [(0.1, 5), (0.3, 2), (0.5, 9)])
def test_prop8_supply_rate_along_trajectories(h, d):
    """V(xbar(t+1)) - V(xbar(t)) <= gamma_m u.u + y.u along random trajectories, y = Cbar xbar."""
    comp = DelayCompensator(h, d)
    om, gm = comp.Omega, comp.gamma_m
    rng = np.random.default_rng(5)
    xbar = rng.normal(size=comp.size) * 10
    worst = -np.inf
    for _ in range(500):
        u = rng.normal(size=2) * 3
        y = comp.C_bar @ xbar
        nxt = comp.A_bar @ xbar + comp.B_bar @ u
        gap = 0.5 * nxt @ om @ nxt - 0.5 * xbar @ om @ xbar - (gm * u @ u + y @ u)
        worst = max(worst, gap / (1 + xbar @ xbar + u @ u))
        xbar = nxt
    assert worst <= 1e-12
    # from xbar = 0 the top eigenvector of Bbar^T Omega Bbar meets the bound with equality
    _, vec = np.linalg.eigh(comp.B_bar.T @ om @ comp.B_bar)
    v = vec[:, -1]
    step = comp.B_bar @ v
    assert 0.5 * step @ om @ step == pytest.approx(gm * v @ v, abs=1e-12)


# ---------------------------------------------------------------- Prop. 8 certificate
@pytest.mark.parametrize("h", [0.05, 0.1, 0.3, 0.5, 0.9])
def test_prop8_certificate_holds_for_d_1_to_60(h):
    for d in range(1, 61):
        comp = DelayCompensator(h, d)
        om, ab, bb = comp.Omega, comp.A_bar, comp.B_bar
        cert = comp.certificate()
        assert cert.holds, (h, d, cert)
        # recompute each part here, independently of certificate()
        np.testing.assert_array_equal(om, om.T)
        min_eig = np.linalg.eigvalsh(om)[0]
        assert min_eig > 0
        np.linalg.cholesky(om)  # positive definite
        lyap_max = np.linalg.eigvalsh(ab.T @ om @ ab - om)[-1]
        assert lyap_max <= PSD_TOL
        gamma_eig = np.linalg.eigvalsh(bb.T @ om @ bb)[-1] / 2
        assert gamma_eig == pytest.approx(gamma_m_delay(h, d), abs=GAMMA_TOL)
        assert np.abs(comp.C_bar - bb.T @ om @ ab).max() <= RESIDUAL_TOL
        assert cert.min_eig_omega == pytest.approx(min_eig, abs=1e-12)
        assert cert.gamma_from_eig == pytest.approx(gamma_eig, abs=1e-12)


def test_omega_min_eigenvalue_of_notes():
    assert DelayCompensator(0.1, 5).certificate().min_eig_omega == pytest.approx(0.059, abs=5e-4)


def kyp45(comp: DelayCompensator, gamma: float) -> np.ndarray:
    om, ab, bb, cb = comp.Omega, comp.A_bar, comp.B_bar, comp.C_bar
    top = np.hstack([ab.T @ om @ ab - om, ab.T @ om @ bb - cb.T])
    bottom = np.hstack([bb.T @ om @ ab - cb, bb.T @ om @ bb - 2 * gamma * np.eye(2)])
    return np.vstack([top, bottom])


@pytest.mark.parametrize("h, d", [(0.1, 1), (0.1, 5), (0.3, 12), (0.9, 30)])
def test_kyp45_semidefinite_at_gamma_m_indefinite_below(h, d):
    comp = DelayCompensator(h, d)
    gm = comp.gamma_m
    assert np.linalg.eigvalsh(kyp45(comp, gm))[-1] <= 1e-9
    below = np.linalg.eigvalsh(kyp45(comp, gm - 1e-6))
    assert below[-1] > 1e-7 and below[0] < 0  # indefinite
    assert below[-1] == pytest.approx(2e-6, rel=1e-3)  # = 2 (gamma_m - gamma)


GOOD = {
    "h": 0.1,
    "d": 5,
    "min_eig_omega": 0.059,
    "max_eig_lyapunov": 0.0,
    "gamma_from_eig": 1.0512,
    "gamma_formula": 1.0512,
    "residual": 0.0,
}


@pytest.mark.parametrize(
    "part, value",
    [
        ("min_eig_omega", 0.0),
        ("min_eig_omega", -1e-3),
        ("max_eig_lyapunov", 1e-6),
        ("gamma_from_eig", 1.0513),
        ("residual", 1e-6),
    ],
)
def test_certificate_reports_each_failing_part(part, value):
    assert CompensatorCertificate(**GOOD).holds
    bad = CompensatorCertificate(**{**GOOD, part: value})
    assert not bad.holds
    out = json.loads(json.dumps(bad.to_dict()))
    assert out["holds"] is False and out[part] == value


class PerturbedOmega(DelayCompensator):
    """A compensator whose storage matrix is replaced, to see the certificate fail."""

    def __init__(self, h: float, d: int, change) -> None:
        super().__init__(h, d)
        object.__setattr__(self, "_change", change)

    @property
    def Omega(self) -> np.ndarray:  # type: ignore[override]
        return self._change(DelayCompensator(self.h, self.d).Omega)


def test_certificate_fails_when_omega_is_perturbed():
    h, d = 0.1, 5
    n = 2 * (d + 1)
    # shifted down past its smallest eigenvalue: not positive definite
    lam = np.linalg.eigvalsh(DelayCompensator(h, d).Omega)[0]
    cert = PerturbedOmega(h, d, lambda om: om - (lam + 1e-3) * np.eye(n)).certificate()
    assert cert.min_eig_omega < 0 and not cert.holds
    # a symmetric bump in the x-block: C-bar no longer equals Bbar^T Omega Abar, gamma moves
    bump = np.zeros((n, n))
    bump[1, 1] = 0.05
    cert = PerturbedOmega(h, d, lambda om: om + bump).certificate()
    assert cert.residual > RESIDUAL_TOL and not cert.holds
    assert abs(cert.gamma_from_eig - cert.gamma_formula) > GAMMA_TOL
    # weight only on the oldest delayed input: the Lyapunov part turns indefinite
    old = np.zeros((n, n))
    old[2, 2] = 0.5
    cert = PerturbedOmega(h, d, lambda om: om + old).certificate()
    assert cert.max_eig_lyapunov > PSD_TOL and not cert.holds


def test_compensator_accepts_integral_numbers():
    ref = DelayCompensator(0.1, 2)
    for d in (2.0, np.int64(2)):
        comp = DelayCompensator(np.float64(0.1), d)
        assert type(comp.d) is int and type(comp.h) is float
        np.testing.assert_array_equal(comp.Omega, ref.Omega)
        assert comp.certificate().holds


@pytest.mark.parametrize("h, d", [(0.0, 1), (1.0, 1), (0.1, 0), (0.1, -2), (0.1, 1.5)])
def test_compensator_validation(h, d):
    with pytest.raises(ValueError):
        DelayCompensator(h, d)


# ---------------------------------------------------------------- network condition (47)
def test_paper_cycle_delta_min(paper_cycle):
    b = paper_cycle.B
    p1 = network_condition(b, np.full(6, gamma_m_no_delay(0.1)))
    assert p1.delta_min == pytest.approx(1.1111, abs=NOTES_TOL)
    assert p1.delta_min == pytest.approx(2 / 1.8, abs=EXACT_TOL)
    assert p1.cyclic_formula == pytest.approx(p1.delta_min, abs=EXACT_TOL)
    for d_n, expected in [(5, 2.1024), (12, 2.1832)]:
        net = network_condition(b, np.full(6, gamma_m_delay(0.1, d_n)))
        assert net.delta_min == pytest.approx(expected, abs=NOTES_TOL)
        assert network_condition(b, np.full(6, gamma_m_delay(0.1, d_n)), net.delta_min).holds
        below = network_condition(b, np.full(6, gamma_m_delay(0.1, d_n)), net.delta_min - 1e-6)
        assert not below.holds and below.margin == pytest.approx(-1e-6, abs=1e-12)


def test_margin_at_and_below_delta_min(paper_cycle):
    gamma = np.full(6, gamma_m_no_delay(0.1))
    at = network_condition(paper_cycle.B, gamma)  # delta=None: at delta_min
    assert at.holds and at.margin >= 0
    np.testing.assert_allclose(at.delta, at.delta_min)
    above = network_condition(paper_cycle.B, gamma, 1.5)
    assert above.margin == pytest.approx(1.5 - 2 / 1.8, abs=EXACT_TOL)
    below = network_condition(paper_cycle.B, gamma, at.delta_min - 1e-6)
    assert below.margin < 0 and not below.holds
    out = json.loads(json.dumps(below.to_dict()))
    assert out["holds"] is False and out["margin"] < 0


def test_star4_needs_the_matrix_condition(star4):
    """Routes 1->2, 1->3 share O^1 and 2->4, 3->4 share I^4, so B^T Gamma B =
    gamma [[2, 1, 0, 0], [1, 2, 0, 0], [0, 0, 2, 1], [0, 0, 1, 2]] with eigenvalues
    gamma {1, 3, 1, 3}: delta_min = 3 gamma, not the cyclic 2 gamma."""
    g = gamma_m_no_delay(0.1)
    gamma = np.full(4, g)
    np.testing.assert_allclose(
        network_matrix(star4.B, gamma).toarray(),
        g * np.array([[2, 1, 0, 0], [1, 2, 0, 0], [0, 0, 2, 1], [0, 0, 1, 2]]),
        atol=EXACT_TOL,
    )
    net = network_condition(star4.B, gamma)
    assert net.delta_min == pytest.approx(3 * g, abs=EXACT_TOL)  # 1.6667
    assert net.cyclic_formula == pytest.approx(2 * g, abs=EXACT_TOL)  # 1.1111: wrong here
    at_cyclic = network_condition(star4.B, gamma, net.cyclic_formula)
    assert not at_cyclic.holds
    assert at_cyclic.margin == pytest.approx(-g, abs=EXACT_TOL)  # 2g - 3g
    # brute force: v = [1, 1, 0, 0] is a negative direction of diag(delta) - B^T Gamma B
    v = np.array([1.0, 1.0, 0.0, 0.0])
    mat = network_matrix(star4.B, gamma).toarray()
    for delta in (net.cyclic_formula, 3 * g - 1e-6):
        assert v @ (delta * np.eye(4) - mat) @ v < 0
    assert np.linalg.eigvalsh(3 * g * np.eye(4) - mat)[0] >= -EXACT_TOL
    assert network_condition(star4.B, gamma, 3 * g).holds


@pytest.mark.parametrize("n", [3, 5, 8])
def test_star_delta_min_grows_with_fan_out(n):
    # n - 2 routes leave O^1: the block gamma (I + J) has top eigenvalue gamma (n - 1)
    g = gamma_m_no_delay(0.2)
    net = network_condition(make(star(n), 0.2).B, np.full(n, g))
    assert net.delta_min == pytest.approx((n - 1) * g, abs=1e-12)


def test_unequal_gains_on_a_cycle():
    h = [0.1, 0.2, 0.5]
    f = make(cycle(3), h)
    gamma = gamma_m_no_delay(np.array(h))  # [1/1.8, 1/1.6, 1]
    per_route = np.array([1 / 1.8 + 1 / 1.6, 1 / 1.6 + 1.0, 1.0 + 1 / 1.8])  # gamma^s + gamma^d
    net = network_condition(f.B, gamma)
    assert net.delta_min == pytest.approx(1.625, abs=EXACT_TOL)
    assert net.cyclic_formula == pytest.approx(2.0, abs=EXACT_TOL)
    tight = network_condition(f.B, gamma, per_route)
    assert tight.holds and tight.margin == pytest.approx(0.0, abs=EXACT_TOL)
    short = per_route.copy()
    short[0] -= 1e-3
    assert network_condition(f.B, gamma, short).margin == pytest.approx(-1e-3, abs=EXACT_TOL)


def test_unequal_gains_on_star4():
    h = np.array([0.1, 0.3, 0.5, 0.7])
    f = make(star(4), h)
    g1, g2, g3, g4 = 1 / (2 * (1 - h))
    # two 2 x 2 blocks [[g1+g2, g1], [g1, g1+g3]] and [[g2+g4, g4], [g4, g3+g4]]

    def top(a, b, c):
        return (a + c) / 2 + math.sqrt(((a - c) / 2) ** 2 + b**2)

    expected = max(top(g1 + g2, g1, g1 + g3), top(g2 + g4, g4, g3 + g4))
    net = network_condition(f.B, 1 / (2 * (1 - h)))
    assert net.delta_min == pytest.approx(expected, abs=EXACT_TOL)


@pytest.mark.parametrize(
    "graph, h",
    [
        (star(10), 0.1),
        (grid(16), 0.3),
        (cycle(20), np.linspace(0.05, 0.9, 20)),
        (random_factory(40, seed=3), 0.2),
        (random_factory(25, seed=8), np.linspace(0.9, 0.1, 25)),
    ],
)
def test_sparse_eigensolver_agrees_with_dense(monkeypatch, graph, h):
    f = make(graph, h)
    gamma = gamma_m_no_delay(f.h)
    mat = network_matrix(f.B, gamma).toarray()
    top = np.linalg.eigvalsh(mat)[-1]
    # a non-uniform delta around delta_min exercises the general (smallest-eigenvalue) path
    uneven = top * np.random.default_rng(0).uniform(0.95, 1.3, f.n_routes)
    uneven_margin = np.linalg.eigvalsh(np.diag(uneven) - mat)[0]
    for limit in (network.DENSE_LIMIT, 3):
        monkeypatch.setattr(network, "DENSE_LIMIT", limit)
        at_min = network_condition(f.B, gamma)
        assert at_min.delta_min == pytest.approx(top, abs=1e-8)
        assert abs(at_min.margin) <= 1e-8 and at_min.holds
        low = network_condition(f.B, gamma, 0.9 * top)
        assert low.margin == pytest.approx(-0.1 * top, abs=1e-8) and not low.holds
        assert network_condition(f.B, gamma, uneven).margin == pytest.approx(
            uneven_margin, abs=1e-8
        )


def test_sparse_path_on_cycles(monkeypatch, paper_cycle):
    """On a cycle diag(delta_min) - B^T Gamma B is the zero matrix, on which ARPACK fails."""
    monkeypatch.setattr(network, "DENSE_LIMIT", 3)
    net = network_condition(paper_cycle.B, np.full(6, gamma_m_no_delay(0.1)))
    assert net.delta_min == pytest.approx(2 / 1.8, abs=EXACT_TOL) and net.margin == 0.0
    h = np.linspace(0.1, 0.6, 6)
    f = make(cycle(6), h)
    g = gamma_m_no_delay(h)
    low = network_condition(f.B, g, 1.0)
    assert low.margin == pytest.approx(1.0 - max(g + np.roll(g, -1)), abs=EXACT_TOL)
    monkeypatch.undo()
    big = make(cycle(2000))  # M = 2000 > DENSE_LIMIT: the real sparse path
    net = network_condition(big.B, np.full(2000, gamma_m_delay(0.1, 5)))
    assert net.delta_min == pytest.approx(2.1024, abs=NOTES_TOL) and net.holds


def test_sparse_eigensolver_over_many_random_factories(monkeypatch):
    """With k = 1, ARPACK returned the second-smallest eigenvalue on about 1 in 6 of these."""
    misses = []
    for seed in range(40):
        n = 5 + 3 * seed
        rng = np.random.default_rng(seed)
        f = make(random_factory(n, seed=seed), rng.uniform(0.05, 0.95, n))
        gamma = gamma_m_no_delay(f.h)
        mat = network_matrix(f.B, gamma).toarray()
        top = np.linalg.eigvalsh(mat)[-1]
        # per-route delta at the bound on all routes but one: smallest eigenvalue near 0
        delta = np.full(f.n_routes, top)
        delta[rng.integers(f.n_routes)] *= 1.5
        expected = np.linalg.eigvalsh(np.diag(delta) - mat)[0]
        monkeypatch.setattr(network, "DENSE_LIMIT", 3)
        net = network_condition(f.B, gamma, delta)
        monkeypatch.undo()
        if abs(net.delta_min - top) > 1e-8 or abs(net.margin - expected) > 1e-8:
            misses.append((seed, net.delta_min - top, net.margin - expected))
    assert misses == []


@settings(max_examples=30, deadline=None)
@given(
    st.integers(3, 60),
    st.integers(0, 2**32 - 1),
    st.sampled_from(["random", "star", "grid", "cycle"]),
    st.floats(0.8, 1.5),
)
def test_sparse_and_dense_paths_agree(n, seed, kind, spread):
    rng = np.random.default_rng(seed)
    graph = {
        "random": lambda: random_factory(n, seed=seed),
        "star": lambda: star(n),
        "grid": lambda: grid(n),
        "cycle": lambda: cycle(n),
    }[kind]()
    f = make(graph, rng.uniform(0.02, 0.98, n))
    gamma = gamma_m_no_delay(f.h)
    mat = network_matrix(f.B, gamma).toarray()
    top = np.linalg.eigvalsh(mat)[-1]
    delta = top * rng.uniform(min(1.0, spread), max(1.0, spread), f.n_routes)
    expected = np.linalg.eigvalsh(np.diag(delta) - mat)[0]
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(network, "DENSE_LIMIT", 1)
        net = network_condition(f.B, gamma, delta)
        at_min = network_condition(f.B, gamma)
    assert net.delta_min == pytest.approx(top, abs=1e-8)
    assert net.margin == pytest.approx(expected, abs=1e-8)
    assert abs(at_min.margin) <= 1e-8


@pytest.mark.slow
def test_sparse_path_above_dense_limit():
    f = make(random_factory(1100, seed=1), 0.1)  # M = 1650 > DENSE_LIMIT
    assert f.n_routes > network.DENSE_LIMIT
    gamma = gamma_m_no_delay(f.h)
    net = network_condition(f.B, gamma)
    ev = np.linalg.eigvalsh(network_matrix(f.B, gamma).toarray())
    assert net.delta_min == pytest.approx(ev[-1], abs=1e-8)
    assert net.holds
