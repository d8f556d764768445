"""``sqp``: the hand-written sparse SQP (``solvers.sqp.method``) behind the uniform backend signature.

Options (``DEFAULTS`` in ``solvers.sqp.method``): ``hessian = "exact" | "block-bfgs" | "bfgs"``,
``negative_curvature = "mirror" | "clip"``, ``mirror_scale``, ``block_max``,
``large_blocks = "gershgorin" | "shift" | "elements"``, ``element_max``, ``augment_equalities``, ``hessian_multiplier_cap``,
``trust_radius``, ``qp_projection``, ``qp_resolves``, ``prox_increase``,
``second_order_correction = "qp" | "projection" | "off"``, ``steering_weight``, ``elastic_weight``,
``qp = "osqp" | "clarabel" | "cvxpy"``, tolerances ``tol_pr, tol_du, tol_comp``, limits ``max_iter``,
``max_cpu_time`` (s), ``penalty_rule = "descent-decay" | "descent" | "multipliers"``,
``globalization = "merit" | "filter"``, the OSQP stall rule ``qp_stalls, qp_skip, qp_require_polish`` and the
``qp_fallback`` (Clarabel), line-search parameters, extra ``osqp`` settings.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from problems.mpcc import NLP
from solvers.base import COMMON_OPTIONS, SolverResult, check_keys
from solvers.sqp.method import DEFAULTS, kkt_residuals, sqp

_STATUS = {"converged": "converged", "max_iter": "max_iter", "timeout": "timeout", "error": "error"}


def cause_of(raw_status: str) -> str:
    """The failure cause of one of the method's ``raw_status`` texts (``solvers.base.CAUSES``)."""
    if raw_status.startswith("QP subproblem"):
        return "qp_failure"
    if raw_status.startswith("convexification failed"):
        return "linear_algebra"
    return ""


def check_options(options: Mapping[str, Any]) -> None:
    check_keys(options, COMMON_OPTIONS | set(DEFAULTS), "sqp")


def solve(
    nlp: NLP,
    x0: np.ndarray,
    p: np.ndarray,
    *,
    lam_x0: np.ndarray | None = None,
    lam_g0: np.ndarray | None = None,
    options: Mapping[str, Any] | None = None,
) -> SolverResult:
    opts = {k: v for k, v in dict(options or {}).items() if k != "warm_start_duals"}
    out = sqp(nlp, x0, p, lam_g0=lam_g0, lam_x0=lam_x0, options=opts)
    return SolverResult(
        status=_STATUS[out["status"]],
        raw_status=out["raw_status"],
        x=out["x"],
        objective=float(out["f"]),
        iterations=out["iterations"],
        solve_time=out["solve_time"],
        build_time=out["build_time"],
        lam_g=out["lam_g"],
        lam_x=out["lam_x"],
        trace=out["trace"],
        evaluations=dict(nlp.functions.counters),
        timings=out["timings"],
        cause=cause_of(out["raw_status"]) if out["status"] == "error" else "",
    )


__all__ = ["solve", "sqp", "kkt_residuals", "DEFAULTS"]
