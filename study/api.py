"""``study.solve``: one problem, one backend, one schedule -> one validated record."""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from problems import MPCC, Scenario, build_pushing, load_scenario
from study.schedules import ScheduleRun, run, schedule_from
from study.validate import validate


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


def solve(
    problem: MPCC | Scenario | str | Path,
    solver: str = "ipopt",
    schedule: str | Mapping[str, Any] | None = "scholtes",
    *,
    transcription: str = "euler",
    friction: str = "seed",
    knots: int | None = None,
    options: Mapping[str, Any] | None = None,
    with_fidelity: bool = True,
    time_limit: float | None = None,
    x0: np.ndarray | None = None,
) -> RunRecord:
    """Solve an MPCC or a pushing scenario (name, path or Scenario) and validate the result.

    ``x0`` (one value per MPCC variable) replaces the problem's own start point.
    """
    t0 = time.perf_counter()
    sch = schedule_from(schedule)
    config: dict[str, Any] = {"solver": solver, "schedule": sch.to_dict(), "options": dict(options or {})}
    if isinstance(problem, MPCC):
        mpcc = problem
    else:
        scenario = load_scenario(problem)
        mpcc = build_pushing(scenario, transcription=transcription, friction=friction, knots=knots)
        config |= {"transcription": transcription, "friction": friction, "knots": mpcc.meta["knots"]}
    t_build = time.perf_counter() - t0

    def accept(x: np.ndarray) -> bool:
        return bool(validate(mpcc, x, with_fidelity=False)["success"])

    res: ScheduleRun = run(mpcc, solver, sch, options=options, accept=accept, time_limit=time_limit, x0=x0)
    metrics = validate(mpcc, res.x, with_fidelity=with_fidelity)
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
        iterations=res.iterations,
        build_time=t_build + res.build_time,
        solve_time=res.solve_time,
        wall_time=wall,
        metrics=metrics,
        x=res.x,
        stages=[dict(vars(s)) for s in res.stages],
        trace=res.trace,
        evaluations=dict(res.evaluations),
        config=config,
        mpcc=mpcc,
    )
