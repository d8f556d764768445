"""The SQP's quadratic subproblem, set up once with fixed sparsity and updated in place.

At an iterate x with Hessian model B (positive definite), gradient q = grad f(x) and
Jacobian J = dg/dx, the step d solves::

    min_d  1/2 d'B d + q'd   s.t.   lbg - g(x) <= J d <= ubg - g(x),   lbx - x <= d <= ubx - x

posed for OSQP as ``l <= A d <= u`` with ``A = [J; I]`` and ``P = triu(B)``. Its multipliers
``y = [y_g; y_x]`` follow OSQP's (and CasADi's) sign convention, ``B d + q + A'y = 0``: positive
on an active upper side, negative on an active lower side.

The elastic variant (``elastic=True``) adds slacks ``s+, s- >= 0`` to every constraint row,
``lbg - g <= J d + s+ - s- <= ubg - g``, and ``rho * sum(s+ + s-)`` to the objective: it is
feasible whatever the linearisation, and its multipliers are bounded by rho.

``OsqpQP`` keeps one OSQP instance per variant, set up on first use with the full sparsity
pattern (explicit zeros kept), then ``update(Px, Ax, q, l, u)`` and ``warm_start``. ``CvxpyQP``
builds the same QP in cvxpy (Clarabel) from scratch each time: the reference path.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any, Literal

import numpy as np
import scipy.sparse as sp

from problems.fields import check_field_types

OSQP_INFTY = 1e30


@dataclass
class QPResult:
    status: str  # "solved" | "solved_inaccurate" | "max_iter" | "primal_infeasible" | "dual_infeasible" | "error"
    d: np.ndarray
    y_g: np.ndarray
    y_x: np.ndarray
    slack: float  # elastic: sum(s+ + s-); else 0
    iterations: int
    setup_time: float  # s: pattern mapping, setup or update, warm start
    solve_time: float  # s: inside the QP solver
    fallback_from: str = ""  # status of the OSQP solve this result replaced ("" if none)
    polished: bool = True  # OSQP: its polish (the active-set KKT solve) succeeded; other solvers: True


def _ordered(rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int]) -> tuple[sp.csc_matrix, np.ndarray]:
    """CSC matrix with the given (unique) entries and ``order`` such that ``data = values[order]``."""
    marks = np.arange(1, rows.size + 1, dtype=float)
    m = sp.csc_matrix((marks, (rows, cols)), shape=shape)
    m.sort_indices()
    order = m.data.astype(np.int64) - 1
    return m, order


class Pattern:
    """Index maps from the Hessian model's entries and CasADi's Jacobian to OSQP's P and A = [J; I].

    ``p_rows, p_cols`` list the upper-triangle entries (unique, ``row <= col``) whose values the
    Hessian model produces in that order; ``p_values`` reorders them into P's CSC data.
    """

    def __init__(self, p_rows: np.ndarray, p_cols: np.ndarray, jac: sp.csc_matrix) -> None:
        m, n = jac.shape
        self.n, self.m = n, m
        assert np.all(p_rows <= p_cols)
        self.P0, self.p_order = _ordered(np.asarray(p_rows), np.asarray(p_cols), (n, n))
        self.p_rows, self.p_cols = np.asarray(p_rows)[self.p_order], np.asarray(p_cols)[self.p_order]
        j = jac.tocoo()
        ar = np.r_[j.row, m + np.arange(n)]
        ac = np.r_[j.col, np.arange(n)]
        self.A0, self.a_order = _ordered(ar, ac, (m + n, n))
        self.j_nnz = jac.nnz

    def hess_times(self, p_data: np.ndarray, d: np.ndarray) -> np.ndarray:
        """``B d`` from P's CSC data (the upper triangle of the symmetric B)."""
        U = sp.csc_matrix((p_data, self.P0.indices, self.P0.indptr), shape=self.P0.shape)
        return U @ d + U.T @ d - U.diagonal() * d

    def p_values(self, entry_values: np.ndarray) -> np.ndarray:
        return entry_values[self.p_order]

    def a_values(self, jac_data: np.ndarray) -> np.ndarray:
        return np.r_[jac_data, np.ones(self.n)][self.a_order]


