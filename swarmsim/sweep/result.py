"""What a sweep returns: its points table, each point's run on disk, and a plot."""

from __future__ import annotations

import itertools
import json
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from swarmsim.sweep.spec import SweepSpec

__all__ = ["PointResult", "SweepResult", "plot_points"]


@dataclass(frozen=True)
class PointResult:
    """One point's results directory (``DIR/points/<p>/``), read on demand."""

    path: Path

    @cached_property
    def summary(self) -> dict[str, Any]:
        return json.loads((self.path / "summary.json").read_text())

    @property
    def overrides(self) -> dict[str, Any]:
        return self.summary["overrides"]

    @property
    def scenario(self):
        """The point's scenario (its ``scenario.toml``, overrides applied)."""
        from swarmsim.scenario import load_scenario

        return load_scenario(self.path / "scenario.toml")

    def metrics(self) -> pd.DataFrame:
        """Per-replicate metrics (``metrics.parquet``)."""
        return pd.read_parquet(self.path / "metrics.parquet")

    def table(self, name: str) -> pd.DataFrame:
        """One of the point's tables: ``trajectories``, ``routes``, ... or ``stats``."""
        file = self.path / f"{name}.parquet"
        if not file.is_file():
            have = sorted(p.stem for p in self.path.glob("*.parquet"))
            raise FileNotFoundError(f"{file}: no table {name!r}; this point has {have}")
        return pd.read_parquet(file)

    def trajectories(self) -> pd.DataFrame:
        return self.table("trajectories")

    def levels(self) -> np.ndarray:
        """``(R, T+1, 2N)`` stock levels (full-trajectory sweeps)."""
        from swarmsim.metrics import levels_from_frame

        return levels_from_frame(self.trajectories())


@dataclass(frozen=True)
class SweepResult:
    """A finished (or partly failed) sweep in the directory ``out``.

    ``points``: one row per point (``point``, the swept keys, ``<metric>_mean``,
    ``<metric>_ci_low``, ``<metric>_ci_high``, ``state``).
    """

    out: Path
    spec: SweepSpec
    points: pd.DataFrame

    @property
    def ok(self) -> bool:
        """Whether every point succeeded."""
        return bool((self.points["state"] == "done").all())

    @property
    def failed(self) -> pd.DataFrame:
        return self.points[self.points["state"] != "done"]

    def point(self, index: int) -> PointResult:
        if not 0 <= index < len(self.spec.points):
            raise IndexError(
                f"point = {index}: the sweep has points 0..{len(self.spec.points) - 1}"
            )
        row = self.points.loc[index]
        if row["state"] != "done":
            raise ValueError(f"point {index} did not finish: {row.get('error', row['state'])}")
        return PointResult(self.out / "points" / str(index))

    def plot(self, metric: str, x: str | None = None, y: str | None = None):
        """A matplotlib Figure of ``metric`` (ensemble mean with its 95% CI) over the swept
        keys ``x`` (and ``y``): lines with error bars for one key, a heatmap annotated with
        the CI half-width for two; one panel per value of any other swept key.

        A time to an event (``settling_step``, ``recovery_<step>``: the metrics with a
        ``_settled_fraction`` column) is right-censored where a replicate never got there, so
        its mean is NaN at such points; it is drawn as its Kaplan-Meier median with the
        median's 95% CI, and a point whose median is not reached (more than half never got
        there) is marked (a red triangle at the top of a line panel, a hatched cell with the
        fraction that got there in a heatmap), not left out."""
        return plot_points(self.points, self.spec.keys, metric, x, y)


#: Metrics ``swarmsim plot DIR`` draws for a sweep: how far from consensus the levels end
#: (stability) and how much they move in the fluctuation window (performance).
MAP_METRICS = ("spread_final", "fluctuation")


def plot_directory(directory: Path, target: Path | None = None) -> Path:
    """Draw a sweep's results directory: one row of panels per metric of
    :data:`MAP_METRICS`, over its first two swept keys (panels per value of the others), the
    region where the design certifies stability outlined. Returns the PNG written
    (default ``DIR/sweep.png``)."""
    from swarmsim.io import atomic_path

    manifest = json.loads((directory / "manifest.json").read_text())
    table = directory / "points.parquet"
    if not table.is_file():
        raise FileNotFoundError(f"{table}: not found; the sweep has not finished (run it again)")
    points = pd.read_parquet(table)
    keys = tuple(manifest["keys"])
    done = points[points["state"] == "done"]
    if done.empty:
        raise ValueError(f"{directory}: no point of the sweep has finished")
    certified = done["design_verdict"] != "violated" if "design_verdict" in done else None
    # the axes: the first two numeric swept keys (a key such as control.law makes panels)
    numeric = [k for k in keys if pd.api.types.is_numeric_dtype(done[k])]
    axes_keys = (numeric + [k for k in keys if k not in numeric])[:2]
    x, y = [*axes_keys, None][:2]
    from matplotlib.figure import Figure

    fig = Figure(layout="constrained")
    subs = fig.subfigures(len(MAP_METRICS), 1, squeeze=False)[:, 0]
    panels = 1
    for sub, m in zip(subs, MAP_METRICS, strict=True):
        panels = _draw_into(sub, done, keys, m, certified, x, y)
    fig.set_size_inches(5.6 * panels, 4.4 * len(MAP_METRICS) + 0.4)
    fig.suptitle(
        f"sweep {Path(manifest['sweep_file']).name}: scenario {manifest['scenario']}, "
        f"{manifest['replicates']} replicates per point (mean, 95% CI half-width)"
    )
    target = target or directory / "sweep.png"
    with atomic_path(target) as tmp:
        fig.savefig(tmp, dpi=150, format="png")
    return target


