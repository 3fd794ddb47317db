"""What a study writes: its tables as CSV, one figure as PNG and ``report.md``, each atomically."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import pandas as pd

__all__ = ["write_outputs"]


def write_outputs(
    out: Path, tables: Mapping[str, pd.DataFrame], figure_name: str, fig, report: str
) -> list[Path]:
    """Write ``out/<name>`` for each of ``tables`` (CSV without the index), ``fig`` (a
    matplotlib Figure, closed afterwards) to ``out/figure_name`` (PNG, 200 dpi) and
    ``report`` to ``out/report.md``; returns the paths in that order."""
    import matplotlib.pyplot as plt

    from swarmsim import io as sio

    out = Path(out)
    paths = [sio.write_text(t.to_csv(index=False), out / name) for name, t in tables.items()]
    try:
        with sio.atomic_path(out / figure_name, ".png.tmp") as tmp:
            fig.savefig(tmp, dpi=200, format="png")
    finally:
        plt.close(fig)
    return [*paths, out / figure_name, sio.write_text(report, out / "report.md")]
