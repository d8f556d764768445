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

    ``schedule`` None is the backend's own default (``BackendInfo.schedule``).
    ``time_limit`` counts the CPU seconds of this process and of its ended children
    (:func:`solvers.base.cpu_seconds`), so that a verdict does not depend on the machine's
    load; ``wall_time`` is recorded beside it.
    ``x0`` (one value per MPCC variable) replaces the problem's own start point.
    ``refinement`` (collocation only; default on there, ``Refinement()``) bisects the mesh
    intervals whose force replay drifts and re-solves from the interpolated plan
    (:mod:`study.planning.refine`) until the plan is faithful (a finer plan that is not valid ends it);
    the most faithful valid plan it met is returned. ``False`` solves on the given mesh only.
    """
    t0, cpu0 = time.perf_counter(), cpu_seconds()
    if schedule is None:  # the backend's own default scheme (scholtes; FATROP: penalty)
        schedule = REGISTRY[solver].schedule if solver in REGISTRY else "scholtes"
    sch = schedule_from(schedule)
    config: dict[str, Any] = {"solver": solver, "schedule": sch.to_dict(), "options": dict(options or {})}

    def remaining() -> float | None:
        return None if time_limit is None else time_limit - (cpu_seconds() - cpu0)

    runs: list[tuple[int, ScheduleRun]] = []

    def from_sigma(sigma0: float) -> Schedule:
        """The schedule for a start close to a plan: begun no looser than sigma0, with the
        polish tried after every stage (such stages are often degenerate well before their
        sigma is small, while the branch they identify is already right)."""
        return replace(sch, sigma0=max(sch.sigma_min, min(sch.sigma0, sigma0)), polish_each_stage=True)

    form = stage_form(solver) if transcription == "euler" else {}
    if isinstance(problem, MPCC):
        mpcc = problem
    else:
        scenario = load_scenario(problem)
        mpcc = build_pushing(scenario, transcription=transcription, friction=friction, knots=knots, **form)
        config |= {"transcription": transcription, "friction": friction, "knots": mpcc.meta["knots"]}
    t_build = time.perf_counter() - t0  # s building the MPCC; the solves report their own set-up
    # (start name, schedule, start point, share of the time left) of each try, the later ones
    # fallbacks; a start point may be a function that computes it (None: the try is skipped)
    starts: list[tuple[str, Schedule, Start, float]] = [("given" if x0 is not None else "guess", sch, x0, 1.0)]
    if not isinstance(problem, MPCC) and transcription == "collocation" and x0 is None:
        # start from an Euler plan of the same task, solved by the same backend (study.planning.refine),
        # first under the studied schedule, then under the elastic one; such a try ends when its
        # first stage fails (a recovery never rescued one). The default guess under the full
        # schedule is the last fallback, with the time left. The seed's Euler (contact at the
        # start of each step) is the better start (docs/decisions.md).
        coarse = build_pushing(
            scenario,
            transcription="euler",
            friction=friction,
            knots=knots,
            euler_contact="start",
            **stage_form(solver),
        )

        def euler_plan(schedule: Schedule) -> Callable[[], np.ndarray | None]:
            def start() -> np.ndarray | None:
                plan = run(coarse, solver, schedule, options=options, time_limit=remaining())
                runs.append((-1, plan))
                if not validate(coarse, plan.x, with_fidelity=False)["success"]:
                    return None
                return initial_guess(
                    mpcc, SliderModel(mpcc.meta["scenario"]), overrides=euler_start(coarse.unpack(plan.x))
                )

            return start

        near = replace(from_sigma(EULER_START_SIGMA0), max_recoveries=0)
        starts = [("euler", near, euler_plan(sch), EULER_START_SHARE)]
        if sch.scheme != EULER_ELASTIC.scheme:
            starts.append(("euler-elastic", near, euler_plan(EULER_ELASTIC), EULER_START_SHARE))
        starts.append(("guess", sch, None, 1.0))
        config["euler_start"] = {"elastic_schedule": EULER_ELASTIC.to_dict(), "sigma0": EULER_START_SIGMA0}
    ref = refinement_from(refinement, mpcc) if with_fidelity else None  # refinement is judged by the replay
    if ref is not None:
        config["refinement"] = ref.to_dict()

    def attempt(problem: MPCC, tries: list[tuple[str, Schedule, Start, float]], round_: int, from_plan: bool = False):
        """Solve under the first of ``tries`` (name, schedule, start point, None for
        ``problem.x0`` or a function giving it, share of the time left) whose point is valid; the later ones are
        fallbacks; ``metrics["start"]`` names the one that gave the point. Every solve tried
        is recorded in ``runs`` under ``round_`` (its stages, iterations and time count).
        ``from_plan``: ``problem.x0`` is a valid plan interpolated onto a finer mesh, so first
        only the branch it identifies is polished. (The Euler start is not such a plan: its
        forces act over whole steps, and the branch it gives collocation's midpoints is not
        feasible.)"""

        def accept(x: np.ndarray) -> bool:
            return bool(validate(problem, x, with_fidelity=False)["success"])

        if from_plan:
            res = polish_from(problem, solver, problem.x0, options=options, accept=accept, time_limit=remaining())
            runs.append((round_, res))
            if res.polished:
                return res, validate(problem, res.x, with_fidelity=with_fidelity) | {"start": "plan"}
        for name, schedule, start, share in tries:
            if callable(start):
                start = start()
                if start is None:  # no such start (its Euler plan is not valid)
                    continue
            left = remaining()
            res = run(
                problem,
                solver,
                schedule,
                options=options,
                accept=accept,
                time_limit=None if left is None else share * left,
                x0=start,
            )
            runs.append((round_, res))
            metrics = validate(problem, res.x, with_fidelity=with_fidelity) | {"start": name}
            left = remaining()
            if metrics["success"] or (left is not None and left <= 0):
                break
        return res, metrics

    res, metrics = attempt(mpcc, starts, 0)
    start_used = metrics["start"]
    rounds = 0
    warm = from_sigma(REFINE_SIGMA0)
    if ref is not None:
        best = (mpcc, res, metrics)  # the most faithful valid plan so far is the one returned
        while metrics["success"] and not _within(metrics, ref) and rounds < ref.max_rounds:
            left = remaining()
            if left is not None and left <= 0:
                break
            try:
                mesh = refined_mesh(mpcc.meta["mesh"], interval_defects(mpcc, res.x), ref)
            except RuntimeError:  # a replay that cannot be integrated: keep the plan
                break
            if len(mesh) > ref.max_knots:
                break
            finer = refined_problem(mpcc, res.x, mesh)
            res_f, metrics_f = attempt(finer, [("plan", warm, None, 1.0), ("plan", sch, None, 1.0)], rounds + 1, True)
            rounds += 1
            if not metrics_f["success"]:
                break
            mpcc, res, metrics = finer, res_f, metrics_f  # refinement goes on from the finer plan
            if _misfit(metrics, ref) < _misfit(best[2], ref):
                best = (mpcc, res, metrics)
        mpcc, res, metrics = best
        metrics["refinement_rounds"] = rounds
        metrics["knots_final"] = mpcc.meta["knots"]
    # "euler", "euler-elastic", "guess" or "given": the start of the first solve that counted
    metrics["start"] = start_used
    wall = time.perf_counter() - t0
    return RunRecord(
        problem=mpcc.name,
        solver=solver,
        schedule=sch.to_dict(),
        status=res.status,
        raw_status=res.raw_status,
        success=bool(metrics["success"]),
        faithful=metrics.get("faithful"),
        objective=float(metrics.get("objective_check", np.nan)),  # the MPCC objective at the returned point
        iterations=sum(r.iterations for _, r in runs),
        build_time=t_build + sum(r.build_time for _, r in runs),
        solve_time=sum(r.solve_time for _, r in runs),
        wall_time=wall,
        metrics=metrics,
        x=res.x,
        stages=[dict(vars(s)) | {"round": k} for k, r in runs for s in r.stages],
        trace=[t | {"round": k} for k, r in runs for t in r.trace],
        evaluations={k: sum(r.evaluations.get(k, 0) for _, r in runs) for k in res.evaluations},
        config=config,
        mpcc=mpcc,
        cpu_time=cpu_seconds() - cpu0,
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
