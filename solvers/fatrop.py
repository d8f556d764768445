"""FATROP (Vanroye et al. 2023), the structure-exploiting interior point, through CasADi's ``nlpsol``.

FATROP factorises the KKT system stage by stage (a Riccati recursion), so it reads the NLP as
an optimal-control problem: variables ``x_0, u_0, ..., x_K, u_K``, rows
``dyn_0, path_0, ..., path_K`` (:mod:`problems.stages`). The adapter needs an NLP built in
that layout (``layout="stages"``, whose stages are ``nlp.meta["stages"]``); it moves the
rows the relaxation appended (the complementarity rows of each stage) into their stages,
passes the stage sizes to FATROP (``structure_detection = "manual"``) and maps the solution
back. An NLP with a variable shared by all stages (the ``elastic-inf`` slack) has no stage
form, and the solve is an ``error`` that says so. An NLP without stages (MacMPEC, a test
problem) is solved in FATROP's general mode (``structure_detection = "none"``, one dense stage).

Options (with defaults): ``max_iter`` 3000, ``tol`` 1e-8, ``max_cpu_time`` (s) 600; other
keys go to FATROP as they are. FATROP through CasADi initialises its multipliers itself
(passing ``lam_g0``, even far-off values, gives the same iterates), so the adapter takes no
dual warm start (``warm_start_duals`` is accepted and has no effect). FATROP has no time limit and CasADi calls no iteration callback for it, so the
solve runs in a forked child process that is stopped at ``max_cpu_time`` CPU seconds
(a ``timeout``; the CPU the child used is counted as the caller's, :func:`solvers.base.cpu_seconds`).
"""

from __future__ import annotations

import os
import pickle
import re
import select
import signal
import time
from collections.abc import Mapping
from typing import Any

import casadi as ca
import numpy as np

from problems.mpcc import NLP
from problems.stages import Stages, row_order
from solvers.base import COMMON_OPTIONS, SolverResult, child_cpu_seconds, failed

DEFAULTS: dict[str, Any] = {"max_iter": 3000, "tol": 1e-8, "max_cpu_time": 600.0}
LAYOUT = "stages"  # the variable and row order this backend needs (problems.pushing.transcription)
# the scheme used when none is given: the penalty keeps the pairs out of the constraints, whose
# Jacobian under the other schemes loses rank near the pairs' corners, which the stage-wise
# factorisation does not absorb (docs/decisions/fatrop.md)
SCHEDULE = "penalty"

_POLL = 0.02  # s between checks of the child's CPU time


# FATROP's IpSolverReturnFlag, in order: Success, MaxIterExceeded, StopAtAcceptablePoint,
# LocalInfeasibility, LineSearchFailed, ErrorInStepComputation, Unknown
_STATUS = {0: "converged", 1: "max_iter", 2: "converged", 3: "infeasible", 4: "error", 5: "error"}
_CAUSE = {5: "linear_algebra"}
_FLAGS = (
    "success",
    "maximum iterations",
    "acceptable point",
    "local infeasibility",
    "line search failed",
    "error in step computation",
    "unknown",
)


def _solve_limited(solver: ca.Function, args: dict[str, Any], cpu_limit: float) -> tuple[str, Any, dict]:
    """Solve in a forked child process, stopped once it has used ``cpu_limit`` CPU seconds.

    Returns ("ok", solution, stats), ("error", message, {}) or ("timeout", None, {}). The
    child is always reaped, so its CPU time counts in :func:`solvers.base.cpu_seconds`.
    """
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: solve, send the result, leave without Python's clean-up
        code = 0
        try:
            os.close(r)
            try:
                sol = solver(**args)
                msg = ("ok", {k: np.asarray(v, float).ravel() for k, v in sol.items()}, dict(solver.stats()))
            except Exception as exc:  # noqa: BLE001 - any failure goes back to the parent as a message
                msg = ("error", f"{type(exc).__name__}: {exc}", {})
            with os.fdopen(w, "wb") as f:
                pickle.dump(msg, f)
        except BaseException:  # noqa: BLE001
            code = 1
        finally:
            os._exit(code)
    os.close(w)
    chunks: list[bytes] = []
    try:
        while True:
            ready, _, _ = select.select([r], [], [], _POLL)
            if ready:
                data = os.read(r, 1 << 20)
                if not data:
                    break
                chunks.append(data)
            elif child_cpu_seconds(pid) > cpu_limit:
                os.kill(pid, signal.SIGKILL)
                return "timeout", None, {}
    finally:
        os.close(r)
        os.waitpid(pid, 0)
    if not chunks:
        return "error", "the FATROP process ended without a result", {}
    return pickle.loads(b"".join(chunks))


def _fixed(nlp: NLP) -> np.ndarray:
    """Indices of the variables fixed by their bounds (lbx = ubx)."""
    return np.flatnonzero(nlp.lbx == nlp.ubx)


