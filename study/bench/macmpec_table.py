"""The MacMPEC validation table: every relaxation scheme x backend on the 21-problem subset.

Each cell is one :func:`study.solve` run (the scheme's default schedule, see
``study.planning.schedules.Schedule``) classified by :func:`problems.macmpec.classify` from the
returned point: ``solved`` (valid to 1e-6 and at the best known value), ``feasible``
(valid, other value) or ``failed``. Writes ``macmpec.md`` and ``macmpec.csv`` under OUT
(``make macmpec``). Runs go through a process pool; a run that raises or exceeds the
per-run limit is a ``failed`` row with the reason, never a crash of the table.
"""

from __future__ import annotations

import datetime as dt
import os
import platform
from dataclasses import replace
from pathlib import Path

import pandas as pd

from study.campaign.parallel import pool
from study.report.tables import markdown

RUN_TIME_LIMIT = 60.0  # s per (problem, backend, scheme)
DEFAULT_BACKENDS = ("ipopt", "slsqp", "sqp", "casadi-sqp", "casadi-sqp-qrqp", "snopt")  # compared by default
CLASSES = ("solved", "feasible", "failed")


def _one(task: dict) -> dict:
    from problems.macmpec import PROBLEMS, classify
    from study.planning.api import solve
    from study.planning.schedules import schedule_from

    row = dict(task)
    try:
        mpcc = PROBLEMS[task["problem"]]()
        schedule = schedule_from(task["scheme"])
        if task.get("sigma0") is not None and schedule.scheme != "exact":
            schedule = replace(schedule, sigma0=float(task["sigma0"]))
        rec = solve(mpcc, solver=task["backend"], schedule=schedule, time_limit=RUN_TIME_LIMIT)
        m = rec.metrics
        row |= {
            "f_star": mpcc.meta["f_star"],
            "objective": rec.objective,
            "result": classify(mpcc, rec.x, rec.objective, rec.success),
            "status": rec.status,
            "success": rec.success,
            "iterations": rec.iterations,
            "stages": len(rec.stages),
            "polished": any(s["kind"] == "polish" and s["accepted"] for s in rec.stages),
            "wall_time_s": rec.wall_time,
            "constraint_violation": m.get("constraint_violation"),
            "complementarity": m.get("complementarity"),
            "note": ",".join(m.get("failed_checks", [])),
        }
    except Exception as exc:  # a crash is a row
        row |= {"result": "failed", "status": "error", "success": False, "note": f"{type(exc).__name__}: {exc}"}
    return row


SIGMA0 = (1e-2, 1.0, 10.0)  # initial sigma: the package default (tuned on pushing), the published one, and larger


def tasks(
    backends: list[str] | None = None, schemes: list[str] | None = None, sigma0s: list[float] | None = None
) -> list[dict]:
    """The grid: backend x scheme x sigma0 x problem (``exact`` has no sigma: one column)."""
    from problems.macmpec import PROBLEMS
    from problems.relaxation import SCHEMES
    from solvers import available

    backends = backends or [b for b in DEFAULT_BACKENDS if b in available()]
    out = []
    for b in backends:
        for s in schemes or SCHEMES:
            for s0 in [None] if s == "exact" else (sigma0s or SIGMA0):
                label = s if s0 is None else f"{s} s0={s0:g}"
                out += [{"problem": p, "backend": b, "scheme": s, "sigma0": s0, "schedule": label} for p in PROBLEMS]
    return out


def run_table(tasks_: list[dict], workers: int | None = None) -> pd.DataFrame:
    workers = workers or os.cpu_count() or 1
    if workers == 1:
        rows = [_one(t) for t in tasks_]
    else:
        with pool(workers) as ex:
            rows = list(ex.map(_one, tasks_, chunksize=4))
    return pd.DataFrame(rows)


