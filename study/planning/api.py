"""``study.solve``: one problem, one backend, one schedule -> one validated record."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from problems import MPCC, Scenario, build_pushing, load_scenario
from problems.pushing.guess import initial_guess
from problems.pushing.model import SliderModel
from solvers import REGISTRY
from solvers.base import cpu_seconds
from study.planning.refine import Refinement, euler_start, interval_defects, refined_mesh, refined_problem
from study.planning.schedules import Schedule, ScheduleRun, polish_from, run, schedule_from
from study.verdict.validate import validate

Start = np.ndarray | Callable[[], np.ndarray | None] | None  # a try's start point, or how to compute it
Try = tuple[str, Schedule, Start, float]  # start name, schedule, start point, share of the time left


@dataclass
class RunRecord:
    """The outcome of one solve: configuration, backend status, validated verdicts, timings."""

    problem: str
    solver: str
    schedule: dict[str, Any]
    status: str  # normalised backend status of the returned point's stage
    raw_status: str
    success: bool  # decided by the validator
    faithful: bool | None  # pushing only: force replay within tolerance
    objective: float
    iterations: int
    build_time: float  # s: MPCC + relaxed NLP + backend set-up
    solve_time: float  # s: inside the backend
    wall_time: float  # s: the whole call
    metrics: dict[str, Any]
    x: np.ndarray = field(repr=False)
    stages: list[dict[str, Any]] = field(default_factory=list, repr=False)
    trace: list[dict[str, float]] = field(default_factory=list, repr=False)
    evaluations: dict[str, int] = field(default_factory=dict)
    config: dict[str, Any] = field(default_factory=dict)
    mpcc: MPCC | None = field(default=None, repr=False)
    cpu_time: float = float("nan")  # s of this process's CPU time for the whole call (what time_limit counts)

    def summary(self) -> str:
        verdict = "SUCCESS" if self.success else "FAILED"
        extra = ""
        if self.faithful is not None:
            extra = (
                f" faithful={self.faithful} drift={1e3 * self.metrics.get('drift_pos', float('nan')):.2f} mm/"
                f"{np.degrees(self.metrics.get('drift_theta', float('nan'))):.2f} deg"
            )
        bad = f" failed={','.join(self.metrics.get('failed_checks', []))}" if not self.success else ""
        return (
            f"{self.problem} [{self.solver}/{self.schedule['name']}] {verdict} status={self.status} "
            f"obj={self.objective:.6g} iters={self.iterations} stages={len(self.stages)} "
            f"time={self.wall_time:.2f}s (build {self.build_time:.2f}s){extra} "
            f"viol={self.metrics.get('constraint_violation', float('nan')):.1e} "
            f"comp={self.metrics.get('complementarity', float('nan')):.1e}{bad}"
        )


def stage_form(solver: str) -> dict[str, Any]:
    """The Euler build options a backend needs: FATROP reads the stage form
    (``substitute_next_state``, ``layout="stages"``), the others the default form."""
    if solver in REGISTRY and REGISTRY[solver].layout == "stages":
        return {"substitute_next_state": True, "layout": "stages"}
    return {}


def solve(
    problem: MPCC | Scenario | str | Path,
    solver: str = "ipopt",
    schedule: str | Mapping[str, Any] | None = None,
    *,
    transcription: str = "euler",
    friction: str = "seed",
    knots: int | None = None,
    options: Mapping[str, Any] | None = None,
    with_fidelity: bool = True,
    time_limit: float | None = None,
    x0: np.ndarray | None = None,
    refinement: Refinement | Mapping[str, Any] | bool | None = None,
) -> RunRecord:
    """Solve an MPCC or a pushing scenario (name, path or Scenario) and validate the result.

    ``schedule`` None is the backend's own default for the transcription
    (``BackendInfo.default_schedule``).
    ``time_limit`` counts the CPU seconds of this process and of its ended children
    (:func:`solvers.base.cpu_seconds`), so that a verdict does not depend on the machine's
    load; ``wall_time`` is recorded beside it.
    ``x0`` (one value per MPCC variable) replaces the problem's own start point.
    ``refinement`` (collocation only; default on there, ``Refinement()``) bisects the mesh
    intervals whose force replay drifts and re-solves from the interpolated plan
    (:mod:`study.planning.refine`) until the plan is faithful (a finer plan that is not valid ends it);
    the most faithful valid plan it met is returned. ``False`` solves on the given mesh only.
    """
    if schedule is None:  # the backend's own default scheme (scholtes; FATROP: penalty; Ipopt on Euler: elastic-inf)
        pushing = transcription if not isinstance(problem, MPCC) else None
        schedule = REGISTRY[solver].default_schedule(pushing) if solver in REGISTRY else "scholtes"
    run_ = _Solve(solver, schedule_from(schedule), options, time_limit, with_fidelity)
    mpcc = run_.problem(problem, transcription, friction, knots)
    tries = run_.starts(problem, mpcc, transcription, friction, knots, x0)
    ref = refinement_from(refinement, mpcc) if with_fidelity else None  # refinement is judged by the replay
    if ref is not None:
        run_.config["refinement"] = ref.to_dict()
    res, metrics = run_.attempt(mpcc, tries, 0)
    start = metrics["start"]  # "euler", "euler-elastic", "guess" or "given": the first solve that counted
    if ref is not None:
        mpcc, res, metrics = run_.refine(mpcc, res, metrics, ref)
    metrics["start"] = start
    return run_.record(mpcc, res, metrics)


class _Solve:
    """The state one :func:`solve` call carries between its steps: the backend, schedule and
    options, the CPU-time budget, the configuration recorded and every schedule run so far
    (with the refinement round it belongs to; -1 for the Euler start of collocation)."""

    def __init__(self, solver: str, sch: Schedule, options, time_limit: float | None, with_fidelity: bool) -> None:
        self.solver, self.sch, self.options = solver, sch, options
        self.time_limit, self.with_fidelity = time_limit, with_fidelity
        self.t0, self.cpu0 = time.perf_counter(), cpu_seconds()
        self.config: dict[str, Any] = {"solver": solver, "schedule": sch.to_dict(), "options": dict(options or {})}
        self.runs: list[tuple[int, ScheduleRun]] = []
        self.t_build = 0.0

    def remaining(self) -> float | None:
        """CPU s left of the time limit (None: no limit)."""
        return None if self.time_limit is None else self.time_limit - (cpu_seconds() - self.cpu0)

    def from_sigma(self, sigma0: float) -> Schedule:
        """The schedule for a start close to a plan: begun no looser than sigma0, with the
        polish tried after every stage (such stages are often degenerate well before their
        sigma is small, while the branch they identify is already right)."""
        sch = self.sch
        return replace(sch, sigma0=max(sch.sigma_min, min(sch.sigma0, sigma0)), polish_each_stage=True)

    # ------------------------------------------------------------------ the problem
    def problem(self, problem, transcription: str, friction: str, knots: int | None) -> MPCC:
        """The MPCC: the user's own, or the scenario's pushing MPCC in the backend's layout."""
        if isinstance(problem, MPCC):
            mpcc = problem
        else:
            form = stage_form(self.solver) if transcription == "euler" else {}
            mpcc = build_pushing(
                load_scenario(problem), transcription=transcription, friction=friction, knots=knots, **form
            )
            self.config |= {"transcription": transcription, "friction": friction, "knots": mpcc.meta["knots"]}
            if transcription == "collocation":
                # collocation solves, their Euler start included, keep the full schedule at the
                # backend's own tolerance: the Euler plans of the stable-branch polish and of the
                # looser stage tolerance agree with the full schedule's to that tolerance, but the
                # collocation solves and refinement that start from them change with such
                # differences (make bench's fast-path section, 150 CPU s: two of eight faithful
                # plans lost with the stable polish; rotate 85 s against 42 s with stage_tol)
                self.sch = replace(self.sch, polish_stable=False, stage_tol=None)
                self.config["schedule"] = self.sch.to_dict()
        self.t_build = time.perf_counter() - self.t0  # s building the MPCC; the solves report their own set-up
        return mpcc

    # ------------------------------------------------------------------ the start
    def starts(self, problem, mpcc: MPCC, transcription: str, friction: str, knots, x0) -> list[Try]:
        """The tries of the first solve: (start name, schedule, start point, share of the time
        left), the later ones fallbacks; a start point may be a function that computes it (None:
        the try is skipped). Collocation starts from an Euler plan of the same task, solved by
        the same backend, first under the studied schedule, then under the elastic one; such a
        try ends when its first stage fails (a recovery never rescued one). The default guess
        under the full schedule is the last fallback, with the time left. The seed's Euler
        (contact at the start of each step) is the better start (docs/decisions/collocation.md)."""
        if isinstance(problem, MPCC) or transcription != "collocation" or x0 is not None:
            return [("given" if x0 is not None else "guess", self.sch, x0, 1.0)]
        scenario = mpcc.meta["scenario"]
        coarse = build_pushing(
            scenario,
            transcription="euler",
            friction=friction,
            knots=knots,
            euler_contact="start",
            **stage_form(self.solver),
        )

        def euler_plan(schedule: Schedule) -> Callable[[], np.ndarray | None]:
            def start() -> np.ndarray | None:
                plan = run(coarse, self.solver, schedule, options=self.options, time_limit=self.remaining())
                self.runs.append((-1, plan))
                if not validate(coarse, plan.x, with_fidelity=False)["success"]:
                    return None
                return initial_guess(mpcc, SliderModel(scenario), overrides=euler_start(coarse.unpack(plan.x)))

            return start

        near = replace(self.from_sigma(EULER_START_SIGMA0), max_recoveries=0)
        tries: list[Try] = [("euler", near, euler_plan(self.sch), EULER_START_SHARE)]
        if self.sch.scheme != EULER_ELASTIC.scheme:
            elastic = replace(EULER_ELASTIC, polish_stable=self.sch.polish_stable, stage_tol=self.sch.stage_tol)
            tries.append(("euler-elastic", near, euler_plan(elastic), EULER_START_SHARE))
        tries.append(("guess", self.sch, None, 1.0))
        self.config["euler_start"] = {"elastic_schedule": EULER_ELASTIC.to_dict(), "sigma0": EULER_START_SIGMA0}
        return tries

    # ------------------------------------------------------------------ the homotopy
    def attempt(self, problem: MPCC, tries: list[Try], round_: int, from_plan: bool = False):
        """Solve under the first of ``tries`` whose point is valid; the later ones are fallbacks;
        ``metrics["start"]`` names the one that gave the point. Every solve tried is recorded in
        ``runs`` under ``round_``. ``from_plan``: ``problem.x0`` is a valid plan interpolated onto
        a finer mesh, so first only the branch it identifies is polished. (The Euler start is not
        such a plan: its forces act over whole steps, and the branch it gives collocation's
        midpoints is not feasible.)"""

        def accept(x: np.ndarray) -> bool:
            return bool(validate(problem, x, with_fidelity=False)["success"])

        if from_plan:
            res = polish_from(
                problem, self.solver, problem.x0, options=self.options, accept=accept, time_limit=self.remaining()
            )
            self.runs.append((round_, res))
            if res.polished:
                return res, validate(problem, res.x, with_fidelity=self.with_fidelity) | {"start": "plan"}
        for name, schedule, start, share in tries:
            if callable(start):
                start = start()
                if start is None:  # no such start (its Euler plan is not valid)
                    continue
            left = self.remaining()
            res = run(
                problem,
                self.solver,
                schedule,
                options=self.options,
                accept=accept,
                time_limit=None if left is None else share * left,
                x0=start,
            )
            self.runs.append((round_, res))
            metrics = validate(problem, res.x, with_fidelity=self.with_fidelity) | {"start": name}
            left = self.remaining()
            if metrics["success"] or (left is not None and left <= 0):
                break
        return res, metrics

    # ------------------------------------------------------------------ the refinement
    def refine(self, mpcc: MPCC, res: ScheduleRun, metrics: dict[str, Any], ref: Refinement):
        """Bisect the drifting intervals and re-solve from the interpolated plan while the plan
        is valid and not faithful; the most faithful valid plan met is returned."""
        rounds = 0
        warm = self.from_sigma(REFINE_SIGMA0)
        best = (mpcc, res, metrics)
        while metrics["success"] and not _within(metrics, ref) and rounds < ref.max_rounds:
            left = self.remaining()
            if left is not None and left <= 0:
                break
            try:
                mesh = refined_mesh(mpcc.meta["mesh"], interval_defects(mpcc, res.x), ref)
            except RuntimeError:  # a replay that cannot be integrated: keep the plan
                break
            if len(mesh) > ref.max_knots:
                break
            finer = refined_problem(mpcc, res.x, mesh)
            tries = [("plan", warm, None, 1.0), ("plan", self.sch, None, 1.0)]
            res_f, metrics_f = self.attempt(finer, tries, rounds + 1, True)
            rounds += 1
            if not metrics_f["success"]:
                break
            mpcc, res, metrics = finer, res_f, metrics_f  # refinement goes on from the finer plan
            if _misfit(metrics, ref) < _misfit(best[2], ref):
                best = (mpcc, res, metrics)
        mpcc, res, metrics = best
        metrics["refinement_rounds"] = rounds
        metrics["knots_final"] = mpcc.meta["knots"]
        return mpcc, res, metrics

    # ------------------------------------------------------------------ the record
    def record(self, mpcc: MPCC, res: ScheduleRun, metrics: dict[str, Any]) -> RunRecord:
        """The validated record of the returned point, with every solve's stages and times."""
        runs = self.runs
        return RunRecord(
            problem=mpcc.name,
            solver=self.solver,
            schedule=self.sch.to_dict(),
            status=res.status,
            raw_status=res.raw_status,
            success=bool(metrics["success"]),
            faithful=metrics.get("faithful"),
            objective=float(metrics.get("objective_check", np.nan)),  # the MPCC objective at the returned point
            iterations=sum(r.iterations for _, r in runs),
            build_time=self.t_build + sum(r.build_time for _, r in runs),
            solve_time=sum(r.solve_time for _, r in runs),
            wall_time=time.perf_counter() - self.t0,
            metrics=metrics,
            x=res.x,
            stages=[dict(vars(s)) | {"round": k} for k, r in runs for s in r.stages],
            trace=[t | {"round": k} for k, r in runs for t in r.trace],
            evaluations={k: sum(r.evaluations.get(k, 0) for _, r in runs) for k in res.evaluations},
            config=self.config,
            mpcc=mpcc,
            cpu_time=cpu_seconds() - self.cpu0,
        )