def plot_points(
    points: pd.DataFrame,
    keys: tuple[str, ...] | list[str],
    metric: str,
    x: str | None = None,
    y: str | None = None,
    certified: pd.Series | None = None,
):
    """See :meth:`SweepResult.plot`. ``certified`` (bool per row, optional) outlines the
    points whose design satisfies the stability condition."""
    from matplotlib.figure import Figure

    fig = Figure(layout="constrained")
    n = _draw_into(fig, points, keys, metric, certified, x, y)
    fig.set_size_inches(5.2 * n, 4.2)
    return fig


def _draw_into(fig, points, keys, metric, certified, x=None, y=None) -> int:
    """Draw the panels of :func:`plot_points` into ``fig`` (a Figure or SubFigure); returns
    the number of panels."""

    keys = list(keys)
    if f"{metric}_mean" not in points:
        have = sorted(c[: -len("_mean")] for c in points.columns if c.endswith("_mean"))
        raise ValueError(f"metric = {metric!r}: the points table has {', '.join(have)}")
    if not keys:
        raise ValueError("the sweep has no swept keys to plot against")
    x = x or keys[0]
    if y is None and len(keys) > 1 and x != keys[1]:
        y = keys[1]
    for k in (x, y):
        if k is not None and k not in keys:
            raise ValueError(f"{k!r} is not a swept key; swept are {', '.join(keys)}")
    rest = [k for k in keys if k not in (x, y)]
    groups = (
        [((), points)]
        if not rest
        else [(g if isinstance(g, tuple) else (g,), f) for g, f in points.groupby(rest, sort=False)]
    )
    axes = fig.subplots(1, len(groups), squeeze=False)[0]
    for ax, (values, frame) in zip(axes, groups, strict=True):
        title = ", ".join(f"{k} = {v}" for k, v in zip(rest, values, strict=True))
        if y is None:
            _lines(ax, frame.sort_values(x), metric, x)
        else:
            _heatmap(fig, ax, frame, metric, x, y, None if certified is None else certified)
        ax.set_title(f"{metric}: {title}" if title else metric)
    return len(groups)


def _timed(points: pd.DataFrame, metric: str) -> bool:
    """Whether ``metric`` is a right-censored time to an event (it has a settled fraction)."""
    return f"{metric}_settled_fraction" in points


