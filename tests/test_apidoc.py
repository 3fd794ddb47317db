"""The API reference: numpydoc docstrings on the flat API, and docs/api.md generated from them."""

from __future__ import annotations

import inspect
import subprocess
import sys
from pathlib import Path

import pytest

import swarmsim
from swarmsim._apidoc import MEMBERS, render, section_names

ROOT = Path(__file__).resolve().parents[1]
FUNCTIONS = ["load_scenario", "simulate", "design", "check", "compare"]


def test_docs_api_md_is_what_the_generator_prints():
    """Fails until `python -m swarmsim._apidoc > docs/api.md` is run after a docstring edit."""
    printed = subprocess.run(
        [sys.executable, "-m", "swarmsim._apidoc"],
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
    ).stdout
    assert printed == render()
    on_disk = (ROOT / "docs" / "api.md").read_text()
    assert on_disk == printed, "docs/api.md is stale: python -m swarmsim._apidoc > docs/api.md"


def test_every_public_name_is_in_the_reference():
    text = render()
    for name in swarmsim.__all__:
        if name != "__version__":
            assert f"### `ss.{name}" in text, name
    for cls, members in MEMBERS.items():
        for member in members:
            assert f"#### `{cls}.{member}" in text, (cls, member)


@pytest.mark.parametrize("name", FUNCTIONS)
def test_functions_have_numpydoc_parameters_and_returns(name):
    func = getattr(swarmsim, name)
    doc = inspect.getdoc(func)
    assert section_names(doc)[:2] == ["Parameters", "Returns"], name
    params = doc.split("Parameters\n----------\n", 1)[1].split("\n\nReturns", 1)[0]
    documented = [line.split(" : ")[0] for line in params.splitlines() if line[:1].strip()]
    assert documented == list(inspect.signature(func).parameters), name
    assert set(FUNCTIONS) <= set(swarmsim.__all__)


@pytest.mark.parametrize(
    ("cls", "method"),
    [
        ("Scenario", "with_overrides"),
        ("Scenario", "vehicle_config"),
        *[
            (c, m)
            for c in ("AggregateResult", "VehicleResult")
            for m in ("to_pandas", "to_xarray", "plot", "summary")
        ],
    ],
)
def test_api_methods_have_numpydoc_returns_with_units(cls, method):
    doc = " ".join(inspect.getdoc(getattr(getattr(swarmsim, cls), method)).split())
    raw = inspect.getdoc(getattr(getattr(swarmsim, cls), method))
    assert "Returns" in section_names(raw) or doc.startswith("The content of"), (cls, method)
    assert any(u in doc for u in ("units of material", "seconds", "steps", "metres")), (cls, method)


def test_section_names_reads_numpydoc_headings():
    doc = """Summary.

    Parameters
    ----------
    x : int
        A number.

    Returns
    -------
    int
    """
    assert section_names(doc) == ["Parameters", "Returns"]
    assert section_names("Only a line.") == []