EULER_ELASTIC = Schedule(scheme="elastic-inf")  # the second Euler plan that may start collocation
EULER_START_SIGMA0 = 1e-4  # sigma0 of a collocation solve that starts from the Euler plan
EULER_START_SHARE = 0.5  # of the time left that the Euler start may take before the default guess is tried
REFINE_SIGMA0 = 1e-5  # sigma0 of the re-solves: they start from a complementary plan


def _within(metrics: dict[str, Any], ref: Refinement) -> bool:
    return metrics.get("drift_pos", np.inf) <= ref.tol_pos and metrics.get("drift_theta", np.inf) <= ref.tol_theta


def _misfit(metrics: dict[str, Any], ref: Refinement) -> float:
    """The replay drift in units of the refinement's tolerances: max(drift_pos / tol_pos, drift_theta / tol_theta)."""
    return max(metrics.get("drift_pos", np.inf) / ref.tol_pos, metrics.get("drift_theta", np.inf) / ref.tol_theta)


def refinement_from(spec: Refinement | Mapping[str, Any] | bool | None, mpcc: MPCC) -> Refinement | None:
    """The refinement for ``mpcc``: on by default for pushing collocation, never otherwise."""
    colloc = mpcc.meta.get("kind") == "pushing" and mpcc.meta.get("transcription") == "collocation"
    if spec is False or not colloc:
        return None
    if spec is None or spec is True:
        return Refinement()
    if isinstance(spec, Refinement):
        return spec
    allowed = {f.name for f in fields(Refinement)}
    unknown = set(spec) - allowed
    if unknown:
        raise ValueError(f"refinement: unknown key(s) {sorted(unknown)}; allowed: {sorted(allowed)}")
    return Refinement(**dict(spec))
