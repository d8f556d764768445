"""``sqp``: the hand-written sparse SQP (``solvers.sqp.method``) behind the uniform backend signature.

Options (``SQPOptions`` in ``solvers.sqp.method``, defaults ``DEFAULTS``): tolerances ``tol_pr, tol_du, tol_comp`` and
the acceptable level, limits ``max_iter``, ``max_cpu_time`` (s); the Hessian model's
``block_max``, ``hessian_floor``, ``mirror_scale``, ``augment_equalities``,
``hessian_multiplier_cap`` and proximal term ``prox_*``; the QP layer as one table
``qp`` (``QPOptions`` in ``solvers.sqp.qp``: ``solver = "osqp" | "clarabel"``, ``eps_min``,
``eps_max``, ``projection``, the ``fallback`` (Clarabel) with the OSQP stall rule ``stalls,
skip, require_polish`` and extra ``osqp`` settings); the
penalty ``penalty_*``, elastic QP ``elastic_limit``, ``elastic_weight``, ``steering_weight``;
the line search ``armijo``, ``backtrack``, ``min_step``, ``max_line_search_failures`` and
``second_order_correction = "qp" | "projection" | "off"``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from problems.mpcc import NLP
from solvers.base import COMMON_OPTIONS, SolverResult, check_keys
from solvers.sqp.method import DEFAULTS, SQPOptions, kkt_residuals, sqp

_STATUS = {"converged": "converged", "max_iter": "max_iter", "timeout": "timeout", "error": "error"}


def cause_of(raw_status: str) -> str:
    """The failure cause of one of the method's ``raw_status`` texts (``solvers.base.CAUSES``)."""
    if raw_status.startswith("QP subproblem"):
        return "qp_failure"
    if raw_status.startswith("convexification failed"):
        return "linear_algebra"
    return ""


def check_options(options: Mapping[str, Any]) -> None:
    """Names and values, as a study's configuration is read (``SQPOptions`` checks the values)."""
    check_keys(options, COMMON_OPTIONS | set(DEFAULTS), "sqp")
    SQPOptions.from_mapping({k: v for k, v in options.items() if k in DEFAULTS})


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


__all__ = ["solve", "sqp", "kkt_residuals", "DEFAULTS", "SQPOptions"]
