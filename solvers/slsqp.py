"""scipy SLSQP (the fmincon analogue) fed by the NLP's compiled CasADi functions.

Translation: variable bounds -> ``bounds``; each constraint row ``lbg <= g <= ubg`` -> an
equality when ``lbg == ubg``, else one-sided inequalities ``g - lbg >= 0`` and
``ubg - g >= 0`` for the finite sides (see :func:`constraint_rows`). Jacobians are densified
only here, at the boundary. Options (defaults): ``max_iter`` 500, ``ftol`` 1e-10,
``max_cpu_time`` 600 s (SLSQP has none: the callback stops it and the result says
``timeout``), ``derivatives`` "exact" (CasADi) or "finite-difference" (scipy's own),
``max_variables`` 2000 (larger NLPs are ``skipped``: SLSQP's dense QP is O(n^3) and runs out
of memory long before Ipopt would).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

import numpy as np
from scipy.optimize import minimize

from problems.mpcc import NLP
from solvers.base import COMMON_OPTIONS, SolverResult, check_keys

DEFAULTS: dict[str, Any] = {
    "max_iter": 500,
    "ftol": 1e-10,
    "max_cpu_time": 600.0,
    "derivatives": "exact",
    "max_variables": 2000,
}

# scipy's SLSQP exit modes
_STATUS = {
    0: "converged",
    9: "max_iter",
    8: "diverged",
    4: "infeasible",
    6: "error",
    5: "error",
    7: "error",
    3: "error",
    2: "error",
    1: "error",
    -1: "error",
}


def status_of(mode: int) -> str:
    """scipy's SLSQP exit mode (``OptimizeResult.status``) to the normalised statuses."""
    return _STATUS.get(int(mode), "error")


class _Timeout(Exception):
    pass


def constraint_rows(lbg: np.ndarray, ubg: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Row indices and signs: equality rows, and inequality rows as ``sign * (g - bound) >= 0``.

    Returns ``(eq_rows, ineq_rows, ineq_sign, ineq_bound)``; infinite sides are dropped.
    """
    eq = np.flatnonzero(lbg == ubg)
    lo = np.flatnonzero((lbg != ubg) & np.isfinite(lbg))
    hi = np.flatnonzero((lbg != ubg) & np.isfinite(ubg))
    rows = np.r_[lo, hi]
    sign = np.r_[np.ones(lo.size), -np.ones(hi.size)]
    bound = np.r_[lbg[lo], ubg[hi]]
    return eq, rows, sign, bound


def check_options(options: Mapping[str, Any]) -> None:
    check_keys(options, COMMON_OPTIONS | set(DEFAULTS), "slsqp")


def _constraints(nlp: NLP, p: np.ndarray, cache: dict[str, Any], exact: bool) -> list[dict[str, Any]]:
    """scipy's constraint dicts of the NLP's rows (equalities, then one-sided inequalities), with
    the exact Jacobian when ``exact``; g and its Jacobian are evaluated once per point (``cache``,
    whose ``g_of`` is the cached g)."""
    F = nlp.functions
    eq, rows, sign, bound = constraint_rows(nlp.lbg, nlp.ubg)

    def g(x):
        if cache.get("gx") is None or not np.array_equal(cache["gx"], x):
            cache["gx"], cache["g"] = x.copy(), F.constraints(x, p)
        return cache["g"]

    def jac(x):
        if cache.get("jx") is None or not np.array_equal(cache["jx"], x):
            cache["jx"], cache["j"] = x.copy(), F.jacobian(x, p).toarray()
        return cache["j"]

    cons = []
    if eq.size:
        c = {"type": "eq", "fun": lambda x: g(x)[eq] - nlp.lbg[eq]}
        if exact:
            c["jac"] = lambda x: jac(x)[eq]
        cons.append(c)
    if rows.size:
        c = {"type": "ineq", "fun": lambda x: sign * (g(x)[rows] - bound)}
        if exact:
            c["jac"] = lambda x: sign[:, None] * jac(x)[rows]
        cons.append(c)
    cache["g_of"] = g
    return cons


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
    x0 = np.clip(np.asarray(x0, float), nlp.lbx, nlp.ubx)
    if nlp.nx > opts["max_variables"]:
        return SolverResult(
            "skipped",
            f"size cap: {nlp.nx} variables > max_variables={opts['max_variables']}",
            x0,
            float("nan"),
            0,
            0.0,
            message="SLSQP's dense subproblem does not scale to this size",
        )
    if opts["derivatives"] not in ("exact", "finite-difference"):
        raise ValueError(f"derivatives: {opts['derivatives']!r} is not 'exact' or 'finite-difference'")
    exact = opts["derivatives"] == "exact"
    t0 = time.perf_counter()
    F = nlp.functions
    build = time.perf_counter() - t0
    cache: dict[str, Any] = {}
    cons = _constraints(nlp, p, cache, exact)
    g = cache["g_of"]
    trace: list[dict[str, float]] = []
    deadline = time.process_time() + float(opts["max_cpu_time"])  # CPU s of this process

    def callback(xk):
        gv = g(xk)
        viol = max(np.max(np.maximum(nlp.lbg - gv, 0), initial=0.0), np.max(np.maximum(gv - nlp.ubg, 0), initial=0.0))
        trace.append({"obj": F.objective(xk, p), "inf_pr": float(viol)})
        cache["last"] = xk.copy()
        if time.process_time() > deadline:
            raise _Timeout

    bounds = [(lo if np.isfinite(lo) else None, hi if np.isfinite(hi) else None) for lo, hi in zip(nlp.lbx, nlp.ubx)]
    t1 = time.perf_counter()
    try:
        res = minimize(
            lambda x: F.objective(x, p),
            x0,
            jac=(lambda x: F.gradient(x, p)) if exact else None,
            method="SLSQP",
            bounds=bounds,
            constraints=cons,
            callback=callback,
            options={"maxiter": int(opts["max_iter"]), "ftol": float(opts["ftol"])},
        )
    except _Timeout:
        x = cache["last"]
        return SolverResult(
            "timeout",
            "CPU-time limit",
            x,
            F.objective(x, p),
            len(trace),
            time.perf_counter() - t1,
            build,
            trace=trace,
            evaluations=dict(F.counters),
        )
    except (MemoryError, np.linalg.LinAlgError, ValueError) as exc:
        return SolverResult(
            "error",
            type(exc).__name__,
            x0,
            float("nan"),
            len(trace),
            time.perf_counter() - t1,
            build,
            trace=trace,
            message=str(exc),
            evaluations=dict(F.counters),
        )
    return SolverResult(
        status=status_of(res.status),
        raw_status=f"{res.status}: {res.message}",
        x=np.asarray(res.x, float),
        objective=float(res.fun),
        iterations=int(res.nit),
        solve_time=time.perf_counter() - t1,
        build_time=build,
        trace=trace,
        evaluations=dict(F.counters),
    )
