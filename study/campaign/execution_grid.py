"""The study's execution axis: valid plans run in Drake under a small perturbation grid.

A study file may carry one ``[execution]`` table::

    [execution]
    scenarios = ["seed", "rotate"]               # plans of these scenarios are executed
    controllers = ["open-loop", "tvlqr", "mpc"]
    sizes = [0.0, 0.5, 1.0]                      # multiples of the perturbation below
    start = [0.005, 0.005, 0.0873]               # m, m, rad: start-pose offsets at size 1
    friction = 0.2                               # friction scales within 1 -+ friction x size
    trials = 10                                  # seeded worlds per size (one at size 0)
    seed = 0

After the solves, one valid plan per scenario x backend x transcription x friction (the first
in the study's cell order) is executed with every controller at every size, in the same seeded
worlds for every controller (:func:`study.execution.simulator.trials`). Each (plan, controller, size) is a
job whose trials are stored in ``execution/<key>.json``; its key hashes the run's key and the
job's settings, so a finished job is not run again and a changed grid is new work. A job that
raises is stored as an error row; the study goes on.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
import traceback
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from study.io import atomic_write, jsonable

EXECUTION_KEYS = {"scenarios", "controllers", "sizes", "start", "friction", "trials", "seed"}


def _numbers(value: Any, where: str, n: int | None = None) -> tuple[float, ...]:
    ok = isinstance(value, list | tuple) and (n is None or len(value) == n) and len(value) > 0
    ok = ok and all(
        isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v >= 0 for v in value
    )
    if not ok:
        count = f"{n} " if n else "a list of "
        raise ValueError(f"execution.{where}: {count}finite numbers >= 0, got {value!r}")
    return tuple(float(v) for v in value)


@dataclass(frozen=True)
class ExecutionGrid:
    """The ``[execution]`` table of a study (module docstring); checked on construction."""

    scenarios: tuple[str, ...] = ("seed", "rotate")
    controllers: tuple[str, ...] = ("open-loop", "tvlqr", "mpc")
    sizes: tuple[float, ...] = (0.0, 0.5, 1.0)
    start: tuple[float, float, float] = (0.005, 0.005, 0.0873)
    friction: float = 0.2
    trials: int = 10
    seed: int = 0

    def __post_init__(self) -> None:
        from study.execution.simulator import CONTROLLERS

        for name in ("scenarios", "controllers"):
            v = getattr(self, name)
            if not (isinstance(v, list | tuple) and v and all(isinstance(s, str) for s in v)):
                raise ValueError(f"execution.{name}: a non-empty list of names, got {v!r}")
            object.__setattr__(self, name, tuple(dict.fromkeys(v)))  # each once, in the order given
        for i, c in enumerate(self.controllers):
            if c not in CONTROLLERS:
                raise ValueError(f"execution.controllers[{i}]: {c!r} is not one of {', '.join(CONTROLLERS)}")
        object.__setattr__(self, "sizes", tuple(dict.fromkeys(_numbers(self.sizes, "sizes"))))
        object.__setattr__(self, "start", _numbers(self.start, "start", 3))
        f = self.friction
        if isinstance(f, bool) or not isinstance(f, int | float) or not (math.isfinite(f) and 0 <= f < 1):
            raise ValueError(f"execution.friction: a number in [0, 1) (the scale's half-range at size 1), got {f!r}")
        for name, low in (("trials", 1), ("seed", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise ValueError(f"execution.{name}: an integer >= {low}, got {v!r}")
        if max(self.sizes) * max(self.friction, 0.0) >= 1:
            raise ValueError(
                f"execution.sizes: the largest size {max(self.sizes):g} times friction {self.friction:g} must be < 1 "
                "(a friction scale must stay positive)"
            )

    def perturbation(self, size: float):
        """The :class:`study.execution.simulator.Perturbation` at ``size``."""
        from study.execution.simulator import Perturbation

        return Perturbation(
            start=tuple(size * a for a in self.start),
            friction=(1 - size * self.friction, 1 + size * self.friction),
        )

    def count(self, size: float) -> int:
        """Trials at ``size``: one in the nominal world, else ``trials``."""
        return 1 if size == 0 else self.trials


def chosen_plans(records: list[dict[str, Any]], grid: ExecutionGrid) -> list[dict[str, Any]]:
    """The first valid record with a stored plan per scenario x backend x transcription x
    friction, among the scenarios of ``grid``, in the order given."""
    chosen: dict[tuple, dict[str, Any]] = {}
    for r in records:
        c = r["config"]
        if r.get("success") and r.get("plan") and c["scenario"] in grid.scenarios:
            chosen.setdefault((c["scenario"], c["solver"], c["transcription"], c["friction"]), r)
    return list(chosen.values())


def jobs(records: list[dict[str, Any]], grid: ExecutionGrid, version: str) -> list[dict[str, Any]]:
    """One job per chosen plan x controller x size, each with its key."""
    out = []
    for r in chosen_plans(records, grid):
        c = r["config"]
        for controller in grid.controllers:
            for size in grid.sizes:
                job = {
                    "run_key": r["key"],
                    "scenario": c["scenario"],
                    "solver": c["solver"],
                    "transcription": c["transcription"],
                    "friction": c["friction"],
                    "schedule": c["schedule"]["name"],
                    "controller": controller,
                    "size": size,
                    "trials": grid.count(size),
                    "seed": grid.seed,
                    "perturbation": asdict(grid.perturbation(size)),
                    "code_version": version,
                }
                text = json.dumps(jsonable(job), sort_keys=True)
                out.append(job | {"key": hashlib.sha256(text.encode()).hexdigest()[:16]})
    return out


def run_job(job: dict[str, Any], scenario_data: dict[str, Any], plan: dict[str, list]) -> dict[str, Any]:
    """The job's trials as rows (never raises: an exception becomes an ``error`` entry)."""
    from problems import Scenario
    from study.execution.simulator import Execution, Perturbation, trials

    try:
        rows = {k: np.asarray(v, float) for k, v in plan.items()}
        outcomes = trials(
            Scenario.from_dict(scenario_data),
            rows,
            Perturbation(**job["perturbation"]),
            job["trials"],
            job["seed"],
            Execution(controller=job["controller"]),
        )
    except Exception as exc:  # a bug or a simulator failure: a row, not a crash
        return {"job": job, "error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc(limit=5)}
    trials_out = []
    for i, o in enumerate(outcomes):
        trials_out.append(
            {
                "trial": i,
                "success": o.success,
                "error_pos_m": o.error_pos,
                "error_theta_rad": o.error_theta,
                "max_penetration_m": o.max_penetration,
                "effort": o.effort,
                "solve_times_s": o.solve_times,
                "fallbacks": o.fallbacks,
                "world": o.settings["world"],
                "wall_time_s": o.wall_time,
                "error": o.error,
                # the executed path of the nominal trial, for the report's figure
                "trajectory": o.trajectory.tolist() if job["size"] == 0 else None,
            }
        )
    return {"job": job, "trials": trials_out}


def _run_one(args: tuple[dict, dict, dict, str]) -> str:
    job, scenario_data, plan, path = args
    atomic_write(Path(path), json.dumps(jsonable(run_job(job, scenario_data, plan))).encode())
    return path


def run_executions(
    records: list[dict[str, Any]],
    grid: ExecutionGrid,
    out: Path,
    version: str,
    workers: int = 1,
    quiet: bool = False,
) -> dict[str, Any]:
    """Run the jobs not stored yet under ``out/execution``; returns counts and the keys of
    all the grid's jobs. Without Drake nothing runs and the count ``skipped`` says so."""
    from solvers import MISSING

    todo = jobs(records, grid, version)
    keys = [j["key"] for j in todo]
    if "snopt" in MISSING:  # Drake carries the simulator
        print(f"pushstudy: execution skipped: Drake is not installed ({MISSING['snopt']})", file=sys.stderr)
        return {"jobs": len(todo), "ran": 0, "skipped": len(todo), "keys": keys}
    folder = Path(out) / "execution"
    folder.mkdir(parents=True, exist_ok=True)
    by_key = {r["key"]: r for r in records}
    pending = [j for j in todo if not (folder / f"{j['key']}.json").exists()]
    args = [
        (
            j,
            by_key[j["run_key"]]["config"]["scenario_data"],
            by_key[j["run_key"]]["plan"],
            str(folder / f"{j['key']}.json"),
        )
        for j in pending
    ]
    # the longest jobs first: feedback before open loop, perturbed before nominal
    args.sort(key=lambda a: (a[0]["controller"] == "open-loop", -a[0]["trials"]))
    from tqdm import tqdm

    bar = tqdm(total=len(args), desc="execution", unit="job", file=sys.stderr, disable=quiet or None)
    try:
        if workers <= 1 or len(args) <= 1:
            for a in args:
                _run_one(a)
                bar.update()
        else:
            import multiprocessing as mp

            from study.campaign.parallel import worker_init

            # one native thread per worker, as the solves' workers: two multi-threaded BLAS pools
            # on two cores make the controllers' matrix exponentials 100x slower (docs/decisions/study.md)
            pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"), initializer=worker_init)
            with pool:
                for _ in pool.map(_run_one, args):
                    bar.update()
    finally:
        bar.close()
    return {"jobs": len(todo), "ran": len(args), "skipped": 0, "keys": keys}


def load_executions(out: Path, keys: set[str] | None = None) -> list[dict[str, Any]]:
    """The stored jobs under ``out/execution`` (only ``keys`` if given); unreadable files are
    skipped with a warning."""
    docs = []
    for p in sorted((Path(out) / "execution").glob("*.json")):
        if keys is not None and p.stem not in keys:
            continue
        try:
            doc = json.loads(p.read_text(encoding="utf-8"))
            doc["job"]["key"]  # noqa: B018 - a file without a job is unreadable
        except (OSError, ValueError, KeyError, TypeError) as exc:
            print(f"pushstudy: warning: skipped {p}: {str(exc)[:120]}", file=sys.stderr)
            continue
        docs.append(doc)
    return docs


__all__ = ["ExecutionGrid", "chosen_plans", "jobs", "load_executions", "run_executions", "run_job"]
