"""``swarmsim study topologies``: general factories beyond the paper's cycle.

Two questions, each answered from runs and exact drifts, not from the paper:

1. **Is the cyclic formula safe elsewhere?** On a cycle (and a line) no two routes share a
   buffer, ``B^T Gamma B`` is diagonal and (47) reduces to ``delta >= 2 gamma_m``. Where routes
   share buffers it does not. For every factory of ``scenarios/topologies/`` the study designs
   the controllers with ``delta`` from the cyclic formula ``2 max gamma_m`` instead of
   ``delta_min`` and searches for a state whose exact one-step drift is positive (the project's
   drift checks: visited, random and adversarial states).
2. **How do fluctuation and spread scale with the factory's size?** On one family (random
   meshes, Procedure 1, ``delta = "min"``, no flows) with N from 6 to 1,000 PPs, the ensemble
   fluctuation and spread over steps 250-300, against the spread a frozen state can keep: a
   state in which no route acts has every route's imbalance below ``delta`` and, once
   production has balanced each PP, the levels of two PPs ``k`` hops apart differ by less than
   ``k delta``; so its spread (population standard deviation of the 2N levels, at most half
   their range) is below ``delta_min diam(G) / 2`` with ``diam`` the diameter of the
   undirected graph. This is a bound on where the controllers stop, derived from (47) through
   ``delta_min``; it is not a bound on the stochastic transient.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path

import networkx as nx
import numpy as np
import pandas as pd

from swarmsim.aggregate import simulate_aggregate
from swarmsim.analysis import metrics as mt
from swarmsim.analysis.checks import VIOLATED, drift_checks
from swarmsim.analysis.stats import mean_ci
from swarmsim.analysis.studies.output import write_outputs
from swarmsim.scenario import load_scenario
from swarmsim.scenario.builtin import builtin_names
from swarmsim.scenario.loader import parse_scenario
from swarmsim.scenario.model import Scenario
from swarmsim.theory import design

__all__ = [
    "DEFAULT_REPLICATES",
    "DEFAULT_SIZES",
    "TopologiesStudy",
    "cyclic_formula_rows",
    "run",
    "scaling_rows",
]

#: Replicates per factory size of the scaling part by default (a few minutes on 2 cores).
DEFAULT_REPLICATES = 20
#: Factory sizes (PPs) of the scaling family by default.
DEFAULT_SIZES = (6, 12, 25, 50, 100, 250, 500, 1000)
#: Steps of the scaling runs and the window of the metrics (as the paper's figures).
STEPS = 300
WINDOW = (250, 300)


@dataclass
class TopologiesStudy:
    """The study's tables: one row per factory of ``scenarios/topologies/`` and one per size."""

    cyclic: pd.DataFrame
    scaling: pd.DataFrame
    replicates: int
    seed: int


def _shares_buffers(B) -> bool:
    btb = (B.T @ B).tocoo()
    return bool(np.any((btb.row != btb.col) & (btb.data != 0)))


#: Gains of the uniform-gain variants: the controllers act harder at the dead zone's edge as
#: ``L`` grows (``u_c = f(L delta)``), which is where the cyclic formula's missing margin shows.
UNIFORM_H = 0.1
UNIFORM_GAINS = (0.3, 0.75, 2.0, 5.0)


def _variants(sc: Scenario) -> list[tuple[str, Scenario]]:
    """The scenario as its file designs it, and with every gain ``h = 0.1`` (the paper's) at
    each of :data:`UNIFORM_GAINS` (atan normalizer), the graph, delays and levels unchanged."""
    out = [("as in the file", sc)]
    for gain in UNIFORM_GAINS:
        uniform = {
            "factory.production_gain": UNIFORM_H,
            "control.gain": gain,
            "control.normalizer": "arctan",
            "control.theta_max": None,
        }
        out.append((f"h = {UNIFORM_H}, L = {gain}", sc.with_overrides(uniform)))
    return out


def _worst(sc: Scenario, dsg, seed: int) -> tuple[float, str, bool, str]:
    """The largest exact drift the drift checks find on ``dsg``, which check found it, whether
    it is a violation (positive beyond rounding) and, if so, the violating state as JSON
    (``drift``, ``V`` and the state's labelled coordinates, units of material)."""
    results = [r for r in drift_checks(sc, dsg, seed=seed) if r.margin is not None]
    worst = min(results, key=lambda r: r.margin)
    bad = worst.verdict == VIOLATED
    state = json.dumps(worst.violating_state) if bad and worst.violating_state else ""
    return -float(worst.margin), worst.name, bad, state


