"""``swarmsim study time-varying-delays``: Procedure 2 against delays drawn for every trip.

The paper's future work. On the paper's cycle (as :mod:`.delay_hypothesis`: flows,
disturbance, L = 0.75, ``delta = "min"`` for the nominal delay), every dispatch draws its own
delay, uniformly from the integers of ``[MEAN - w, MEAN + w]``: the mean stays at
:data:`MEAN` steps while the variability grows with ``w``. Each width is run with the
compensator's nominal delay ``d_n = 1 .. 2 MEAN - 1`` (and ``d_n = 0``, Procedure 1), and
``d_n`` is read as a quantile of the delay distribution, ``P(D <= d_n)``.

Reference: the matched design on the constant delay (``w = 0``, ``d_n = MEAN``; Prop. 9
certifies it). A point is ``as constant`` when its fluctuation's 95% interval reaches the
reference's (lower end at or below the reference's upper end), ``degraded`` when it lies
above it, and ``fails`` when it lies above :data:`FAIL_FACTOR` times the reference's mean
(the threshold of the delay-hypothesis map).

Not covered: heavy-tailed per-trip delays (e.g. a shifted geometric). The scenario schema
draws per-trip delays uniformly from an integer range only; a new distribution belongs in
the scenario loader and both simulator backends, which this study does not change.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from swarmsim.analysis.studies.delays import WINDOW, DelayPoint, run_points

__all__ = [
    "DEFAULT_REPLICATES",
    "MEAN",
    "DelayPoint",
    "TimeVaryingStudy",
    "default_points",
    "quantile",
    "report",
    "run",
    "statuses",
    "summary",
    "write",
]

#: Replicates per point by default (the whole study in a few minutes on 2 cores).
DEFAULT_REPLICATES = 40
#: Mean delay, steps, and the half-widths of the uniform per-trip ranges.
MEAN = 10
WIDTHS = tuple(range(0, MEAN))
#: A point fails when its fluctuation is above this many times the reference's.
FAIL_FACTOR = 2.0
AS_CONSTANT, DEGRADED, FAILS = "as constant", "degraded", "fails"


@dataclass
class TimeVaryingStudy:
    """One row per point (``width``, ``delay_std``, ``quantile``, the delay map's columns and
    ``status``) and how it was made."""

    table: pd.DataFrame
    replicates: int
    seed: int


def quantile(nominal: int, low: int, high: int) -> float:
    """``P(D <= nominal)`` for ``D`` uniform on the integers ``low .. high``."""
    return float(np.clip((nominal - low + 1) / (high - low + 1), 0.0, 1.0))


def delay_std(low: int, high: int) -> float:
    """Standard deviation of the uniform integers ``low .. high``, steps."""
    n = high - low + 1
    return float(np.sqrt((n * n - 1) / 12.0))


def default_points(widths: tuple[int, ...] = WIDTHS, mean: int = MEAN) -> list[DelayPoint]:
    return [DelayPoint(dn, mean - w, mean + w, "trip") for w in widths for dn in range(0, 2 * mean)]


def statuses(table: pd.DataFrame) -> pd.Series:
    """Each point's status against the reference (see the module docstring)."""
    ref = table[(table["width"] == 0) & (table["nominal_delay"] == MEAN)]
    if ref.empty:
        raise ValueError(f"no reference point (width 0, nominal delay {MEAN}) in the table")
    r = ref.iloc[0]
    out = np.where(
        table["fluctuation_lo"] > FAIL_FACTOR * r["fluctuation"],
        FAILS,
        np.where(table["fluctuation_lo"] > r["fluctuation_hi"], DEGRADED, AS_CONSTANT),
    )
    return pd.Series(out, index=table.index, name="status")


