"""Relaxation schedules: drive sigma of a relaxed NLP through stages, warm-starting each one.

A :class:`Schedule` names a scheme (``problems.relaxation.SCHEMES``) and how sigma moves:
``sigma0``, reduction ``sigma <- kappa sigma`` (``rule="geometric"``) or
``sigma <- min(kappa sigma, sigma^1.5)`` (``rule="superlinear"``), floor ``sigma_min``,
at most ``max_stages`` stages. A stage's point is usable when the backend converged or
when it stopped at a point feasible for that stage to ``feas_tol`` (Ipopt often stops
with exploding multipliers next to a degenerate pair); the next stage starts from it.
The run stops early once a usable point is complementary to ``comp_tol``
(max_i min(|G_i|, |H_i|) and sign violations).

With ``polish_each_stage`` the polish is tried after every usable stage, and the run ends
as soon as one is accepted (for starts that are already close to a solution, such as a
collocation plan started from the Euler plan). Otherwise, with ``polish_stable`` (default),
the polish is tried once two successive usable stages identify the same branch (the same
smaller side of every pair), with at most ``stable_polish_max_iter`` iterations and once per
branch: the late stages at small sigma mostly refine a branch that is already identified.

Recovery: a failed stage is retried from the last good point at the geometric mean of the
failed and the last good sigma, with a gentler reduction afterwards (``kappa <- sqrt(kappa)``),
at most ``max_recoveries`` times. Polish: from the final relaxed point, the active branch of
each pair (the smaller of G_i, H_i is fixed to 0) is imposed and the resulting ordinary NLP
solved with sigma = 0; the polished point is kept only if ``accept`` (the validator) says so.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np

from problems.fields import check_field_types
from problems.mpcc import MPCC
from problems.relaxation import SCHEMES, Branches, relax
from solvers import get as get_backend
from solvers.base import cpu_seconds

RULES = ("geometric", "superlinear")
POLISH_MAX_ITER = 1000  # iterations of one polish (docs/relaxation.md)
STABLE_POLISH_MAX_ITER = 200  # iterations of a polish tried on a stable branch before the schedule ends
STABLE_COMP = 1e-2  # a branch counts as identified only at stages complementary to this (the pairs' units)
STAGE_TOL = 1e-6  # convergence tolerance of a relaxed stage, for backends that name theirs (docs/relaxation.md)


@dataclass(frozen=True)
class Schedule:
    """A named relaxation schedule (see module docstring)."""

    scheme: str = "scholtes"
    sigma0: float = 1e-2
    kappa: float = 0.1
    sigma_min: float = 1e-12
    rule: str = "geometric"
    max_stages: int = 14
    comp_tol: float = 1e-6
    max_recoveries: int = 3
    polish: bool = True
    polish_each_stage: bool = False  # try the polish after every usable stage; stop once it is accepted
    polish_max_iter: int = POLISH_MAX_ITER  # the backend's iteration limit (``max_iter``) in a polish
    stage_tol: float | None = STAGE_TOL  # the backend's tolerance in relaxed stages a polish follows; None: its own
    polish_stable: bool = True  # try the polish once two successive usable stages identify the same branch
    stable_polish_max_iter: int = STABLE_POLISH_MAX_ITER  # the iteration limit of such a polish
    stable_comp: float = STABLE_COMP  # ... once both stages are complementary to this (max_i min(G_i, H_i))
    feas_tol: float = 1e-6
    name: str = ""

    def __post_init__(self) -> None:
        check_field_types(self, "schedule")
        if self.scheme not in SCHEMES:
            raise ValueError(f"schedule.scheme: {self.scheme!r} is not one of {', '.join(SCHEMES)}")
        if self.rule not in RULES:
            raise ValueError(f"schedule.rule: {self.rule!r} is not one of {', '.join(RULES)}")
        for key in ("sigma0", "sigma_min", "comp_tol", "feas_tol", "stage_tol", "stable_comp"):
            v = getattr(self, key)
            if key == "stage_tol" and v is None:
                continue
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"schedule.{key}: must be a positive number, got {v!r}")
        if not 0 < self.kappa < 1:
            raise ValueError(f"schedule.kappa: must be in (0, 1), got {self.kappa!r}")
        if self.sigma_min > self.sigma0:
            raise ValueError("schedule.sigma_min: must not exceed sigma0")
        for key in ("polish_max_iter", "stable_polish_max_iter"):
            if int(getattr(self, key)) < 1:
                raise ValueError(f"schedule.{key}: must be >= 1, got {getattr(self, key)!r}")
        if int(self.max_stages) < 1 or int(self.max_recoveries) < 0:
            raise ValueError("schedule.max_stages must be >= 1 and schedule.max_recoveries >= 0")
        if not self.name:
            object.__setattr__(self, "name", self.scheme)

    def next_sigma(self, sigma: float, kappa: float) -> float:
        s = kappa * sigma if self.rule == "geometric" else min(kappa * sigma, sigma**1.5)
        return max(s, self.sigma_min)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def schedule_from(spec: str | Mapping[str, Any] | Schedule | None) -> Schedule:
    """A Schedule from a scheme name, a config mapping (``{scheme = ..., sigma0 = ...}``) or itself."""
    if spec is None:
        return Schedule()
    if isinstance(spec, Schedule):
        return spec
    if isinstance(spec, str):
        if spec not in SCHEMES:
            raise ValueError(f"schedule: {spec!r} is not one of {', '.join(SCHEMES)}")
        return Schedule(scheme=spec, max_stages=1, polish=False) if spec == "exact" else Schedule(scheme=spec)
    allowed = {f.name for f in fields(Schedule)}
    unknown = set(spec) - allowed
    if unknown:
        raise ValueError(f"schedule: unknown key(s) {sorted(unknown)}; allowed: {sorted(allowed)}")
    return Schedule(**dict(spec))


@dataclass
class Stage:
    """One relaxation stage (or the polish step, ``kind="polish"``)."""

    index: int
    kind: str  # "relax" | "recovery" | "polish"
    sigma: float
    status: str
    raw_status: str
    iterations: int
    build_time: float
    solve_time: float
    objective: float
    constraint_violation: float  # of the MPCC's own rows and bounds
    complementarity: float  # max_i min(|G_i|, |H_i|) plus sign violation
    accepted: bool = True
    message: str = ""  # the backend's full final message
    cause: str = ""  # the adapter's explanation of an error (solvers.base.CAUSES)


@dataclass
class ScheduleRun:
    x: np.ndarray  # point in the MPCC's variables
    status: str  # backend status of the stage that produced x
    raw_status: str
    objective: float
    stages: list[Stage] = field(default_factory=list)
    trace: list[dict[str, float]] = field(default_factory=list)
    evaluations: dict[str, int] = field(default_factory=dict)
    polished: bool = False

    @property
    def iterations(self) -> int:
        return sum(s.iterations for s in self.stages)

    def add(self, stage: Stage, res) -> None:
        """Record a stage: its row, the backend's trace and evaluation counts."""
        self.stages.append(stage)
        self.trace += [t | {"stage": stage.index} for t in res.trace]
        for k, v in res.evaluations.items():
            self.evaluations[k] = self.evaluations.get(k, 0) + v

    @property
    def build_time(self) -> float:
        return sum(s.build_time for s in self.stages)

    @property
    def solve_time(self) -> float:
        return sum(s.solve_time for s in self.stages)


