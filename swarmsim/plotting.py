"""Figures in the style of the paper's Figs. 9-11: the 2N stock levels over time.

Input buffers are solid lines, output buffers dashed, one colour per PP. An ensemble is
shown as its mean with a shaded 5-95% band per buffer.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")  # headless: figures are files, never windows

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

__all__ = ["figure_levels", "plot_ensemble", "plot_realization", "pp_colours"]

#: Quantiles of the ensemble band.
BAND = (0.05, 0.95)


def pp_colours(n: int) -> list:
    """One distinct colour per PP."""
    cmap = plt.get_cmap("tab10" if n <= 10 else "viridis")
    return [cmap(i % 10) if n <= 10 else cmap(i / max(1, n - 1)) for i in range(n)]


def plot_realization(
    ax: Axes, levels: np.ndarray, *, legend: bool = True, title: str | None = None
) -> None:
    """Plot one realization: ``levels`` is ``(T+1, 2N)`` (units of material)."""
    t = np.arange(levels.shape[0])
    n = levels.shape[1] // 2
    cols = pp_colours(n)
    for i in range(n):
        ax.plot(t, levels[:, 2 * i], color=cols[i], lw=1.2, label=f"PP{i + 1} input")
        ax.plot(t, levels[:, 2 * i + 1], color=cols[i], lw=1.2, ls="--", label=f"PP{i + 1} output")
    _dress(ax, title or "one realization", legend, n)


def plot_ensemble(
    ax: Axes, levels: np.ndarray, *, legend: bool = True, title: str | None = None
) -> None:
    """Plot an ensemble: ``levels`` is ``(R, T+1, 2N)``; mean line and 5-95% band per buffer."""
    r, t1, nb = levels.shape
    t = np.arange(t1)
    n = nb // 2
    cols = pp_colours(n)
    mean = levels.mean(axis=0)
    lo, hi = np.quantile(levels, BAND, axis=0) if r > 1 else (mean, mean)
    for i in range(n):
        for b, ls, name in ((0, "-", "input"), (1, "--", "output")):
            k = 2 * i + b
            ax.fill_between(t, lo[:, k], hi[:, k], color=cols[i], alpha=0.12, lw=0)
            ax.plot(t, mean[:, k], color=cols[i], lw=1.2, ls=ls, label=f"PP{i + 1} {name}")
    _dress(
        ax,
        title or f"ensemble mean and {int(BAND[0] * 100)}-{int(BAND[1] * 100)}% band, R = {r}",
        legend,
        n,
    )


def _dress(ax: Axes, title: str, legend: bool, n: int) -> None:
    ax.set_xlabel("time (control steps)")
    ax.set_ylabel("stock level (units of material)")
    ax.set_title(title, fontsize=10)
    ax.grid(True, alpha=0.3)
    if legend and n <= 12:
        ax.legend(fontsize=7, ncol=2 if n > 3 else 1, loc="upper right", framealpha=0.8)


def figure_levels(levels: np.ndarray, *, replicate: int = 0, title: str = "") -> Figure:
    """Two panels: replicate ``replicate`` of ``levels`` ``(R, T+1, 2N)``, and the ensemble."""
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.8), sharey=True, layout="constrained")
    plot_realization(axes[0], levels[replicate], legend=False, title=f"replicate {replicate}")
    plot_ensemble(axes[1], levels)
    if title:
        fig.suptitle(title)
    return fig
