"""The simulator (swarmsim/) does not import the analysis layer (swarmsim.analysis, in analysis/).

Only the front ends, the flat API (swarmsim/api.py) and the command (swarmsim/cli/), may load
it, and only inside the functions that need it (swarmsim/__init__.py says so; imports under
``if TYPE_CHECKING:`` never run). Two checks: an AST scan of every file under swarmsim/ for
imports of swarmsim.analysis (a lazy import inside a function included), and importing every
module under swarmsim/ in a fresh interpreter.
"""

from __future__ import annotations

import ast
import subprocess
import sys
import textwrap
from pathlib import Path

import swarmsim

ROOT = Path(swarmsim.__file__).parent
#: The front ends: they may import the analysis layer inside functions, never at module level.
FRONT_ENDS = ("api.py", "cli/")


def _imported_names(node: ast.AST) -> list[str]:
    """Module names an import statement or an ``importlib.import_module("...")`` call names."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
        return [node.module] + [f"{node.module}.{a.name}" for a in node.names]
    if (
        isinstance(node, ast.Call)
        and getattr(node.func, "attr", getattr(node.func, "id", None)) == "import_module"
        and node.args
        and isinstance(node.args[0], ast.Constant)
        and isinstance(node.args[0].value, str)
    ):
        return [node.args[0].value]
    return []


def _is_type_checking(test: ast.expr) -> bool:
    """Whether an ``if`` tests ``TYPE_CHECKING`` (or ``typing.TYPE_CHECKING``)."""
    return getattr(test, "id", getattr(test, "attr", None)) == "TYPE_CHECKING"


def analysis_imports(root: Path) -> list[tuple[str, int, str, bool]]:
    """Every import of swarmsim.analysis in the ``.py`` files under ``root``:
    ``(path relative to root, line, module, at import time)`` (at import time: not inside a
    function)."""
    found = []

    def visit(node: ast.AST, rel: str, in_function: bool) -> None:
        for name in _imported_names(node):
            if name == "swarmsim.analysis" or name.startswith("swarmsim.analysis."):
                found.append((rel, node.lineno, name, not in_function))
                break
        inner = in_function or isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda)
        children = list(ast.iter_child_nodes(node))
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            children = node.orelse  # the body runs for type checkers only
        for child in children:
            visit(child, rel, inner)

    for path in sorted(root.rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        visit(tree, path.relative_to(root).as_posix(), False)
    return found


def _is_front_end(rel: str) -> bool:
    return any(rel == f or (f.endswith("/") and rel.startswith(f)) for f in FRONT_ENDS)


def test_no_simulator_module_imports_the_analysis_layer():
    bad = [f for f in analysis_imports(ROOT) if not _is_front_end(f[0]) or f[3]]
    assert not bad, f"swarmsim/ modules importing swarmsim.analysis: {bad}"


def test_the_scan_finds_imports_where_they_are(tmp_path):
    """The scan is shown to fail where it should (each form of import) and not elsewhere."""
    (tmp_path / "cli").mkdir()
    (tmp_path / "sim.py").write_text(
        textwrap.dedent(
            """
            from typing import TYPE_CHECKING
            import swarmsim.metrics
            from swarmsim import analysis_free_name
            if TYPE_CHECKING:
                from swarmsim.analysis.compare import Comparison
            def f():
                from swarmsim.analysis.metrics import spread
            """
        )
    )
    (tmp_path / "top.py").write_text("from swarmsim.analysis import metrics\n")
    (tmp_path / "dyn.py").write_text(
        "import importlib\nm = importlib.import_module('swarmsim.analysis.stats')\n"
    )
    (tmp_path / "cli" / "cmd.py").write_text("def main():\n    import swarmsim.analysis.checks\n")
    found = analysis_imports(tmp_path)
    assert [(f[0], f[1], f[3]) for f in found] == [
        ("cli/cmd.py", 2, False),
        ("dyn.py", 2, True),
        ("sim.py", 8, False),
        ("top.py", 1, True),
    ]
    assert [f[0] for f in found if not _is_front_end(f[0]) or f[3]] == [
        "dyn.py",
        "sim.py",
        "top.py",
    ]


CHECK = """
import importlib, sys
from pathlib import Path
import swarmsim
root = Path(swarmsim.__file__).parent
names = []
for path in sorted(root.rglob("*.py")) if sys.argv[1] == "all" else ():
    parts = path.relative_to(root.parent).with_suffix("").parts
    if parts[-1] == "__main__":
        continue  # running it is the command
    names.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
names += sys.argv[2:]
for name in names:
    importlib.import_module(name)
print(len(names), sorted(m for m in sys.modules if m.startswith("swarmsim.analysis")))
"""


def _import(cwd: Path, which: str, *extra: str) -> str:
    """In a fresh interpreter (in ``cwd``, outside the repository, whose analysis/ folder is
    not the package), import ``which`` ("all": every module under swarmsim/; "none") and
    ``extra``; print how many and the swarmsim.analysis modules loaded."""
    done = subprocess.run(
        [sys.executable, "-c", CHECK, which, *extra],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=cwd,
    )
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


def test_importing_every_simulator_module_loads_no_analysis_module(tmp_path):
    count, _, loaded = _import(tmp_path, "all").partition(" ")
    assert int(count) > 50  # every module of swarmsim/, not an empty list
    assert loaded == "[]"
    # the same check sees the analysis layer once a module imports it
    assert "'swarmsim.analysis.metrics'" in _import(tmp_path, "none", "swarmsim.analysis.metrics")
