"""The seed task under every relaxation scheme, side by side, for each backend (``make schemes``).

One :func:`study.solve` run per (backend, scheme) on the seed scenario (Euler, seed
friction, N = 10), each capped at ``RUN_TIME_LIMIT``; writes ``seed_schemes.md`` and
``seed_schemes.csv`` under OUT with success (the validator's), status, stages, total
iterations, wall time, final complementarity residual and constraint violation.
"""

from __future__ import annotations

import datetime as dt
import os
import platform
from pathlib import Path

import pandas as pd

from study.campaign.parallel import pool
from study.report.tables import markdown

RUN_TIME_LIMIT = 60.0  # s per run
DEFAULT_BACKENDS = ("ipopt", "slsqp")  # backends compared by default (others with --backend)


def _one(task: dict) -> dict:
    from study.planning.api import solve

    row = dict(task)
    try:
        rec = solve(
            task["scenario"],
            solver=task["backend"],
            schedule=task["scheme"],
            transcription=task["transcription"],
            friction=task["friction"],
            time_limit=RUN_TIME_LIMIT,
        )
        m = rec.metrics
        row |= {
            "success": rec.success,
            "faithful": rec.faithful,
            "status": rec.status,
            "raw_status": rec.raw_status,
            "stages": len(rec.stages),
            "iterations": rec.iterations,
            "wall_time_s": rec.wall_time,
            "objective": rec.objective,
            "complementarity": m.get("complementarity"),
            "constraint_violation": m.get("constraint_violation"),
            "drift_mm": 1e3 * m.get("drift_pos", float("nan")),
            "failed_checks": ",".join(m.get("failed_checks", [])),
        }
    except Exception as exc:  # a crash is a row
        row |= {"success": False, "status": "error", "failed_checks": f"{type(exc).__name__}: {exc}"}
    return row


def tasks(backends: list[str] | None = None, scenario: str = "seed") -> list[dict]:
    from problems.relaxation import SCHEMES
    from solvers import available

    backends = backends or [b for b in DEFAULT_BACKENDS if b in available()]
    return [
        {"scenario": scenario, "transcription": "euler", "friction": "seed", "backend": b, "scheme": s}
        for b in backends
        for s in SCHEMES
    ]


def write(df: pd.DataFrame, out: Path) -> Path:
    from study.io import atomic_write

    cols = [
        "backend",
        "scheme",
        "success",
        "faithful",
        "status",
        "stages",
        "iterations",
        "wall_time_s",
        "objective",
        "complementarity",
        "constraint_violation",
        "drift_mm",
        "failed_checks",
    ]
    df = df.sort_values(["backend", "success", "wall_time_s"], ascending=[True, False, True])
    lines = [
        "# The seed task under every relaxation scheme",
        "",
        f"Generated {dt.datetime.now(dt.UTC):%Y-%m-%d %H:%M} UTC on {platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()} by `make schemes`. Seed scenario, Euler transcription, seed "
        f"friction, N = 10; each scheme's default schedule; each run capped at {RUN_TIME_LIMIT:g} s. "
        "`success` is the validator's verdict on the returned point; `complementarity` is "
        "max_i min(|G_i|, |H_i|) there; `iterations` and `wall_time_s` sum all stages.",
        "",
        markdown(df[[c for c in cols if c in df]]),
    ]
    for b, sub in df.groupby("backend"):
        ok = sub[sub.success == True]  # noqa: E712 - pandas column
        lines.append(
            f"- {b}: {len(ok)}/{len(sub)} schemes give a valid plan"
            + (f"; fastest {ok.iloc[0].scheme} ({ok.iloc[0].wall_time_s:.2f} s)." if len(ok) else ".")
        )
    atomic_write(out / "seed_schemes.csv", df.to_csv(index=False).encode())
    md = out / "seed_schemes.md"
    atomic_write(md, ("\n".join(lines) + "\n").encode())
    return md


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m study.bench.seed_schemes", description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=Path("results"))
    ap.add_argument("--backend", action="append")
    ap.add_argument("--workers", type=int, default=None)
    args = ap.parse_args(argv)
    workers = args.workers or os.cpu_count() or 1
    with pool(workers) as ex:
        rows = list(ex.map(_one, tasks(args.backend)))
    df = pd.DataFrame(rows)
    md = write(df, args.out)
    print(df[["backend", "scheme", "success", "status", "iterations", "wall_time_s", "complementarity"]].to_string())
    print(f"wrote {md}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
