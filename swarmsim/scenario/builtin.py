"""Built-in scenarios: the TOML files shipped with swarmsim, addressed by name.

The repository folder ``scenarios/`` is installed as the package ``swarmsim._scenarios``.
A built-in scenario is named by its path below that folder without the ``.toml`` suffix,
e.g. ``paper/case-2-3`` or ``examples/star-fork-join``. In an editable install where the
package is not mapped, the repository's ``scenarios/`` folder next to ``swarmsim/`` is used.
"""

from __future__ import annotations

import importlib.resources
import importlib.util
import stat
from pathlib import Path

from swarmsim.errors import ScenarioError

__all__ = ["builtin_names", "builtin_root", "resolve_scenario"]

_PACKAGE = "swarmsim._scenarios"
_SUFFIX = ".toml"
#: Folder of the shipped example sweep files (``swarmsim sweep``): not scenarios.
SWEEPS_FOLDER = "sweeps"


def _repo_folder() -> Path:
    # swarmsim/scenario/builtin.py -> repository root -> scenarios/
    return Path(__file__).resolve().parents[2] / "scenarios"


def builtin_root() -> Path | None:
    """The folder that holds the built-in scenario files, or None when there is none."""
    try:
        root = importlib.resources.files(_PACKAGE)
    except ModuleNotFoundError:
        root = None
    if root is not None:
        # A regular package gives a pathlib.Path. The folder has no __init__.py, so it is
        # usually a namespace package, for which Python 3.11 gives a MultiplexedPath; its
        # ``_paths`` (private) and the spec's search locations (public) are real folders.
        # Zip imports are not supported (none is shipped).
        candidates: list[object] = [root, *getattr(root, "_paths", ())]
        spec = importlib.util.find_spec(_PACKAGE)
        if spec is not None and spec.submodule_search_locations:
            candidates += [Path(p) for p in spec.submodule_search_locations]
        for candidate in candidates:
            if isinstance(candidate, Path) and candidate.is_dir():
                return candidate
    repo = _repo_folder()
    return repo if repo.is_dir() else None


def builtin_names() -> list[str]:
    """Sorted names of the built-in scenarios, e.g. ``["examples/custom-graph", ...]``."""
    root = builtin_root()
    if root is None:
        return []
    return sorted(
        p.relative_to(root).with_suffix("").as_posix()
        for p in root.rglob(f"*{_SUFFIX}")
        if p.relative_to(root).parts[0] != SWEEPS_FOLDER
    )


def _special_kind(path: Path) -> str | None:
    """What ``path`` is when it exists but is not a regular file (None otherwise)."""
    try:
        mode = path.stat().st_mode
    except (OSError, ValueError):
        return None
    kinds = (
        (stat.S_ISDIR, "a directory"),
        (stat.S_ISFIFO, "a FIFO (named pipe)"),
        (stat.S_ISSOCK, "a socket"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
    )
    return next((name for test, name in kinds if test(mode)), "not a regular file")


def resolve_scenario(name_or_path: str | Path) -> Path:
    """The scenario file meant by ``name_or_path``.

    An existing file wins; otherwise the argument is looked up as a built-in name (with
    or without the ``.toml`` suffix). Raises :class:`ScenarioError` naming what is allowed
    when it is neither.
    """
    path = Path(name_or_path).expanduser()
    if path.is_file():
        return path
    kind = _special_kind(path)
    if kind is not None:  # there, but not a file: reading it would fail or never end
        raise ScenarioError(
            str(name_or_path), "scenario", str(name_or_path), f"is {kind}; give a TOML file"
        )
    name = str(name_or_path).replace("\\", "/").strip("/")
    if name.endswith(_SUFFIX):
        name = name[: -len(_SUFFIX)]
    root = builtin_root()
    if root is not None and name in builtin_names():
        return root / f"{name}{_SUFFIX}"
    names = builtin_names()
    raise ScenarioError(
        str(name_or_path),
        "scenario",
        str(name_or_path),
        "no such file, and not a built-in scenario; built-in names are: "
        + (", ".join(names) if names else "(none installed)"),
    )
