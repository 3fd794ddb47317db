"""Checks of the design itself: OSP (46) of the route cascades, the network condition
(Prop. 5 / 47), local dissipativity without delay (Procedure 1) and Prop. 8's certificate."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pandas as pd
from scipy import stats

from swarmsim.analysis.checks.result import HOLDS, NOT_APPLICABLE, VIOLATED, CheckResult
from swarmsim.control.actuator import actuate
from swarmsim.theory.design import Design
from swarmsim.theory.local import local_certificate

__all__ = ["OSP_GRID", "OSP_TOL", "local_check", "network_check", "osp_check", "prop8_check"]

#: Points of the dense y_c grid of the exact OSP check (per route).
OSP_GRID = 40_001
#: E[u_a y_c] - delta E[u_a^2] above -OSP_TOL counts as >= 0 (rounding), units of material.
OSP_TOL = 1e-12
#: Actuator samples per grid point, grid points sampled, and the family-wise false-alarm rate
#: of the sampled confirmation (Bonferroni over points and routes).
OSP_SAMPLES = 4000
OSP_SAMPLE_POINTS = 41
OSP_ALPHA = 1e-3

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


def osp_check(
    design: Design,
    index: np.ndarray | float | None = None,
    *,
    rng: np.random.Generator | None = None,
    actuator: Actuator = actuate,
) -> CheckResult:
    """(46) for every route: ``E[u_a y_c] - delta E[u_a^2] >= 0`` for all y_c.

    Exact part: with ``E[u_a] = u_c`` and ``E[u_a^2] = |u_c|`` the left side is
    ``u_c y_c - delta |u_c|``, evaluated on a dense grid of y_c. Sampled part: at
    ``OSP_SAMPLE_POINTS`` grid points per route, ``OSP_SAMPLES`` draws of ``actuator`` estimate
    the same quantity; each estimate must agree with the exact value (z test, Bonferroni at
    ``OSP_ALPHA``). ``index`` is the OSP index to test (default: the design's dead zones).
    """
    c = design.controllers
    m = c.delta.size
    delta = c.delta if index is None else np.broadcast_to(np.asarray(index, dtype=float), (m,))
    y = _grid(design)
    u = c.guidance(y)
    value = u * y - delta[None, :] * np.abs(u)
    worst = np.argmin(value, axis=0)
    worst_val = value[worst, np.arange(m)]
    exact_margin = float(worst_val.min()) + 0.0  # + 0.0: no "-0" in reports

    # Sampled confirmation: the actuator as implemented, not its moments.
    rng = rng if rng is not None else np.random.default_rng(46)
    # Evenly spread grid points plus the dead-zone edges, where a wrong actuator shows first.
    pick = np.concatenate(
        [
            np.linspace(0, OSP_GRID - 1, OSP_SAMPLE_POINTS).astype(int),
            np.arange(OSP_GRID, y.shape[0]),
        ]
    )
    ys, us = y[pick], u[pick]
    draws = actuator(
        np.broadcast_to(us, (OSP_SAMPLES, *us.shape)), rng.random((OSP_SAMPLES, *us.shape))
    )
    sample = draws * ys[None] - delta[None, None, :] * draws**2
    est = sample.mean(axis=0)
    exact = us * ys - delta[None, :] * np.abs(us)
    # Under (8) one draw is w = sign(u_c) y_c - delta with probability p = |u_c|, else 0, so the
    # estimate's standard error is |w| sqrt(p (1 - p) / n) exactly.
    p = np.abs(us)
    w = np.sign(us) * ys - delta[None, :]
    se = np.abs(w) * np.sqrt(p * (1.0 - p) / OSP_SAMPLES)
    diff = est - exact
    exact_tol = OSP_TOL * (1.0 + np.abs(ys))
    z = np.where(
        se > 0, diff / np.where(se > 0, se, 1.0), np.where(np.abs(diff) <= exact_tol, 0.0, np.inf)
    )
    z_crit = float(stats.norm.isf(OSP_ALPHA / (2 * z.size)))
    z_max = float(np.abs(z).max())

    exact_ok = exact_margin >= -OSP_TOL
    sampled_ok = z_max <= z_crit
    labels = design.factory.route_labels()
    details = pd.DataFrame(
        {
            "route": [f"{s}->{d}" for s, d in labels],
            "delta": delta,
            "worst_y_c": y[worst, np.arange(m)],
            "worst_value": worst_val,
            "sampled_max_abs_z": np.abs(z).max(axis=0),
        }
    )
    cert = {
        "grid_points": int(y.shape[0]),
        "exact_min": exact_margin,
        "samples_per_point": OSP_SAMPLES,
        "sampled_points": OSP_SAMPLE_POINTS,
        "sampled_max_abs_z": z_max,
        "z_critical": z_crit,
        "alpha": OSP_ALPHA,
        "index": delta.tolist(),
    }
    passive_only = bool((delta <= 0).all())
    if exact_ok and sampled_ok:
        kind = "passive only (delta = 0)" if passive_only else f"OSP with index {delta.min():.4g}"
        return CheckResult(
            "osp",
            "OSP (46)",
            HOLDS,
            f"{kind} on {y.shape[0]} y_c values per route; sampled actuator agrees (max |z| {z_max:.2f} "
            f"<= {z_crit:.2f})",
            exact_margin,
            "units of material",
            cert,
            None,
            details,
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
    else:
        k, e = np.unravel_index(int(np.argmax(np.abs(z))), z.shape)
        state = {
            "route": f"{labels[e][0]}->{labels[e][1]}",
            "y_c": float(ys[k, e]),
            "u_c": float(us[k, e]),
            "sampled": float(est[k, e]),
            "exact": float(exact[k, e]),
            "z": float(z[k, e]),
        }
        reason = (
            f"the sampled actuator disagrees with (8): |z| = {abs(z[k, e]):.1f} > {z_crit:.2f} on route "
            f"{state['route']} at y_c = {state['y_c']:.4g}"
        )
    return CheckResult(
        "osp", "OSP (46)", VIOLATED, reason, exact_margin, "units of material", cert, state, details
    )


def network_check(design: Design) -> CheckResult:
    """Prop. 5 / (47): ``diag(delta) - B^T diag(gamma_m^i I_2) B >= 0``.

    The margin is its smallest eigenvalue; when negative, the violating state is the
    eigenvector: the route signals along which the network inequality fails.
    """
    net = design.network
    cert = {**net.to_dict(), "delta": design.delta.tolist(), "gamma_m": design.gamma_m.tolist()}
    if net.holds:
        return CheckResult(
            "network",
            "Prop. 5 (47)",
            HOLDS,
            f"diag(delta) - B^T Gamma B >= 0: delta {design.delta.min():.4g} >= delta_min {net.delta_min:.4g}",
            net.margin,
            "units of material",
            cert,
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
    )


def local_check(design: Design, gamma: np.ndarray | None = None) -> CheckResult:
    """KYP certificate of ``(0, gamma I, 0.5 I)`` dissipativity (Procedure 1 / Prop. 6's first
    step) for every PP without a compensator, at ``gamma`` (default the design's gamma_m)."""
    pps = [i for i, comp in enumerate(design.compensators) if comp is None]
    if not pps:
        return CheckResult(
            "local",
            "Procedure 1 (KYP)",
            NOT_APPLICABLE,
            "every PP has a delay compensator; see Prop. 8",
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
    )


def prop8_check(design: Design) -> CheckResult:
    """Prop. 8: every PP's compensator certificate (Omega > 0, Abar^T Omega Abar - Omega <= 0,
    lambda_max(Bbar^T Omega Bbar) / 2 = gamma_m of (44), Cbar = Bbar^T Omega Abar)."""
    comps = [(i, c) for i, c in enumerate(design.compensators) if c is not None]
    if not comps:
        return CheckResult(
            "prop8",
            "Prop. 8 (40)-(45)",
            NOT_APPLICABLE,
            f"law {design.law}: no PP has a delay compensator",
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
    )