def totals(df: pd.DataFrame) -> pd.DataFrame:
    """Counts of solved / feasible / failed per backend x scheme, best first."""
    t = df.pivot_table(index=["backend", "schedule"], columns="result", values="problem", aggfunc="count", fill_value=0)
    for c in CLASSES:
        if c not in t:
            t[c] = 0
    t = t[list(CLASSES)].astype(int)
    t["time_s"] = df.groupby(["backend", "schedule"])["wall_time_s"].sum()
    t["iterations"] = df.groupby(["backend", "schedule"])["iterations"].sum()
    return t.sort_values(["solved", "feasible", "time_s"], ascending=[False, False, True]).reset_index()


def _symbol(result: str) -> str:
    return {"solved": "S", "feasible": "f", "failed": "x"}.get(result, "?")


def matrix(df: pd.DataFrame, backend: str) -> pd.DataFrame:
    sub = df[df.backend == backend]
    m = sub.pivot(index="problem", columns="schedule", values="result").map(_symbol)
    return m.reindex(sorted(m.index))


def write(df: pd.DataFrame, out: Path) -> Path:
    from study.io import atomic_write

    out.mkdir(parents=True, exist_ok=True)
    n_problems = df.problem.nunique()
    tot = totals(df)
    lines = [
        "# MacMPEC subset: relaxation schemes x backends",
        "",
        f"Generated {dt.datetime.now(dt.UTC):%Y-%m-%d %H:%M} UTC on {platform.machine()}, "
        f"{os.cpu_count()} cores, Python {platform.python_version()} by `make macmpec`. "
        f"{n_problems} problems from `../shared/macmpec/PROBLEMS.md`. A result is **solved** (S) when "
        "the returned point satisfies every constraint and complementarity to 1e-6 and its objective "
        "is within 1e-4 max(1, |f*|) of the best known value, **feasible** (f) when it is valid but at "
        "another value, **failed** (x) otherwise: decided from the point, not from the solver's flag. "
        "Each scheme runs its default schedule (`study/planning/schedules.py`: kappa = 0.1, sigma_min = 1e-12, "
        "recovery and polish on) from three initial sigma0 (`s0`); `exact` is one unrelaxed solve, no polish.",
        "",
        "## Totals",
        "",
        markdown(tot),
    ]
    best = tot.iloc[0]
    lines += [
        f"Best: **{best.backend} + {best.schedule}**, {best.solved}/{n_problems} solved to the best known value.",
        "",
    ]
    unsolved = sorted(set(df.problem) - set(df[df.result == "solved"].problem))
    lines += [
        "Problems that no scheme and backend solved: " + (", ".join(unsolved) if unsolved else "none") + ".",
        "",
    ]
    for backend in df.backend.unique():
        lines += [f"## Per problem: {backend}", "", markdown(matrix(df, backend).reset_index())]
        bad = df[(df.backend == backend) & (df.result != "solved")]
        if len(bad):
            lines += ["Not solved (objective found vs best known; checks failed or error):", ""]
            lines += [
                f"- {r.problem} / {r.schedule}: {r.result}, f = {r.objective:.6g} (f* = {r.f_star:g}), "
                f"status {r.status}{'; ' + r.note if isinstance(r.note, str) and r.note else ''}"
                for r in bad.sort_values(["problem", "schedule"]).itertuples()
            ]
            lines.append("")
    atomic_write(out / "macmpec.csv", df.to_csv(index=False).encode())
    md = out / "macmpec.md"
    atomic_write(md, ("\n".join(lines) + "\n").encode())
    return md


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m study.bench.macmpec_table", description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=Path("results"))
    ap.add_argument("--backend", action="append", help="backend(s); default: every installed one")
    ap.add_argument("--scheme", action="append", help="scheme(s); default: all")
    ap.add_argument("--sigma0", action="append", type=float, help=f"initial sigma(s); default {SIGMA0}")
    ap.add_argument("--workers", type=int, default=None)
    args = ap.parse_args(argv)
    df = run_table(tasks(args.backend, args.scheme, args.sigma0), workers=args.workers)
    md = write(df, args.out)
    tot = totals(df)
    print(tot.to_string(index=False))
    print(f"wrote {md}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
