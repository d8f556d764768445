"""CasADi's own SQP (``nlpsol("sqpmethod")``) as a peer backend: the SQP that users already have.

Two registered variants differ in the QP solver: ``casadi-sqp`` (``qpsol="osqp"``) and
``casadi-sqp-qrqp`` (``qpsol="qrqp"``, CasADi's active-set QP). Options (with defaults):
``max_iter`` 1000, ``tol_pr`` 1e-8, ``tol_du`` 1e-6, ``max_cpu_time`` (s) 600 (checked from the
iteration callback: sqpmethod has no time limit of its own), ``qpsol_options``; other keys go
to sqpmethod as they are. sqpmethod uses the exact Hessian, regularised by CasADi when
indefinite (``convexify_strategy = "regularize"``), and its own l1 merit line search.
"""

from __future__ import annotations

import contextlib
import io
import re
import time
from collections.abc import Mapping
from typing import Any

import casadi as ca
import numpy as np

from problems.mpcc import NLP
from solvers.base import COMMON_OPTIONS, SolverResult, check_keys

DEFAULTS: dict[str, Any] = {
    "max_iter": 1000,
    "tol_pr": 1e-8,
    "tol_du": 1e-6,
    "max_cpu_time": 600.0,
    "convexify_strategy": "regularize",  # OSQP needs a convex QP
}
_QP_DEFAULTS = {
    "osqp": {"osqp": {"verbose": False, "eps_abs": 1e-8, "eps_rel": 1e-8, "max_iter": 10000, "polishing": True}},
    "qrqp": {"print_iter": False, "print_header": False, "print_info": False, "error_on_fail": False},
}
_STATUS = {
    "Solve_Succeeded": "converged",
    "SOLVED": "converged",
    "Maximum_Iterations_Exceeded": "max_iter",
    "MAX_ITER": "max_iter",
    "Search_Direction_Becomes_Too_Small": "error",
    "User_Requested_Stop": "timeout",
}


@contextlib.contextmanager
def _quiet_stderr():
    """Catch what CasADi writes to stderr while sqpmethod runs (its output goes through
    Python's ``sys.stderr``): on a failed QP it prints the whole QP, tens of kB per failure.
    Yields a one-element list that holds the number of characters discarded afterwards."""
    dumped = [0]
    sink = io.StringIO()
    try:
        with contextlib.redirect_stderr(sink):
            yield dumped
    finally:
        dumped[0] = len(sink.getvalue())


def status_of(raw: str, success: bool) -> str:
    """sqpmethod's ``return_status`` to the normalised statuses (``User_Requested_Stop`` is the
    adapter's own CPU-time callback); an unlisted status is ``converged`` only if CasADi's
    ``success`` flag says so."""
    return _STATUS.get(raw, "converged" if success else "error")


def check_options(options: Mapping[str, Any]) -> None:
    """The keys of ``DEFAULTS``, ``qpsol_options``, or any sqpmethod option (``ca.nlpsol_options``)."""
    allowed = COMMON_OPTIONS | set(DEFAULTS) | {"qpsol_options"} | set(ca.nlpsol_options("sqpmethod"))
    check_keys(options, allowed, "casadi-sqp")


