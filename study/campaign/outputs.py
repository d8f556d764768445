"""Files of one solve: result.json, trajectory.csv, trajectory.png (written atomically)."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from problems.pushing.model import STATE_NAMES
from study.io import FILE_MODE, jsonable, temporary_folder
from study.verdict.validate import THRESHOLDS, pushing_trajectory

if TYPE_CHECKING:  # the outputs do not import the solvers
    from study.planning.api import RunRecord


def trajectory_frame(rec: RunRecord) -> pd.DataFrame:
    """One row per knot (and, with collocation, per interval midpoint), in time order: t,
    ``point`` (``knot`` or ``midpoint``), state, control, per-side forces (N, slider frame).
    A midpoint's forces are the mean of its two knots' (the transcription's interpolation)."""
    traj = pushing_trajectory(rec.mpcc, rec.x)
    X, U, lam, ft = traj["X"], traj["U"], traj["lam"], traj["ft"]
    t, kind = traj["t"], np.full(len(X), "knot", dtype=object)
    if "XC" in traj:  # interleave knots 0..N and midpoints 0..N-1
        order = np.argsort(np.r_[t, traj["tc"]], kind="stable")
        t = np.r_[t, traj["tc"]][order]
        kind = np.r_[kind, np.full(len(traj["XC"]), "midpoint", dtype=object)][order]
        X = np.vstack([X, traj["XC"]])[order]
        U = np.vstack([U, traj["UC"]])[order]
        lam = np.vstack([lam, traj["lam_c"]])[order]
        ft = np.vstack([ft, traj["ft_c"]])[order]
    n_rows = len(X)
    df = pd.DataFrame({"t": t, "point": kind})
    sc = rec.mpcc.meta["scenario"]
    if sc.sliders:
        return _several_columns(df, sc, traj, order if "XC" in traj else None, X, U, lam, ft)
    for j, name in enumerate(STATE_NAMES):  # the CSV state columns are the model's state names
        df[name] = X[:, j]
    for j, name in enumerate(("ux", "uy")):
        col = np.full(n_rows, np.nan)
        col[: len(U)] = U[:, j]
        df[name] = col
    for k in range(lam.shape[1]):
        fn, tt = np.full(n_rows, np.nan), np.full(n_rows, np.nan)
        fn[: len(lam)], tt[: len(ft)] = lam[:, k], ft[:, k]
        df[f"fn_{k}"], df[f"ft_{k}"] = fn, tt
    return df


def _padded(values: np.ndarray, n_rows: int) -> np.ndarray:
    col = np.full(n_rows, np.nan)
    col[: len(values)] = values
    return col


def _several_columns(df, sc, traj, order, X, U, lam, ft) -> pd.DataFrame:
    """The columns of a plan with several sliders: the pusher (``x_p .. vy_p``, ``ux, uy``);
    per slider ``<name>`` its state ``x_<name> .. omega_<name>`` and the pusher's forces on its
    sides ``fn_<name>_<k>, ft_<name>_<k>`` (N, its frame); per pair ``<a>_<b>`` the force a
    exerts on b, ``fx_<a>_<b>, fy_<a>_<b>`` (N, world; b exerts the opposite on a), applied at
    ``cx_<a>_<b>, cy_<a>_<b>`` (m, world; empty without contact). Forces of Euler's step n are
    on row n."""
    from study.verdict.sliders import CONTACT_KEYS, pair_forces

    bodies, K, n_rows = sc.bodies, len(sc.bodies), len(X)
    nq = 3 * K + 2
    for j, name in enumerate(("x_p", "y_p")):
        df[name] = X[:, 3 * K + j]
    for j, name in enumerate(("vx_p", "vy_p")):
        df[name] = X[:, nq + 3 * K + j]
    for j, name in enumerate(("ux", "uy")):
        df[name] = _padded(U[:, j], n_rows)
    offsets = np.cumsum([0] + [len(b.vertices) for b in bodies])
    for i, b in enumerate(bodies):
        for j, key in enumerate(("x", "y", "theta")):
            df[f"{key}_{b.name}"] = X[:, 3 * i + j]
        for j, key in enumerate(("vx", "vy", "omega")):
            df[f"{key}_{b.name}"] = X[:, nq + 3 * i + j]
        for k in range(offsets[i + 1] - offsets[i]):
            df[f"fn_{b.name}_{k}"] = _padded(lam[:, offsets[i] + k], n_rows)
            df[f"ft_{b.name}_{k}"] = _padded(ft[:, offsets[i] + k], n_rows)
    keys = CONTACT_KEYS
    forces = pair_forces(sc, traj["XF"], *(traj[k] for k in keys))
    if order is not None:
        mid = pair_forces(sc, traj["XC"], *(traj[f"{k}_c"] for k in keys))
        forces = {key: np.vstack([v, mid[key]])[order] for key, v in forces.items()}
    for key, v in forces.items():
        for j, col in enumerate(("fx", "fy", "cx", "cy")):
            df[f"{col}_{key}"] = _padded(v[:, j], n_rows)
    return df


def result_document(rec: RunRecord) -> dict[str, Any]:
    doc: dict[str, Any] = {
        "problem": rec.problem,
        "solver": rec.solver,
        "schedule": rec.schedule,
        "status": rec.status,
        "raw_status": rec.raw_status,
        "success": rec.success,
        "faithful": rec.faithful,
        "objective": rec.objective,
        "iterations": rec.iterations,
        "build_time_s": rec.build_time,
        "solve_time_s": rec.solve_time,
        "wall_time_s": rec.wall_time,
        "metrics": rec.metrics,
        "thresholds": THRESHOLDS,
        "stages": rec.stages,
        "evaluations": rec.evaluations,
        "config": rec.config,
    }
    meta = rec.mpcc.meta if rec.mpcc is not None else {}
    if meta.get("kind") == "pushing":
        doc["scenario"] = meta["scenario"].to_dict() | {"knots": meta["knots"]}
        doc["transcription"] = meta["transcription"]
        doc["friction"] = meta["friction"]
        doc["force_interpolation"] = meta["force_interpolation"]
        doc["dt_s"] = meta["dt"]
        doc["mesh_s"] = meta["mesh"]
    return jsonable(doc)


def write_outputs(rec: RunRecord, out: Path, figure: bool = True) -> list[Path]:
    """result.json (+ trajectory.csv and trajectory.png for pushing problems) under ``out``."""
    out = Path(out)
    paths = [out / "result.json"]
    files: dict[Path, bytes] = {paths[0]: json.dumps(result_document(rec), indent=2).encode()}
    if rec.mpcc is not None and rec.mpcc.meta.get("kind") == "pushing":
        csv = out / "trajectory.csv"
        files[csv] = trajectory_frame(rec).to_csv(index=False, na_rep="").encode()
        paths.append(csv)
        if figure:
            from study.campaign.plots import plot_plan

            png = out / "trajectory.png"
            files[png] = plot_plan(rec.mpcc, rec.x, title=rec.summary().split(" time=")[0])
            paths.append(png)
    # everything is computed before the first file is written; the folder is written beside
    # ``out`` and renamed into place, so no file of an earlier run in ``out`` survives
    check_output_folder(out, "out")
    tmp = temporary_folder(out)
    for p, data in files.items():
        (tmp / p.name).write_bytes(data)
        os.chmod(tmp / p.name, FILE_MODE)
    old = None
    if out.exists():
        old = temporary_folder(out, "old.")
        os.replace(out, old / out.name)
    os.replace(tmp, out)
    if old is not None:
        import shutil

        shutil.rmtree(old, ignore_errors=True)
    return paths


OUTPUT_FILES = ("result.json", "trajectory.csv", "trajectory.png")


def check_output_folder(out: Path, what: str = "--out", replace: bool = True) -> None:
    """Raise ``ValueError`` naming ``what`` unless ``out`` can be created (or, with ``replace``,
    replaced: an existing folder may hold nothing but a solve's own files)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{what}: {out} exists and is not a folder; choose another path")
    if replace and out.is_dir():
        other = sorted(p.name for p in out.iterdir() if p.name not in OUTPUT_FILES)
        if other:
            raise ValueError(
                f"{what}: {out} holds other files ({', '.join(other[:3])}{', ...' if len(other) > 3 else ''}); "
                "give a new folder or one written by an earlier solve"
            )
    parent = out if out.exists() else out.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise ValueError(f"{what}: {out} lies under {parent}, which is a file; choose another path")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"{what}: {parent} is not writable; choose another path")