def _residual(mpcc: MPCC, x: np.ndarray) -> float:
    r = mpcc.complementarity_residual(x)
    return max(r["min"], r["sign"])


def run(
    mpcc: MPCC,
    solver: str,
    schedule: str | Mapping[str, Any] | Schedule | None = None,
    options: Mapping[str, Any] | None = None,
    accept: Callable[[np.ndarray], bool] | None = None,
    x0: np.ndarray | None = None,
    time_limit: float | None = None,
) -> ScheduleRun:
    """Solve ``mpcc`` with backend ``solver`` under ``schedule``; never raises for solver failures.

    ``time_limit`` (CPU seconds of this process and its ended children) bounds the whole run:
    no stage starts after it, and each stage gets the remaining time as the backend's
    ``max_cpu_time``.
    """
    t_start = cpu_seconds()

    def remaining() -> float:  # CPU s left of time_limit
        return time_limit - (cpu_seconds() - t_start)

    def polish(left: float | None, max_iter: int | None = None) -> None:  # with ``left`` CPU s (None: no limit)
        opts = options if left is None else dict(options or {}) | {"max_cpu_time": left}
        _polish(mpcc, backend, out, opts, accept, sch.polish_max_iter if max_iter is None else max_iter)

    def branch(x: np.ndarray) -> np.ndarray:  # the smaller side of each pair: True where G_i <= H_i
        g, h = mpcc.pair_values(x)
        return g <= h

    sch = schedule_from(schedule)
    backend = get_backend(solver)
    stage_options = _stage_options(backend, sch, mpcc, options)
    key = ("relaxed", sch.scheme)
    nlp = mpcc.cache.get(key) or mpcc.cache.setdefault(key, relax(mpcc, sch.scheme))
    n = mpcc.nx
    if x0 is not None:
        x0 = np.asarray(x0, float).ravel()
        if x0.size != n:
            raise ValueError(f"x0: {x0.size} values, but the MPCC has {n} variables; give one value per variable")
    x = np.array(nlp.x0 if x0 is None else np.r_[x0, nlp.x0[n:]], float)
    lam_x = lam_g = None
    out = ScheduleRun(x=x[:n], status="error", raw_status="not run", objective=float("nan"))
    sigma, kappa, last_good, recoveries, kind = sch.sigma0, sch.kappa, None, 0, "relax"
    last_branch, polished_branches = None, []  # the last usable stage's branch; branches polished so far
    for index in range(int(sch.max_stages)):
        if time_limit is not None:
            left = remaining()
            if left <= 0:
                out.status = "timeout" if last_good is None else out.status
                break
            options = dict(options or {}) | {"max_cpu_time": left}
            stage_options["max_cpu_time"] = left
        p = np.r_[mpcc.p_value, sigma]
        res, stage = _stage(mpcc, nlp, backend, x, p, (lam_x, lam_g), stage_options, (index, kind, sigma), sch.feas_tol)
        out.add(stage, res)
        xb, good = res.x[:n], stage.accepted
        if good or last_good is None:
            out.x, out.status, out.raw_status, out.objective = xb, res.status, res.raw_status, res.objective
        if good:
            x = res.x
            if backend.warm_duals:
                lam_x, lam_g = res.lam_x, res.lam_g
            last_good, kind = sigma, "relax"
            if sch.scheme == "exact" or stage.complementarity <= sch.comp_tol or sigma <= sch.sigma_min:
                break
            if sch.polish_each_stage and sch.polish and accept is not None and mpcc.npairs:
                left = None if time_limit is None else remaining()
                if left is not None and left <= 0:  # no time for the polish or another stage
                    break
                polish(left)
                if out.polished:
                    return out
            elif sch.polish_stable and sch.polish and mpcc.npairs:
                # a branch read off a loosely relaxed stage (both sides of its pairs still large) is
                # not identified yet: only stages complementary to stable_comp count
                now = branch(xb) if stage.complementarity <= sch.stable_comp else None
                stable = now is not None and last_branch is not None and np.array_equal(now, last_branch)
                if stable and not any(np.array_equal(now, b) for b in polished_branches):
                    left = None if time_limit is None else remaining()
                    if left is not None and left <= 0:
                        break
                    polished_branches.append(now)
                    polish(left, int(sch.stable_polish_max_iter))
                    if out.polished:
                        return out
                last_branch = now
            sigma = sch.next_sigma(sigma, kappa)
        else:
            if sch.scheme == "exact" or recoveries >= sch.max_recoveries:
                break
            recoveries += 1
            kind = "recovery"
            kappa = math.sqrt(kappa)
            sigma = math.sqrt(sigma * last_good) if last_good is not None else min(10 * sigma, 1e3)
    if sch.polish and last_good is not None and mpcc.npairs:
        left = None if time_limit is None else remaining()
        if left is None or left > 0:  # the polish gets what is left of the time limit, no more
            polish(left)
    return out


