"""Ipopt (interior point) through CasADi's ``nlpsol``: a translation of the NLP, nothing more.

Options (with defaults): ``max_iter`` 3000 (per stage), ``tol`` 1e-8, ``max_cpu_time`` (s) 600,
``print_level`` 0, ``linear_solver`` "mumps", ``mu_strategy`` "adaptive",
``perturb_always_cd`` "yes", ``warm_start_duals`` True (use the multipliers passed in), and
any other key is passed to Ipopt as is.

``perturb_always_cd``: the relaxed MPCCs' constraint Jacobians are rank-deficient wherever a
pair is near its corner, and Ipopt by default regularises the constraint block (delta_c) only
after a factorisation has reported the matrix singular, which costs extra factorisations in
every such iteration; with the regularisation always on, the degenerate collocation stages
run several times faster and reach plans they did not reach within the time limit
(docs/decisions/ipopt.md).
"""

from __future__ import annotations

import re
import time
from collections.abc import Mapping
from typing import Any

import casadi as ca
import numpy as np

from problems.mpcc import NLP
from solvers.base import COMMON_OPTIONS, SolverResult

# Ipopt's default relaxation scheme for Euler transcriptions: Anitescu's elastic mode (one slack
# on every pair's product, penalised) reaches an exactly complementary point in its first stages,
# in fewer iterations than scholtes's sigma ladder (docs/decisions/schedules.md); collocation and
# other MPCCs keep scholtes.
EULER_SCHEDULE = "elastic-inf"

DEFAULTS: dict[str, Any] = {
    "max_iter": 3000,
    "tol": 1e-8,
    "max_cpu_time": 600.0,
    "print_level": 0,
    "linear_solver": "mumps",
    "mu_strategy": "adaptive",
    "perturb_always_cd": "yes",
}

_STATUS = {
    "Solve_Succeeded": "converged",
    "Solved_To_Acceptable_Level": "converged",
    "Feasible_Point_Found": "converged",
    "Maximum_Iterations_Exceeded": "max_iter",
    "Maximum_WallTime_Exceeded": "timeout",
    "Maximum_CpuTime_Exceeded": "timeout",
    "Infeasible_Problem_Detected": "infeasible",
    "Restoration_Failed": "infeasible",
    "Diverging_Iterates": "diverged",
}


_LINEAR_ALGEBRA = ("Error_In_Step_Computation", "Insufficient_Memory")  # the KKT system could not be solved


def status_of(raw: str) -> str:
    """Ipopt's ``return_status`` (its ApplicationReturnStatus names) to the normalised statuses;
    anything not listed (step failures, invalid numbers, exceptions) is ``error``."""
    return _STATUS.get(raw, "error")


def _solver(nlp: NLP, opts: dict[str, Any], warm: bool) -> tuple[ca.Function, float]:
    key = ("ipopt", warm, tuple(sorted((k, repr(v)) for k, v in opts.items())))
    if key in nlp.cache:
        return nlp.cache[key], 0.0
    t0 = time.perf_counter()
    ipopt = {k: v for k, v in opts.items()}
    if warm:
        ipopt |= {
            "warm_start_init_point": "yes",
            "warm_start_bound_push": 1e-9,
            "warm_start_mult_bound_push": 1e-9,
            "warm_start_slack_bound_push": 1e-9,
            "mu_init": 1e-6,
        }
    ipopt.setdefault("sb", "yes")
    derivatives = nlp.cache.get(_DERIVATIVES, {}) if _exact_hessian(ipopt) else {}
    solver = ca.nlpsol(
        "ipopt_" + re.sub(r"[^A-Za-z0-9]+", "_", nlp.name).strip("_"),  # CasADi: letters, digits, single _
        "ipopt",
        {"x": nlp.x, "f": nlp.f, "g": nlp.g, "p": nlp.p},
        {"ipopt": ipopt, "print_time": False, "error_on_fail": False, "record_time": True} | derivatives,
    )
    if _exact_hessian(ipopt) and _DERIVATIVES not in nlp.cache:
        nlp.cache[_DERIVATIVES] = {option: solver.get_function(name) for option, name in _DERIVATIVE_FUNCTIONS}
    nlp.cache[key] = solver
    return solver, time.perf_counter() - t0


# Building an nlpsol differentiates the NLP (the Lagrangian's Hessian above all): 0.1-0.7 s on the
# pushing NLPs, and a schedule builds one per stage, since the options (the CPU time left, the
# warm start) differ. The first build's derivative functions are kept on the NLP and handed to
# every later build of the same NLP, which then takes a tenth of the time.
_DERIVATIVES = "ipopt derivatives"
_DERIVATIVE_FUNCTIONS = (("grad_f", "nlp_grad_f"), ("jac_g", "nlp_jac_g"), ("hess_lag", "nlp_hess_l"))


def _exact_hessian(ipopt: Mapping[str, Any]) -> bool:
    return ipopt.get("hessian_approximation", "exact") == "exact"


def check_options(options: Mapping[str, Any]) -> None:
    """Ipopt itself judges each option: an unknown name or a wrong value type is a ``ValueError``
    naming it."""
    x = ca.SX.sym("x")
    for key, value in options.items():
        if key in COMMON_OPTIONS:
            continue
        try:
            ca.nlpsol(
                "ipopt_check", "ipopt", {"x": x, "f": x**2}, {"ipopt": {key: value, "sb": "yes"}, "print_time": False}
            )
        except RuntimeError as exc:
            if "No such IPOPT option" in str(exc):
                raise ValueError(
                    f"options.{key}: not an Ipopt option; the adapter's keys are "
                    f"{', '.join(sorted(set(DEFAULTS) | COMMON_OPTIONS))}, and every option of "
                    "https://coin-or.github.io/Ipopt/OPTIONS.html is passed to Ipopt"
                ) from None
            reason = str(exc).strip().splitlines()[-1].rsplit(": ", 1)[-1]
            raise ValueError(f"options.{key}: Ipopt refuses {value!r} ({reason})") from None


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
    warm_duals = bool(opts.pop("warm_start_duals", True))
    warm = lam_g0 is not None and warm_duals
    solver, build = _solver(nlp, opts, warm)
    args: dict[str, Any] = {"x0": x0, "p": p, "lbx": nlp.lbx, "ubx": nlp.ubx, "lbg": nlp.lbg, "ubg": nlp.ubg}
    if warm:
        args["lam_g0"] = lam_g0
        if lam_x0 is not None:
            args["lam_x0"] = lam_x0
    t0 = time.perf_counter()
    sol = solver(**args)
    wall = time.perf_counter() - t0
    st = solver.stats()
    raw = str(st.get("return_status", "unknown"))
    it = st.get("iterations", {})
    trace = [
        {"obj": float(o), "inf_pr": float(a), "inf_du": float(b)}
        for o, a, b in zip(it.get("obj", []), it.get("inf_pr", []), it.get("inf_du", []), strict=False)
    ]
    evals = {k.removeprefix("n_call_nlp_"): int(v) for k, v in st.items() if k.startswith("n_call_nlp_")}
    return SolverResult(
        status=status_of(raw),
        cause="linear_algebra" if raw in _LINEAR_ALGEBRA else "",
        raw_status=raw,
        x=np.asarray(sol["x"], float).ravel(),
        objective=float(sol["f"]),
        iterations=int(st.get("iter_count", 0)),
        solve_time=wall,
        build_time=build,
        lam_g=np.asarray(sol["lam_g"], float).ravel(),
        lam_x=np.asarray(sol["lam_x"], float).ravel(),
        trace=trace,
        evaluations=evals,
    )
