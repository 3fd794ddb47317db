"""Packaging: one version, the analysis layer installed as swarmsim.analysis, the licence shipped."""

from __future__ import annotations

import importlib.metadata
import re
import subprocess
import sys
from pathlib import Path

import swarmsim

ROOT = Path(__file__).resolve().parents[1]


def test_version_is_written_once_and_read_everywhere() -> None:
    assert importlib.metadata.version("swarmsim") == swarmsim.__version__
    pyproject = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    assert not re.search(r'^version\s*=\s*"', pyproject, re.M), "pyproject.toml repeats the version"
    cff = (ROOT / "CITATION.cff").read_text(encoding="utf-8")
    assert re.search(rf'^version:\s*"{re.escape(swarmsim.__version__)}"', cff, re.M)


def test_analysis_is_a_subpackage_not_a_top_level_package(tmp_path: Path) -> None:
    # Run outside the repository, so that its analysis/ folder is not on sys.path.
    code = (
        "import importlib.util, swarmsim.analysis.checks;"
        "print(importlib.util.find_spec('analysis') is None)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "True"


def test_licence_matches_the_metadata() -> None:
    assert "MIT License" in (ROOT / "LICENSE").read_text(encoding="utf-8")
    assert importlib.metadata.metadata("swarmsim")["License-Expression"] == "MIT"
