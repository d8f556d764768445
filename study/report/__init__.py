"""``pushstudy report RESULTS_DIR``: tables, figures and ``REPORT.md`` from a study's run records.

Reads ``RESULTS_DIR/runs/*.json`` (only the keys of the study's current grid, from
``study.json``), writes ``runs.parquet`` / ``runs.csv``, ``stages.csv``, ``iterations.parquet``,
``summary_*.csv``, ``figures/*.png`` (and ``figures/plan.gif``) and ``REPORT.md``: a header
(date, versions, CPU), the summary tables, the figures, the metric definitions, and
findings computed from the tables.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from study.io import atomic_write
from study.report import figures, tables
from study.verdict.validate import THRESHOLDS

METRICS = """\
- **success** (the validator, `study/verdict/validate.py`, from the returned point alone): constraint
  violation and complementarity residual max_i min(|G_i|, |H_i|) <= {constraint_violation:g},
  pusher penetration <= {penetration:g} m, force x distance to its side <= {force_gap:g},
  friction-cone and no-slip violations <= {cone:g}, and the final pose inside the goal box.
  A backend's own "converged" flag is never used.
- **faithful**: the planned push forces replayed on the continuous dynamics (scipy LSODA,
  exact Coulomb friction) end within {drift_pos_mm:g} mm and {drift_theta_deg:g} degree of the plan.
- **status**: the backend's normalised status of the stage that produced the point
  (`converged`, `max_iter`, `timeout`, `infeasible`, `diverged`, `error`, `skipped`); a run
  killed at its hard wall-time limit is `timeout`, a worker that died is `error`.
- **sgm_time_s**: shifted geometric mean of wall time, exp(mean(log(t + {shift:g} s))) - {shift:g} s,
  with each failed run charged the largest time limit of the study (the same charge for every
  backend, whatever its own limit); **time_ratio** is it divided by the best group's.
- **performance profile** (Dolan & More 2002): for each backend, the share of problems
  (scenario x transcription x friction x N x schedule) it solves within tau times the
  fastest backend's time on that problem; a failure never counts as solved.
