"""SNOPT (sparse SQP, Gill, Murray & Saunders) through Drake's ``pydrake.solvers``: the seed's solver.

The NLP is posed as a ``MathematicalProgram`` whose cost and constraint evaluators call the
MPCC's compiled CasADi functions: values, and for Drake's AutoDiffXd inputs the chain rule
``d(out)/dz = (CasADi gradient or sparse Jacobian) @ dx/dz`` (no finite differences, no
re-derivation); the constraint declares the Jacobian's sparsity pattern to Drake.
Variable bounds are one bounding-box constraint. Options (SNOPT's names, with defaults):

=============================  ========  =====================================
``major_feasibility``          1e-8      "Major feasibility tolerance"
``major_optimality``           1e-6      "Major optimality tolerance"
``minor_feasibility``          1e-8      "Minor feasibility tolerance"
``major_iterations``           3000      "Major iterations limit" (also set by ``max_iter``)
``iterations``                 200000    "Iterations limit" (minor, total)
``max_cpu_time``              600 s     "Time limit" (see below)
=============================  ========  =====================================

Drake's SNOPT ignores "Time limit" (docs/decisions/snopt.md), so the adapter enforces ``max_cpu_time`` itself: the first cost or constraint
evaluation past it ends the solve with status ``timeout`` at the last evaluated point.
Any other key is passed to SNOPT as an option name. SNOPT's ``info`` code is mapped to
the normalised statuses and kept as the raw status. Drake reports no iteration count or
trace for SNOPT: ``iterations`` counts constraint evaluations with derivatives instead
(one per major iteration and line-search trial), and the trace is empty.
"""

from __future__ import annotations

import re
import tempfile
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from problems.mpcc import NLP
from solvers.base import COMMON_OPTIONS, SolverResult, check_keys

DEFAULTS: dict[str, Any] = {
    "major_feasibility": 1e-8,
    "major_optimality": 1e-6,
    "minor_feasibility": 1e-8,
    "major_iterations": 3000,
    "iterations": 200000,
    "max_cpu_time": 600.0,
}
_NAMES = {
    "major_feasibility": "Major feasibility tolerance",
    "major_optimality": "Major optimality tolerance",
    "minor_feasibility": "Minor feasibility tolerance",
    "major_iterations": "Major iterations limit",
    "iterations": "Iterations limit",
    "max_cpu_time": "Time limit",
}


_QUIET = ("Major print level", "Minor print level")  # the print file then holds only errors


def workspace(n: int, m: int, nnz: int) -> tuple[int, int]:
    """SNOPT's real and integer workspace (words) for ``n`` variables, ``m`` constraints and
    ``nnz`` Jacobian nonzeros: several times SNOPT's own rule of thumb (500 + 200 (m + n)
    reals, 500 + 100 (m + n) integers), plus room for the LU factors' fill-in, so that
    ``lu1fac`` never runs out of storage. Drake passes them on only as ints."""
    return 100_000 + 1000 * (m + n) + 40 * nnz, 100_000 + 500 * (m + n) + 40 * nnz


def _diagnostics(print_file: Path) -> str:
    """SNOPT's error lines from its print file (storage, LU and exit messages)."""
    try:
        text = print_file.read_text(errors="replace")
    except OSError:
        return ""
    keep = [ln.strip() for ln in text.splitlines() if re.search(r"error|insufficient|increase|EXIT|lu1fac", ln, re.I)]
    return " | ".join(dict.fromkeys(ln for ln in keep if ln))


class _OutOfTime(Exception):
    """Raised from a user function once ``max_cpu_time`` has passed; Drake ends the solve."""


def cause_of(info: int) -> str:
    """SNOPT's numerical difficulties (41-45) and storage limits (81-84) are linear algebra."""
    return "linear_algebra" if 41 <= info <= 45 or 81 <= info <= 84 else ""


def status_of(info: int) -> str:
    """SNOPT 7 info codes (User's Guide, section 8.6) to the normalised statuses."""
    if info in (1, 2, 3):  # optimal; feasible point (no objective); requested accuracy not quite achieved
        return "converged"
    if 11 <= info <= 16:
        return "infeasible"
    if info in (21, 22):
        return "diverged"
    if info in (31, 32, 33):
        return "max_iter"
    if info == 34:
        return "timeout"
    return "error"  # 41-44 numerical difficulties, 5x-6x user functions, 7x-9x stops and input errors


def check_options(options: Mapping[str, Any]) -> None:
    """The keys of ``DEFAULTS``, or SNOPT's own option names as its manual spells them
    (they contain spaces, e.g. ``"Major print level"``)."""
    check_keys({k: v for k, v in options.items() if " " not in k}, COMMON_OPTIONS | set(DEFAULTS), "snopt")


def _timed_out(F, xs: np.ndarray, p: np.ndarray, iterations: int, wall: float, build: float, diagnostics: str):
    """The result of a solve stopped at the CPU-time limit: the last point SNOPT evaluated."""
    return SolverResult(
        status="timeout",
        raw_status="CPU-time limit (enforced by the adapter)",
        x=xs,
        objective=float(F.objective(xs, p)),
        iterations=iterations,
        solve_time=wall,
        build_time=build,
        evaluations=dict(F.counters),
        message="stopped at the last point SNOPT evaluated" + (f"; SNOPT: {diagnostics}" if diagnostics else ""),
    )