def cyclic_formula_rows(seed: int = 0, names: list[str] | None = None) -> pd.DataFrame:
    """Per factory of ``scenarios/topologies/`` and variant (:func:`_variants`): ``delta_min``
    of (47), the cyclic formula ``2 max gamma_m``, and the largest exact drift the drift checks
    find with ``delta`` set to each (positive at the cyclic formula: unsafe; at ``delta_min``
    it must not be, which the study checks as a control), and ``violating_state``: where the
    cyclic formula is unsafe, the state of that drift as JSON (``drift``, ``V``, then the
    state's coordinates by label), which ``swarmsim check`` reports on the same design."""
    rows = []
    for name in names or [n for n in builtin_names() if n.startswith("topologies/")]:
        for variant, sc in _variants(load_scenario(name)):
            base = design(sc.factory, sc.control, sc.transport.delays)
            cyclic = base.network.cyclic_formula
            row = {
                "scenario": name,
                "variant": variant,
                "law": sc.control.law,
                "pps": sc.factory.n_pp,
                "routes": sc.factory.n_routes,
                "shares_buffers": _shares_buffers(sc.factory.B),
                "delta_min": base.network.delta_min,
                "cyclic_formula": cyclic,
                "max_drift": math.nan,
                "where": "",
                "violating_state": "",
                "verdict": "cyclic formula admissible",
                "max_drift_at_delta_min": math.nan,
                "control_holds": True,
            }
            trial = design(
                sc.factory, dataclasses.replace(sc.control, delta=cyclic), sc.transport.delays
            )
            if not trial.network.holds:
                row["max_drift"], row["where"], bad, row["violating_state"] = _worst(
                    sc, trial, seed
                )
                row["verdict"] = "unsafe: positive drift found" if bad else "no violation found"
                drift, _, bad_control, _ = _worst(sc, base, seed)
                row["max_drift_at_delta_min"], row["control_holds"] = drift, not bad_control
            rows.append(row)
    return pd.DataFrame(rows)


#: Throughput of the scaling runs with flows: raw material into I^1, product out of O^N.
FLOW_RATE = 0.05


def _mesh_table(n: int, rng: np.random.Generator, flows: bool) -> dict:
    """A random-mesh scenario of ``n`` PPs (Procedure 1, ``delta = "min"``), with or without
    the exogenous flows of :data:`FLOW_RATE`."""
    table = {
        "name": f"random-mesh-{n}",
        "description": f"random mesh of {n} PPs for the scaling study",
        "steps": STEPS,
        "seed": int(rng.integers(2**31)),
        "factory": {
            "topology": "random",
            "size": n,
            "production_gain": [round(float(h), 3) for h in rng.uniform(0.05, 0.3, n)],
            "input_levels": [round(float(v), 2) for v in rng.uniform(0.0, 30.0, n)],
            "output_levels": [round(float(v), 2) for v in rng.uniform(0.0, 30.0, n)],
        },
        "control": {"law": "procedure1", "normalizer": "arctan", "gain": 0.5, "delta": "min"},
    }
    if flows:
        table["flows"] = [
            {"pp": 1, "buffer": "input", "rate": FLOW_RATE},
            {"pp": n, "buffer": "output", "rate": -FLOW_RATE},
        ]
    return table


def scaling_rows(
    sizes: tuple[int, ...] = DEFAULT_SIZES, replicates: int = DEFAULT_REPLICATES, seed: int = 0
) -> pd.DataFrame:
    """Fluctuation and spread (ensemble means, 95% CIs) of random meshes of each size, with
    ``delta_min`` of (47), the graph's diameter and the frozen-state spread bound."""
    rows = []
    for k, n in enumerate(sizes):
        row: dict = {"pps": int(n)}
        for flows, tag in ((False, ""), (True, "_flows")):
            # The same factory and start with and without flows: one generator per size.
            rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(k,)))
            sc = parse_scenario(_mesh_table(int(n), rng, flows), f"topologies study, N = {n}")
            res = simulate_aggregate(sc, replicates=replicates, seed=sc.seed, steps=STEPS)
            fl = mean_ci(mt.fluctuation(res.levels, WINDOW))
            sp = mean_ci(mt.spread(res.levels)[:, WINDOW[0] : WINDOW[1] + 1].mean(axis=1))
            for name, est in (("fluctuation", fl), ("spread", sp)):
                row[f"{name}{tag}"] = est.mean
                row[f"{name}{tag}_lo"] = est.low
                row[f"{name}{tag}_hi"] = est.high
        dsg = design(sc.factory, sc.control, sc.transport.delays)
        diam = nx.diameter(sc.factory.to_graph().to_undirected())
        row.update(
            routes=sc.factory.n_routes,
            delta_min=dsg.network.delta_min,
            diameter=int(diam),
            spread_bound=dsg.network.delta_min * diam / 2.0,
            initial_spread=float(res.levels[0, 0].std()),
        )
        rows.append(row)
    return pd.DataFrame(rows)


