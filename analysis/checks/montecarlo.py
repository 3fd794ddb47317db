"""The exact drift against a Monte Carlo estimate from the vehicle-level simulator.

At a few sampled states, the vehicle level runs one control step ``MC_REPLICATES`` times from
that state (flows and disturbances off, nothing in transit); the mean of
``V(x(1)) - V(x(0))`` estimates the drift, and must agree with the exact value of
``swarmsim.theory.drift`` within its confidence interval (z test, Bonferroni over the states at
family-wise false-alarm rate ``MC_ALPHA``). With transport delays and matching compensators the
storage function of Prop. 9 is used: with nothing in transit at step 0 the augmented state is
``[x~; 0]``, and after one step it holds the dispatches of step 0, read from the simulator's
per-route record.
"""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Callable

import numpy as np
import pandas as pd
from scipy import stats

from swarmsim.analysis.checks.drift_checks import delay_mismatches, random_levels
from swarmsim.analysis.checks.result import HOLDS, NOT_APPLICABLE, VIOLATED, CheckResult
from swarmsim.scenario.model import Scenario
from swarmsim.theory.design import Design
from swarmsim.theory.drift import augmented_system, drift_compensated, drift_no_delay

__all__ = ["MC_ALPHA", "MC_REPLICATES", "MC_STATES", "montecarlo_check"]

MC_STATES = 4
MC_REPLICATES = 1000
MC_ALPHA = 1e-3
#: Below this relative standard error a state's step is deterministic (rounding only).
DETERMINISTIC_TOL = 1e-9

Simulator = Callable[..., object]


def _default_simulator() -> Simulator | None:
    try:
        from swarmsim.vehicles import simulate_vehicles
    except ImportError:
        return None
    return simulate_vehicles


def _u_a(result, replicates: int, m: int) -> np.ndarray:
    """``(R, M)`` net dispatches of step 0 from a result's per-route table."""
    if getattr(result, "u_a", None) is not None and np.shape(result.u_a)[0] == replicates:
        return np.asarray(result.u_a)[:, 0, :]
    routes = (
        result.routes() if callable(getattr(result, "routes", None)) else result.tables()["routes"]
    )
    first = routes[routes["step"] == 0]
    out = np.zeros((replicates, m))
    out[first["replicate"].to_numpy(), first["route"].to_numpy() - 1] = first["u_a"].to_numpy()
    if first["replicate"].nunique() != replicates:
        raise ValueError("the simulator's route table does not cover every replicate")
    return out