def run(
    replicates: int = DEFAULT_REPLICATES,
    seed: int = 0,
    points: list[DelayPoint] | None = None,
    workers: int | None = None,
) -> TimeVaryingStudy:
    table = run_points(points or default_points(), replicates, seed, workers=workers, drift=False)
    table = table.drop(columns=["drift_max", "drift_check", "delays", "true_max"])
    table.insert(0, "width", (table["delay_max"] - table["delay_min"]) // 2)
    table.insert(1, "delay_std", [delay_std(a, b) for a, b in zip(table["delay_min"],
                                                                table["delay_max"], strict=True)])  # fmt: skip
    table.insert(
        3,
        "quantile",
        [
            quantile(n, a, b)
            for n, a, b in zip(
                table["nominal_delay"], table["delay_min"], table["delay_max"], strict=True
            )
        ],
    )
    table["status"] = statuses(table)
    return TimeVaryingStudy(table, replicates, seed)


def summary(table: pd.DataFrame) -> pd.DataFrame:
    """Per width: the status at ``d_n = MEAN``, Procedure 1's status, and the smallest nominal
    delay at or above the mean that is ``as constant`` (with its quantile)."""
    rows = []
    for w, g in table.groupby("width"):
        at_mean = g[g["nominal_delay"] == MEAN].iloc[0]
        p1 = g[g["nominal_delay"] == 0].iloc[0]
        ok = g[(g["nominal_delay"] >= MEAN) & (g["status"] == AS_CONSTANT)]
        first = ok.loc[ok["nominal_delay"].idxmin()] if len(ok) else None
        best = g[g["nominal_delay"] > 0].sort_values("fluctuation").iloc[0]
        rows.append(
            {
                "width": int(w),
                "delay_min": int(at_mean["delay_min"]),
                "delay_max": int(at_mean["delay_max"]),
                "delay_std": float(at_mean["delay_std"]),
                "status_at_mean": at_mean["status"],
                "fluctuation_at_mean": at_mean["fluctuation"],
                "fluctuation_at_mean_lo": at_mean["fluctuation_lo"],
                "fluctuation_at_mean_hi": at_mean["fluctuation_hi"],
                "procedure1_status": p1["status"],
                "procedure1_fluctuation": p1["fluctuation"],
                "restoring_nominal_delay": np.nan if first is None else int(first["nominal_delay"]),
                "restoring_quantile": np.nan if first is None else float(first["quantile"]),
                "restoring_fluctuation": np.nan if first is None else float(first["fluctuation"]),
                "best_nominal_delay": int(best["nominal_delay"]),
                "best_quantile": float(best["quantile"]),
                "best_fluctuation": float(best["fluctuation"]),
                "best_fluctuation_lo": float(best["fluctuation_lo"]),
                "best_fluctuation_hi": float(best["fluctuation_hi"]),
            }
        )
    return pd.DataFrame(rows)


def figure(study: TimeVaryingStudy):
    """Left: fluctuation against the delay's standard deviation (Procedure 1, Procedure 2 at
    the mean and at the restoring nominal delay). Right: fluctuation over width x d_n with
    the quantile lines."""
    from matplotlib.colors import LogNorm
    from matplotlib.figure import Figure

    t = study.table
    s = summary(t)
    fig = Figure(figsize=(13, 5.2), layout="constrained")
    a, b = fig.subplots(1, 2)

    def band(frame, label, marker):
        err = np.vstack(
            [frame["fluctuation"] - frame["fluctuation_lo"],
             frame["fluctuation_hi"] - frame["fluctuation"]]
        )  # fmt: skip
        a.errorbar(frame["delay_std"], frame["fluctuation"], yerr=err, marker=marker, capsize=3,
                   label=label)  # fmt: skip

    band(t[t["nominal_delay"] == 0].sort_values("width"), "Procedure 1 (d_n = 0)", "s")
    band(t[t["nominal_delay"] == MEAN].sort_values("width"), f"Procedure 2, d_n = mean = {MEAN}",
         "o")  # fmt: skip
    rest = s.dropna(subset=["restoring_nominal_delay"])
    a.plot(rest["delay_std"], rest["restoring_fluctuation"], "^--",
           label="Procedure 2, smallest d_n >= mean as constant")  # fmt: skip
    ref = t[(t["width"] == 0) & (t["nominal_delay"] == MEAN)].iloc[0]
    a.axhspan(ref["fluctuation_lo"], ref["fluctuation_hi"], color="grey", alpha=0.3,
              label="reference: constant delay, d_n = d (95% CI)")  # fmt: skip
    a.set_yscale("log")
    a.set_xlabel(f"standard deviation of the per-trip delay, steps (mean {MEAN})")
    a.set_ylabel(f"fluctuation, steps {WINDOW[0]}-{WINDOW[1]} (mean, 95% CI)")
    a.legend(fontsize=8, loc="center right")
    a.set_title("uniform per-trip delays at a fixed mean")

    widths = sorted(t["width"].unique())
    ys = sorted(t["nominal_delay"].unique())
    g = np.full((len(ys), len(widths)), np.nan)
    for r in t.itertuples():
        g[ys.index(r.nominal_delay), widths.index(r.width)] = r.fluctuation
    im = b.imshow(g, origin="lower", aspect="auto", cmap="viridis",
                  norm=LogNorm(vmin=np.nanmin(g), vmax=np.nanmax(g)))  # fmt: skip
    fig.colorbar(im, ax=b, label="fluctuation (ensemble mean), units of material")
    for q, style in ((0.5, "w:"), (0.75, "w--"), (1.0, "w-")):
        # d_n with P(D <= d_n) = q for the range MEAN -+ w: MEAN - w - 1 + q (2 w + 1)
        line = [MEAN - w - 1 + q * (2 * w + 1) for w in widths]
        b.plot(range(len(widths)), [ys.index(0) + v for v in line], style, label=f"quantile {q:g}")
    bad = t[t["status"] == FAILS]
    b.scatter([widths.index(w) for w in bad["width"]], [ys.index(n) for n in bad["nominal_delay"]],
              marker="x", color="red", s=30, label="fails")  # fmt: skip
    b.scatter([widths.index(w) for w in s["width"]], [ys.index(n) for n in s["best_nominal_delay"]],
              marker="*", color="orange", s=60, label="lowest fluctuation (Procedure 2)")  # fmt: skip
    b.set_xticks(range(len(widths)), [f"{MEAN - w}-{MEAN + w}" for w in widths], fontsize=8)
    b.set_yticks(range(len(ys)), [str(v) for v in ys], fontsize=8)
    b.set_xlabel("range of the per-trip delay, steps")
    b.set_ylabel("nominal delay d_n (0: Procedure 1)")
    b.legend(fontsize=7, loc="upper left", framealpha=0.6)
    b.set_title(f"fluctuation, {study.replicates} replicates per point")
    return fig


def _ci(mean: float, lo: float, hi: float) -> str:
    return f"{mean:.3g} [{lo:.3g}, {hi:.3g}]"


def report(study: TimeVaryingStudy) -> str:
    t = study.table
    s = summary(t)
    ref = t[(t["width"] == 0) & (t["nominal_delay"] == MEAN)].iloc[0]
    p2 = t[t["nominal_delay"] > 0]
    stop = s[s["status_at_mean"] != AS_CONSTANT]
    lines = [
        "# Study: time-varying (per-trip) delays",
        "",
        "## Method",
        "",
        f'The paper\'s cycle (flows, the disturbance at step 150, L = 0.75, `delta = "min"` for '
        f"the nominal delay). Every dispatch draws its delay uniformly from the integers of "
        f"`[{MEAN} - w, {MEAN} + w]`, w = {min(s['width'])}..{max(s['width'])}: mean {MEAN} "
        f"steps, standard deviation {s['delay_std'].min():.2g}-{s['delay_std'].max():.3g} steps. "
        f"Nominal delays d_n = 0 (Procedure 1) to {int(t['nominal_delay'].max())}; "
        f"{len(t)} points, {study.replicates} replicates each, root seed {study.seed}. "
        f"Fluctuation and spread as in the delay-hypothesis study (steps {WINDOW[0]}-"
        f"{WINDOW[1]}, ensemble means with 95% t intervals).",
        f"Reference: constant delay {MEAN} with d_n = {MEAN} (certified by Prop. 9), "
        f"fluctuation {_ci(ref['fluctuation'], ref['fluctuation_lo'], ref['fluctuation_hi'])}. "
        f"`as constant`: a point's interval reaches the reference's; `degraded`: it lies above; "
        f"`fails`: above {FAIL_FACTOR:g} x the reference's mean.",
        "",
        "## Results per width",
        "",
        "| range | delay std | d_n = mean | Procedure 1 | smallest d_n >= mean as constant "
        "(quantile) | its fluctuation | lowest fluctuation: d_n (quantile), fluctuation |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in s.itertuples():
        rest = (
            "none"
            if np.isnan(r.restoring_nominal_delay)
            else f"{int(r.restoring_nominal_delay)} ({r.restoring_quantile:.2f})"
        )
        rest_f = "" if np.isnan(r.restoring_fluctuation) else f"{r.restoring_fluctuation:.3g}"
        lines.append(
            f"| [{r.delay_min}, {r.delay_max}] | {r.delay_std:.2f} | {r.status_at_mean}: "
            f"{_ci(r.fluctuation_at_mean, r.fluctuation_at_mean_lo, r.fluctuation_at_mean_hi)} | "
            f"{r.procedure1_status}: {r.procedure1_fluctuation:.3g} | {rest} | {rest_f} | "
            f"{r.best_nominal_delay} ({r.best_quantile:.2f}), "
            f"{_ci(r.best_fluctuation, r.best_fluctuation_lo, r.best_fluctuation_hi)} |"
        )
    lines += ["", "## Where the design stops working", ""]
    p2_fail = p2[p2["status"] == FAILS]
    if p2_fail.empty:
        lines.append(
            f"Procedure 2 does not fail at any point of the study: its fluctuation stays below "
            f"{FAIL_FACTOR:g} x the reference at every width and every nominal delay "
            f"(largest {p2['fluctuation'].max():.3g}, against {ref['fluctuation']:.3g})."
        )
    else:
        lines.append(
            f"Procedure 2 fails at {len(p2_fail)} of {len(p2)} points, from a delay standard "
            f"deviation of {p2_fail['delay_std'].min():.2f} steps."
        )
    if stop.empty:
        lines.append("With d_n = mean it stays as constant at every width.")
    else:
        first = stop.iloc[0]
        lines.append(
            f"With d_n = mean = {MEAN} it is {first['status_at_mean']} from a standard deviation "
            f"of {first['delay_std']:.2f} steps (range [{int(first['delay_min'])}, "
            f"{int(first['delay_max'])}]) on: {len(stop)} of {len(s)} widths."
        )
    p1 = t[t["nominal_delay"] == 0]
    lines.append(
        f"Procedure 1 fails at {int((p1['status'] == FAILS).sum())} of {len(p1)} widths "
        f"(fluctuation {p1['fluctuation'].min():.3g}-{p1['fluctuation'].max():.3g})."
    )
    lines += ["", "## Which nominal delay restores it", ""]
    restored = stop.dropna(subset=["restoring_quantile"])
    if stop.empty:
        lines.append("Nothing needs restoring.")
    else:
        lines.append(
            f"Of the {len(stop)} widths where d_n = mean is not as constant, a nominal delay at "
            f"or above the mean restores the reference's fluctuation at {len(restored)}"
            + (
                f", with quantiles {restored['restoring_quantile'].min():.2f}-"
                f"{restored['restoring_quantile'].max():.2f} of the delay distribution "
                f"(d_n = {int(restored['restoring_nominal_delay'].min())}-"
                f"{int(restored['restoring_nominal_delay'].max())})."
                if len(restored)
                else "."
            )
        )
        never = stop[stop["restoring_quantile"].isna()]
        if len(never):
            lines.append(
                "No nominal delay restores it at ranges "
                + ", ".join(f"[{int(r.delay_min)}, {int(r.delay_max)}]" for r in never.itertuples())
                + f"; the lowest fluctuation there is "
                f"{never['best_fluctuation'].min():.3g}-{never['best_fluctuation'].max():.3g}."
            )
    var = s[s["width"] > 0]
    gain = 1.0 - var["best_fluctuation"] / var["fluctuation_at_mean"]
    lines.append(
        f"The nominal delay of lowest fluctuation lies at quantiles "
        f"{var['best_quantile'].min():.2f}-{var['best_quantile'].max():.2f} of the delay "
        f"(d_n = {int(var['best_nominal_delay'].min())}-{int(var['best_nominal_delay'].max())}) "
        f"and lowers the fluctuation by {gain.min():.0%}-{gain.max():.0%} against d_n = mean. "
        + (
            "d_n = mean is the best at no width above 0."
            if (var["best_nominal_delay"] != MEAN).all()
            else f"d_n = mean is the best at {int((var['best_nominal_delay'] == MEAN).sum())} "
            f"of {len(var)} widths above 0."
        )
        if len(var)
        else ""
    )
    lines += [
        "",
        "## Limits",
        "",
        "- Uniform per-trip delays only: the scenario schema has no heavy-tailed per-trip "
        "distribution (a shifted geometric, for instance), so that half of the question is open.",
        "- No storage function certifies per-trip delays (Prop. 9 assumes each PP's delay fixed "
        "and known): the statuses are statistical, from 95% intervals.",
        "- One factory, one gain and one mean delay; the thresholds are choices, the numbers are "
        "in points.csv.",
        "",
    ]
    return "\n".join(lines)


def write(study: TimeVaryingStudy, out: Path) -> list[Path]:
    """Write points.csv, summary.csv, delays.png and report.md into ``out``."""
    from swarmsim import io as sio

    out = Path(out)
    paths = [
        sio.write_text(study.table.to_csv(index=False), out / "points.csv"),
        sio.write_text(summary(study.table).to_csv(index=False), out / "summary.csv"),
    ]
    fig = figure(study)
    with sio.atomic_path(out / "delays.png", ".png.tmp") as tmp:
        fig.savefig(tmp, dpi=200, format="png")
    paths += [out / "delays.png", sio.write_text(report(study), out / "report.md")]
    return paths