def run(
    replicates: int = DEFAULT_REPLICATES, seed: int = 0, sizes: tuple[int, ...] = DEFAULT_SIZES
) -> TopologiesStudy:
    """Both parts of the study."""
    return TopologiesStudy(
        cyclic_formula_rows(seed), scaling_rows(sizes, replicates, seed), replicates, seed
    )


def figure(study: TopologiesStudy):
    """Fluctuation and spread against N (log x), with the frozen-state bound."""
    import matplotlib.pyplot as plt

    s = study.scaling
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    for ax, col in ((a, "spread"), (b, "fluctuation")):
        for tag, label in (("", "no flows"), ("_flows", f"flows {FLOW_RATE} per step")):
            c = f"{col}{tag}"
            err = np.vstack([s[c] - s[f"{c}_lo"], s[f"{c}_hi"] - s[c]])
            ax.errorbar(s["pps"], s[c], yerr=err, marker="o", capsize=3, label=f"{label} (95% CI)")
        ax.set_xscale("log")
        ax.set_xlabel("PPs N (random mesh, Procedure 1, delta = delta_min)")
        ax.set_ylabel("units of material")
        ax.set_title(f"{col} over steps {WINDOW[0]}-{WINDOW[1]}")
    a.plot(s["pps"], s["spread_bound"], "k--", label="frozen-state bound delta_min diam / 2")
    a.plot(s["pps"], s["initial_spread"], ":", color="grey", label="initial spread")
    a.legend(fontsize=8)
    b.legend(fontsize=8)
    return fig


def _state_text(state_json: str, shown: int = 8) -> str:
    """A violating state in a line: its drift and V, then its first ``shown`` coordinates."""
    state = json.loads(state_json)
    drift, value = state.pop("drift"), state.pop("V")
    coords = [f"{k} = {v:.4g}" for k, v in list(state.items())[:shown]]
    more = f", ... ({len(state) - shown} more)" if len(state) > shown else ""
    return f"drift {drift:+.4g} at V = {value:.4g}; " + ", ".join(coords) + more


