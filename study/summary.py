"""`make study` (foundation version): every shipped scenario with one backend, and drift vs N.

Writes under OUT: ``summary.md`` (the tables), ``summary.csv`` (one row per run),
``figures/<run>.png`` (each plan, drawn as the seed's Fig. 4) and ``figures/drift_vs_N.png``.
Runs go through a process pool (one per core); a run that raises becomes a row.
"""

from __future__ import annotations

import datetime as dt
import os
import platform
import traceback
from pathlib import Path

import numpy as np
import pandas as pd

from study.parallel import pool
from study.tables import markdown

RUN_TIME_LIMIT = 90.0  # s per run (keeps `make study` near 15 minutes on 2 cores)
DRIFT_KNOTS = (10, 20, 40)


def _one(task: dict) -> dict:
    from study.api import solve
    from study.outputs import atomic_write
    from study.plots import plot_plan

    row = dict(task)
    try:
        rec = solve(
            task["scenario"],
            solver=task["solver"],
            schedule="scholtes",
            transcription=task["transcription"],
            friction=task["friction"],
            knots=task.get("knots"),
            time_limit=RUN_TIME_LIMIT,
        )
        m = rec.metrics
        row |= {
            "knots": rec.config["knots"],
            "status": rec.status,
            "success": rec.success,
            "faithful": rec.faithful,
            "objective": rec.objective,
            "iterations": rec.iterations,
            "stages": len(rec.stages),
            "wall_time_s": rec.wall_time,
            "constraint_violation": m.get("constraint_violation"),
            "complementarity": m.get("complementarity"),
            "penetration_m": m.get("penetration"),
            "goal_error_m": m.get("goal_error_pos"),
            "drift_mm": 1e3 * m.get("drift_pos", np.nan),
            "drift_deg": np.degrees(m.get("drift_theta", np.nan)),
            "failed_checks": ",".join(m.get("failed_checks", [])),
        }
        if task.get("figure"):
            atomic_write(Path(task["figure"]), plot_plan(rec.mpcc, rec.x, title=rec.summary().split(" time=")[0]))
    except Exception as exc:  # a crash is a row, not the end of the study
        row |= {
            "status": "error",
            "success": False,
            "failed_checks": f"{type(exc).__name__}: {exc}",
            "traceback": traceback.format_exc(limit=3),
        }
    return row


def run_summary(out: Path, solver: str = "ipopt", workers: int | None = None) -> int:
    from problems import shipped_names

    out = Path(out)
    fig = out / "figures"
    tasks = []
    for name in shipped_names():
        for tr in ("euler", "collocation"):
            for fr in ("seed", "complementarity"):
                tasks.append(
                    {
                        "group": "scenarios",
                        "scenario": name,
                        "solver": solver,
                        "transcription": tr,
                        "friction": fr,
                        "figure": str(fig / f"{name}_{tr}_{fr}.png"),
                    }
                )
    for tr in ("euler", "collocation"):
        for n in DRIFT_KNOTS:
            tasks.append(
                {
                    "group": "drift",
                    "scenario": "seed",
                    "solver": solver,
                    "transcription": tr,
                    "friction": "seed",
                    "knots": n,
                    "figure": str(fig / f"seed_{tr}_N{n}.png"),
                }
            )
    tasks.sort(key=lambda t: t["transcription"] != "collocation")  # long runs first
    with pool(workers) as ex:
        rows = list(ex.map(_one, tasks))
    df = pd.DataFrame(rows)
    (out).mkdir(parents=True, exist_ok=True)
    df.drop(columns=["figure"]).to_csv(out / "summary.csv", index=False)
    _drift_plot(df[df.group == "drift"], fig / "drift_vs_N.png")
    cols = [
        "scenario",
        "transcription",
        "friction",
        "knots",
        "status",
        "success",
        "faithful",
        "objective",
        "iterations",
        "wall_time_s",
        "complementarity",
        "drift_mm",
        "drift_deg",
        "failed_checks",
    ]
    sc = df[df.group == "scenarios"].sort_values(["scenario", "transcription", "friction"])
    dr = df[df.group == "drift"].sort_values(["transcription", "knots"])
    text = [
        "# Shipped scenarios solved with Ipopt (scholtes schedule)\n",
        f"Generated {dt.datetime.now(dt.UTC).strftime('%Y-%m-%d %H:%M UTC')} on {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores, Python {platform.python_version()}. `success` is the validator's verdict "
        "(residuals within the thresholds of `study/validate.py`); `faithful` means the planned forces, replayed on "
        "the continuous dynamics with exact Coulomb friction, end within 5 mm and 1 degree of the plan. "
        f"Each run is capped at {RUN_TIME_LIMIT:.0f} s.\n",
        f"**{int(sc.success.sum())}/{len(sc)} runs succeed; {int((sc.success & (sc.faithful == True)).sum())} are also faithful.**\n",  # noqa: E712
        markdown(sc[[c for c in cols if c in sc]]),
        "\n## Plan fidelity against N (seed task)\n",
        "![drift vs N](figures/drift_vs_N.png)\n",
        markdown(dr[[c for c in cols if c in dr]]),
    ]
    (out / "summary.md").write_text("\n".join(text))
    print(f"wrote {out / 'summary.md'}: {int(sc.success.sum())}/{len(sc)} scenario runs succeed")
    return 0


def _drift_plot(df: pd.DataFrame, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.6))
    for tr, g in df.groupby("transcription"):
        g = g.sort_values("knots")
        ax.plot(g.knots, g.drift_mm, "o-", label=tr)
        for _, r in g[~g.success.astype(bool)].iterrows():
            ax.plot(r.knots, r.drift_mm, "x", color="r", ms=10)
    ax.axhline(5.0, color="k", ls=":", lw=1, label="faithful limit (5 mm)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("knots N")
    ax.set_ylabel("final-position drift of force replay (mm)")
    ax.set_title("seed task: plan fidelity (red x: not a valid solution)", fontsize=8)
    ax.legend(fontsize=8)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
