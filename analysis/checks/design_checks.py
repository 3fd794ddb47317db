"""Checks of the design itself: OSP (46) of the route cascades, the network condition
(Prop. 5 / 47), local dissipativity without delay (Procedure 1) and Prop. 8's certificate."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import numpy as np
import pandas as pd
from scipy import stats

from swarmsim.analysis.checks.result import (
    HOLDS,
    NOT_APPLICABLE,
    PROPOSITION,
    SELF_CHECK,
    VIOLATED,
    CheckResult,
)
from swarmsim.analysis.checks.sampling import binomial_pvalues
from swarmsim.control.actuator import actuate
from swarmsim.theory.compensator import PSD_TOL
from swarmsim.theory.design import Design
from swarmsim.theory.local import EIG_TOL, local_certificate
from swarmsim.theory.swarm import swarm_moments

__all__ = [
    "OSP_GRID",
    "OSP_TOL",
    "actuator_pvalues",
    "local_check",
    "network_check",
    "osp_check",
    "prop8_check",
    "swarm_actuator",
    "swarm_actuator_pvalues",
]

#: Points of the dense y_c grid of the exact OSP check (per route).
OSP_GRID = 40_001
#: E[u_a y_c] - delta E[u_a^2] above -OSP_TOL counts as >= 0 (rounding), units of material.
OSP_TOL = 1e-12
#: Actuator draws per tested point, evenly spread grid points tested per route, and the fixed
#: probe probabilities at which the actuator is also tested (both signs), so that a wrong
#: actuator is caught even on designs whose guidance is always 0 or saturated.
OSP_SAMPLES = 4000
OSP_SAMPLE_POINTS = 41
OSP_PROBES = (0.01, 0.1, 0.3, 0.5, 0.7, 0.9, 0.99)
#: Default false-alarm rate of the sampled part (Bonferroni over its points and routes).
OSP_ALPHA = 1e-3
#: Largest number of uniforms drawn at once (memory), as routes are tested in blocks.
_DRAW_BLOCK = 4_000_000

Actuator = Callable[[np.ndarray, np.ndarray], np.ndarray]


def _grid(design: Design) -> np.ndarray:
    """``(G, M)`` y_c values: a dense symmetric grid reaching well past the dead zone and the
    normalizer's knee, plus points just inside and outside each route's dead zone edge."""
    c = design.controllers
    reach = np.maximum(10.0 * c.delta, 20.0 / c.gain) + 1.0
    base = np.linspace(-1.0, 1.0, OSP_GRID)[:, None] * reach[None, :]
    eps = np.array([-1e-9, 0.0, 1e-9])
    edges = (c.delta[None, :] + eps[:, None]) * np.array([1.0, -1.0])[:, None, None]
    return np.vstack([base, edges.reshape(-1, c.delta.size)])


def _draw_blocks(
    u_c: np.ndarray, actuator: Actuator, rng: np.random.Generator, samples: int
) -> Iterator[tuple[slice, np.ndarray, np.ndarray]]:
    """``samples`` draws of ``actuator`` at every entry of ``u_c`` (``(P, M)``), a block of
    columns at a time (about ``_DRAW_BLOCK`` draws): ``(columns, u_c[:, columns], draws)``
    with ``draws`` of shape ``(samples, P, len(columns))``, as floats."""
    pts, m = u_c.shape
    block = max(1, _DRAW_BLOCK // (samples * pts))
    for lo in range(0, m, block):
        u = u_c[:, lo : lo + block]
        draws = np.asarray(
            actuator(np.broadcast_to(u, (samples, *u.shape)), rng.random((samples, *u.shape))),
            dtype=float,
        )
        yield slice(lo, lo + block), u, draws


def actuator_pvalues(
    u_c: np.ndarray, actuator: Actuator, rng: np.random.Generator, samples: int = OSP_SAMPLES
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact test of ``actuator`` against (8) at every entry of ``u_c`` (``(P, M)``).

    Each entry gets ``samples`` draws. Under (8) a draw is ``sign(u_c)`` with probability
    ``|u_c|`` and 0 otherwise, so anything else (a ``-1`` where ``u_c > 0``, a firing where
    ``u_c = 0``, a value outside {-1, 0, 1}) is impossible and gives p-value 0, and the number
    of firings is ``Binomial(samples, |u_c|)``: :func:`binomial_pvalues`. Returns the p-values,
    the firing counts and the impossible-draw counts, each ``(P, M)``.
    """
    u_c = np.asarray(u_c, dtype=float)
    fired = np.zeros(u_c.shape, dtype=np.int64)
    impossible = np.zeros(u_c.shape, dtype=np.int64)
    for cols, u, draws in _draw_blocks(u_c, actuator, rng, samples):
        nonzero = draws != 0
        impossible[:, cols] = (nonzero & (draws != np.sign(u)[None])).sum(axis=0)
        fired[:, cols] = nonzero.sum(axis=0)
    p = np.where(impossible > 0, 0.0, binomial_pvalues(fired, samples, np.abs(u_c)))
    return p, fired, impossible


