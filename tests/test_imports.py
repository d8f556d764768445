"""The package layers: ``problems`` <- ``solvers`` <- ``study``, and no import cycle.

The module-level imports of every module of the three packages are read with ``ast`` (imports
inside functions, which run late, and ``if TYPE_CHECKING:`` blocks are left out); the graph
they form must be acyclic, and no import may point against the layers. Each package is also
imported alone in a fresh interpreter, to see what it really loads.
"""

from __future__ import annotations

import ast
import graphlib
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("problems", "solvers", "study")
LAYER = {"problems": 0, "solvers": 1, "study": 2}


def modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path
    return out


def _top_level(tree: ast.Module):
    for node in tree.body:
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            continue
        if isinstance(node, ast.Try):
            yield from node.body
            for h in node.handlers:
                yield from h.body
            continue
        yield node


def imports(name: str, path: Path, known: set[str]) -> set[str]:
    """Project modules that ``name`` imports at module level."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in _top_level(ast.parse(path.read_text())):
        targets = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
        for t in targets:
            while t and t not in known:
                t = t.rpartition(".")[0]
            if t and t != name and not name.startswith(t + "."):  # a module's own parent package is no edge
                found.add(t)
    return found


def graph() -> dict[str, set[str]]:
    mods = modules()
    return {name: imports(name, path, set(mods)) for name, path in mods.items()}


def test_no_import_cycle():
    graphlib.TopologicalSorter(graph()).prepare()  # raises CycleError naming the cycle


def test_imports_follow_the_layers():
    wrong = [
        f"{m} imports {d}"
        for m, deps in graph().items()
        for d in deps
        if LAYER[d.split(".")[0]] > LAYER[m.split(".")[0]]
    ]
    assert not wrong


@pytest.mark.parametrize(
    "module, must_not_load",
    [
        ("problems", ("solvers", "study")),
        ("solvers", ("study",)),
        ("study.outputs", ("solvers", "study.api")),
        ("study.io", ("problems", "solvers", "casadi")),
        ("study.failures", ("problems", "solvers", "casadi")),
    ],
)
def test_a_module_imported_alone_loads_only_its_layers(module, must_not_load):
    code = f"import sys, {module}; print('\\n'.join(sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True).stdout
    loaded = set(out.split())
    bad = sorted(m for m in loaded if any(m == p or m.startswith(p + ".") for p in must_not_load))
    assert not bad, f"importing {module} loads {bad}"