def montecarlo_check(
    scenario: Scenario,
    design: Design,
    *,
    simulator: Simulator | None = None,
    states: int = MC_STATES,
    replicates: int = MC_REPLICATES,
    seed: int = 0,
    label: str | None = None,
) -> CheckResult:
    """Exact drift vs the Monte Carlo estimate of ``simulator`` (default the vehicle level in
    ``aggregate`` mode) at ``states`` random states."""
    name, prop = "montecarlo", "exact drift vs Monte Carlo"
    t = scenario.transport
    delayed = t.kind == "trip" or bool((t.delays > 0).any())
    matched = (
        design.law == "procedure2" and t.kind != "trip" and not delay_mismatches(scenario, design)
    )
    if delayed and not matched:
        return CheckResult(
            name,
            prop,
            NOT_APPLICABLE,
            "transport delay without a matching compensator: no exact drift of the propositions",
        )
    sim = simulator if simulator is not None else _default_simulator()
    if sim is None:
        return CheckResult(
            name, prop, NOT_APPLICABLE, "the vehicle-level simulator is not installed"
        )
    if label is None:
        mod = getattr(sim, "__module__", "") or ""
        label = (
            "vehicle level (aggregate mode)"
            if mod.startswith("swarmsim.vehicles")
            else (f"{mod}.{getattr(sim, '__name__', 'simulator')}")
        )
    f = scenario.factory
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(9,)))
    # States with moderate imbalances, so that the actuators fire with intermediate probability.
    # Keep states where some actuator fires: elsewhere the step is deterministic and says
    # nothing about the sampling.
    pool = random_levels(50 * states, f.n_buffers, rng)
    firing = (np.abs(design.controllers.guidance(-(f.B.T @ pool.T).T)) > 0.05).any(axis=1)
    X = pool[firing][:states] if firing.sum() >= states else pool[:states]
    sysm = augmented_system(design) if delayed else None
    kwargs = {}
    params = inspect.signature(sim).parameters
    if "mode" in params:
        kwargs["mode"] = "aggregate"
    if "detail" in params and delayed:
        kwargs["detail"] = tuple(range(replicates))
    rows = []
    for k, x in enumerate(X):
        fac = f.with_levels(x[0::2], x[1::2])
        sc = dataclasses.replace(scenario, factory=fac, flows=(), disturbances=(), steps=1)
        res = sim(sc, replicates, seed=seed + k, steps=1, **kwargs)
        lv = np.asarray(res.levels)
        c = float(x.mean())
        if not delayed:
            exact = float(drift_no_delay(design, x[None], center=c)[0])
            v0 = 0.5 * float(((x - c) ** 2).sum())
            v1 = 0.5 * ((lv[:, 1, :] - c) ** 2).sum(axis=1)
        else:
            assert sysm is not None
            d_max = int(design.nominal_delay.max())
            xbar0 = sysm.augment(x[None], np.zeros((1, d_max, f.n_buffers)), center=c)
            exact = float(drift_compensated(design, xbar0, sysm)[0])
            u = (f.B @ _u_a(res, replicates, f.n_routes).T).T  # (R, 2N): u(0) per PP
            hist = np.zeros((replicates, d_max, f.n_buffers))
            hist[:, -1, :] = u
            xbar1 = sysm.augment(lv[:, 1, :], hist, center=c)
            v0 = float(0.5 * xbar0[0] @ (sysm.Omega @ xbar0[0]))
            v1 = 0.5 * np.einsum("bi,bi->b", xbar1, (sysm.Omega @ xbar1.T).T)
        sample = v1 - v0
        se = float(sample.std(ddof=1) / np.sqrt(replicates))
        z = (
            (float(sample.mean()) - exact) / se
            if se > 0
            else (0.0 if sample.mean() == exact else np.inf)
        )
        rows.append(
            {"state": k, "exact": exact, "estimate": float(sample.mean()), "se": se, "z": z}
        )
    table = pd.DataFrame(rows)
    z_crit = float(stats.norm.isf(MC_ALPHA / (2 * states)))
    z_max = float(table["z"].abs().max())
    cert = {
        "states": states,
        "replicates": replicates,
        "z_critical": z_crit,
        "alpha": MC_ALPHA,
        "max_abs_z": z_max,
        "simulator": label,
        "storage": "Prop. 9 V" if delayed else "V = 0.5 x~^T x~",
    }
    if z_max <= z_crit:
        return CheckResult(
            name,
            prop,
            HOLDS,
            f"{label}: {states} states x {replicates} replicates agree with the exact drift "
            f"(max |z| {z_max:.2f} <= {z_crit:.2f})",
            z_crit - z_max,
            "(z)",
            cert,
            None,
            table,
        )
    k = int(table["z"].abs().idxmax())
    state = {
        "z": float(table.z[k]),
        "exact": float(table.exact[k]),
        "estimate": float(table.estimate[k]),
        **{
            f"{b}{f.pp_label(i)}": float(X[k, 2 * i + j])
            for i in range(f.n_pp)
            for j, b in enumerate("IO")
        },
    }
    return CheckResult(
        name,
        prop,
        VIOLATED,
        f"{label}: Monte Carlo drift {table.estimate[k]:.4g} +- {1.96 * table.se[k]:.2g} vs exact "
        f"{table.exact[k]:.4g} (|z| {abs(table.z[k]):.1f} > {z_crit:.2f})",
        z_crit - z_max,
        "(z)",
        cert,
        state,
        table,
    )
