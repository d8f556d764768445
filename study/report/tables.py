"""Tidy tables of a study (pandas): runs, stages, iterations, and summary statistics.

``runs``: one row per run (configuration columns, normalised status, validated success,
objective, iterations, function evaluations, build/solve/wall time, residuals, penetration,
goal error, plan fidelity). ``stages``: one row per relaxation stage. ``iterations``: one
row per solver iteration (whatever trace the backend reports). ``failures``: backend x
failure category (:mod:`study.verdict.failures`).

Summary statistics: success rate, and the shifted geometric mean of wall time
``sgm(t) = exp(mean(log(t + s))) - s`` (shift ``s`` = :data:`SGM_SHIFT` s), where a failed
run is charged the largest time limit of the table (the same charge for every backend); it
is reported normalised to the best group (= 1.0).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from study.verdict import failures

SGM_SHIFT = 1.0  # s

CONFIG_COLUMNS = ["grid", "scenario", "transcription", "friction", "knots", "solver", "schedule", "repetition"]


def runs_table(records: list[dict[str, Any]]) -> pd.DataFrame:
    rows = []
    for r in records:
        c = r["config"]
        m = r.get("metrics") or {}
        ev = r.get("evaluations") or {}
        rows.append(
            {
                "key": r["key"],
                "grid": c.get("grid"),
                "scenario": c["scenario"],
                "transcription": c["transcription"],
                "friction": c["friction"],
                "knots": c["knots"],
                "solver": c["solver"],
                "schedule": c["schedule"]["name"],
                "scheme": c["schedule"]["scheme"],
                "repetition": c["repetition"],
                "time_limit": c["time_limit"],
                "status": r["status"],
                "category": r["category"] if "category" in r else failures.category(r),
                "raw_status": r.get("raw_status", ""),
                "success": bool(r.get("success", False)),
                "faithful": m.get("faithful"),
                "objective": r.get("objective"),
                "iterations": r.get("iterations"),
                "stages": len(r.get("stages") or []),
                "f_evals": ev.get("f"),
                "g_evals": ev.get("g"),
                "jac_evals": ev.get("jac_g"),
                "hess_evals": ev.get("hess_lag"),
                "build_time": r.get("build_time"),
                "solve_time": r.get("solve_time"),
                "wall_time": r.get("wall_time"),
                "constraint_violation": m.get("constraint_violation"),
                "complementarity": m.get("complementarity"),
                "penetration": m.get("penetration"),
                "goal_error": m.get("goal_error_pos"),
                "drift_pos": m.get("drift_pos"),
                "drift_theta": m.get("drift_theta"),
                "failed_checks": ",".join(m.get("failed_checks", []) or []),
                "code_version": c.get("code_version"),
                "date": (r.get("environment") or {}).get("date"),
            }
        )
    df = pd.DataFrame(rows)
    if len(df):
        df = df.sort_values(CONFIG_COLUMNS, na_position="last").reset_index(drop=True)
    return df


def failure_table(df: pd.DataFrame) -> pd.DataFrame:
    """Backend x failure category: how many runs failed for each cause (``study.verdict.failures``)."""
    bad = df[(~df.success) & (df.category != "")]
    if bad.empty:
        return pd.DataFrame()
    order = [c for c in failures.CATEGORIES if c in set(bad.category)]
    t = pd.crosstab(bad.solver, bad.category).reindex(columns=order, fill_value=0)
    return t.assign(failed=t.sum(axis=1)).reset_index()


def stages_table(records: list[dict[str, Any]]) -> pd.DataFrame:
    rows = []
    for r in records:
        for s in r.get("stages") or []:
            rows.append(
                {"key": r["key"], "solver": r["config"]["solver"], "schedule": r["config"]["schedule"]["name"]} | s
            )
    return pd.DataFrame(rows)


def iterations_table(records: list[dict[str, Any]]) -> pd.DataFrame:
    rows = []
    for r in records:
        base = {"key": r["key"], "solver": r["config"]["solver"], "schedule": r["config"]["schedule"]["name"]}
        for i, t in enumerate(r.get("trace") or []):
            rows.append(base | {"iteration": i} | {k: v for k, v in t.items() if not isinstance(v, dict | list)})
    return pd.DataFrame(rows)


def charged_time(df: pd.DataFrame, cap: float | None = None) -> pd.Series:
    """Wall time, with failures (and missing times) charged ``cap`` (default: the largest time
    limit in ``df``, so that a backend given a shorter limit gains nothing by failing fast)."""
    cap = float(df["time_limit"].astype(float).max()) if cap is None else cap
    t = df["wall_time"].astype(float).where(df["success"], np.nan)
    return t.fillna(cap)


def sgm(values: pd.Series, shift: float = SGM_SHIFT) -> float:
    v = np.asarray(values, float)
    return float(np.exp(np.mean(np.log(v + shift))) - shift) if v.size else float("nan")


def summary(df: pd.DataFrame, by: list[str]) -> pd.DataFrame:
    """Per group: runs, successes, success rate, faithful count, sgm time (charged) and its ratio to the best."""
    if df.empty:
        return pd.DataFrame()
    d = df[df.status != "skipped"]
    faithful = d["faithful"].map(lambda v: v is True or v == 1.0)
    d = d.assign(charged=charged_time(d), vf=d["success"].astype(bool) & faithful)
    if d.empty:
        return pd.DataFrame()
    g = d.groupby(by, dropna=False)
    out = pd.DataFrame(
        {
            "runs": g.size(),
            "succeeded": g["success"].sum().astype(int),
            "success_rate": g["success"].mean(),
            "valid_faithful": g["vf"].sum().astype(int),
            "sgm_time_s": g["charged"].apply(sgm),
            "median_iterations": g["iterations"].median(),
            "median_complementarity": g["complementarity"].median(),
        }
    ).reset_index()
    out["time_ratio"] = out["sgm_time_s"] / out["sgm_time_s"].min()
    return out.sort_values(["success_rate", "time_ratio"], ascending=[False, True]).reset_index(drop=True)


def performance_profile(df: pd.DataFrame, by: str = "solver", taus: np.ndarray | None = None) -> pd.DataFrame:
    """Dolan-More profile: for each group, the share of problems solved within tau x the best time.

    A problem is a configuration cell without the grouping column; failures count as unsolved.
    """
    d = df[df.status != "skipped"].copy()
    if d.empty:
        return pd.DataFrame(columns=["tau", by, "share"])
    cell = [c for c in ("scenario", "transcription", "friction", "knots", "solver", "schedule") if c != by]
    d["t"] = d["wall_time"].astype(float).where(d["success"], np.inf)
    t = d.groupby(cell + [by])["t"].median().unstack(by)
    best = t.min(axis=1)
    ratio = t.div(best, axis=0)
    if taus is None:
        finite = ratio.replace(np.inf, np.nan).stack()
        top = float(finite.max()) if len(finite) else 2.0
        taus = np.logspace(0, np.log10(max(top, 2.0)) + 0.05, 60)
    rows = []
    for name in ratio.columns:
        r = ratio[name].to_numpy()
        for tau in taus:
            rows.append({"tau": tau, by: name, "share": float(np.mean(r <= tau))})
    return pd.DataFrame(rows)


def markdown(df: pd.DataFrame, floatfmt: str = ".3g") -> str:
    if df is None or df.empty:
        return "_(no rows)_\n"

    def cell(v) -> str:
        if isinstance(v, bool | np.bool_):
            return str(bool(v))
        if isinstance(v, float | np.floating):
            return "" if np.isnan(v) else format(float(v), floatfmt)
        return "" if v is None else str(v)

    cols = [str(c) for c in df.columns]
    head = "| " + " | ".join(cols) + " |\n|" + "---|" * len(cols) + "\n"
    return head + "".join("| " + " | ".join(cell(v) for v in r) + " |\n" for r in df.itertuples(index=False))


EXECUTION_COLUMNS = ["scenario", "solver", "transcription", "friction", "schedule", "controller", "size"]


def execution_table(docs: list[dict[str, Any]]) -> pd.DataFrame:
    """One row per executed trial of the study's execution axis (``execution/*.json``); a
    job that raised is one row with its ``error`` and ``success`` False."""
    rows = []
    for d in docs:
        job = d["job"]
        base = {c: job[c] for c in EXECUTION_COLUMNS} | {"run_key": job["run_key"], "job_key": job["key"]}
        if "error" in d:
            rows.append(base | {"trial": 0, "success": False, "error": d["error"]})
            continue
        for t in d["trials"]:
            times = np.asarray(t.get("solve_times_s") or [], float)
            rows.append(
                base
                | {
                    "trial": t["trial"],
                    "success": bool(t["success"]),
                    "error_pos_mm": 1e3 * t["error_pos_m"],
                    "error_theta_deg": float(np.degrees(t["error_theta_rad"])),
                    "max_penetration_mm": 1e3 * t["max_penetration_m"],
                    "effort": t["effort"],
                    "fallbacks": t["fallbacks"],
                    "solve_steps": times.size,
                    "solve_median_ms": 1e3 * float(np.median(times)) if times.size else np.nan,
                    "solve_p95_ms": 1e3 * float(np.percentile(times, 95)) if times.size else np.nan,
                    "wall_time_s": t["wall_time_s"],
                    "error": t.get("error", ""),
                }
            )
    columns = [*EXECUTION_COLUMNS, "run_key", "job_key", "trial", "success", "error_pos_mm", "error_theta_deg"]
    columns += ["max_penetration_mm", "effort", "fallbacks", "solve_steps", "solve_median_ms", "solve_p95_ms"]
    columns += ["wall_time_s", "error"]
    return pd.DataFrame(rows).reindex(columns=columns)  # every column, also when every job raised


def execution_summary(trials: pd.DataFrame) -> pd.DataFrame:
    """Per plan x controller x size: trials, success rate, median final errors, and for MPC the
    per-step solve time's median over the trials' medians and the largest 95th percentile."""
    if trials.empty:
        return trials
    keys = [c for c in EXECUTION_COLUMNS if c != "schedule"]
    g = trials.groupby(keys, sort=True)
    out = g.agg(
        trials=("success", "size"),
        success_rate=("success", "mean"),
        median_error_mm=("error_pos_mm", "median"),
        median_error_deg=("error_theta_deg", "median"),
        solve_median_ms=("solve_median_ms", "median"),
        solve_p95_ms=("solve_p95_ms", "max"),
        fallbacks=("fallbacks", "sum"),
        errors=("error", lambda e: int((e.fillna("") != "").sum())),
    ).reset_index()
    return out


def execution_pivot(summary: pd.DataFrame, controllers: list[str] | None = None) -> pd.DataFrame:
    """Success rates with one row per plan and one column per controller (in the order given,
    else by name) and size."""
    if summary.empty:
        return summary
    s = summary.assign(column=[f"{c} s={z:g}" for c, z in zip(summary.controller, summary["size"], strict=True)])
    rank = {c: i for i, c in enumerate(controllers or sorted(set(summary.controller)))}
    s = s.assign(rank=s.controller.map(rank).fillna(len(rank)))
    order = list(dict.fromkeys(s.sort_values(["rank", "controller", "size"]).column))
    p = s.pivot_table(
        index=["scenario", "transcription", "friction", "solver"], columns="column", values="success_rate"
    )
    return p[[c for c in order if c in p.columns]].reset_index()
