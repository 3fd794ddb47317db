"""Write the API reference ``docs/api.md`` from the docstrings of the flat API.

Run ``python -m swarmsim._apidoc > docs/api.md`` after changing a docstring of a public name;
``tests/test_apidoc.py`` fails while the file in the repository differs from what this
prints. The names are those of ``swarmsim.__all__`` (the table of lazy names in
``swarmsim/__init__.py``), in that order, each with the members listed in :data:`MEMBERS`.
Docstrings are numpydoc; their sections become Markdown headings and lists.
"""

from __future__ import annotations

import importlib
import inspect
import re
import sys
from collections.abc import Iterator

import swarmsim

__all__ = ["MEMBERS", "render", "section_names"]

#: The members of each public class that the reference documents (the rest are internals
#: other modules of swarmsim use, or plain dataclass fields named in the class docstring).
MEMBERS: dict[str, tuple[str, ...]] = {
    "Scenario": ("with_overrides", "vehicle_config", "run_parameters"),
    "AggregateResult": (
        "to_pandas",
        "to_xarray",
        "plot",
        "summary",
        "replicate_index",
        "mass_balance_error",
        "routes_frame",
    ),
    "VehicleResult": (
        "to_pandas",
        "to_xarray",
        "plot",
        "summary",
        "replicate_index",
        "ledger_error",
        "trips",
        "routes",
        "positions",
        "events",
    ),
    "Design": ("to_dict", "certificates"),
    "CheckReport": (
        "ok",
        "exit_status",
        "verdict",
        "certified_by",
        "violated",
        "to_pandas",
        "to_dict",
        "text",
    ),
    "CheckResult": ("holds", "violated", "applicable", "to_dict", "to_pandas"),
    "Comparison": ("predicts", "sentence", "to_dict", "figure"),
}

_HEADING = re.compile(r"^(\w[\w ]*)\n-{3,}$", re.MULTILINE)
_ROLE = re.compile(r":[a-z]+(?::[a-z]+)?:`~?([^`]+)`")
_LITERAL = re.compile(r"``([^`]+)``")


def _markdown_inline(text: str) -> str:
    """RST roles and literals as Markdown code spans."""
    text = _ROLE.sub(lambda m: f"`{m.group(1)}`", text)
    return _LITERAL.sub(lambda m: f"`{m.group(1)}`", text)


def section_names(doc: str) -> list[str]:
    """The numpydoc section headings of ``doc`` (``Parameters``, ``Returns``, ...)."""
    return _HEADING.findall(inspect.cleandoc(doc or ""))


def _sections(doc: str) -> Iterator[tuple[str | None, str]]:
    """``(heading or None, body)`` of a cleaned numpydoc docstring, in order."""
    doc = inspect.cleandoc(doc)
    parts = _HEADING.split(doc)
    yield None, parts[0].strip()
    for k in range(1, len(parts), 2):
        yield parts[k], parts[k + 1].strip("\n")


def _entries(body: str) -> str:
    """A numpydoc entry list (``name : type`` then an indented description) as a Markdown
    list; lines that are not entries are kept as text."""
    out: list[str] = []
    for line in body.splitlines():
        if line and not line[0].isspace():
            name, _, kind = line.partition(" : ")
            name = name.rstrip(":")
            out.append(f"- `{name}`" + (f" (*{kind.strip()}*)" if kind.strip() else "") + ":")
        elif line.strip():
            if out and out[-1]:
                out[-1] += " " + line.strip()  # the description joins its entry
            else:
                out.append("  " + line.strip())  # a further paragraph of the entry
        else:
            out.append("")
    return _markdown_inline("\n".join(out).strip())


def _doc(obj: object) -> str:
    """The docstring of ``obj`` as Markdown."""
    doc = inspect.getdoc(obj) or "(no docstring)"
    blocks: list[str] = []
    for heading, body in _sections(doc):
        if heading is None:
            if body:
                blocks.append(_markdown_inline(_doctest_as_code(body)))
        elif heading in ("Parameters", "Returns", "Raises", "Attributes", "Yields"):
            blocks.append(f"**{heading}**\n\n{_entries(body)}")
        else:
            blocks.append(f"**{heading}**\n\n{_markdown_inline(body)}")
    return "\n\n".join(blocks)