"""


def _keys(out: Path) -> list[str] | None:
    """The study's run keys from study.json; None (every record in runs/) when it is missing
    or unreadable."""
    p = out / "study.json"
    try:
        keys = json.loads(p.read_text(encoding="utf-8"))["keys"]
        return [str(k) for k in keys]
    except FileNotFoundError:
        return None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        print(
            f"pushstudy: warning: {p} is unreadable ({type(exc).__name__}); reporting every record in runs/",
            file=sys.stderr,
        )
        return None


def load_records(out: Path) -> list[dict[str, Any]]:
    from study.campaign.runner import Store

    return Store(out).records(_keys(out))


def _write_png(path: Path, data: bytes | None) -> bool:
    if data is None:
        return False
    atomic_write(path, data)
    return True


def _findings(df: pd.DataFrame, by_solver: pd.DataFrame, by_sched: pd.DataFrame) -> list[str]:
    out = []
    d = df[df.status != "skipped"]
    if d.empty:
        return ["No run completed."]
    if not by_solver.empty:
        best = by_solver.iloc[0]
        out.append(
            f"Most reliable backend: **{best.solver}**, {int(best.succeeded)}/{int(best.runs)} runs valid "
            f"({100 * best.success_rate:.0f}%), time ratio {best.time_ratio:.2f}."
        )
        for r in by_solver.itertuples():
            sub = d[d.solver == r.solver]
            bad = sub[~sub.success]
            if len(bad):
                causes = bad.category.value_counts()
                checks = pd.Series(",".join(bad.failed_checks.fillna("")).split(",")).replace("", np.nan).dropna()
                top = checks.value_counts().head(3).to_dict()
                out.append(
                    f"- {r.solver}: {int(r.succeeded)}/{int(r.runs)} valid; dominant cause of failure "
                    f"**{causes.index[0]}** ({int(causes.iloc[0])} of {len(bad)}; all: {causes.to_dict()})"
                    + (f"; most failed checks {top}" if top else "")
                    + "."
                )
            else:
                out.append(f"- {r.solver}: every run valid.")
    if not by_sched.empty:
        top = by_sched.iloc[0]
        out.append(
            f"Best backend x schedule: **{top.solver} + {top.schedule}** ({int(top.succeeded)}/{int(top.runs)} valid, "
            f"time ratio {top.time_ratio:.2f})."
        )
    ok = d[d.success]
    if "faithful" in d and len(ok):
        nf = int((ok.faithful == True).sum())  # noqa: E712
        out.append(f"Of {len(ok)} valid plans, {nf} are also faithful under the force replay.")
    none = d.groupby(["scenario", "transcription"])["success"].any()
    unsolved = [f"{s}/{t}" for (s, t), v in none.items() if not v]
    if unsolved:
        out.append("No backend produced a valid plan for: " + ", ".join(unsolved) + ".")
    return out


def trial_view(trial: dict[str, Any]):
    """A stored execution trial as :func:`figures.execution` reads an
    :class:`~study.execution.simulator.Outcome`: its logged trajectory and its verdict."""
    from types import SimpleNamespace

    return SimpleNamespace(trajectory=np.asarray(trial["trajectory"], float), success=trial["success"])


def _execution(out: Path, study: dict[str, Any], records: list[dict[str, Any]]) -> list[str]:
    """The execution axis: ``execution.csv`` (one row per trial), ``summary_execution.csv``,
    the success-rate figure, the seed plan executed open loop, and the report's section."""
    from study.campaign.execution_grid import load_executions

    keys = study.get("execution_keys")
    if not keys:
        return []
    docs = load_executions(out, set(keys))
    trials = tables.execution_table(docs)
    if trials.empty:
        return ["## Execution in Drake", "", "No execution job has run (is Drake installed?).", ""]
    summary = tables.execution_summary(trials)
    atomic_write(out / "execution.csv", trials.to_csv(index=False).encode())
    atomic_write(out / "summary_execution.csv", summary.to_csv(index=False).encode())
    fig = out / "figures"
    lines = ["## Execution in Drake", ""]
    grid = study.get("config", {}).get("execution") or {}
    if grid:
        lines += [
            f"Every valid plan of {', '.join(grid['scenarios'])} (one per backend x transcription x friction) run in "
            f"Drake (`study.execution.simulator`) with {', '.join(grid['controllers'])}. Size s: start-pose offsets drawn within "
            f"±({1e3 * grid['start'][0]:g} mm, {1e3 * grid['start'][1]:g} mm, {np.degrees(grid['start'][2]):.0f}°)·s "
            f"and both friction coefficients scaled within 1 ± {grid['friction']:g}·s; {grid['trials']} seeded trials "
            "per size (one at s = 0), the same worlds for every controller. Success: within 5 mm and 3° of the "
            "plan's final pose without penetration. Cells: success rate.",
            "",
        ]
    lines += [tables.markdown(tables.execution_pivot(summary, grid.get("controllers")), floatfmt=".2f")]
    mpc = summary[summary.controller == "mpc"]
    if not mpc.empty and mpc.solve_median_ms.notna().any():
        steps = trials[trials.controller == "mpc"]
        lines += [
            f"MPC per-step QP solve time over {int(steps.solve_steps.sum())} steps: median of the trials' medians "
            f"{steps.solve_median_ms.median():.2f} ms, largest 95th percentile {steps.solve_p95_ms.max():.2f} ms; "
            f"{int(steps.fallbacks.sum())} failed solves fell back to the previous solution.",
            "",
        ]
    errors = trials[trials.error.fillna("") != ""]
    if len(errors):
        lines += [f"{len(errors)} job(s) raised: " + "; ".join(sorted(set(errors.error)))[:500], ""]
    if _write_png(fig / "execution_success.png", figures.execution_success(summary, grid.get("controllers"))):
        lines += ["![success against size](figures/execution_success.png)", ""]
    # the seed task's collocation plan by Ipopt, executed open loop in the nominal world
    by_key = {r["key"]: r for r in records}
    for d in docs:
        j = d["job"]
        if (j["scenario"], j["solver"], j["transcription"], j["controller"], j["size"]) != (
            "seed", "ipopt", "collocation", "open-loop", 0.0
        ) or not d.get("trials"):  # fmt: skip
            continue
        t = d["trials"][0]
        frame = pd.DataFrame(by_key[j["run_key"]]["plan"])
        done = trial_view(t)
        name = f"execution_seed_{j['friction']}.png"
        if _write_png(fig / name, figures.execution(frame, [done], "open-loop")):
            cap = (
                f"The seed task's collocation plan (Ipopt, {j['friction']} friction) open loop in Drake, nominal "
                f"world: {t['error_pos_m'] * 1e3:.1f} mm, {np.degrees(t['error_theta_rad']):.1f}° off the plan."
            )
            lines += [f"![{cap}](figures/{name})", "", f"_{cap}_", ""]
    return lines