def _estimate(frame: pd.DataFrame, metric: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What is drawn of ``metric`` per row, with its 95% CI: the ensemble mean, or the
    Kaplan-Meier median for a time to an event (NaN where it is not reached, upper end inf
    where the interval reaches past the run)."""
    stat, ci = ("_median", "_median_ci") if _timed(frame, metric) else ("_mean", "_ci")
    return tuple(frame[f"{metric}{c}"].to_numpy(float) for c in (stat, f"{ci}_low", f"{ci}_high"))


def _word(metric: str) -> str:
    """The event a time-to-event metric waits for, in words."""
    return "settled" if metric.startswith("settl") else "recovered"


def _lines(ax, frame: pd.DataFrame, metric: str, x: str) -> None:
    m, low, high = _estimate(frame, metric)
    xs = frame[x].to_numpy()
    open_top = np.isinf(high)
    err = np.vstack([m - low, np.where(open_top, 0.0, high - m)])
    ax.errorbar(xs, m, yerr=err, marker="o", capsize=3)
    ax.set_xlabel(x)
    if not _timed(frame, metric):
        ax.set_ylabel(f"{metric} (mean, 95% CI)")
        return
    ax.set_ylabel(f"{metric} (Kaplan-Meier median, 95% CI)")
    for xv, mv in zip(xs[open_top & np.isfinite(m)], m[open_top & np.isfinite(m)], strict=True):
        # the upper end lies past the run: an arrow from the median out of the panel's top
        ax.annotate(
            "", xy=(xv, 1.0), xycoords=("data", "axes fraction"), xytext=(xv, mv),
            textcoords="data", arrowprops={"arrowstyle": "->", "color": "C0"},
        )  # fmt: skip
    missing = np.isnan(m)
    if missing.any():
        ax.plot(
            xs[missing], np.full(int(missing.sum()), 0.97), linestyle="none", marker="^",
            markersize=9, color="red", transform=ax.get_xaxis_transform(),
            label=f"median not reached (more than half never {_word(metric)})",
        )  # fmt: skip
        ax.legend(loc="lower right", fontsize=7)


def _heatmap(fig, ax, frame: pd.DataFrame, metric: str, x: str, y: str, certified) -> None:
    from matplotlib.patches import Rectangle

    xs = sorted(frame[x].unique())
    ys = sorted(frame[y].unique())
    timed = _timed(frame, metric)
    grid = np.full((len(ys), len(xs)), np.nan)
    low, high = np.full_like(grid, np.nan), np.full_like(grid, np.nan)
    present = np.zeros_like(grid, dtype=bool)  # the cells with a point (NaN: not reached)
    est = _estimate(frame, metric)
    fraction = frame[f"{metric}_settled_fraction"].to_numpy(float) if timed else None
    share = np.full_like(grid, np.nan)
    for k, (_, row) in enumerate(frame.iterrows()):
        i, j = ys.index(row[y]), xs.index(row[x])
        grid[i, j], low[i, j], high[i, j] = (e[k] for e in est)
        present[i, j] = True
        if fraction is not None:
            share[i, j] = fraction[k]
    im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
    what = "Kaplan-Meier median" if timed else "ensemble mean"
    fig.colorbar(im, ax=ax, label=f"{metric} ({what})")
    for i, j in itertools.product(range(len(ys)), range(len(xs))):
        if np.isfinite(grid[i, j]):
            ink = "black" if im.norm(grid[i, j]) > 0.6 else "white"  # readable on the colour
            if timed:  # the median's interval is not symmetric, and may be open above
                hi = f"{high[i, j]:.3g}" if np.isfinite(high[i, j]) else "∞"
                ci = f"[{low[i, j]:.3g}, {hi}]"
            else:
                ci = f"±{(high[i, j] - low[i, j]) / 2:.2g}"
            ax.text(
                j, i, f"{grid[i, j]:.3g}\n{ci}", ha="center", va="center", fontsize=7,
                color=ink,
            )  # fmt: skip
        elif timed and present[i, j]:
            # the median is not reached: a hatched cell saying how many got there
            ax.add_patch(
                Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, hatch="//", edgecolor="grey")
            )
            ax.text(
                j, i, f"median not\nreached\n({share[i, j]:.0%} {_word(metric)})", ha="center",
                va="center", fontsize=7, color="black",
            )  # fmt: skip
    if certified is not None:
        mask = np.zeros_like(grid, dtype=bool)
        for idx, row in frame.iterrows():
            mask[ys.index(row[y]), xs.index(row[x])] = bool(certified.loc[idx])
        if mask.any():
            # the region where the design's condition holds: the cell edges on its boundary
            segs = []
            for i, j in zip(*np.nonzero(mask), strict=True):
                for di, dj, edge in (
                    (-1, 0, ((j - 0.5, j + 0.5), (i - 0.5, i - 0.5))),
                    (1, 0, ((j - 0.5, j + 0.5), (i + 0.5, i + 0.5))),
                    (0, -1, ((j - 0.5, j - 0.5), (i - 0.5, i + 0.5))),
                    (0, 1, ((j + 0.5, j + 0.5), (i - 0.5, i + 0.5))),
                ):
                    a, b = i + di, j + dj
                    inside = 0 <= a < mask.shape[0] and 0 <= b < mask.shape[1]
                    if not (inside and mask[a, b]):
                        segs.append(edge)
            for xs_, ys_ in segs:
                ax.plot(xs_, ys_, color="red", linewidth=2.5)
            ax.set_xlabel(f"{x}   (red outline: the design certifies stability)")
    ax.set_xticks(range(len(xs)), [f"{v:g}" if isinstance(v, float) else str(v) for v in xs])
    ylabels = [f"{v:g}" if isinstance(v, float) else str(v) for v in ys]
    if y == "control.delta" and "delta_min" in frame and frame["delta_min"].nunique() == 1:
        dmin = float(frame["delta_min"].iloc[0])  # the dead zone as a multiple of (47)'s bound
        ylabels = [f"{v:.3g} ({float(v) / dmin:.2g} dmin)" for v in ys]
    ax.set_yticks(range(len(ys)), ylabels)
    if not ax.get_xlabel():
        ax.set_xlabel(x)
    ax.set_ylabel(y)