def _stage_options(backend, sch: Schedule, mpcc: MPCC, options: Mapping[str, Any] | None) -> dict[str, Any]:
    """The options of a relaxed stage. With a polish to come the stages need not be solved to
    the backend's final tolerance, the polish is: they get ``stage_tol`` in the backend's
    tolerance option; without one (the exact scheme) they are the answer. A tolerance the caller
    sets is kept."""
    stage_options = dict(options or {})
    loose = sch.stage_tol is not None and sch.polish and mpcc.npairs > 0
    if backend.tolerance and loose and backend.tolerance not in stage_options:
        stage_options[backend.tolerance] = float(sch.stage_tol)
    return stage_options


def _stage(mpcc: MPCC, nlp, backend, x, p, duals, options, where: tuple[int, str, float], feas_tol: float):
    """One relaxed stage: the backend's solve of ``nlp`` at parameters ``p`` from ``x`` (and the
    multipliers ``duals``), and its :class:`Stage` record (``where``: index, kind, sigma). Its
    point is usable when the backend converged, or when it stopped (e.g. with exploding
    multipliers at a degenerate pair) at a point feasible for this stage to ``feas_tol``."""
    index, kind, sigma = where
    try:
        res = backend.solve(nlp, x, p, lam_x0=duals[0], lam_g0=duals[1], options=options)
    except Exception as exc:  # a backend bug must not take the run down
        from solvers.base import failed

        res = failed(f"{type(exc).__name__}: {exc}", x)
    xb = res.x[: mpcc.nx]
    finite = bool(np.all(np.isfinite(res.x)))
    good = finite and (res.status == "converged" or nlp.constraint_violation(res.x, p) <= feas_tol)
    checked = bool(np.all(np.isfinite(xb)))
    stage = Stage(
        index,
        kind,
        sigma,
        res.status,
        res.raw_status,
        res.iterations,
        res.build_time,
        res.solve_time,
        res.objective,
        mpcc.constraint_violation(xb) if checked else math.inf,
        _residual(mpcc, xb) if checked else math.inf,
        accepted=good,
        message=res.message,
        cause=res.cause,
    )
    return res, stage