class _Deadline(ca.Callback):
    """An iteration callback that asks sqpmethod to stop once the CPU-time limit has passed."""

    def __init__(self, name: str, nx: int, ng: int, np_: int) -> None:
        ca.Callback.__init__(self)
        self.nx, self.ng, self.np = nx, ng, np_
        self.deadline = float("inf")
        self.construct(name, {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        n = ca.nlpsol_out(i)
        if n in ("f",):
            return ca.Sparsity.scalar()
        if n in ("x", "lam_x"):
            return ca.Sparsity.dense(self.nx)
        if n in ("g", "lam_g"):
            return ca.Sparsity.dense(self.ng)
        if n == "lam_p":
            return ca.Sparsity.dense(self.np)
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        return [1 if time.process_time() > self.deadline else 0]


def _make(qpsol: str):
    def solve(
        nlp: NLP,
        x0: np.ndarray,
        p: np.ndarray,
        *,
        lam_x0: np.ndarray | None = None,
        lam_g0: np.ndarray | None = None,
        options: Mapping[str, Any] | None = None,
    ) -> SolverResult:
        opts = DEFAULTS | {k: v for k, v in dict(options or {}).items() if k != "warm_start_duals"}
        cpu = float(opts.pop("max_cpu_time"))  # CPU s of this process, checked by the callback
        qp_name = str(opts.pop("qpsol", qpsol))
        key = ("casadi-sqp", qp_name, tuple(sorted((k, repr(v)) for k, v in opts.items())))
        t0 = time.perf_counter()
        if key not in nlp.cache:
            name = re.sub(r"[^A-Za-z0-9]+", "_", nlp.name).strip("_")
            cb = _Deadline(f"deadline_{qpsol}_{name}", nlp.nx, nlp.ng, int(np.asarray(nlp.p_value).size))
            sqp_opts = {
                "qpsol": qp_name,
                # the variant's QP defaults only for its own QP solver (a `qpsol` option picks another)
                "qpsol_options": _QP_DEFAULTS.get(qp_name, {}) | dict(opts.pop("qpsol_options", {})),
                "print_header": False,
                "print_iteration": False,
                "print_status": False,
                "print_time": False,
                "error_on_fail": False,
                "record_time": True,
                "iteration_callback": cb,
            } | opts
            solver = ca.nlpsol(
                f"sqp_{qp_name}_{name}", "sqpmethod", {"x": nlp.x, "f": nlp.f, "g": nlp.g, "p": nlp.p}, sqp_opts
            )
            nlp.cache[key] = (solver, cb)
        solver, cb = nlp.cache[key]
        build = time.perf_counter() - t0
        args: dict[str, Any] = {"x0": x0, "p": p, "lbx": nlp.lbx, "ubx": nlp.ubx, "lbg": nlp.lbg, "ubg": nlp.ubg}
        if lam_g0 is not None:
            args["lam_g0"] = lam_g0
        if lam_x0 is not None:
            args["lam_x0"] = lam_x0
        t1 = time.perf_counter()
        cb.deadline = time.process_time() + cpu
        try:
            with _quiet_stderr() as dumped:
                sol = solver(**args)
        except RuntimeError as exc:  # the QP solver failed and sqpmethod raised
            text = str(exc) + (
                f"\n(CasADi printed the failing QP's data, {dumped[0]} characters, to stderr; not kept)"
                if dumped[0]
                else ""
            )
            qp = re.findall(r"for '\w+' \[(\w+)\]", text)
            return SolverResult(
                "error",
                f"qp_failure: {qp[-1] if qp else qp_name} ({text.strip().splitlines()[-1].split(': ', 1)[-1]})",
                np.asarray(x0, float),
                float("nan"),
                0,
                time.perf_counter() - t1,
                build,
                message=text,
                cause="qp_failure",
            )
        dt = time.perf_counter() - t1
        try:
            st = solver.stats()
        except RuntimeError as exc:  # qrqp's stats can throw after a failed QP
            st = {"return_status": f"stats unavailable: {str(exc).strip().splitlines()[-1]}", "success": False}
        raw = str(st.get("return_status", "unknown"))
        status = status_of(raw, bool(st.get("success")))
        it = st.get("iterations", {})
        trace = [
            {"obj": float(o), "inf_pr": float(a), "inf_du": float(b)}
            for o, a, b in zip(it.get("obj", []), it.get("inf_pr", []), it.get("inf_du", []), strict=False)
        ]
        return SolverResult(
            status=status,
            raw_status=raw,
            x=np.asarray(sol["x"], float).ravel(),
            objective=float(sol["f"]),
            iterations=int(st.get("iter_count", len(trace))),
            solve_time=dt,
            build_time=build,
            lam_g=np.asarray(sol["lam_g"], float).ravel(),
            lam_x=np.asarray(sol["lam_x"], float).ravel(),
            trace=trace,
            evaluations={k.removeprefix("n_call_nlp_"): int(v) for k, v in st.items() if k.startswith("n_call_nlp_")},
        )

    return solve


solve_osqp = _make("osqp")
solve_qrqp = _make("qrqp")
