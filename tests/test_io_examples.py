"""The documentation's example commands never overwrite each other's results.

A user who runs the README's commands one after the other (and those of docs/*.md) must end
with every result they produce: no two examples may write the same results directory or the
same file. Each `swarmsim ...` command of a shell block is parsed with swarmsim's own parser
and its outputs worked out as the command does (its --out, or the default it falls back to).
"""

from __future__ import annotations

import os
import re
import shlex
from pathlib import Path

import pytest

from swarmsim.cli.main import build_parser

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
#: Shell blocks: the examples a reader copies.
SHELL = re.compile(r"```(?:bash|sh|shell|console)\n(.*?)```", re.S)


def example_commands(path: Path) -> list[tuple[str, list[str]]]:
    """``(where, argv)`` of every swarmsim command in the shell blocks of ``path``."""
    text = path.read_text(encoding="utf-8")
    found = []
    for block in SHELL.finditer(text):
        number = text.count("\n", 0, block.start(1))  # of the line before the block's first
        pending, start = "", 0
        for line in block.group(1).splitlines():
            number += 1
            if not pending:
                start = number
            if line.endswith("\\"):  # continued on the next line
                pending += line[:-1] + " "
                continue
            line, pending = pending + line, ""
            line = re.sub(r"\s#.*$", "", line)  # a trailing comment
            line = re.sub(r"\s*\[[^\]]*\]", "", line)  # [--optional K]: a synopsis's
            for part in re.split(r"&&|\|\||;|\|", line):
                words = shlex.split(part)
                if words[:1] == ["swarmsim"]:
                    found.append((f"{path.name}:{start}", words[1:]))
    return found


def outputs(argv: list[str]) -> tuple[list[str], list[str]]:
    """The results directories and the files the command ``swarmsim argv`` writes."""
    args = build_parser().parse_args(argv)
    dirs, files = [], []
    if args.command == "run":
        from swarmsim.cli.common import load

        scenario = args.scenario
        if (ROOT / scenario).is_file():
            scenario = str(ROOT / scenario)
        dirs.append(str(args.out or Path("results") / load(scenario).name))
        if args.rerun:
            files.append(str(args.rerun))
    elif args.command == "compare":
        from swarmsim.cli.common import default_out, load

        dirs.append(str(default_out(args.out, "compare", load(args.scenario).name)))
    elif args.command in ("paper", "sweep"):
        dirs.append(str(args.out))
    elif args.command == "plot":
        files.append(str(args.out or args.dir / "levels.png"))
    elif args.command == "rerun":
        files.append(str(args.out or args.dir / "recording.rrd"))
    elif args.command == "bench" and args.json:
        files.append(str(args.json))
    return [os.path.normpath(d) for d in dirs], [os.path.normpath(f) for f in files]


def all_examples() -> list[tuple[str, list[str]]]:
    return [c for doc in DOCS for c in example_commands(doc)]


def collisions(examples) -> list[str]:
    """Every output two examples share, as "A and B both write X"."""
    seen: dict[str, str] = {}
    found = []
    for where, argv in examples:
        dirs, files = outputs(argv)
        for target in (*dirs, *files):
            if target in seen and seen[target] != where:
                found.append(f"{seen[target]} and {where} both write {target}")
            seen.setdefault(target, where)
    return found


def test_the_examples_are_found_and_parsed():
    examples = all_examples()
    readme = [argv[0] for where, argv in examples if where.startswith("README.md")]
    assert {"run", "plot", "paper"} <= set(readme)
    assert len(examples) >= 5


def test_no_two_examples_write_the_same_results():
    assert collisions(all_examples()) == []


@pytest.mark.parametrize(
    "lines, clash",
    [
        (["run paper/case-2-3 --out results/x", "run paper/case-2-3 --out results/x/"], True),
        (["run paper/case-2-3 --out results/case-2-3", "run paper/case-2-3 --model vehicle"], True),
        (["run paper/case-1 --rerun a.rrd --out r1", "rerun r1 --out a.rrd"], True),
        (["plot results/a", "plot results/b"], False),  # each into its own directory
        (["plot results/a --out f.png", "plot results/b --out f.png"], True),
        (["run paper/case-1", "run paper/case-2-3"], False),  # results/case-1, results/case-2-3
        (["paper", "compare paper/case-2-3"], False),  # results/paper, results/compare-case-2-3
        (["run paper/case-2-3", "compare paper/case-2-3"], False),  # results/case-2-3, ...
    ],
)
def test_the_check_finds_a_clash_and_only_a_clash(lines, clash):
    examples = [(f"ex:{i}", shlex.split(line)) for i, line in enumerate(lines)]
    assert bool(collisions(examples)) is clash


def test_commands_are_read_from_shell_blocks_with_chains_and_continuations(tmp_path):
    doc = tmp_path / "x.md"
    doc.write_text(
        "text `swarmsim run not-an-example`\n"
        "```bash\n"
        "pip install -e . && swarmsim run paper/case-1 --out a  # first\n"
        "swarmsim run paper/case-1 \\\n"
        "    --out b --rerun b.rrd\n"
        "swarmsim rerun a --out a.rrd [--replicate K]\n"
        "```\n"
        "```python\nswarmsim run ignored\n```\n"
    )
    assert example_commands(doc) == [
        ("x.md:3", ["run", "paper/case-1", "--out", "a"]),
        ("x.md:4", ["run", "paper/case-1", "--out", "b", "--rerun", "b.rrd"]),
        ("x.md:6", ["rerun", "a", "--out", "a.rrd"]),
    ]
