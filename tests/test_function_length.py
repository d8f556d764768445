"""No function of the packages is longer than ``MAX_LINES`` (an ``ast`` scan; nested functions
count in the function that holds them). ``LONGER`` lists the functions still over it, each with
its length today: the scan fails when one of them grows or another one crosses the limit, and
when a listed one is shortened below the limit without being taken off the list."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MAX_LINES = 100
LONGER = {"solvers/sqp/method.py:sqp": 269}  # the SQP's iteration, to be split into its steps


def _lengths() -> dict[str, int]:
    out = {}
    for pkg in ("problems", "solvers", "study"):
        for path in sorted((ROOT / pkg).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                    out[f"{path.relative_to(ROOT).as_posix()}:{node.name}"] = node.end_lineno - node.lineno + 1
    return out


def test_no_function_is_longer_than_the_limit():
    long = {name: n for name, n in _lengths().items() if n > MAX_LINES}
    grown = {name: n for name, n in long.items() if n > LONGER.get(name, MAX_LINES)}
    assert not grown, f"functions over {MAX_LINES} lines: {grown}"
    assert set(long) == set(LONGER), f"listed but now short enough, take off LONGER: {set(LONGER) - set(long)}"