def write_report(out: Path, with_animation: bool = True) -> Path:
    """The tables, figures and ``REPORT.md`` of a study folder, from its run records."""
    out = Path(out)
    records = load_records(out)
    if not records:
        raise FileNotFoundError(f"{out}/runs: no run records (run `pushstudy study` first)")
    try:
        study = json.loads((out / "study.json").read_text(encoding="utf-8"))
        study["config"]  # noqa: B018 - a study.json without its config is unreadable too
    except (OSError, ValueError, KeyError, TypeError):
        study = {"config": {}}
    data = _write_tables(out, records)
    made, slopes = _write_figures(out, records, data, with_animation)
    lines = _report_lines(out, study, records, data, made, slopes)
    rep = out / "REPORT.md"
    atomic_write(rep, ("\n".join(lines) + "\n").encode())
    return rep


def _write_tables(out: Path, records: list[dict]) -> dict:
    """runs, stages and iterations tables and the summaries, written to ``out``; returned by name."""
    df = tables.runs_table(records)
    stages = tables.stages_table(records)
    iters = tables.iterations_table(records)
    df.to_parquet(out / "runs.parquet", index=False)
    atomic_write(out / "runs.csv", df.to_csv(index=False).encode())
    atomic_write(out / "stages.csv", stages.to_csv(index=False).encode())
    if not iters.empty:
        iters.astype({c: str for c in iters.columns if iters[c].dtype == object}).to_parquet(
            out / "iterations.parquet", index=False
        )
    by_solver = tables.summary(df, ["solver"])
    fails = tables.failure_table(df)
    by_sched = tables.summary(df, ["solver", "schedule"])
    by_tr = tables.summary(df, ["solver", "transcription"])
    by_sc = tables.summary(df, ["scenario", "solver"])
    for name, t in (
        ("solver", by_solver),
        ("solver_schedule", by_sched),
        ("transcription", by_tr),
        ("scenario", by_sc),
        ("failures", fails),
    ):
        atomic_write(out / f"summary_{name}.csv", t.to_csv(index=False).encode())
    return {
        "df": df,
        "stages": stages,
        "iters": iters,
        "by_solver": by_solver,
        "fails": fails,
        "by_sched": by_sched,
        "by_tr": by_tr,
        "by_sc": by_sc,
    }


def _several_sliders(name: str) -> bool:
    """Whether the shipped scenario ``name`` has several sliders (False for one not shipped)."""
    from problems import ScenarioError, load_scenario

    try:
        return bool(load_scenario(name).sliders)
    except ScenarioError:
        return False


def _write_figures(out: Path, records: list[dict], data: dict, with_animation: bool):
    """The report's figures under ``out/figures``: (file, caption) of each one made, and the scaling slopes."""
    df, stages, iters = data["df"], data["stages"], data["iters"]
    fig = out / "figures"
    made: list[tuple[str, str]] = []
    # plans of each backend on the seed task: a valid one if it has one (scholtes first), else scholtes
    seed = [r for r in records if r["config"]["scenario"] == "seed" and r["config"]["transcription"] == "euler"]
    if seed:
        chosen = {}
        for r in sorted(seed, key=lambda r: (not r.get("success"), r["config"]["schedule"]["name"] != "scholtes")):
            chosen.setdefault(r["config"]["solver"], r)
        if _write_png(fig / "plans_seed.png", figures.plans(list(chosen.values()), "Seed task (Euler)")):
            made.append(("plans_seed.png", "Each backend's plan on the seed task (the seed's Fig. 4 view)."))
        best = [r for r in seed if r.get("success")]
        if with_animation and best:
            gif = figures.animation(min(best, key=lambda r: r.get("wall_time") or 1e9))
            if gif:
                atomic_write(fig / "plan.gif", gif)
                made.append(("plan.gif", "Animation of the fastest valid seed plan."))
    several = [r for r in records if r.get("success") and _several_sliders(r["config"]["scenario"])]
    if with_animation and several:
        gif = figures.animation(min(several, key=lambda r: r.get("wall_time") or 1e9))
        if gif:
            atomic_write(fig / "sliders.gif", gif)
            made.append(("sliders.gif", "Animation of the fastest valid plan with several sliders."))
    # Ipopt's plan on every scenario, per transcription (seed friction, scholtes)
    for tr in ("euler", "collocation"):
        per = [
            r
            for r in records
            if r["config"]["solver"] == "ipopt"
            and r["config"]["transcription"] == tr
            and r["config"]["friction"] == "seed"
            and r["config"]["schedule"]["name"] == "scholtes"
        ]
        first: dict[str, dict] = {}
        for r in sorted(per, key=lambda r: r["config"]["knots"]):  # each scenario at its smallest N
            first.setdefault(r["config"]["scenario"], r)
        per = [first[k] for k in sorted(first)]
        if len(per) > 1 and _write_png(fig / f"plans_ipopt_{tr}.png", figures.plans(per, f"Ipopt plans, {tr}")):
            made.append((f"plans_ipopt_{tr}.png", f"Ipopt's plan on every scenario ({tr}, seed friction, scholtes)."))
    # convergence on the seed task
    seed_keys = {r["key"] for r in seed if r["config"]["schedule"]["name"] == "scholtes"}
    sk = {r["key"] for r in seed if r["config"]["solver"] == "ipopt"}
    if seed_keys:
        img = figures.convergence(
            iters[iters.key.isin(seed_keys)] if not iters.empty else iters,
            stages[stages.key.isin(sk)] if not stages.empty else stages,
            "Seed task: per backend (scholtes) and per schedule (Ipopt)",
        )
        if _write_png(fig / "convergence_seed.png", img):
            made.append(
                ("convergence_seed.png", "Convergence: infeasibility per iteration, complementarity per stage.")
            )
    prof = tables.performance_profile(df, "solver")
    if _write_png(fig / "profile_solver.png", figures.profiles(prof, "solver", "Performance profile: backends")):
        made.append(("profile_solver.png", "Dolan-More performance profile over all runs, by backend."))
    img, slopes = figures.scaling(df, "Scaling in N")
    if _write_png(fig / "scaling.png", img):
        made.append(("scaling.png", "Time and iterations against N (log-log) with fitted slopes."))
    if _write_png(fig / "drift_vs_N.png", figures.drift(df, "Seed task, Ipopt + scholtes")):
        made.append(("drift_vs_N.png", "Plan fidelity against N for both transcriptions."))
    from problems import load_scenario

    if _write_png(fig / "sparsity.png", figures.sparsity(load_scenario("seed"))):
        made.append(("sparsity.png", "Constraint-Jacobian sparsity: direct transcription vs single shooting."))
    return made, slopes