def report(study: TopologiesStudy) -> str:
    """report.md: method, numbers with CIs, limits."""
    c, s = study.cyclic, study.scaling
    shared = c[c["shares_buffers"]]
    unsafe = shared[shared["verdict"].str.startswith("unsafe")]
    lines = [
        "# Study: general factories",
        "",
        "## 1. The cyclic formula where routes share buffers",
        "",
        "Each factory of `scenarios/topologies/` is designed again with `delta` from the cyclic",
        "formula `2 max gamma_m` instead of `delta_min` of (47), as its file sets it and with",
        f"every gain `h = {UNIFORM_H}` (the paper's) at control gains L = "
        f"{', '.join(str(g) for g in UNIFORM_GAINS)} (atan). The drift checks (exact one-step",
        "drift at visited, random, dead-zone-boundary and adversarial states) look for a state",
        "where the storage function grows in expectation; the same search at `delta_min` is the",
        "control (Prop. 5 says it finds none).",
        "",
        "| scenario | variant | shares buffers | delta_min | cyclic formula | largest drift at the cyclic formula | verdict | largest drift at delta_min |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in c.itertuples():
        drift = "" if math.isnan(r.max_drift) else f"{r.max_drift:+.4g} ({r.where})"
        ctrl = "" if math.isnan(r.max_drift_at_delta_min) else f"{r.max_drift_at_delta_min:+.3g}"
        lines.append(
            f"| {r.scenario} | {r.variant} | {'yes' if r.shares_buffers else 'no'} | "
            f"{r.delta_min:.4f} | {r.cyclic_formula:.4f} | {drift} | {r.verdict} | {ctrl} |"
        )
    lines += [
        "",
        "A violating state of each factory where the cyclic formula is unsafe (the first "
        "unsafe variant; every coordinate is in cyclic.csv, column `violating_state`):",
        "",
    ]
    for name, g in unsafe.groupby("scenario", sort=False):
        r = g.iloc[0]
        lines.append(f"- {name} ({r['variant']}): {_state_text(r['violating_state'])}")
    shared_names = sorted(set(shared["scenario"]))
    unsafe_names = sorted(set(unsafe["scenario"]))
    failed_controls = c[~c["control_holds"]]
    by_variant = [
        f"{v}: {int((unsafe['variant'] == v).sum())} of {int((shared['variant'] == v).sum())}"
        for v in dict.fromkeys(c["variant"])
    ]
    lines += [
        "",
        f"Of the {len(shared_names)} factories whose routes share buffers, the cyclic formula is "
        f"unsafe (a state of positive drift was found) in {len(unsafe_names)} for at least one "
        f"variant; per variant, {'; '.join(by_variant)}. The violation needs controllers that "
        "act hard right at the dead zone's edge (a large `f(L delta)`) and little slack in the "
        "local dissipativity, which unequal gains give (`2 max gamma_m` exceeds what most routes "
        "need) and small uniform gains take away."
        + (
            " No violating state was found for "
            + ", ".join(n for n in shared_names if n not in unsafe_names)
            + " at any variant run (not a proof that the cyclic formula is safe there)."
            if len(unsafe_names) < len(shared_names)
            else ""
        ),
        f"Where no route shares a buffer ({', '.join(sorted(set(c[~c['shares_buffers']]['scenario'])))}) "
        "`B^T Gamma B` is diagonal with entries `gamma^s + gamma^d <= 2 max gamma_m`, so the "
        "cyclic formula is admissible (with unequal gains it is above `delta_min`).",
        (
            "At `delta_min` the search found no positive drift in any case (the control holds)."
            if failed_controls.empty
            else "At `delta_min` the search found a positive drift in "
            + ", ".join(f"{r.scenario} ({r.variant})" for r in failed_controls.itertuples())
            + ": a defect to investigate, since Prop. 5 excludes it."
        ),
        "",
        "## 2. Scaling with the factory's size",
        "",
        f"Random meshes (a random cycle plus chords) of N PPs, gains drawn in [0.05, 0.3], initial "
        f"levels in [0, 30], Procedure 1 with `delta = delta_min`, without flows and with "
        f"raw material entering I^1 and product leaving O^N at {FLOW_RATE} per step, "
        f"{study.replicates} "
        f"replicates each, steps 0..{STEPS}; spread and fluctuation over steps "
        f"{WINDOW[0]}-{WINDOW[1]}, ensemble means with 95% t intervals.",
        "",
        "| N | routes | delta_min | diameter | bound delta_min diam / 2 | spread, no flows | "
        "spread, flows | fluctuation, flows |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]

    def ci(r, c: str) -> str:
        return f"{getattr(r, c):.3g} [{getattr(r, c + '_lo'):.3g}, {getattr(r, c + '_hi'):.3g}]"

    for r in s.itertuples():
        lines.append(
            f"| {r.pps} | {r.routes} | {r.delta_min:.3f} | {r.diameter} | {r.spread_bound:.2f} | "
            f"{ci(r, 'spread')} | {ci(r, 'spread_flows')} | {ci(r, 'fluctuation_flows')} |"
        )
    within = s[s["spread_hi"] <= s["spread_bound"]]
    lines += [
        "",
        f"Without flows the spread stays below the frozen-state bound at {len(within)} of "
        f"{len(s)} sizes (upper CI end below the bound) and the fluctuation is "
        f"{s['fluctuation'].max():.2g} at most: the controllers stop inside their dead zones. "
        f"With a throughput of {FLOW_RATE} per step the fluctuation ranges from "
        f"{s['fluctuation_flows'].min():.3g} to {s['fluctuation_flows'].max():.3g} and the "
        f"spread from {s['spread_flows'].min():.3g} to {s['spread_flows'].max():.3g}. "
        f"`delta_min` grows from {s['delta_min'].iloc[0]:.3f} to {s['delta_min'].iloc[-1]:.3f} "
        f"as more routes share buffers, and the diameter from {s['diameter'].iloc[0]} to "
        f"{s['diameter'].iloc[-1]}.",
        "",
        "## Limits",
        "",
        "- The search for positive drift is a search: a verdict 'no violation found' is not a",
        "  proof of safety, while a positive drift is a certificate of the violation (the state",
        "  is reported by `swarmsim check` on the same design).",
        "- The bound of part 2 holds for states where the controllers have stopped; steps 250-300",
        "  of a large factory may still be in the transient, and exogenous flows (the runs",
        "  with flows) keep the state from freezing, so the bound does not apply to them.",
        "- One family (random meshes) and one gain; other families are in the scenario files.",
        "",
    ]
    return "\n".join(lines)


def write(study: TopologiesStudy, out: Path) -> list[Path]:
    """Write cyclic.csv, scaling.csv, scaling.png and report.md into ``out`` (a staging dir)."""
    tables = {"cyclic.csv": study.cyclic, "scaling.csv": study.scaling}
    return write_outputs(out, tables, "scaling.png", figure(study), report(study))
