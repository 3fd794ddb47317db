"""The Python snippets of README.md and docs/*.md run as written (like SimPy's documentation
tests): every fenced ```python block is run in a fresh interpreter, in an empty working
directory, with matplotlib's Agg backend.

A block that cannot run standalone (it needs a cluster, a file made elsewhere, or names from
the surrounding text) is preceded by the marker line ``<!-- snippet: skip (why) -->``; the
reason is required, and such blocks are kept few (a test counts them).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
BLOCK = re.compile(r"(?P<before>[^\n]*)\n```python\n(?P<code>.*?)```", re.S)
SKIP = re.compile(r"<!-- snippet: skip \((?P<why>[^)]+)\) -->")
#: At most this many blocks may be skipped, over all documents.
MAX_SKIPPED = 6


def snippets() -> list[tuple[str, str, str | None]]:
    """``(where, code, reason to skip or None)`` of every python block of the documents."""
    found = []
    for path in DOCS:
        text = path.read_text(encoding="utf-8")
        for m in BLOCK.finditer(text):
            line = text.count("\n", 0, m.start("code")) + 1
            skip = SKIP.search(m.group("before"))
            found.append((f"{path.name}:{line}", m.group("code"), skip and skip.group("why")))
    return found


SNIPPETS = snippets()


def test_the_documents_have_snippets_and_few_are_skipped():
    assert any(where.startswith("README.md") for where, _, _ in SNIPPETS)
    skipped = [where for where, _, why in SNIPPETS if why]
    assert len(skipped) <= MAX_SKIPPED, skipped


def test_the_skip_marker_is_read():
    text = "<!-- snippet: skip (needs a cluster) -->\n```python\nraise SystemExit(1)\n```\n"
    m = BLOCK.search("\n" + text)
    assert SKIP.search(m.group("before")).group("why") == "needs a cluster"
    assert SKIP.search("<!-- snippet: skip -->") is None  # a reason is required


@pytest.mark.parametrize(("where", "code", "why"), SNIPPETS, ids=[s[0] for s in SNIPPETS])
def test_snippet_runs(where, code, why, tmp_path):
    if why:
        pytest.skip(f"{where}: {why}")
    env = {**os.environ, "MPLBACKEND": "Agg"}
    done = subprocess.run(
        [sys.executable, "-c", code],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, f"{where} failed:\n{done.stderr[-3000:]}"
