"""The package layers: ``problems`` <- ``solvers`` <- ``study``, and no import cycle.

Every import of every module of the three packages is read with ``ast``, those inside
functions too (only ``if TYPE_CHECKING:`` blocks are left out); the graph they form must be
acyclic, and no import may point against the layers. A lazy import of an optional dependency
(Drake) is no edge: only the project's own modules are. Each package is also imported alone
in a fresh interpreter, to see what it really loads.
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
# study's own layers, lowest first: a module imports only from its own layer or those before it
STUDY_LAYERS = (
    "study.io",
    "study.verdict",
    "study.planning",
    "study.execution",
    "study.campaign",
    "study.report",
    "study.bench",
    "study.cli",
)


def study_layer(name: str) -> int | None:
    """The index in STUDY_LAYERS of a study module (None: the package itself and ``__main__``)."""
    for i, prefix in enumerate(STUDY_LAYERS):
        if name == prefix or name.startswith(prefix + "."):
            return i
    return None


def modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path
    return out


def _import_nodes(tree: ast.AST):
    """Every ``import`` and ``from ... import`` below ``tree``, at any depth (in functions,
    ``try`` blocks, classes), except inside ``if TYPE_CHECKING:``."""
    for node in ast.iter_child_nodes(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            yield from (n for branch in node.orelse for n in _import_nodes(ast.Module(body=[branch], type_ignores=[])))
            continue
        if isinstance(node, ast.Import | ast.ImportFrom):
            yield node
        yield from _import_nodes(node)


def imports(name: str, path: Path, known: set[str]) -> set[str]:
    """Project modules that ``name`` imports anywhere (module level or inside functions)."""
    return imports_in(ast.parse(path.read_text()), name, path.name == "__init__.py", known)


def imports_in(tree: ast.AST, name: str, is_package: bool, known: set[str]) -> set[str]:
    """Project modules imported anywhere in ``tree``, the source of module ``name``."""
    package = name if is_package else name.rpartition(".")[0]
    found = set()
    for node in _import_nodes(tree):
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


def test_a_planted_cycle_of_function_level_imports_is_found():
    """Two modules that import each other only inside functions form a cycle for this test."""
    known = set(modules())
    a = ast.parse("def f():\n    from study.verdict.replay import replay\n    return replay\n")
    b = ast.parse("import numpy\n\ndef g():\n    import study.verdict.validate as v\n    return v\n")
    planted = graph() | {
        "study.verdict.validate": graph()["study.verdict.validate"]
        | imports_in(a, "study.verdict.validate", False, known),
        "study.verdict.replay": graph()["study.verdict.replay"] | imports_in(b, "study.verdict.replay", False, known),
    }
    assert (
        "study.verdict.replay" in planted["study.verdict.validate"]
        and "study.verdict.validate" in planted["study.verdict.replay"]
    )
    with pytest.raises(graphlib.CycleError):
        graphlib.TopologicalSorter(planted).prepare()


def test_imports_follow_the_layers():
    wrong = [
        f"{m} imports {d}"
        for m, deps in graph().items()
        for d in deps
        if LAYER[d.split(".")[0]] > LAYER[m.split(".")[0]]
    ]
    assert not wrong


def test_study_imports_follow_its_layers():
    layers = list(STUDY_LAYERS)
    assert all(study_layer(m) is not None for m in graph() if m.startswith("study.") and m != "study.__main__"), [
        m for m in graph() if m.startswith("study.") and study_layer(m) is None
    ]
    wrong = [
        f"{m} ({layers[study_layer(m)]}) imports {d} ({layers[study_layer(d)]})"
        for m, deps in graph().items()
        if study_layer(m) is not None
        for d in deps
        if study_layer(d) is not None and study_layer(d) > study_layer(m)
    ]
    assert not wrong


@pytest.mark.parametrize(
    "module, must_not_load",
    [
        ("problems", ("solvers", "study")),
        ("solvers", ("study",)),
        ("study.campaign.outputs", ("solvers", "study.planning.api")),
        ("study.io", ("problems", "solvers", "casadi")),
        ("study.verdict.failures", ("problems", "solvers", "casadi")),
    ],
)
def test_a_module_imported_alone_loads_only_its_layers(module, must_not_load):
    code = f"import sys, {module}; print('\\n'.join(sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True).stdout
    loaded = set(out.split())
    bad = sorted(m for m in loaded if any(m == p or m.startswith(p + ".") for p in must_not_load))
    assert not bad, f"importing {module} loads {bad}"