def _set_options(prog, solver, opts: dict[str, Any], n: int, m: int, nnz: int):
    """SNOPT's options on ``prog``: the workspace its sizes need (unless given), and its print
    file in a temporary folder (so that SNOPT writes nothing to the working directory) with the
    quiet print levels. Returns (the folder, the print file)."""
    rw, iw = workspace(n, m, nnz)
    given = {_NAMES.get(k, k) for k in opts}
    sizes = {"Total real workspace": rw, "Total integer workspace": iw}
    opts |= {k: v for k, v in sizes.items() if k not in given}
    folder = tempfile.TemporaryDirectory(prefix="pushstudy-snopt-")  # SNOPT's files go here, never to the cwd
    print_file = Path(folder.name) / "snopt.out"
    if "Print file" not in given:
        opts |= {"Print file": str(print_file)} | {k: 0 for k in _QUIET if k not in given}
    for key, value in opts.items():
        prog.SetSolverOption(solver.solver_id(), _NAMES.get(key, key), value)
    return folder, print_file


def solve(
    nlp: NLP,
    x0: np.ndarray,
    p: np.ndarray,
    *,
    lam_x0: np.ndarray | None = None,
    lam_g0: np.ndarray | None = None,
    options: Mapping[str, Any] | None = None,
) -> SolverResult:
    from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, ExtractValue, InitializeAutoDiff
    from pydrake.solvers import MathematicalProgram, SnoptSolver

    opts = DEFAULTS | {k: v for k, v in dict(options or {}).items() if k != "warm_start_duals"}
    if "max_iter" in opts:  # the common iteration limit is SNOPT's major iterations limit
        opts["major_iterations"] = int(opts.pop("max_iter"))
    t0 = time.perf_counter()
    F = nlp.functions
    n, m = nlp.nx, nlp.ng
    p = np.asarray(p, float)
    calls = {"jac": 0}

    deadline = [np.inf]  # s (perf_counter), set just before Solve
    last = {"x": np.clip(np.asarray(x0, float), nlp.lbx, nlp.ubx)}

    def on_time(v) -> None:
        """Drake's SNOPT ignores "Time limit": the limit is enforced here, at every evaluation."""
        last["x"] = np.array(v, float).ravel()
        if time.process_time() > deadline[0]:
            raise _OutOfTime

    def cost(z):
        on_time(z if z.dtype == float else ExtractValue(z))
        if z.dtype == float:
            return F.objective(z, p)
        v = ExtractValue(z).ravel()
        return AutoDiffXd(F.objective(v, p), F.gradient(v, p) @ ExtractGradient(z))

    def constraints(z):
        on_time(z if z.dtype == float else ExtractValue(z))
        if z.dtype == float:
            return F.constraints(z, p)
        v = ExtractValue(z).ravel()
        calls["jac"] += 1
        J = F.jacobian(v, p)
        return InitializeAutoDiff(F.constraints(v, p), np.asarray(J @ ExtractGradient(z))).ravel()

    prog = MathematicalProgram()
    x = prog.NewContinuousVariables(n, "x")
    prog.AddCost(cost, vars=x)
    rows = None
    if m:
        rows = prog.AddConstraint(constraints, nlp.lbg, nlp.ubg, x)
        pat = F.jac_pattern
        r, c = pat.get_triplet()
        rows.evaluator().SetGradientSparsityPattern(list(zip(map(int, r), map(int, c))))
    box = prog.AddBoundingBoxConstraint(nlp.lbx, nlp.ubx, x)
    prog.SetInitialGuess(x, np.clip(np.asarray(x0, float), nlp.lbx, nlp.ubx))
    solver = SnoptSolver()
    if not solver.available():
        return SolverResult("skipped", "SNOPT not available in this Drake build", np.asarray(x0, float), np.nan, 0, 0.0)
    folder, print_file = _set_options(prog, solver, opts, n, m, int(F.jac_pattern.nnz()) if m else 0)
    build = time.perf_counter() - t0
    t1 = time.perf_counter()
    deadline[0] = time.process_time() + float(opts["max_cpu_time"])
    try:
        with folder:
            try:
                res = solver.Solve(prog)
            finally:
                diagnostics = _diagnostics(print_file)
    except RuntimeError as exc:
        if _OutOfTime.__name__ not in str(exc):
            raise
        return _timed_out(F, last["x"], p, calls["jac"], time.perf_counter() - t1, build, diagnostics)
    wall = time.perf_counter() - t1
    info = int(res.get_solver_details().info)
    xs = np.asarray(res.GetSolution(x), float)
    # Drake's duals are <= 0 on an active upper side; CasADi's (and ours) are >= 0 there
    lam_g = -np.asarray(res.GetDualSolution(rows), float) if m else np.zeros(0)
    lam_x = -np.asarray(res.GetDualSolution(box), float)
    return SolverResult(
        status=status_of(info),
        raw_status=f"SNOPT info {info}",
        cause=cause_of(info),
        x=xs,
        objective=float(F.objective(xs, p)),
        iterations=calls["jac"],
        solve_time=wall,
        build_time=build,
        lam_g=lam_g,
        lam_x=lam_x,
        evaluations=dict(F.counters),
        message="iterations = constraint evaluations with derivatives (Drake exposes no SNOPT iteration count)"
        + (f"; SNOPT: {diagnostics}" if diagnostics else ""),
    )