def _doctest_as_code(text: str) -> str:
    """``>>>`` blocks and ``::`` literal blocks as fenced code (not run by the docs test)."""
    lines, out, in_code = text.splitlines(), [], False
    for line in lines:
        code = line.startswith(">>>") or line.startswith("...") or line.startswith("    ")
        if code and not in_code:
            out.append("```text")
            in_code = True
        elif not code and in_code and line.strip():
            out.append("```")
            in_code = False
        out.append(line[4:] if line.startswith("    ") else line)
    if in_code:
        out.append("```")
    return "\n".join(out).replace("::\n```", ":\n```")


def _annotation(a: object) -> str:
    return a if isinstance(a, str) else inspect.formatannotation(a)


def _signature(name: str, obj: object) -> str:
    """``name(a: int = 1, *, b: str = 'x') -> T`` with the annotations as written."""
    try:
        sig = inspect.signature(obj)
    except (TypeError, ValueError):
        return name
    parts: list[str] = []
    keyword_only = False
    for p in sig.parameters.values():
        if p.name == "self":
            continue
        if p.kind is p.KEYWORD_ONLY and not keyword_only:
            parts.append("*")
            keyword_only = True
        text = {p.VAR_POSITIONAL: "*", p.VAR_KEYWORD: "**"}.get(p.kind, "") + p.name
        keyword_only |= p.kind is p.VAR_POSITIONAL
        if p.annotation is not p.empty:
            text += f": {_annotation(p.annotation)}"
        if p.default is not p.empty:
            text += f" = {p.default!r}"
        parts.append(text)
    ret = "" if sig.return_annotation is sig.empty else f" -> {_annotation(sig.return_annotation)}"
    one_line = f"{name}({', '.join(parts)}){ret}"
    if len(one_line) <= 90:
        return one_line
    return f"{name}(\n" + "".join(f"    {x},\n" for x in parts) + f"){ret}"


def _code(text: str) -> str:
    return f"```text\n{text}\n```"


def _where(name: str) -> object:
    return getattr(importlib.import_module(swarmsim._LAZY[name]), name)


def _member(cls: type, attr: str) -> str:
    raw = inspect.getattr_static(cls, attr)
    if isinstance(raw, property):
        head = f"#### `{cls.__name__}.{attr}` (property)"
        return f"{head}\n\n{_doc(raw.fget)}"
    func = getattr(cls, attr)
    return f"#### `{cls.__name__}.{attr}`\n\n{_code(_signature(attr, func))}\n\n{_doc(func)}"


def render() -> str:
    """The whole of ``docs/api.md``."""
    names = [n for n in swarmsim.__all__ if n != "__version__"]
    functions = [n for n in names if inspect.isfunction(_where(n))]
    errors = [n for n in names if isinstance(_where(n), type) and issubclass(_where(n), Exception)]
    classes = [n for n in names if n not in functions and n not in errors]
    lines = [
        "# API reference",
        "",
        "<!-- Generated from the docstrings by `python -m swarmsim._apidoc > docs/api.md`;",
        "     edit the docstrings, not this file (tests/test_apidoc.py checks it is current). -->",
        "",
        _markdown_inline(inspect.cleandoc(swarmsim.__doc__ or "").split("\n\n")[0]),
        "",
        "```python",
        "import swarmsim as ss",
        "```",
        "",
        "Every name below is an attribute of `swarmsim`, imported when first used. Units: stock",
        "levels and amounts in units of material, times in control steps, wall times in",
        "seconds, gains in 1 / units of material.",
        "",
        "## Functions",
        "",
    ]
    for n in functions:
        lines += [f"### `ss.{n}`", "", _code(_signature(n, _where(n))), "", _doc(_where(n)), ""]
    lines += ["## Types", ""]
    for n in classes:
        cls = _where(n)
        lines += [f"### `ss.{n}`", "", f"Defined in `{cls.__module__}`.", "", _doc(cls), ""]
        for attr in MEMBERS.get(n, ()):
            lines += [_member(cls, attr), ""]
    lines += ["## Errors", ""]
    for n in errors:
        cls = _where(n)
        bases = ", ".join(b.__name__ for b in cls.__bases__)
        lines += [f"### `ss.{n}({bases})`", "", _doc(cls), ""]
    return "\n".join(lines).rstrip() + "\n"


if __name__ == "__main__":
    sys.stdout.write(render())
