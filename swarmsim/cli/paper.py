"""``swarmsim paper``: the paper's Section V reproduced with ensembles (analysis.paper).

Writes fig9.png, fig10.png (a-c), fig11.png (a-c), table1.csv, claims.csv and report.md into
``--out`` (default ``results/paper``), all atomically; the directory is replaced only when every
file has been written.
"""

from __future__ import annotations

import argparse
import sys

from swarmsim.cli.common import check_output_directory, staged_directory
from swarmsim.errors import SwarmsimError

__all__ = ["register", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "paper",
        description=(
            "Run the seven cases of Table 1 with R replicates each (aggregate model) and write "
            "fig9.png, fig10.png, fig11.png, table1.csv (metrics as ensemble means with 95% CI), "
            "claims.csv and report.md (each claim of the paper and whether the ensembles support it)."
        ),
    )
    p.add_argument(
        "--replicates",
        "-R",
        type=int,
        default=1000,
        metavar="R",
        help="replicates per case (default 1000)",
    )
    p.add_argument(
        "--seed", type=int, default=None, help="root seed (default: each scenario file's seed)"
    )
    p.add_argument(
        "--out",
        default="results/paper",
        metavar="DIR",
        help="output directory (default results/paper)",
    )
    p.add_argument("--quiet", "-q", action="store_true", help="print nothing on success")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from swarmsim.analysis.paper import (  # only the CLI imports the analysis layer
        run_paper,
        write_paper,
    )

    if args.replicates < 2:
        raise SwarmsimError(
            f"--replicates = {args.replicates}: must be >= 2 (confidence intervals need two)"
        )

    check_output_directory(args.out)  # before the long computation, not after it

    def say(case: str) -> None:
        if not args.quiet:
            print(f"swarmsim paper: case {case} ({args.replicates} replicates)", file=sys.stderr)

    res = run_paper(args.replicates, args.seed, progress=say)
    with staged_directory(args.out) as stage:
        write_paper(res, stage)
    claims = res.claims.drop_duplicates("claim")
    counts = claims["overall"].value_counts().to_dict()
    print(f"wrote {args.out}/: fig9.png fig10.png fig11.png table1.csv claims.csv report.md")
    print("claims: " + ", ".join(f"{v} {k}" for k, v in counts.items()))
    return 0