def polish_from(
    mpcc: MPCC,
    solver: str,
    x0: np.ndarray,
    options: Mapping[str, Any] | None = None,
    accept: Callable[[np.ndarray], bool] | None = None,
    time_limit: float | None = None,
    max_iter: int = POLISH_MAX_ITER,
) -> ScheduleRun:
    """Only the polish step, from ``x0``: the branch of each pair that ``x0`` identifies is
    imposed and the ordinary NLP solved, with at most ``max_iter`` backend iterations. For a
    start that is already (nearly) complementary, such as a plan interpolated onto a finer mesh."""
    x0 = np.asarray(x0, float).ravel()
    out = ScheduleRun(x=x0, status="error", raw_status="not run", objective=float("nan"))
    opts = dict(options or {}) | ({} if time_limit is None else {"max_cpu_time": max(time_limit, 1e-3)})
    _polish(mpcc, get_backend(solver), out, opts, accept, max_iter)
    if out.polished:
        out.status = out.stages[-1].status
    return out


def _polish(mpcc: MPCC, backend, out: ScheduleRun, options, accept, max_iter: int = POLISH_MAX_ITER) -> None:
    """Solve the branch NLP that ``out.x`` identifies (at most ``max_iter`` iterations); keep
    its point in ``out`` if the backend converged and ``accept`` agrees."""
    options = dict(options or {}) | {"max_iter": int(max_iter)}
    g, h = mpcc.pair_values(out.x)
    branches = mpcc.cache.get("branch") or mpcc.cache.setdefault("branch", Branches(mpcc))
    nlp = branches.nlp(g <= h)
    t0 = time.perf_counter()
    try:
        res = backend.solve(nlp, out.x, mpcc.p_value, options=options)
    except Exception as exc:
        from solvers.base import failed

        res = failed(f"{type(exc).__name__}: {exc}", out.x)
    finite = bool(np.all(np.isfinite(res.x)))
    ok = res.status == "converged" and finite and (accept is None or accept(res.x))
    out.stages.append(
        Stage(
            len(out.stages),
            "polish",
            0.0,
            res.status,
            res.raw_status,
            res.iterations,
            res.build_time,
            res.solve_time if res.solve_time else time.perf_counter() - t0,
            res.objective,
            mpcc.constraint_violation(res.x) if finite else math.inf,
            _residual(mpcc, res.x) if finite else math.inf,
            accepted=ok,
            message=res.message,
            cause=res.cause,
        )
    )
    out.trace += [t | {"stage": len(out.stages) - 1} for t in res.trace]
    if ok:
        out.x, out.objective, out.polished = res.x, res.objective, True
        out.status, out.raw_status = res.status, res.raw_status


__all__ = ["Schedule", "Stage", "ScheduleRun", "schedule_from", "run", "polish_from", "RULES"]