def swarm_actuator(vehicles: int) -> Actuator:
    """The swarm actuator of ``vehicles`` = K as the aggregate backends draw it
    (:func:`~swarmsim.control.actuator.swarm_draw`, vectorized): ``u_a = f(u_c, uniforms)``."""
    from swarmsim.control.jit import swarm_draw_ufunc  # numba: loaded only for a swarm

    draw = swarm_draw_ufunc()

    def actuator(u_c: np.ndarray, uniforms: np.ndarray) -> np.ndarray:
        return draw(np.asarray(u_c, dtype=float), np.asarray(uniforms, dtype=float), vehicles)

    return actuator


#: The counts :func:`swarm_actuator_pvalues` tests at each point, in the order of ``which``.
SWARM_TESTS = ("units moved", "draws moving nothing", "draws moving two or more")


def swarm_actuator_pvalues(
    u_c: np.ndarray,
    actuator: Actuator,
    rng: np.random.Generator,
    vehicles: int,
    samples: int = OSP_SAMPLES,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Exact tests of ``actuator`` against the swarm of ``vehicles`` = K at every entry of
    ``u_c`` (``(P, M)``), ``samples`` draws each.

    Under the model a draw is ``sign(u_c) N`` with ``N ~ Binomial(K, |u_c| / K)``, so anything
    else (a fraction, the wrong sign, more than K units, a unit moved where ``u_c = 0``) gives
    p-value 0. Three counts have known binomial laws and each gets the exact equal-tail test
    (:func:`binomial_pvalues`): the units moved in all draws, ``Binomial(samples K, |u_c| / K)``
    (the mean); the draws that move nothing, ``Binomial(samples, P(N = 0))``; and the draws that
    move two or more, ``Binomial(samples, P(N >= 2))`` (the spread: an actuator with the right
    mean that moves at most one unit per step, or K at once, fails these). The point's p-value
    is Bonferroni's ``min(1, 3 min(p))``, valid whatever the dependence of the three counts.
    Returns the p-values ``(P, M)``, the three counts and their expected values under the
    model (each ``(3, P, M)``, in the order of :data:`SWARM_TESTS`), the impossible-draw counts
    and the index into :data:`SWARM_TESTS` of the smallest of the three p-values (``(P, M)``).
    """
    u_c = np.asarray(u_c, dtype=float)
    k = int(vehicles)
    units, none, many, impossible = (np.zeros(u_c.shape, dtype=np.int64) for _ in range(4))
    for cols, u, draws in _draw_blocks(u_c, actuator, rng, samples):
        count = np.abs(draws)
        bad = ~np.isfinite(draws) | (count != np.round(count)) | (count > k)
        bad |= (draws != 0) & (np.sign(draws) != np.sign(u)[None])
        ok = np.where(bad, 0.0, count)
        impossible[:, cols] = bad.sum(axis=0)
        units[:, cols] = ok.sum(axis=0).astype(np.int64)
        none[:, cols] = ((ok == 0) & ~bad).sum(axis=0)
        many[:, cols] = (ok >= 2).sum(axis=0)
    p = np.abs(u_c) / k
    trials = (samples * k, samples, samples)
    rates = np.stack([p, stats.binom.pmf(0, k, p), stats.binom.sf(1, k, p)])
    counts = np.stack([units, none, many])
    tests = np.stack(
        [binomial_pvalues(c, n, r) for c, n, r in zip(counts, trials, rates, strict=True)]
    )
    expected = rates * np.asarray(trials, dtype=float)[:, None, None]
    pval = np.where(impossible > 0, 0.0, np.minimum(1.0, 3.0 * tests.min(axis=0)))
    return pval, counts, expected, impossible, np.argmin(tests, axis=0)


def osp_check(
    design: Design,
    index: np.ndarray | float | None = None,
    *,
    rng: np.random.Generator | None = None,
    actuator: Actuator | None = None,
    alpha: float = OSP_ALPHA,
) -> CheckResult:
    """(46) for every route: ``E[u_a y_c] - delta E[u_a^2] >= 0`` for all y_c.

    Exact part: with ``E[u_a] = u_c`` and the actuator's ``E[u_a^2]`` (``|u_c|`` for (8),
    ``|u_c| + (1 - 1/K) u_c^2`` for the swarm of K vehicles, docs/theory.md 9) the left side is
    ``u_c y_c - delta E[u_a^2]``, evaluated on a dense grid of y_c. Sampled part: the actuator
    as implemented (``actuator``; default the library's draw for the design's K), tested
    against its law at ``OSP_SAMPLE_POINTS`` grid points and the dead-zone edges of every route
    and at the probe probabilities ``OSP_PROBES``, ``OSP_SAMPLES`` draws each, by exact
    binomial tests (:func:`actuator_pvalues` for (8), :func:`swarm_actuator_pvalues` for the
    swarm); the family-wise false-alarm rate of the sampled part is ``alpha`` (Bonferroni over
    points and routes).

    ``index`` is the OSP index to test. By default it is the design's ``delta``, the index
    (47) uses. With the dead zone the design derives from it (``delta`` itself for K = 1) the
    exact part holds by construction (sign of ``y_c``, 0 inside the dead zone, docs/theory.md
    9): the check is then an implementation self-check. With a dead zone set by ``[control]
    dead_zone`` or with another ``index`` it checks (46) itself, a proposition.
    """
    c = design.controllers
    m = c.delta.size
    k = int(design.vehicles)
    need = design.delta if design.min_dead_zone is None else design.min_dead_zone
    derived = bool(np.array_equal(design.dead_zone, need))
    delta = (
        np.asarray(design.delta, dtype=float)
        if index is None
        else np.broadcast_to(np.asarray(index, dtype=float), (m,))
    )
    kind = SELF_CHECK if index is None and derived else PROPOSITION
    y = _grid(design)
    u = c.guidance(y)
    second = np.abs(u) if k == 1 else swarm_moments(u, k)[1]  # E[u_a^2]
    value = u * y - delta[None, :] * second
    worst = np.argmin(value, axis=0)
    worst_val = value[worst, np.arange(m)]
    exact_margin = float(worst_val.min()) + 0.0  # + 0.0: no "-0" in reports

    # Sampled part: the actuator as implemented, not its moments.
    rng = rng if rng is not None else np.random.default_rng(46)
    if actuator is None:
        actuator = actuate if k == 1 else swarm_actuator(k)
    law = "(8)" if k == 1 else f"the swarm actuator (K = {k})"
    # Evenly spread grid points plus the dead-zone edges, where a wrong actuator shows first,
    # plus the probes (u_c = +-p), which reach probabilities a saturating design never uses.
    pick = np.concatenate(
        [
            np.linspace(0, OSP_GRID - 1, OSP_SAMPLE_POINTS).astype(int),
            np.arange(OSP_GRID, y.shape[0]),
        ]
    )
    probes = np.concatenate([np.asarray(OSP_PROBES), -np.asarray(OSP_PROBES)])
    us = np.vstack([u[pick], np.repeat(probes[:, None], m, axis=1)])
    ys = np.vstack([y[pick], np.full((probes.size, m), np.nan)])
    if k == 1:
        pval, fired, impossible = actuator_pvalues(us, actuator, rng)
    else:
        pval, counts, expected, impossible, which = swarm_actuator_pvalues(us, actuator, rng, k)
        fired = counts[0]
    level = alpha / pval.size
    p_min = float(pval.min())

    exact_ok = exact_margin >= -OSP_TOL
    sampled_ok = p_min > level
    labels = design.factory.route_labels()
    details = pd.DataFrame(
        {
            "route": [f"{s}->{d}" for s, d in labels],
            "delta": delta,
            "worst_y_c": y[worst, np.arange(m)],
            "worst_value": worst_val,
            "sampled_min_pvalue": pval.min(axis=0),
        }
    )
    cert = {
        "grid_points": int(y.shape[0]),
        "exact_min": exact_margin,
        "tolerance": OSP_TOL,
        "samples_per_point": OSP_SAMPLES,
        "sampled_points": int(pval.shape[0]),
        "probes": list(OSP_PROBES),
        "test": "exact binomial (equal-tail) per point; impossible draws reject",
        "min_pvalue": p_min,
        "level": level,
        "alpha": alpha,
        "index": delta.tolist(),
    }
    if k > 1:
        details["dead_zone"] = design.dead_zone
        details["min_dead_zone"] = need
        cert["vehicles"] = k
        cert["second_moment"] = "|u_c| + (1 - 1/K) u_c^2"
        cert["test"] = (
            "exact binomial (equal-tail) of the units moved, the draws moving none and those "
            "moving two or more, Bonferroni over the three per point; impossible draws reject"
        )
    passive_only = bool((delta <= 0).all())
    if exact_ok and sampled_ok:
        what = "passive only (delta = 0)" if passive_only else f"OSP with index {delta.min():.4g}"
        return CheckResult(
            "osp",
            "OSP (46)",
            HOLDS,
            f"{what} on {y.shape[0]} y_c values per route; sampled actuator agrees with {law} "
            f"at {pval.shape[0]} points per route (smallest p-value {p_min:.3g} > {level:.2g})",
            exact_margin,
            "units of material",
            cert,
            None,
            details,
            kind=kind,
            margin_tol=OSP_TOL,
        )
    if not exact_ok:
        e = int(np.argmin(worst_val))
        state = {
            "route": f"{labels[e][0]}->{labels[e][1]}",
            "y_c": float(y[worst[e], e]),
            "u_c": float(u[worst[e], e]),
            "value": float(worst_val[e]),
            "delta": float(delta[e]),
        }
        reason = (
            f"E[u_a y_c] - delta E[u_a^2] = {worst_val[e]:.4g} < 0 on route {state['route']} at "
            f"y_c = {state['y_c']:.4g}"
        )
        if k > 1:
            state["dead_zone"] = float(design.dead_zone[e])
            state["min_dead_zone"] = float(need[e])
            reason += (
                f" (swarm of K = {k}: dead zone {design.dead_zone[e]:.4g}"
                + (
                    f", narrower than the {need[e]:.4g} that delta {delta[e]:.4g} needs)"
                    if index is None and design.dead_zone[e] < need[e]
                    else ")"
                )
            )
    else:
        j, e = np.unravel_index(int(np.argmin(pval)), pval.shape)
        state = {
            "route": f"{labels[e][0]}->{labels[e][1]}",
            "y_c": None if np.isnan(ys[j, e]) else float(ys[j, e]),
            "u_c": float(us[j, e]),
            "fired": int(fired[j, e]),
            "expected": float(abs(us[j, e]) * OSP_SAMPLES),
            "impossible_draws": int(impossible[j, e]),
            "pvalue": float(pval[j, e]),
        }
        where = "a probe" if state["y_c"] is None else f"y_c = {state['y_c']:.4g}"
        if impossible[j, e]:
            what = f"{state['impossible_draws']} draws that {law} rules out"
        elif k == 1:
            what = f"{fired[j, e]} firings in {OSP_SAMPLES} draws, expected {state['expected']:.1f}"
        else:
            t = int(which[j, e])
            state.update(
                vehicles=k,
                test=SWARM_TESTS[t],
                count=int(counts[t, j, e]),
                expected_count=float(expected[t, j, e]),
            )
            what = (
                f"{SWARM_TESTS[t]}: {state['count']} in {OSP_SAMPLES} draws, expected "
                f"{state['expected_count']:.1f}"
            )
        reason = (
            f"the sampled actuator disagrees with {law} on route {state['route']} at u_c = "
            f"{us[j, e]:.4g} ({where}): {what} (p-value {pval[j, e]:.3g} <= {level:.2g})"
        )
    return CheckResult(
        "osp",
        "OSP (46)",
        VIOLATED,
        reason,
        exact_margin,
        "units of material",
        cert,
        state,
        details,
        kind=kind,
        margin_tol=OSP_TOL,
    )


def network_tolerance(design: Design) -> float:
    """Rounding tolerance of the margin of (47) (:attr:`Design.margin_tolerance`)."""
    return design.margin_tolerance


def network_check(design: Design) -> CheckResult:
    """Prop. 5 / (47): ``diag(delta) - B^T diag(gamma_m^i I_2) B >= 0``.

    The margin is its smallest eigenvalue; when negative, the violating state is the
    eigenvector: the route signals along which the network inequality fails.
    """
    net = design.network
    cert = {**net.to_dict(), "delta": design.delta.tolist(), "gamma_m": design.gamma_m.tolist()}
    tol = network_tolerance(design)
    cert["tolerance"] = tol
    if net.holds and abs(net.margin) <= tol:
        return CheckResult(
            "network",
            "Prop. 5 (47)",
            HOLDS,
            "on the boundary of (47): diag(delta) - B^T Gamma B >= 0 with smallest eigenvalue "
            f"0 to rounding (|{net.margin:.2g}| <= {tol:.1g}); delta {design.delta.min():.4g}, "
            f"delta_min {net.delta_min:.4g}",
            net.margin,
            "units of material",
            cert,
            margin_tol=tol,
        )
    if net.holds:
        return CheckResult(
            "network",
            "Prop. 5 (47)",
            HOLDS,
            f"diag(delta) - B^T Gamma B >= 0: delta {design.delta.min():.4g} >= delta_min {net.delta_min:.4g}",
            net.margin,
            "units of material",
            cert,
            margin_tol=tol,
        )
    from swarmsim.theory.network import network_matrix

    mat = np.diag(design.delta) - network_matrix(design.factory.B, design.gamma_m).toarray()
    w, v = np.linalg.eigh(mat)
    labels = design.factory.route_labels()
    state = {
        "eigenvalue": float(w[0]),
        "direction": {f"{s}->{d}": float(x) for (s, d), x in zip(labels, v[:, 0], strict=True)},
    }
    why = (
        "the consensus law has no dead zone (delta = 0)"
        if design.law == "consensus"
        else (f"delta {design.delta.min():.4g} < delta_min {net.delta_min:.4g}")
    )
    return CheckResult(
        "network",
        "Prop. 5 (47)",
        VIOLATED,
        f"diag(delta) - B^T Gamma B has eigenvalue {w[0]:.4g} < 0: {why}",
        net.margin,
        "units of material",
        cert,
        state,
        margin_tol=tol,
    )


def local_check(design: Design, gamma: np.ndarray | None = None) -> CheckResult:
    """KYP certificate of ``(0, gamma I, 0.5 I)`` dissipativity (Procedure 1 / Prop. 6's first
    step) for every PP without a compensator, at ``gamma`` (default the design's gamma_m).

    At the design's own gamma_m the KYP matrix is negative semidefinite by construction of
    gamma_m = 1 / (2 (1 - h)): the check is an implementation self-check. At another ``gamma``
    it checks the PP's dissipativity itself."""
    kind = SELF_CHECK if gamma is None else PROPOSITION
    pps = [i for i, comp in enumerate(design.compensators) if comp is None]
    if not pps:
        return CheckResult(
            "local",
            "Procedure 1 (KYP)",
            NOT_APPLICABLE,
            "every PP has a delay compensator; see Prop. 8",
            kind=kind,
        )
    g = (
        design.gamma_m
        if gamma is None
        else np.broadcast_to(np.asarray(gamma, dtype=float), design.gamma_m.shape)
    )
    rows = []
    for i in pps:
        c = local_certificate(float(design.factory.h[i]), float(g[i]))
        rows.append({"pp": design.factory.pp_label(i), **c.to_dict()})
    details = pd.DataFrame(rows)
    margin = float(-details["max_eig_kyp"].max())
    bad = details[~details["holds"]]
    if bad.empty:
        return CheckResult(
            "local",
            "Procedure 1 (KYP)",
            HOLDS,
            f"{len(pps)} PPs (0, gamma I, 0.5 I) dissipative with V = 0.5 x^T x",
            margin,
            "(eigenvalue)",
            {"pps": len(pps)},
            None,
            details,
            kind=kind,
            margin_tol=EIG_TOL,
        )
    row = bad.iloc[0]
    return CheckResult(
        "local",
        "Procedure 1 (KYP)",
        VIOLATED,
        f"PP {row.pp}: KYP matrix has eigenvalue {row.max_eig_kyp:.4g} > 0 at gamma {row.gamma:.4g}",
        margin,
        "(eigenvalue)",
        {"pps": len(pps)},
        row.to_dict(),
        details,
        kind=kind,
        margin_tol=EIG_TOL,
    )


def prop8_check(design: Design) -> CheckResult:
    """Prop. 8: every PP's compensator certificate (Omega > 0, Abar^T Omega Abar - Omega <= 0,
    lambda_max(Bbar^T Omega Bbar) / 2 = gamma_m of (44), Cbar = Bbar^T Omega Abar).

    The certificate is evaluated at its optimum (gamma_m of (44) is where it is tight), so it
    holds by construction on a correct implementation: an implementation self-check."""
    comps = [(i, c) for i, c in enumerate(design.compensators) if c is not None]
    if not comps:
        return CheckResult(
            "prop8",
            "Prop. 8 (40)-(45)",
            NOT_APPLICABLE,
            f"law {design.law}: no PP has a delay compensator",
            kind=SELF_CHECK,
        )
    rows = [{"pp": design.factory.pp_label(i), **c.certificate().to_dict()} for i, c in comps]
    details = pd.DataFrame(rows)
    # The tightest part of the certificate, as a margin: positive definiteness of Omega and
    # negative semidefiniteness of the Lyapunov matrix.
    margin = float(min(details["min_eig_omega"].min(), -details["max_eig_lyapunov"].max()))
    bad = details[~details["holds"]]
    if bad.empty:
        return CheckResult(
            "prop8",
            "Prop. 8 (40)-(45)",
            HOLDS,
            f"certificate holds at {len(comps)} PPs (d_n = {sorted(set(details.d))})",
            margin,
            "(eigenvalue)",
            {"pps": len(comps)},
            None,
            details,
            kind=SELF_CHECK,
            margin_tol=PSD_TOL,
        )
    row = bad.iloc[0]
    return CheckResult(
        "prop8",
        "Prop. 8 (40)-(45)",
        VIOLATED,
        f"PP {row.pp}: certificate fails (min eig Omega {row.min_eig_omega:.3g}, max eig "
        f"Lyapunov {row.max_eig_lyapunov:.3g}, residual {row.residual:.3g}, gamma "
        f"{row.gamma_from_eig:.6g} vs {row.gamma_formula:.6g})",
        margin,
        "(eigenvalue)",
        {"pps": len(comps)},
        row.to_dict(),
        details,
        kind=SELF_CHECK,
        margin_tol=PSD_TOL,
    )
