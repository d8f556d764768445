"""A sparse, globalised SQP method: the exact Hessian convexified block by block, OSQP subproblems
(Clarabel as fallback), an l1 merit function with backtracking and second-order correction, and an
elastic QP.

For ``min f(x) s.t. lbg <= g(x) <= ubg, lbx <= x <= ubx`` (CasADi's NLP form) iterate:

1. Hessian model ``B``: ``H = hess_x (f + lam_g' g)`` convexified per Hessian block
   (negative eigenvalues mirrored and scaled, ``mirror_scale |w|``, at least
   ``hessian_floor``). ``hessian_multiplier_cap`` clips the ``lam_g`` used in ``H`` (a bounded
   ``B``, as the l1-merit SQP theory assumes; the KKT test uses the true multipliers).
   With ``augment_equalities`` (default) each small block first gets ``rho_b A_b'A_b``, ``A_b``
   the equality rows lying inside it (``ConvexifiedHessian.attach_rows``): the QP's solution is
   unchanged, only the curvature in those rows' null space is modified, and the QP's
   multipliers are corrected by ``rho J d``. Components larger than ``block_max`` get the
   per-variable Gershgorin shift to diagonal dominance.
2. QP (``solvers.sqp.qp``): the step ``d`` and multipliers ``y`` of the linearised problem;
   the OSQP tolerance is tightened with the KKT residual, ``eps = clip(0.1 r, eps_min, eps_max)``.
   OSQP meets eps in absolute residuals, so with ``qp.projection`` (default) a least-norm
   correction puts the equality rows and the rows the step violates back on their bounds
   (``_project_linearised``).
   An OSQP solve that does not end ``solved`` (ADMM stalls on these degenerate QPs), or with
   ``qp.require_polish`` ends ``solved`` but unpolished, is re-solved by Clarabel
   (``qp.fallback``, ``FallbackQP``; the trace records ``qp_fallback_from``, ``"unpolished"`` for the latter).
   Unpolished counts because the relaxed pushing QPs are nearly flat in the contact
   variables, OSQP's polish fails on almost all of them and its ADMM point is then far from
   the QP's solution; the default ``"auto"`` requires the polish when every Hessian block is
   eigenvalue-convexified (Euler, MacMPEC), not when large blocks get a shift (collocation),
   where exact solutions of the shifted model slow the SQP down (docs/sqp.md). After
   ``qp.stalls`` consecutive stalls of a QP variant (plain or elastic) the next ``qp.skip``
   solves of it go to Clarabel directly (``qp_fallback_from = "skipped"``), then OSQP again;
   when that first OSQP solve fails too, the next skip period is twice as long (at most
   ``QP_SKIP_GROWTH`` x ``qp.skip``), and a clean OSQP solve resets it.
   If the QP is infeasible, fails, or its multipliers exceed ``elastic_limit``, the elastic
   QP (l1-relaxed rows, weight rho = nu) is solved instead; it always has a solution.
3. Penalty (``_penalty_update``): ``nu >= margin (grad f'd + d'Bd/2) / (0.9 |c|_1)``
   (Nocedal & Wright 18.36), so the step descends the merit, and halved while that holds;
   in elastic mode by steering (Byrd, Nocedal & Waltz 2008): nu x10 (at most 3 times per
   iteration) until the step removes a tenth of the linearised violation that the
   feasibility QP (``min d'Bd/2 + steering_weight |slack|_1``) shows removable. With the
   default weight 1 a stiff ``B`` hides removable violation (the QP trades it against
   curvature); ``steering_weight = 1e6`` makes it the least linearised violation. The elastic
   QP's weight starts at ``max(nu, elastic_weight)``.
4. Line search on ``phi(x) = f(x) + nu |viol(g(x))|_1``: accept ``x + alpha d`` when
   ``phi(x + alpha d) <= phi(x) + armijo alpha D`` with ``D = grad f' d - nu (viol - viol_lin)``
   (the directional derivative's upper bound; ``viol_lin`` is the l1 violation of the
   linearised rows at the step actually returned, elastic or not).
   A rejected full step first tries a second-order correction: the QP re-solved with the
   rows' curvature at ``x + d`` (``second_order_correction="qp"``, default), or a least-norm
   correction that moves the rows the step holds back to their linearised values
   (``"projection"``, ``_soc_projection``; exact where an OSQP re-solve returns noise).
   If alpha falls below ``min_step``, the QP tolerance is cut
   100x (an inexact QP step need not descend) and the proximal term raised (shorter steps),
   at most ``max_line_search_failures`` times in a row; then the
   run stops with ``raw_status="line search failed"``. No step is taken without the test.
   The proximal term ``mu`` is divided by 10 after a full step and multiplied by
   ``prox_increase`` (3) after a backtracked one (with 10, half the steps backtracked on the
   seed task pushed ``mu`` to its cap).
5. Multipliers ``lam <- lam + alpha (y - lam)``, or the QP's ``y`` outright after a short step
   when it fits the KKT conditions at the new point better (the blend lags behind ``y``).

Termination (``converged``): primal infeasibility ``<= tol_pr``, stationarity
``|grad f + J' lam_g + lam_x|_inf <= tol_du * s_d`` and multiplier complementarity
``<= tol_comp * s_d`` (``s_d`` is Ipopt's multiplier scaling, ``max(100, mean|lam|)/100``).
Or ``converged`` at an acceptable level (raw status says so): ``acceptable_iter``
consecutive iterates with ``pr <= acceptable_pr``, ``du <= acceptable_du * s_d`` and
``comp <= acceptable_comp * s_d`` (as Ipopt's acceptable termination; the validator still
judges the point). Limits: ``max_iter`` and ``max_cpu_time``.

Trace per iteration: objective, merit, step length, penalty, tau, primal and dual residuals,
complementarity, QP status / iterations / elastic flag, and times (s) of function evaluations,
convexification, QP set-up/update, QP solve, and the rest (Python overhead).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any, Literal

import numpy as np

from problems.fields import check_field_types
from problems.mpcc import NLP
from solvers.sqp.hessian import ConvexifiedHessian
from solvers.sqp.qp import QP_OK, FallbackQP, Pattern, QPOptions, QPResult


@dataclass(frozen=True)
class SQPOptions:
    """The SQP's options, checked on construction (:meth:`from_mapping` also rejects unknown
    names). Units: CPU seconds for ``max_cpu_time``; tolerances in the NLP's own units."""

    # termination
    max_iter: int = 1000
    max_cpu_time: float = 600.0  # s
    tol_pr: float = 1e-8
    tol_du: float = 1e-6
    tol_comp: float = 1e-8
    acceptable_iter: int = 10  # stop ("acceptable level") after this many consecutive acceptable iterates
    acceptable_pr: float = 1e-8
    acceptable_du: float = 1e-4  # times s_d
    acceptable_comp: float = 1e-6  # times s_d
    # Hessian model
    block_max: int = 64  # components up to this size are convexified by eigenvalue modification (larger: Gershgorin)
    hessian_floor: float = 1e-8  # smallest eigenvalue of a convexified block
    mirror_scale: float = 0.1  # a negative block eigenvalue w becomes max(s |w|, hessian_floor) (1: the full mirror)
    augment_equalities: bool = True  # add rho_b A_b'A_b (the block's own equality rows) before the mirror
    hessian_multiplier_cap: float = math.inf  # the model uses lam_g clipped to +-this (a bounded B; inf: off)
    prox_init: float = 1e-2  # proximal term mu I added to B: / 10 after a full step, x prox_increase after a short one
    prox_min: float = 1e-8
    prox_increase: float = 3.0
    prox_max: float = 1e6
    # QP subproblem: solver, fallback and tolerances (a table, e.g. ``qp = {solver = "clarabel"}``)
    qp: QPOptions = field(default_factory=QPOptions)
    # penalty and elastic mode
    penalty_init: float = 1.0
    penalty_margin: float = 1.5
    penalty_max: float = 1e12
    elastic_limit: float = 1e8  # QP multipliers above this send the step to the elastic QP
    elastic_weight: float = 1.0  # least l1 weight nu of the elastic QP's slacks (SNOPT's "elastic weight" is 1e4)
    steering_weight: float = 1.0  # slack weight of the steering rule's feasibility QP
    # line search
    armijo: float = 1e-4
    backtrack: float = 0.5
    min_step: float = 1e-8
    max_line_search_failures: int = 4
    second_order_correction: Literal["qp", "projection", "off"] = "qp"  # "projection": least-norm, one sparse LU

    def __post_init__(self) -> None:
        object.__setattr__(self, "qp", QPOptions.from_value(self.qp))
        check_field_types(self, "options")
        for name in ("steering_weight", "elastic_weight", "mirror_scale", "hessian_multiplier_cap"):
            if not float(getattr(self, name)) > 0:
                raise ValueError(f"options.{name}: {getattr(self, name)!r} must be > 0 (sqp)")
        if not self.prox_increase >= 1:
            raise ValueError(f"options.prox_increase: {self.prox_increase!r} must be >= 1 (sqp)")
        if not self.block_max >= 1:
            raise ValueError(f"options.block_max: {self.block_max!r} must be >= 1 (sqp)")

    @classmethod
    def from_mapping(cls, options: Mapping[str, Any] | None) -> SQPOptions:
        options = dict(options or {})
        unknown = sorted(set(options) - {f.name for f in fields(cls)})
        if unknown:
            raise ValueError(f"sqp option {unknown[0]!r} is unknown; options are {sorted(DEFAULTS)}")
        return cls(**options)


