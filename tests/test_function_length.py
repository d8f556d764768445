"""No function of the packages is longer than ``MAX_LINES`` (an ``ast`` scan; nested functions
count in the function that holds them)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MAX_LINES = 100


def _lengths() -> dict[str, int]:
    out = {}
    for pkg in ("problems", "solvers", "study"):
        for path in sorted((ROOT / pkg).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                    out[f"{path.relative_to(ROOT).as_posix()}:{node.name}"] = node.end_lineno - node.lineno + 1
    return out


def test_the_scan_sees_the_packages_functions():
    lengths = _lengths()
    assert "solvers/sqp/method.py:sqp" in lengths and "study/planning/api.py:solve" in lengths


def test_no_function_is_longer_than_the_limit():
    long = {name: n for name, n in _lengths().items() if n > MAX_LINES}
    assert not long, f"functions over {MAX_LINES} lines: {long}"
