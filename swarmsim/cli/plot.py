"""``swarmsim plot``: stock levels of a results directory, in the style of the paper's Figs. 9-11."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pandas as pd

from swarmsim.errors import SwarmsimError
from swarmsim.io import atomic_path

__all__ = ["COLUMNS", "levels_from_frame", "register", "run"]

#: The columns of ``trajectories.parquet`` that the figure needs.
COLUMNS = ("replicate", "step", "pp", "buffer", "level")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plot", description=__doc__)
    p.add_argument(
        "dir", type=Path, metavar="DIR", help="a results directory of `swarmsim run` or `swarmsim sweep`"
    )
    p.add_argument("--out", type=Path, help="PNG file (default DIR/levels.png)")
    p.add_argument(
        "--replicate", type=int, default=0, help="the realization shown on the left (default 0)"
    )
    p.set_defaults(func=run)


def levels_from_frame(frame: pd.DataFrame) -> np.ndarray:
    """The tidy ``trajectories`` frame as an ``(R, T+1, 2N)`` array."""
    reps = np.sort(frame["replicate"].unique())
    steps = int(frame["step"].max()) + 1
    n = int(frame["pp"].max())
    arr = np.full((len(reps), steps, 2 * n), np.nan)
    r = np.searchsorted(reps, frame["replicate"].to_numpy())
    col = 2 * (frame["pp"].to_numpy() - 1) + (frame["buffer"].astype(str).to_numpy() == "output")
    arr[r, frame["step"].to_numpy(), col] = frame["level"].to_numpy()
    return arr


def _summary_object(summary: Path) -> dict:
    """The run's ``summary.json``; a SwarmsimError when the file is not the JSON object
    `swarmsim run` writes (truncated, binary, a list, ...)."""
    try:
        s = json.loads(summary.read_bytes().decode("utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise SwarmsimError(
            f"{summary}: not a summary written by `swarmsim run` (UTF-8 JSON): {exc}"
        ) from None
    design = s.get("design", {}) if isinstance(s, dict) else None
    if not isinstance(design, dict):
        what = type(s if design is None else design).__name__
        raise SwarmsimError(
            f"{summary}: not a summary written by `swarmsim run` (a JSON object with a "
            f"'design' object; found a {what})"
        )
    return s


def _title_and_disturbances(directory: Path) -> tuple[str, tuple]:
    """The figure's title (scenario, model, the design in words) from ``summary.json`` and the
    disturbances to mark from ``scenario.toml``; what a directory lacks is left out."""
    from swarmsim.plotting import run_title  # result.plot() titles its figure the same way
    from swarmsim.scenario import load_scenario

    title, disturbances = "", ()
    summary = directory / "summary.json"
    if summary.is_file():
        title = run_title(_summary_object(summary))
    scenario = directory / "scenario.toml"
    if scenario.is_file():
        disturbances = load_scenario(scenario).disturbances
    return title, disturbances


def run(args: argparse.Namespace) -> int:
    from swarmsim.plotting import DPI, figure_levels

    if args.out is not None:  # never one of the results' files (a run's, a sweep's, ...)
        from swarmsim.results_dir import check_file_target

        check_file_target(args.out, "--out")
    if (args.dir / "manifest.json").is_file():  # a sweep's directory: its map
        return _plot_sweep(args)

    path = args.dir / "trajectories.parquet"
    if not path.is_file():
        raise SwarmsimError(
            f"{path}: not found; DIR must be a results directory written by `swarmsim run`"
        )
    try:
        frame = pd.read_parquet(path, columns=list(COLUMNS))
        levels = levels_from_frame(frame)
    except (OSError, ValueError, KeyError, IndexError) as exc:  # pyarrow's errors are ValueErrors
        raise SwarmsimError(
            f"{path}: not a trajectories file written by `swarmsim run` (columns "
            f"{', '.join(COLUMNS)}): {exc}"
        ) from exc
    if not 0 <= args.replicate < levels.shape[0]:
        raise SwarmsimError(
            f"--replicate = {args.replicate}: {path} has replicates 0..{levels.shape[0] - 1}"
        )
    title, disturbances = _title_and_disturbances(args.dir)
    fig = figure_levels(levels, replicate=args.replicate, title=title, disturbances=disturbances)
    out = args.out or args.dir / "levels.png"
    with atomic_path(out, ".png.tmp") as tmp:
        fig.savefig(tmp, dpi=DPI, format="png")
    print(out)
    return 0


def _plot_sweep(args: argparse.Namespace) -> int:
    from swarmsim.sweep.result import plot_directory

    try:
        png = plot_directory(args.dir, args.out)
    except (OSError, ValueError, KeyError) as exc:
        raise SwarmsimError(f"{args.dir}: cannot draw this sweep ({exc})") from None
    print(f"wrote {png}")
    return 0
