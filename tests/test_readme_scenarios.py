"""The README names every built-in scenario (a new scenario file must be listed there)."""

from __future__ import annotations

import re
from pathlib import Path

from swarmsim.scenario.builtin import builtin_names

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_lists_every_builtin_scenario() -> None:
    text = README.read_text(encoding="utf-8")
    named = set(re.findall(r"`([a-z0-9-]+/[a-z0-9-]+)`", text))
    missing = sorted(set(builtin_names()) - named)
    assert not missing, f"README.md does not list the built-in scenarios {missing}"
