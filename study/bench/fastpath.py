"""The fast path in ``make bench``: iterations and solve time per backend, before and after.

"Before" is another revision of the code (default ``HEAD^``), checked out into a temporary git
worktree; "after" is this checkout. Every case runs in a fresh child process of each revision
in turn (before, after, before, ...), so both see the same machine, and a case's child is
limited in CPU time like a study's run. Cases:

* ``euler``: every backend on the seed task at N = 10 and N = 40 and on every shipped scenario
  at its own N (Euler, seed friction, the backend's default schedule);
* ``warm``: the seed task (Ipopt, Euler, N = 10) solved twice in one process: the second
  ``study.solve`` call's wall time, and the solve alone on the built problem
  (:func:`study.planning.schedules.run`, compiled functions cached);
* ``faithful``: the faithful plan (collocation with its Euler start and refinement, Ipopt) of
  the seed task with both friction models and of every shipped scenario with seed friction.

A row's ``valid`` is the validator's verdict on the returned point, never a solver's flag.
``python -m study.bench.fastpath --case KIND:ARGS`` runs one case here and prints its row
(the children call that).
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
BACKENDS = ("ipopt", "fatrop", "sqp", "snopt")
SEED_KNOTS = (10, 40)
LIMIT = 60.0  # CPU s per Euler case
FAITHFUL_LIMIT = 150.0  # CPU s per faithful-plan case
WARM_REPEATS = 5


def _scenarios() -> list[str]:
    from problems.scenario import shipped_names

    return shipped_names()


def cases(backends: tuple[str, ...] = BACKENDS) -> list[str]:
    """The case strings of the module docstring, in the order they run."""
    out = [f"warm:{WARM_REPEATS}"]
    for backend in backends:
        out += [f"euler:{backend}:seed:{n}" for n in SEED_KNOTS]
        out += [f"euler:{backend}:{s}:0" for s in _scenarios() if s != "seed"]
    out += ["faithful:seed:seed", "faithful:seed:complementarity"]
    out += [f"faithful:{s}:seed" for s in _scenarios() if s != "seed"]
    return out


def _layout_has_planning() -> bool:
    """Whether the checkout on ``sys.path`` has ``study/planning/`` (an older layout kept its
    modules flat in ``study/``). Decided from its files: an import attempt could be answered by
    another checkout's editable install."""
    import study

    return (Path(study.__file__).parent / "planning").is_dir()


def _solve():
    """``study.solve`` of the checkout on ``sys.path``."""
    if _layout_has_planning():
        from study.planning.api import solve
    else:
        from study.api import solve
    return solve


def _run():
    """The schedule runner of the checkout on ``sys.path``."""
    if _layout_has_planning():
        from study.planning.schedules import run
    else:
        from study.schedules import run
    return run


def run_case(case: str) -> dict:
    """One case in this process (its row), with the code of the checkout on ``sys.path``."""
    solve = _solve()

    kind, *args = case.split(":")
    if kind == "warm":
        run = _run()
        repeats = int(args[0])
        whole, alone, iters, ok = [], [], [], []
        solve("seed", solver="ipopt", with_fidelity=True)  # builds and caches what it can
        for _ in range(repeats):
            t0 = time.perf_counter()
            rec = solve("seed", solver="ipopt", with_fidelity=True)
            whole.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            res = run(rec.mpcc, "ipopt", rec.schedule)
            alone.append(time.perf_counter() - t0)
            iters.append(res.iterations)
            ok.append(rec.success)
        return {
            "case": case,
            "whole_s": statistics.median(whole),
            "solve_s": statistics.median(alone),
            "iterations": statistics.median(iters),
            "valid": all(ok),
        }
    if kind == "euler":
        backend, scenario, knots = args[0], args[1], int(args[2]) or None
        rec = solve(scenario, solver=backend, knots=knots, with_fidelity=False, time_limit=LIMIT)
    elif kind == "faithful":
        scenario, friction = args
        rec = solve(scenario, solver="ipopt", transcription="collocation", friction=friction, time_limit=FAITHFUL_LIMIT)
    else:
        raise ValueError(f"case {case!r}: kind is warm, euler or faithful")
    return {
        "case": case,
        "iterations": rec.iterations,
        "solve_s": rec.solve_time,
        "wall_s": rec.wall_time,
        "cpu_s": rec.cpu_time,
        "valid": bool(rec.success),
        "faithful": rec.faithful,
        "status": rec.status,
    }