def _report_lines(out: Path, study: dict, records: list[dict], data: dict, made, slopes) -> list[str]:
    """The lines of ``REPORT.md``."""
    df, fails = data["df"], data["fails"]
    by_solver, by_sched, by_tr, by_sc = data["by_solver"], data["by_sched"], data["by_tr"], data["by_sc"]
    execution_lines = _execution(out, study, records)
    # ------------------------------------------------------------ REPORT.md
    env = next((r.get("environment") for r in records if r.get("environment")), {}) or {}
    cfg = study.get("config", {})
    counts = df.status.value_counts().to_dict()
    lines = [
        f"# Study `{cfg.get('name', out.name)}`",
        "",
        cfg.get("description", ""),
        "",
        f"- Runs: {len(df)} ({counts}); valid: {int(df.success.sum())}.",
        f"- Date of the last run: {df.date.dropna().max() if 'date' in df else ''}; code {env.get('git', '?')}.",
        f"- Machine: {env.get('cpu', '?')}, {env.get('cores', '?')} cores; threads per worker {env.get('threads', {})}.",
        f"- Python {env.get('python', '?')}; " + ", ".join(f"{k} {v}" for k, v in (env.get("packages") or {}).items()),
        "",
        "## Findings",
        "",
        *_findings(df, by_solver, by_sched),
        "",
        "## Backends",
        "",
        tables.markdown(by_solver),
        "## Failures by cause",
        "",
        "Runs that did not validate, by backend and cause (`study/verdict/failures.py`: the outcome of the "
        "last solve each run tried).",
        "",
        tables.markdown(fails) if not fails.empty else "No failed run.\n",
        "## Backend x schedule",
        "",
        tables.markdown(by_sched),
        "## Backend x transcription",
        "",
        tables.markdown(by_tr),
        "## Scenario x backend",
        "",
        tables.markdown(by_sc),
    ]
    if not slopes.empty:
        lines += ["## Scaling", "", tables.markdown(slopes)]
    lines += execution_lines
    lines += ["## Figures", ""]
    for f, cap in made:
        lines += [f"![{cap}](figures/{f})", "", f"_{cap}_", ""]
    lines += [
        "## Metric definitions",
        "",
        METRICS.format(
            shift=tables.SGM_SHIFT,
            drift_pos_mm=1e3 * THRESHOLDS["drift_pos"],
            drift_theta_deg=np.degrees(THRESHOLDS["drift_theta"]),
            **{k: v for k, v in THRESHOLDS.items() if k not in ("drift_pos", "drift_theta")},
        ),
        "## All runs",
        "",
        tables.markdown(
            df[
                [
                    "scenario",
                    "transcription",
                    "friction",
                    "knots",
                    "solver",
                    "schedule",
                    "status",
                    "category",
                    "success",
                    "faithful",
                    "iterations",
                    "wall_time",
                    "complementarity",
                    "constraint_violation",
                    "drift_pos",
                    "failed_checks",
                ]
            ]
        ),
    ]
    return lines