DEFAULTS: dict[str, Any] = {f.name: getattr(SQPOptions(), f.name) for f in fields(SQPOptions)}


@dataclass
class KKT:
    pr: float  # max violation of rows and bounds
    du: float  # |grad L|_inf
    comp: float  # max |lam_i| * slack_i (wrong-signed multipliers count in full)
    scale: float  # s_d


def _side_residual(lam: np.ndarray, val: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    up = lam > 0
    slack_hi = np.where(np.isfinite(hi), hi - val, np.inf)
    slack_lo = np.where(np.isfinite(lo), val - lo, np.inf)
    slack = np.where(up, slack_hi, slack_lo)
    eq = np.isfinite(lo) & np.isfinite(hi) & (lo == hi)
    finite = np.isfinite(slack)
    r = np.abs(lam).copy()  # a multiplier on a side without a bound counts in full
    r[finite] *= np.maximum(slack[finite], 0.0)
    return np.where(eq, 0.0, r)


def kkt_residuals(nlp: NLP, x, grad, g, J, lam_g, lam_x) -> KKT:
    """The NLP's KKT residuals at (x, lam) from values already evaluated."""
    pr = max(
        np.max(np.maximum(nlp.lbx - x, 0), initial=0.0),
        np.max(np.maximum(x - nlp.ubx, 0), initial=0.0),
        np.max(np.maximum(nlp.lbg - g, 0), initial=0.0),
        np.max(np.maximum(g - nlp.ubg, 0), initial=0.0),
    )
    r = grad + (J.T @ lam_g if nlp.ng else 0.0) + lam_x
    comp = max(
        np.max(_side_residual(lam_g, g, nlp.lbg, nlp.ubg), initial=0.0),
        np.max(_side_residual(lam_x, x, nlp.lbx, nlp.ubx), initial=0.0),
    )
    s_max = 100.0
    s_d = max(s_max, (np.sum(np.abs(lam_g)) + np.sum(np.abs(lam_x))) / max(nlp.ng + nlp.nx, 1)) / s_max
    return KKT(float(pr), float(np.max(np.abs(r), initial=0.0)), float(comp), float(s_d))


def _l1_violation(nlp: NLP, g: np.ndarray) -> float:
    return float(np.sum(np.maximum(nlp.lbg - g, 0)) + np.sum(np.maximum(g - nlp.ubg, 0)))


@dataclass
class StepTest:
    """Armijo acceptance of a trial point (objective ``ft``, l1 violation ``th``) on the merit
    ``phi = f + nu |viol|_1``, with the directional derivative bound ``D``."""

    phi0: float
    D: float
    nu: float
    armijo: float

    def __call__(self, ft: float, th: float, alpha: float) -> bool:
        if not (np.isfinite(ft) and np.isfinite(th)):
            return False
        phit = ft + self.nu * th
        return phit <= self.phi0 + self.armijo * alpha * min(self.D, 0.0) and (self.D < 0 or phit < self.phi0)


class Timer:
    def __init__(self) -> None:
        self.t: dict[str, float] = {"eval": 0.0, "convexify": 0.0, "qp_setup": 0.0, "qp_solve": 0.0}

    def add(self, key: str, dt: float) -> None:
        self.t[key] += dt


def sqp(nlp: NLP, x0: np.ndarray, p: np.ndarray, lam_g0=None, lam_x0=None, options=None) -> dict[str, Any]:
    """Run the method; returns a dict with status, raw_status, x, multipliers, trace and timings."""
    run = _Run(nlp, x0, p, lam_g0, lam_x0, SQPOptions.from_mapping(options))
    while not run.terminated():
        run.it += 1
        run.iterate()
    return run.result()


@dataclass
class _Step:
    """One iteration's step: the QP's answer ``res`` (its ``d`` possibly corrected), whether it
    came from the elastic QP, the first QP's status, and the linearised l1 violation."""

    res: QPResult
    elastic: bool
    first_status: str
    viol: float = 0.0  # l1 violation at x
    viol_lin: float = 0.0  # of the linearised rows at x + d


class _Run:
    """The state of one SQP run (iterate, multipliers, penalty, proximal term, QP tolerance
    factor, trace) and the method's steps of the module docstring, one method each."""

    def __init__(self, nlp: NLP, x0, p, lam_g0, lam_x0, opts: SQPOptions) -> None:
        self.nlp, self.p, self.opts = nlp, p, opts
        self.t_start = time.perf_counter()
        self.deadline = time.process_time() + float(opts.max_cpu_time)  # CPU s of this process
        self.F = nlp.functions
        self.n, self.m = nlp.nx, nlp.ng
        self.timer = Timer()
        self._setup_structure()
        m = self.m
        self.x = np.clip(np.asarray(x0, float), nlp.lbx, nlp.ubx)
        self.lam_g = np.zeros(m) if lam_g0 is None else np.asarray(lam_g0, float).copy()
        self.lam_x = np.zeros(self.n) if lam_x0 is None else np.asarray(lam_x0, float).copy()
        self.f = self.timed("eval", self.F.objective, self.x, p)
        self.grad = self.timed("eval", self.F.gradient, self.x, p)
        self.g = self.timed("eval", self.F.constraints, self.x, p) if m else np.zeros(0)
        self.J = self.timed("eval", self.F.jacobian, self.x, p) if m else None
        self.jac_data = self.J.data if m else np.zeros(0)
        self.nu = float(opts.penalty_init)
        self.prox = float(opts.prox_init)  # proximal term mu I (Levenberg-Marquardt): adapted by the line search
        self.ls_failures = 0
        self.eps_scale = 1.0  # QP tolerance factor: /100 after a failed line search, back x10 per full step
        self.warm = None
        self.trace: list[dict[str, float]] = []
        self.status, self.raw = "max_iter", "iteration limit"
        self.it = 0
        self.n_acceptable = 0
        self.acceptable = False
        self.stop = False

    # ---------------------------------------------------------------- set-up (patterns, QP object)
    def _setup_structure(self) -> None:
        """The sparsity pattern and the Hessian model's block structure, cached on the NLP; the QP
        solvers' workspaces are fresh for every run, so a run never depends on the one before it."""
        t0 = time.perf_counter()
        nlp, opts, F, m, p = self.nlp, self.opts, self.F, self.m, self.p
        ckey = ("sqp", int(opts.block_max), float(opts.hessian_floor), float(opts.mirror_scale))
        ckey += (bool(opts.augment_equalities),)
        if ckey not in nlp.cache:
            import scipy.sparse as sp

            jp = F.jacobian(nlp.x0, p) if m else sp.csc_matrix((0, self.n))
            model = ConvexifiedHessian(
                F.hessian(nlp.x0, p, 1.0, np.zeros(m)),
                block_max=int(opts.block_max),
                floor=float(opts.hessian_floor),
                mirror_scale=float(opts.mirror_scale),
            )
            if opts.augment_equalities and m:
                model.attach_rows(jp, nlp.lbg == nlp.ubg)
            nlp.cache[ckey] = (Pattern(model.rows, model.cols, jp), model)
        self.pattern, self.model = nlp.cache[ckey]
        require_polish = opts.qp.require_polish
        if require_polish == "auto":  # exact QP solutions of the block-convexified model; not of a shifted one
            require_polish = self.model.big_index.size == 0
        self.qp_layer = FallbackQP.for_pattern(self.pattern, opts.qp, require_polish, on_time=self.timer.add)
        self.build_time = time.perf_counter() - t0

    def timed(self, key, fn, *a, **kw):
        t0 = time.perf_counter()
        out = fn(*a, **kw)
        self.timer.add(key, time.perf_counter() - t0)
        return out

    def eval_fg(self, xt):
        return self.timed("eval", self.F.objective, xt, self.p), (
            self.timed("eval", self.F.constraints, xt, self.p) if self.m else np.zeros(0)
        )

    def row_rho(self) -> np.ndarray | None:
        """rho per constraint row of the current row augmentation (None: not augmented)."""
        return getattr(self.model, "row_rho", None) if self.opts.augment_equalities else None

    def solve_qp(self, p_data, lg, ug, elastic=False, eps=None, q=None, rho=None) -> QPResult:
        nlp, x = self.nlp, self.x
        q = self.grad if q is None else q
        rho = self.nu if rho is None else rho
        lx, ux = nlp.lbx - x, nlp.ubx - x
        kw = {"elastic": elastic, "rho": rho, "eps": eps, "warm": self.warm}
        res = self.qp_layer.solve(p_data, q, self.jac_data, lg, ug, lx, ux, **kw)
        rho_rows = self.row_rho()
        if rho_rows is not None and self.m and np.all(np.isfinite(res.d)):
            res.y_g = res.y_g + rho_rows * (self.J @ res.d)  # the multipliers of the QP without rho |A d|^2
        return res

    def aug_curvature(self, d: np.ndarray) -> float:
        """``d' (rho A'A) d``: the part of ``d'Bd`` that the row augmentation adds."""
        rho_rows = self.row_rho()
        return float(np.sum(rho_rows * (self.J @ d) ** 2)) if rho_rows is not None and self.m else 0.0

    # ---------------------------------------------------------------- termination
    def terminated(self) -> bool:
        """The KKT test, the acceptable level and the limits, at the current iterate."""
        if self.stop:
            return True
        opts, nlp = self.opts, self.nlp
        J = self.J if self.m else np.zeros((0, self.n))
        self.kkt = kkt = kkt_residuals(nlp, self.x, self.grad, self.g, J, self.lam_g, self.lam_x)
        if self.trace:
            self.trace[-1] |= {"inf_pr": kkt.pr, "inf_du": kkt.du, "comp": kkt.comp}
        if kkt.pr <= opts.tol_pr and kkt.du <= opts.tol_du * kkt.scale and kkt.comp <= opts.tol_comp * kkt.scale:
            self.status, self.raw = "converged", "KKT tolerances met"
            return True
        self.acceptable = (
            kkt.pr <= opts.acceptable_pr
            and kkt.du <= opts.acceptable_du * kkt.scale
            and kkt.comp <= opts.acceptable_comp * kkt.scale
        )
        self.n_acceptable = self.n_acceptable + 1 if self.acceptable else 0
        if self.n_acceptable >= int(opts.acceptable_iter) > 0:
            self.status, self.raw = "converged", f"acceptable level ({self.n_acceptable} iterations)"
            return True
        if self.it >= int(opts.max_iter):
            return True
        if time.process_time() > self.deadline:
            self.status, self.raw = "timeout", "CPU-time limit"
            return True
        return False

    # ---------------------------------------------------------------- one iteration
    def iterate(self) -> None:
        """Hessian model, QP step, its correction, penalty, line search, then accept or reject."""
        self.t_it = time.perf_counter()
        self.tt0 = dict(self.timer.t)
        p_data = self.hessian_model()
        if p_data is None:
            return
        qp_opts = self.opts.qp
        eps = float(np.clip(0.1 * max(self.kkt.pr, self.kkt.du) * self.eps_scale, qp_opts.eps_min, qp_opts.eps_max))
        step = self.qp_step(p_data, eps)
        if step is None:
            return
        self.correct(step)
        nu_merit = self.penalty(step, p_data)
        phi0 = self.f + nu_merit * step.viol
        D = float(self.grad @ step.res.d) - nu_merit * (step.viol - step.viol_lin)
        found = self.line_search(step, p_data, eps, StepTest(phi0, D, nu_merit, float(self.opts.armijo)))
        # the step the trace records: the corrected one where the correction was taken
        info = _step_info(step.first_status, D, step.viol, step.res.d) | {"viol1_lin": step.viol_lin}
        if found is None:
            self.reject(step, phi0, info)
        else:
            self.accept(step, phi0, info, *found)

    # ------------------------------------------------------------ Hessian model
    def hessian_model(self) -> np.ndarray | None:
        """The convexified Hessian's QP values (None, and the run stopped, if that failed)."""
        opts = self.opts
        try:
            lam_h = np.clip(self.lam_g, -opts.hessian_multiplier_cap, opts.hessian_multiplier_cap)
            h_data = self.timed("eval", self.F.hessian, self.x, self.p, 1.0, lam_h).data
            kw = {"J_data": self.jac_data} if opts.augment_equalities and self.m else {}
            p_data = self.pattern.p_values(self.timed("convexify", self.model.values, h_data, self.prox, **kw))
            self.tau = self.model.tau
        except np.linalg.LinAlgError as exc:
            self.status, self.raw, self.stop = "error", f"convexification failed: {exc}", True
            return None
        return p_data

    # ------------------------------------------------------------ QP subproblem
    def qp_step(self, p_data: np.ndarray, eps: float) -> _Step | None:
        """The QP's step; the elastic QP with the steering rule when the QP fails, is infeasible
        or has multipliers above ``elastic_limit``. None (the run stopped) if no step comes."""
        opts, nlp, g, n = self.opts, self.nlp, self.g, self.n
        lg, ug = nlp.lbg - g, nlp.ubg - g
        res = self.solve_qp(p_data, lg, ug, eps=eps)
        elastic = False
        big = res.status in QP_OK and np.max(np.abs(res.y_g), initial=0.0) > opts.elastic_limit
        first_status = res.status + (" (multipliers too large)" if big else "")
        if res.status not in QP_OK or big or not np.all(np.isfinite(res.d)):
            self.nu = max(self.nu, float(opts.elastic_weight))
            res = self.solve_qp(p_data, lg, ug, elastic=True, eps=eps)
            elastic = True
            # steering (Byrd, Nocedal & Waltz 2008): the least linearised violation reachable
            # in this model, then nu raised (x10, at most 3 times) until the step removes at
            # least a tenth of what is removable; no raise when nothing can be removed
            feas = self.solve_qp(p_data, lg, ug, elastic=True, eps=eps, q=np.zeros(n), rho=float(opts.steering_weight))
            if feas.status in QP_OK:
                v0 = _l1_violation(nlp, g)
                target = v0 - 0.1 * max(v0 - feas.slack, 0.0)
                for _ in range(3):
                    if res.status in QP_OK and res.slack <= target + 1e-12 or self.nu >= opts.penalty_max:
                        break
                    self.nu = min(10.0 * self.nu, opts.penalty_max)
                    res = self.solve_qp(p_data, lg, ug, elastic=True, eps=eps)
        if res.status not in QP_OK + ("max_iter",) or not np.all(np.isfinite(res.d)):
            self.status, self.raw = "error", f"QP subproblem {res.status}" + (" (elastic)" if elastic else "")
            self.stop = True
            return None
        return _Step(res, elastic, first_status)

    # ------------------------------------------------------------ QP accuracy
    def correct(self, step: _Step) -> None:
        """OSQP meets eps in the residuals, so the step may violate the linearised rows by up to
        eps each: near feasibility that is more than the violation itself, and the merit
        rejects the step. With qp.projection (the default), correct the step by a least-norm
        projection."""
        nlp, g, J = self.nlp, self.g, self.J
        step.viol = _l1_violation(nlp, g)
        step.viol_lin = _l1_violation(nlp, g + J @ step.res.d) if self.m else 0.0
        if self.opts.qp.projection and self.m and step.viol_lin > 0.0:
            d_proj = _project_linearised(nlp, g, J, step.res.d)
            v_proj = _l1_violation(nlp, g + J @ d_proj)
            if v_proj < step.viol_lin:
                step.res.d, step.viol_lin = d_proj, v_proj

    # ------------------------------------------------------------ penalty and merit
    def penalty(self, step: _Step, p_data: np.ndarray) -> float:
        """The merit's penalty for this step (``_penalty_update`` after a non-elastic QP)."""
        if self.m and not step.elastic:
            d = step.res.d
            viol_removed = max(step.viol - step.viol_lin, 0.0)
            nu = _penalty_update(
                self.nu, self.opts, step.res, self.grad, d, p_data, self.pattern, viol_removed, self.aug_curvature(d)
            )
            self.nu = min(nu, self.opts.penalty_max)
        return self.nu

    # ------------------------------------------------------------ line search
    def line_search(self, step: _Step, p_data, eps: float, check: StepTest):
        """Backtracking on the merit, with a second-order correction of a rejected full step.
        Returns (x, f, g, step length, whether the correction was taken) or None."""
        opts, nlp, x, g, J, m = self.opts, self.nlp, self.x, self.g, self.J, self.m
        res, d = step.res, step.res.d
        lg, ug = nlp.lbg - g, nlp.ubg - g
        alpha = 1.0
        while alpha >= opts.min_step:
            xt = np.clip(x + alpha * d, nlp.lbx, nlp.ubx)
            ft, gt = self.eval_fg(xt)
            if check(ft, _l1_violation(nlp, gt) if np.all(np.isfinite(gt)) else math.inf, alpha):
                return xt, ft, gt, alpha, False
            soc = opts.second_order_correction
            if alpha == 1.0 and soc != "off" and m and np.isfinite(ft) and np.all(np.isfinite(gt)):
                if soc == "projection":  # least-norm: J_S ds = (g + J d - g(x + d))_S, one sparse LU
                    d_soc = _soc_projection(nlp, x, g, gt, J, d, res.y_g, eps)
                else:  # the QP re-solved with the rows' curvature along d
                    corr = gt - g - (J @ d)
                    rs = self.solve_qp(p_data, lg - corr, ug - corr, elastic=step.elastic, eps=eps)
                    d_soc = rs.d if rs.status in QP_OK and np.all(np.isfinite(rs.d)) else None
                if d_soc is not None:
                    xs = np.clip(x + d_soc, nlp.lbx, nlp.ubx)
                    fs, gs = self.eval_fg(xs)
                    if check(fs, _l1_violation(nlp, gs) if np.all(np.isfinite(gs)) else math.inf, 1.0):
                        res.d = d_soc
                        return xs, fs, gs, 1.0, True
            alpha *= opts.backtrack
        return None

    def _trace_row(self, step: _Step, phi0: float, alpha: float, soc: bool, info: dict) -> dict:
        """The trace's row of this iteration: the step, the QP and the times spent (s)."""
        spent = {k: self.timer.t[k] - self.tt0[k] for k in self.timer.t}
        wall = time.perf_counter() - self.t_it
        res = step.res
        return {
            "iter": self.it,
            "obj": self.f,
            "merit": phi0,
            "alpha": alpha,
            "penalty": self.nu,
            "tau": self.tau,
            "qp_status": res.status,
            "qp_fallback_from": res.fallback_from,
            "qp_iter": res.iterations,
            "elastic": step.elastic,
            "soc": soc,
            "t_eval": spent["eval"],
            "t_convexify": spent["convexify"],
            "t_qp_setup": spent["qp_setup"],
            "t_qp_solve": spent["qp_solve"],
            "t_overhead": max(wall - sum(spent.values()), 0.0),
        } | info

    def reject(self, step: _Step, phi0: float, info: dict) -> None:
        """No step passed the test: an inexact QP step need not descend, so solve the next QPs
        100x more accurately and take shorter, safer steps; stop after too many in a row."""
        opts = self.opts
        self.ls_failures += 1
        self.trace.append(self._trace_row(step, phi0, 0.0, False, info))
        if self.ls_failures > int(opts.max_line_search_failures):
            if self.acceptable and int(opts.acceptable_iter) > 0:  # no descent left at an acceptable point
                self.status = "converged"
                self.raw = f"acceptable level ({self.n_acceptable} iterations, then no descent)"
            else:
                self.status, self.raw = "error", "line search failed"
            self.stop = True
            return
        self.eps_scale = max(self.eps_scale / 100, 1e-8)
        self.prox = min(max(100 * self.prox, 10 * self.tau, 1e-4), float(opts.prox_max))

    # ------------------------------------------------------------ accept the step
    def accept(self, step: _Step, phi0: float, info: dict, xt, ft, gt, alpha: float, soc_used: bool) -> None:
        """Move to the trial point; adapt the proximal term and the QP tolerance to the step
        length; update the multipliers."""
        opts, m, p = self.opts, self.m, self.p
        self.ls_failures = 0  # the limit counts consecutive failures
        # a full step lets the model be trusted more, a backtracked one less
        self.prox = (
            max(self.prox / 10, float(opts.prox_min))
            if alpha == 1.0
            else min(float(opts.prox_increase) * self.prox, float(opts.prox_max))
        )
        self.eps_scale = min(10 * self.eps_scale, 1.0) if alpha == 1.0 else self.eps_scale
        grad_new = self.timed("eval", self.F.gradient, xt, p)
        J_new = self.timed("eval", self.F.jacobian, xt, p) if m else None
        # multipliers: the blend lam + alpha (y - lam), or the QP's y outright when that fits
        # the KKT conditions at the new point better (after short steps the blend lags behind)
        y_g, y_x = step.res.y_g, step.res.y_x
        blend = (self.lam_g + alpha * (y_g - self.lam_g), self.lam_x + alpha * (y_x - self.lam_x))
        if alpha < 1.0 and m:
            k_blend = kkt_residuals(self.nlp, xt, grad_new, gt, J_new, *blend)
            k_qp = kkt_residuals(self.nlp, xt, grad_new, gt, J_new, y_g, y_x)
            better = max(k_qp.du / k_qp.scale, k_qp.comp / k_qp.scale) < max(
                k_blend.du / k_blend.scale, k_blend.comp / k_blend.scale
            )
            self.lam_g, self.lam_x = (y_g.copy(), y_x.copy()) if better else blend
        else:
            self.lam_g, self.lam_x = blend
        d = step.res.d
        self.warm = (d, np.r_[y_g, y_x])
        self.x, self.f, self.g, self.grad = xt, ft, gt, grad_new
        if m:
            self.J, self.jac_data = J_new, J_new.data
        self.trace.append(self._trace_row(step, phi0, alpha, soc_used, info))

    # ---------------------------------------------------------------- the answer
    def result(self) -> dict[str, Any]:
        total = time.perf_counter() - self.t_start
        timings = dict(self.timer.t)
        timings["overhead"] = max(total - self.build_time - sum(self.timer.t.values()), 0.0)
        timings["build"] = self.build_time
        timings["total"] = total
        return {
            "status": self.status,
            "raw_status": self.raw,
            "x": self.x,
            "f": self.f,
            "lam_g": self.lam_g,
            "lam_x": self.lam_x,
            "iterations": self.it,
            "trace": self.trace,
            "timings": timings,
            "build_time": self.build_time,
            "solve_time": total - self.build_time,
            "kkt": self.kkt,
            "penalty": self.nu,
            "qp_fallbacks": self.qp_layer.fallbacks,
        }


def _project_linearised(nlp: NLP, g: np.ndarray, J, d: np.ndarray) -> np.ndarray:
    """``d + delta`` with the least-norm ``delta`` that puts every equality row and every row the
    linearisation violates on its bound: ``J_S delta = e_S``, ``e = clip(g + J d, lbg, ubg) - (g + J d)``.

    A first-order QP solver meets its tolerance in absolute terms, so a short step can leave
    linearised violations larger than the current violation; the merit function then sees no
    descent. ``delta = J_S' (J_S J_S' + 1e-12 I)^-1 e_S`` (a sparse factorisation of the rows' Gram
    matrix) removes them at the cost of a perturbation of the size of the residual.
    """
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    r = g + J @ d
    e = np.clip(r, nlp.lbg, nlp.ubg) - r
    rows = np.flatnonzero((e != 0.0) | (nlp.lbg == nlp.ubg))
    if not rows.size:
        return d
    Js = J[rows]
    G = (Js @ Js.T + 1e-12 * sp.identity(rows.size)).tocsc()
    try:
        z = spla.splu(G).solve(e[rows])
    except RuntimeError:  # singular Gram matrix: keep the QP's step
        return d
    return d + Js.T @ z


def _soc_projection(nlp: NLP, x, g, g_trial, J, d, y_g, eps: float) -> np.ndarray | None:
    """Second-order correction ``d + ds`` by a least-norm step (Nocedal & Wright 18.51), with
    ``J_S ds = r_S - g(x + d)_S``: the rows ``S`` the QP step holds on a bound (equality rows,
    rows within ``eps`` of a bound or with a nonzero multiplier) or leaves violated (elastic
    QP) are moved back to their linearised values ``r = g + J d``, and the rows the trial
    point violates to their nearest bound. Variables the step puts on a bound stay there.

    The QP re-solve that SQP codes use instead needs the subproblem solved to well below the
    correction's size (``|ds| ~ |d|^2``); with OSQP's tolerance it returns noise.
    """
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    r = g + J @ d
    lo, hi = nlp.lbg, nlp.ubg
    tol = max(eps, 1e-9)
    with np.errstate(invalid="ignore"):  # inf - inf on one-sided rows (masked by isfinite)
        at_lo = np.isfinite(lo) & (r <= lo + tol * (1.0 + np.abs(lo)))
        at_hi = np.isfinite(hi) & (r >= hi - tol * (1.0 + np.abs(hi)))
    held = (lo == hi) | at_lo | at_hi | (y_g != 0.0)
    target = np.where(held, np.clip(r, lo, hi), np.clip(g_trial, lo, hi))
    target = np.where((r < lo) | (r > hi), r, target)  # the elastic step's violation stays (to first order)
    rows = np.flatnonzero(held | (r < lo) | (r > hi) | (g_trial < lo) | (g_trial > hi))
    if not rows.size:
        return None
    xd = x + d
    free = ~((xd <= nlp.lbx) | (xd >= nlp.ubx))
    Js = (J[rows] @ sp.diags(free.astype(float))).tocsr()
    G = (Js @ Js.T + 1e-12 * sp.identity(rows.size)).tocsc()
    try:
        z = spla.splu(G).solve((target - g_trial)[rows])
    except RuntimeError:  # singular Gram matrix
        return None
    ds = Js.T @ z
    return d + ds if np.all(np.isfinite(ds)) else None


def _step_info(first_status: str, D: float, viol: float, d: np.ndarray) -> dict:
    """The trace's record of an iteration's step (accepted or not)."""
    return {"qp_first": first_status, "dir_deriv": D, "viol1": viol, "step_inf": float(np.max(np.abs(d), initial=0.0))}


def _penalty_update(
    nu, opts, res: QPResult, grad, d, p_data, pattern: Pattern, viol: float, aug_curvature: float = 0.0
) -> float:
    """The l1 penalty after a (non-elastic) QP step: ``nu <- max(nu_d, nu / 2, penalty_init)``.

    ``nu_d = margin (grad'd + d'Bd/2) / ((1 - 0.1) |c|_1)`` (N&W 18.36): with ``nu >= nu_d``
    the step descends the merit, ``D <= -d'Bd/2 - 0.1 nu |c|_1``. Near-degenerate rows
    (relaxed complementarity, the friction links at rest) make the QP's ``y`` and ``d'Bd``
    spike for a few iterations; a monotone penalty (``max(nu, nu_d)``, or N&W 18.3's
    ``margin |y_g|_inf``) then stays large and every later step that trades objective for
    second-order violation fails the merit test (docs/decisions/sqp.md). Halving the penalty
    while the step still descends the merit lets it come back down.
    """
    nu_d = 0.0
    if viol > 0.0:
        dBd = float(d @ pattern.hess_times(p_data, d)) - aug_curvature
        nu_d = opts.penalty_margin * max(float(grad @ d) + 0.5 * max(dBd, 0.0), 0.0) / (0.9 * viol)
    return max(nu_d, 0.5 * nu, float(opts.penalty_init))