def _child(tree: Path, case: str, limit: float) -> dict:
    """The case's row from a child process whose project imports come from ``tree``; the case
    itself is this file's :func:`run_case` (the other revision need not have this module)."""
    code = (
        "import importlib.util, json, sys\n"
        f"sys.path.insert(0, {str(tree)!r})\n"
        f"spec = importlib.util.spec_from_file_location('fastpath_case', {str(Path(__file__).resolve())!r})\n"
        "mod = importlib.util.module_from_spec(spec)\n"
        "spec.loader.exec_module(mod)\n"
        "import os\n"
        "for var in ('OMP_NUM_THREADS', 'OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS'):\n"
        "    os.environ[var] = '1'\n"
        f"print('ROW ' + json.dumps(mod.run_case({case!r})))\n"
    )
    try:
        out = subprocess.run(
            [sys.executable, "-c", code], cwd=tree, capture_output=True, text=True, timeout=3 * limit + 120
        )
    except subprocess.TimeoutExpired:
        return {"case": case, "error": "timeout"}
    rows = [line[4:] for line in out.stdout.splitlines() if line.startswith("ROW ")]
    if out.returncode or not rows:
        tail = (out.stderr.strip().splitlines() or ["no output"])[-1]
        return {"case": case, "error": tail[:200]}
    return json.loads(rows[-1])


def compare(before: str = "HEAD^", backends: tuple[str, ...] = BACKENDS) -> list[dict]:
    """Every case at revision ``before`` (a worktree) and in this checkout, interleaved."""
    rows = []
    with tempfile.TemporaryDirectory(prefix="fastpath-") as tmp:
        tree = Path(tmp) / "before"
        subprocess.run(
            ["git", "worktree", "add", "--detach", str(tree), before], cwd=ROOT, check=True, capture_output=True
        )
        try:
            revision = subprocess.run(
                ["git", "rev-parse", "--short", before], cwd=ROOT, check=True, capture_output=True, text=True
            ).stdout.strip()
            for case in cases(backends):
                limit = FAITHFUL_LIMIT if case.startswith("faithful") else LIMIT
                rows.append({"revision": f"before ({revision})"} | _child(tree, case, limit))
                rows.append({"revision": "after"} | _child(ROOT, case, limit))
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(tree)], cwd=ROOT, capture_output=True)
    return rows


def _cell(row: dict, key: str) -> str:
    if "error" in row:
        return row["error"]
    v = row.get(key)
    if isinstance(v, float):
        return f"{v:.3g}"
    return "" if v is None else str(v)


def section(before: str = "HEAD^", backends: tuple[str, ...] = BACKENDS) -> list[str]:
    rows = compare(before, backends)
    keys = ("iterations", "solve_s", "wall_s", "whole_s", "valid", "faithful")
    lines = [
        "## Fast path: before and after",
        "",
        f"Each case in a fresh child process of each revision in turn (`python -m study.bench --only fastpath`; "
        f"Euler cases {LIMIT:.0f} CPU s, faithful plans {FAITHFUL_LIMIT:.0f} CPU s; `warm`: the seed task "
        "solved again in a warm process, `whole_s` the whole `study.solve` call, `solve_s` the schedule alone on "
        "the built problem; times in s, valid by the validator).",
        "",
        "| case | revision | " + " | ".join(keys) + " |",
        "|---|---|" + "---|" * len(keys),
    ]
    lines += [f"| {r['case']} | {r['revision']} | " + " | ".join(_cell(r, k) for k in keys) + " |" for r in rows]
    return lines + [""]


def main(argv: list[str] | None = None) -> int:
    import argparse

    parser = argparse.ArgumentParser(prog="python -m study.bench.fastpath", description=__doc__.splitlines()[0])
    parser.add_argument("--case", help="run one case in this process and print its row")
    parser.add_argument("--before", default="HEAD^", help="the revision to compare with (default HEAD^)")
    parser.add_argument("--backends", default=",".join(BACKENDS), help="comma-separated backends of the Euler cases")
    args = parser.parse_args(argv)
    if args.case:
        print("ROW " + json.dumps(run_case(args.case)))
        return 0
    print("\n".join(section(args.before, tuple(args.backends.split(",")))))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