@contextlib.contextmanager
def _quiet_stdout():
    """Silence C-level writes to stdout (file descriptor 1) for the duration."""
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def _bounds(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return np.where(np.isfinite(lo), lo, -OSQP_INFTY), np.where(np.isfinite(hi), hi, OSQP_INFTY)


_OSQP_STATUS = {
    "solved": "solved",
    "solved inaccurate": "solved_inaccurate",
    "maximum iterations reached": "max_iter",
    "primal infeasible": "primal_infeasible",
    "primal infeasible inaccurate": "primal_infeasible",
    "dual infeasible": "dual_infeasible",
    "dual infeasible inaccurate": "dual_infeasible",
    "run time limit reached": "max_iter",
    "problem non convex": "dual_infeasible",
}


class OsqpQP:
    """The subproblem through OSQP 1.x: set up once per variant, then updated in place."""

    def __init__(self, pattern: Pattern, settings: dict | None = None) -> None:
        self.pat = pattern
        self.settings = {
            "verbose": False,
            "polishing": True,
            "eps_abs": 1e-6,
            "eps_rel": 1e-6,
            "max_iter": 4000,
            "adaptive_rho": True,
        } | dict(settings or {})
        self._prob: dict[bool, object] = {}
        self._warm: dict[bool, tuple[np.ndarray, np.ndarray]] = {}
        self.eps: dict[bool, float] = {}  # the tolerance each variant's instance was last given

    def _elastic_matrices(self, P: sp.csc_matrix, A: sp.csc_matrix) -> tuple[sp.csc_matrix, sp.csc_matrix]:
        """P_e = diag(P, 0), A_e = [[J, I, -I], [I, 0, 0], [0, I, 0], [0, 0, I]], built column by column."""
        n, m = self.pat.n, self.pat.m
        Pe = sp.csc_matrix((P.data, P.indices, np.r_[P.indptr, np.full(2 * m, P.indptr[-1])]), shape=(n + 2 * m,) * 2)
        rows, vals = [A.indices], [A.data]
        for k in range(2 * m):  # slack column k: +-1 in constraint row k mod m, 1 in its own bound row
            rows.append(np.array([k % m, m + n + k]))
            vals.append(np.array([1.0 if k < m else -1.0, 1.0]))
        indptr = np.r_[A.indptr, A.indptr[-1] + 2 * np.arange(1, 2 * m + 1)]
        Ae = sp.csc_matrix((np.concatenate(vals), np.concatenate(rows), indptr), shape=(m + n + 2 * m, n + 2 * m))
        return Pe, Ae

    def solve(
        self,
        p_data: np.ndarray,
        q: np.ndarray,
        jac_data: np.ndarray,
        lg: np.ndarray,
        ug: np.ndarray,
        lx: np.ndarray,
        ux: np.ndarray,
        *,
        elastic: bool = False,
        rho: float = 0.0,
        eps: float | None = None,
        warm: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> QPResult:
        import osqp

        t0 = time.perf_counter()
        pat, n, m = self.pat, self.pat.n, self.pat.m
        a_data = pat.a_values(jac_data)
        lo, hi = _bounds(np.r_[lg, lx], np.r_[ug, ux])
        if elastic:
            q_full = np.r_[q, np.full(2 * m, rho)]
            lo, hi = np.r_[lo, np.zeros(2 * m)], np.r_[hi, np.full(2 * m, OSQP_INFTY)]
        else:
            q_full = q
        prob = self._prob.get(elastic)
        if prob is None:
            P = pat.P0.copy()
            P.data = p_data
            A = pat.A0.copy()
            A.data = a_data
            if elastic:
                P, A = self._elastic_matrices(P, A)
                # CSC column order: the base P and A entries come first, in the same order, then
                # the slack columns (constant +-1 entries): updates only rewrite the base part
                assert np.array_equal(P.data, p_data) and np.array_equal(A.data[: a_data.size], a_data)
                self._slack_fill = A.data[a_data.size :].copy()
            prob = osqp.OSQP()
            prob.setup(P, q_full, A, lo, hi, **self.settings)
            self._prob[elastic] = prob
        else:
            Ax = np.r_[a_data, self._slack_fill] if elastic else a_data
            prob.update(q=q_full, l=lo, u=hi, Px=p_data, Ax=Ax)
        if eps is not None and eps != self.eps.get(elastic):
            prob.update_settings(eps_abs=eps, eps_rel=eps)
            self.eps[elastic] = eps
        if warm is not None:
            wx, wy = warm
            if elastic:
                wx = np.r_[wx, np.zeros(2 * m)]
                wy = np.r_[wy, np.zeros(2 * m)]
            prob.warm_start(x=wx, y=wy)
        t1 = time.perf_counter()
        with _quiet_stdout():  # OSQP's polish prints "Polishing not needed" even with verbose off
            res = prob.solve(raise_error=False)
        t2 = time.perf_counter()
        status = _OSQP_STATUS.get(res.info.status, "error")
        x = np.asarray(res.x, float) if res.x is not None else np.full(n, np.nan)
        y = np.asarray(res.y, float) if res.y is not None else np.full(m + n, np.nan)
        slack = float(np.sum(x[n:])) if elastic else 0.0
        polished = int(res.info.status_polish) == 1  # OSQP_POLISH_SUCCESS (2: no active set, -1/-2: failed)
        return QPResult(
            status, x[:n], y[:m], y[m : m + n], slack, int(res.info.iter), t1 - t0, t2 - t1, polished=polished
        )


class CvxpyQP:
    """The same subproblem built in cvxpy and solved by Clarabel: slow, but assembled
    independently (the reference the tests hold the two QP layers to; not a run-time option)."""

    def __init__(self, pattern: Pattern, solver: str = "CLARABEL") -> None:
        self.pat = pattern
        self.solver = solver

    def solve(self, p_data, q, jac_data, lg, ug, lx, ux, *, elastic=False, rho=0.0, eps=None, warm=None) -> QPResult:
        import cvxpy as cp

        t0 = time.perf_counter()
        pat, n, m = self.pat, self.pat.n, self.pat.m
        # B from the upper triangle held in P's pattern
        U = sp.csc_matrix((p_data, (pat.p_rows, pat.p_cols)), shape=(n, n))
        B = U + sp.triu(U, 1).T
        J = sp.csc_matrix(
            (np.r_[jac_data, np.ones(n)][pat.a_order], pat.A0.indices, pat.A0.indptr), shape=pat.A0.shape
        )[:m]
        d = cp.Variable(n)
        obj = 0.5 * cp.quad_form(d, cp.psd_wrap(B)) + q @ d
        cons = []
        rows_g = J @ d
        s_p = s_m = None
        if elastic:
            s_p, s_m = cp.Variable(m, nonneg=True), cp.Variable(m, nonneg=True)
            rows_g = rows_g + s_p - s_m
            obj = obj + rho * cp.sum(s_p + s_m)
        eq = np.isfinite(lg) & np.isfinite(ug) & (lg == ug)
        lo = np.isfinite(lg) & ~eq
        hi = np.isfinite(ug) & ~eq
        c_eq = rows_g[np.flatnonzero(eq)] == lg[eq] if eq.any() else None
        c_lo = rows_g[np.flatnonzero(lo)] >= lg[lo] if lo.any() else None
        c_hi = rows_g[np.flatnonzero(hi)] <= ug[hi] if hi.any() else None
        fx_lo, fx_hi = np.isfinite(lx), np.isfinite(ux)
        b_lo = d[np.flatnonzero(fx_lo)] >= lx[fx_lo] if fx_lo.any() else None
        b_hi = d[np.flatnonzero(fx_hi)] <= ux[fx_hi] if fx_hi.any() else None
        cons = [c for c in (c_eq, c_lo, c_hi, b_lo, b_hi) if c is not None]
        prob = cp.Problem(cp.Minimize(obj), cons)
        t1 = time.perf_counter()
        try:
            prob.solve(solver=self.solver)
        except cp.error.SolverError:
            return QPResult("error", np.full(n, np.nan), np.full(m, np.nan), np.full(n, np.nan), 0.0, 0, t1 - t0, 0.0)
        t2 = time.perf_counter()
        status = {
            "optimal": "solved",
            "optimal_inaccurate": "solved_inaccurate",
            "infeasible": "primal_infeasible",
            "unbounded": "dual_infeasible",
        }.get(prob.status, "error")
        if status not in ("solved", "solved_inaccurate"):
            return QPResult(
                status, np.full(n, np.nan), np.full(m, np.nan), np.full(n, np.nan), 0.0, 0, t1 - t0, t2 - t1
            )
        y_g, y_x = np.zeros(m), np.zeros(n)
        # OSQP's convention: B d + q + A'y = 0 -> y = +dual on upper sides, -dual on lower sides
        if c_eq is not None:
            y_g[eq] = np.asarray(c_eq.dual_value).ravel()
        if c_lo is not None:
            y_g[lo] -= np.asarray(c_lo.dual_value).ravel()
        if c_hi is not None:
            y_g[hi] += np.asarray(c_hi.dual_value).ravel()
        if b_lo is not None:
            y_x[fx_lo] -= np.asarray(b_lo.dual_value).ravel()
        if b_hi is not None:
            y_x[fx_hi] += np.asarray(b_hi.dual_value).ravel()
        slack = float(np.sum(s_p.value + s_m.value)) if elastic else 0.0
        iters = int(prob.solver_stats.num_iters or 0)
        return QPResult(status, np.asarray(d.value).ravel(), y_g, y_x, slack, iters, t1 - t0, t2 - t1)


class ClarabelQP:
    """The subproblem through Clarabel's own API (interior point): robust where ADMM stalls.

    Rows ``l <= a d <= u`` become cone constraints ``a d + s = b``: equalities in the zero
    cone, each finite upper side ``a d + s = u`` and lower side ``-a d + s = -l`` with
    ``s >= 0``; the elastic variant adds the slack columns as for OSQP. Clarabel's duals
    ``z`` satisfy ``P d + q + A'z = 0``, so ``y = z`` on upper sides and ``-z`` on lower ones.
    """

    def __init__(self, pattern: Pattern, settings: dict | None = None) -> None:
        self.pat = pattern
        # without iterative refinement an interior-point iteration costs half as much, and the
        # solves still meet these tolerances (docs/decisions/sqp.md)
        self.settings = {
            "verbose": False,
            "tol_gap_abs": 1e-9,
            "tol_gap_rel": 1e-9,
            "tol_feas": 1e-9,
            "iterative_refinement_enable": False,
        } | dict(settings or {})
        self._elastic_cache: dict = {}

    def solve(self, p_data, q, jac_data, lg, ug, lx, ux, *, elastic=False, rho=0.0, eps=None, warm=None) -> QPResult:
        import clarabel

        t0 = time.perf_counter()
        pat, n, m = self.pat, self.pat.n, self.pat.m
        P = pat.P0.copy()
        P.data = p_data
        A = pat.A0.copy()
        A.data = pat.a_values(jac_data)
        lo, hi = np.r_[lg, lx], np.r_[ug, ux]
        q_full = q
        if elastic:
            P, A = OsqpQP._elastic_matrices(self, P, A)
            lo, hi = np.r_[lo, np.zeros(2 * m)], np.r_[hi, np.full(2 * m, np.inf)]
            q_full = np.r_[q, np.full(2 * m, rho)]
        eq = np.isfinite(lo) & np.isfinite(hi) & (lo == hi)
        up = np.isfinite(hi) & ~eq
        dn = np.isfinite(lo) & ~eq
        ie, iu, il = np.flatnonzero(eq), np.flatnonzero(up), np.flatnonzero(dn)
        Acsr = A.tocsr()
        Ac = sp.vstack([Acsr[ie], Acsr[iu], -Acsr[il]], format="csc")
        b = np.r_[lo[ie], hi[iu], -lo[il]]
        cones = [clarabel.ZeroConeT(ie.size), clarabel.NonnegativeConeT(iu.size + il.size)]
        settings = clarabel.DefaultSettings()
        for k, v in self.settings.items():
            setattr(settings, k, v)
        solver = clarabel.DefaultSolver(sp.triu(P, format="csc"), q_full, Ac, b, cones, settings)
        t1 = time.perf_counter()
        sol = solver.solve()
        t2 = time.perf_counter()
        name = str(sol.status).split(".")[-1]
        status = {
            "Solved": "solved",
            "AlmostSolved": "solved_inaccurate",
            "PrimalInfeasible": "primal_infeasible",
            "AlmostPrimalInfeasible": "primal_infeasible",
            "DualInfeasible": "dual_infeasible",
            "AlmostDualInfeasible": "dual_infeasible",
            "MaxIterations": "max_iter",
            "MaxTime": "max_iter",
        }.get(name, "error")
        x = np.asarray(sol.x, float)
        z = np.asarray(sol.z, float)
        y = np.zeros(lo.size)
        y[ie] = z[: ie.size]
        y[iu] += z[ie.size : ie.size + iu.size]
        y[il] -= z[ie.size + iu.size :]
        slack = float(np.sum(x[n:])) if elastic else 0.0
        return QPResult(status, x[:n], y[:m], y[m : m + n], slack, int(sol.iterations), t1 - t0, t2 - t1)


QP_OK = ("solved", "solved_inaccurate")
QP_SKIP_GROWTH = 16  # a skip period doubles while OSQP fails right after one, up to this many times ``skip``


@dataclass(frozen=True)
class QPOptions:
    """The SQP's QP layer (``options.qp``): the primary solver, the fallback for the subproblems
    it stalls on, and the tolerance range of the primary."""

    solver: Literal["osqp", "clarabel"] = "osqp"
    osqp: Mapping[str, Any] = field(default_factory=dict)  # extra OSQP settings
    eps_max: float = 1e-4  # OSQP's eps_abs = eps_rel = clip(0.1 r, eps_min, eps_max), r the KKT residual
    eps_min: float = 1e-8
    projection: bool = True  # remove the QP step's residual in the linearised rows by a least-norm correction
    fallback: Literal["clarabel"] | None = "clarabel"  # re-solves an OSQP subproblem that stalls (None: off)
    stalls: int = 2  # after this many consecutive OSQP stalls of a QP variant (0: never) ...
    skip: int = 5  # ... the next this many solves of that variant go straight to the fallback
    # an OSQP "solved" whose polish failed counts as a stall: True, False, or "auto" (True when
    # every Hessian block is eigenvalue-convexified, no large blocks)
    require_polish: bool | Literal["auto"] = "auto"

    def __post_init__(self) -> None:
        check_field_types(self, "options.qp")

    @classmethod
    def from_value(cls, value: QPOptions | Mapping[str, Any]) -> QPOptions:
        if isinstance(value, QPOptions):
            return value
        if not isinstance(value, Mapping):
            raise ValueError(f"options.qp: expected a table of QP options, got {value!r}")
        unknown = sorted(set(value) - {f.name for f in fields(cls)})
        if unknown:
            raise ValueError(f"options.qp.{unknown[0]}: unknown; QP options are {sorted(f.name for f in fields(cls))}")
        return cls(**dict(value))


class FallbackQP:
    """A primary QP solver with a fallback, and the policy between them for one SQP run.

    An OSQP solve that does not end ``solved`` (ADMM stalls on degenerate subproblems), or
    ends unpolished while ``require_polish``, is re-solved by the fallback (Clarabel); the
    result records ``fallback_from``. After ``stalls`` consecutive stalls of a variant (plain
    or elastic) its next ``skip`` solves go to the fallback directly (``"skipped"``), then the
    primary again; when that first solve fails too, the next skip period is twice as long (at
    most ``QP_SKIP_GROWTH x skip``), and a clean primary solve resets it.
    """

    @classmethod
    def for_pattern(cls, pattern: Pattern, opts: QPOptions, require_polish: bool, on_time=None) -> FallbackQP:
        """Fresh solvers on ``pattern``: ``opts.solver`` as the primary, Clarabel as the
        fallback when the primary is OSQP and ``opts.fallback`` asks for it."""
        primary = OsqpQP(pattern, opts.osqp) if opts.solver == "osqp" else ClarabelQP(pattern)
        fallback = ClarabelQP(pattern) if opts.solver == "osqp" and opts.fallback == "clarabel" else None
        return cls(primary, fallback, opts, require_polish, on_time)

    def __init__(self, primary, fallback, opts: QPOptions, require_polish: bool, on_time=None) -> None:
        self.primary, self.fallback = primary, fallback
        self.require_polish = require_polish
        self.stall_limit, self.skip = int(opts.stalls), int(opts.skip)
        self.on_time = on_time or (lambda key, dt: None)  # called with ("qp_setup" | "qp_solve", s)
        self.fallbacks = 0  # results taken from the fallback
        self._stalls = {False: 0, True: 0}  # consecutive primary stalls per variant (plain, elastic)
        self._skips = {False: 0, True: 0}  # solves of a variant left to go straight to the fallback
        self._skip_len = {False: self.skip, True: self.skip}
        self._retry = {False: False, True: False}  # the next primary solve is the first after a skip period

    def _timed(self, res: QPResult) -> QPResult:
        self.on_time("qp_setup", res.setup_time)
        self.on_time("qp_solve", res.solve_time)
        return res

    def _from_fallback(self, args, elastic: bool, rho: float, eps, from_status: str) -> QPResult | None:
        fb = self._timed(self.fallback.solve(*args, elastic=elastic, rho=rho, eps=eps))
        if fb.status in QP_OK + ("primal_infeasible",) and np.all(np.isfinite(fb.d)):
            self.fallbacks += 1
            fb.fallback_from = from_status
            return fb
        return None

    def solve(self, p_data, q, jac_data, lg, ug, lx, ux, *, elastic=False, rho=0.0, eps=None, warm=None) -> QPResult:
        args = (p_data, q, jac_data, lg, ug, lx, ux)
        if self.fallback is not None and self._skips[elastic] > 0:
            self._skips[elastic] -= 1
            self._retry[elastic] = self._skips[elastic] == 0
            res = self._from_fallback(args, elastic, rho, eps, "skipped")
            if res is not None:
                return res
        res = self._timed(self.primary.solve(*args, elastic=elastic, rho=rho, eps=eps, warm=warm))
        if self.fallback is None:
            return res
        ok = res.status == "solved" and (res.polished or not self.require_polish) and np.all(np.isfinite(res.d))
        if ok:
            self._stalls[elastic], self._skip_len[elastic] = 0, self.skip
        elif self._retry[elastic]:  # failed again right after a skip period
            self._skip_len[elastic] = min(2 * self._skip_len[elastic], QP_SKIP_GROWTH * self.skip)
            self._skips[elastic], self._stalls[elastic] = self._skip_len[elastic], 0
        else:
            self._stalls[elastic] += 1
            if self._stalls[elastic] >= self.stall_limit > 0:
                self._skips[elastic], self._stalls[elastic] = self._skip_len[elastic], 0
        self._retry[elastic] = False
        if not ok:
            from_status = res.status if res.status != "solved" else "unpolished"
            res = self._from_fallback(args, elastic, rho, eps, from_status) or res
        return res