def _structure(nlp: NLP) -> tuple[ca.SX, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
    """FATROP's rows (the NLP's, then one equality per fixed variable), their order into
    stages, their bounds, and FATROP's manual structure options.

    A variable fixed by its bounds (the start state, a rest at the goal) becomes an equality
    row ``x_i = value`` of its stage, its bounds opened: an interior point cannot step inside
    a bound interval of zero width, and FATROP, unlike Ipopt, does not take such variables out.
    """
    stages: Stages | None = nlp.meta.get("stages") if nlp.meta.get("layout") == LAYOUT else None
    fixed = _fixed(nlp)
    g = ca.vertcat(nlp.g, nlp.x[fixed.tolist()])
    lbg = np.r_[nlp.lbg, nlp.lbx[fixed]]
    ubg = np.r_[nlp.ubg, nlp.ubx[fixed]]
    if stages is None:  # no stages: FATROP's general-NLP mode, one dense stage
        rows = np.arange(g.numel())
        return g, rows, lbg, ubg, {"structure_detection": "none"}
    rows, paths = row_order(g, nlp.x, stages)
    K = len(stages.starts) - 1
    return (
        g,
        rows,
        lbg[rows],
        ubg[rows],
        {
            "structure_detection": "manual",
            "N": K,
            "nx": list(stages.states),
            "nu": list(stages.controls),
            "ng": [int(n) for n in paths],
        },
    )


def _solver(nlp: NLP, opts: dict[str, Any]) -> tuple[ca.Function, np.ndarray, np.ndarray, np.ndarray, float]:
    key = ("fatrop", tuple(sorted((k, repr(v)) for k, v in opts.items())))
    if key in nlp.cache:
        return (*nlp.cache[key], 0.0)
    t0 = time.perf_counter()
    g, rows, lbg, ubg, structure = _structure(nlp)
    fatrop = {"print_level": 0} | dict(opts)
    solver = ca.nlpsol(
        "fatrop_" + re.sub(r"[^A-Za-z0-9]+", "_", nlp.name).strip("_"),
        "fatrop",
        {"x": nlp.x, "f": nlp.f, "g": g[rows.tolist()], "p": nlp.p},
        structure
        | {
            "equality": [bool(a == b) for a, b in zip(lbg, ubg, strict=True)],
            "fatrop": fatrop,
            "print_time": False,
            "error_on_fail": False,
        },
    )
    nlp.cache[key] = (solver, rows, lbg, ubg)
    return solver, rows, lbg, ubg, time.perf_counter() - t0


def _iterations(stats: Mapping[str, Any]) -> int:
    """Iterations, restoration ones included: one Hessian per iteration (CasADi's
    ``iter_count`` leaves the restoration phase out)."""
    return int(max(stats.get("iter_count", 0), stats.get("n_call_nlp_hess_l", 0)))


def check_options(options: Mapping[str, Any]) -> None:
    """FATROP itself judges each option (it reads them when it first solves): an unknown name
    or a refused value is a ``ValueError`` naming it."""
    x = ca.SX.sym("x")
    for key, value in options.items():
        if key in COMMON_OPTIONS:
            continue
        try:
            probe = ca.nlpsol(
                "fatrop_check",
                "fatrop",
                {"x": x, "f": x**2},
                {"fatrop": {key: value, "print_level": 0}, "print_time": False, "structure_detection": "none"},
            )
            probe(x0=1.0)
        except RuntimeError as exc:
            reason = re.sub(r"^.*?\.cpp:\d+: ", "", str(exc).strip().splitlines()[-1])
            raise ValueError(
                f"options.{key}: FATROP refuses {value!r} ({reason}); the adapter's keys are "
                f"{', '.join(sorted(set(DEFAULTS) | COMMON_OPTIONS))}, the others go to FATROP as they are"
            ) from None


def solve(
    nlp: NLP,
    x0: np.ndarray,
    p: np.ndarray,
    *,
    lam_x0: np.ndarray | None = None,
    lam_g0: np.ndarray | None = None,
    options: Mapping[str, Any] | None = None,
) -> SolverResult:
    opts = DEFAULTS | dict(options or {})
    opts.pop("warm_start_duals", None)
    cpu_limit = float(opts.pop("max_cpu_time"))
    try:
        solver, rows, lbg, ubg, build = _solver(nlp, opts)
    except (ValueError, RuntimeError) as exc:
        return failed(str(exc), x0)
    fixed = _fixed(nlp)
    lbx, ubx = nlp.lbx.copy(), nlp.ubx.copy()
    lbx[fixed], ubx[fixed] = -np.inf, np.inf
    args: dict[str, Any] = {"x0": x0, "p": p, "lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg}
    t0 = time.perf_counter()
    kind, sol, st = _solve_limited(solver, args, cpu_limit)
    wall = time.perf_counter() - t0
    if kind == "timeout":
        res = failed(f"FATROP stopped at the CPU-time limit of {cpu_limit:g} s", x0, status="timeout")
        res.solve_time = wall
        return res
    if kind == "error":
        return failed(sol, x0)
    code = int(st.get("return_status", -1))
    iterations = _iterations(st)
    raw = f"{code}: {_FLAGS[code] if 0 <= code < len(_FLAGS) else 'unknown'}"
    lam = np.empty(rows.size)
    lam[rows] = np.asarray(sol["lam_g"], float).ravel()
    lam_g, lam_x = lam[: nlp.ng], np.asarray(sol["lam_x"], float).ravel()
    lam_x[fixed] = lam[nlp.ng :]  # a fixed variable's multiplier is its equality row's
    evals = {k.removeprefix("n_call_nlp_"): int(v) for k, v in st.items() if k.startswith("n_call_nlp_")}
    return SolverResult(
        status=_STATUS.get(code, "error"),
        cause=_CAUSE.get(code, ""),
        raw_status=raw,
        x=np.asarray(sol["x"], float).ravel(),
        objective=float(sol["f"][0]),
        iterations=iterations,
        solve_time=wall,
        build_time=build,
        lam_g=lam_g,
        lam_x=lam_x,
        evaluations=evals,
        message=f"FATROP return flag {raw}, after {iterations} iterations",
    )
