"""The study's figures (matplotlib, Agg), each written atomically as PNG (or GIF) bytes.

* :func:`plans`: each backend's plan on one scenario, drawn as the seed's Fig. 4;
* :func:`convergence`: primal infeasibility vs iteration per backend, and the
  complementarity residual vs relaxation stage per schedule;
* :func:`profiles`: Dolan-More performance profiles (wall time; failures never solve);
* :func:`scaling`: wall time and iterations vs N, log-log, with the fitted slope;
* :func:`sparsity`: the constraint Jacobian of direct transcription next to that of a
  single-shooting formulation of the same task (seed Fig. 1);
* :func:`animation`: a GIF of a plan;
* :func:`execution`: a plan's slider path and angle against the executed trials, overlaid.
"""

from __future__ import annotations

import io
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from study.campaign.plots import draw_plan  # noqa: E402


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def _mpcc_of(rec: dict[str, Any]):
    """The MPCC a record's ``x`` belongs to, in the layout its backend read (FATROP: stages)."""
    from problems import Scenario, build_pushing
    from study.planning.api import stage_form

    c = rec["config"]
    form = stage_form(c["solver"]) if c["transcription"] == "euler" else {}
    return build_pushing(
        Scenario.from_dict(c["scenario_data"]), transcription=c["transcription"], friction=c["friction"], **form
    )


def plans(records: list[dict[str, Any]], title: str) -> bytes | None:
    """One panel per record (already chosen: one per backend)."""
    recs = [r for r in records if r.get("x")]
    if not recs:
        return None
    cols = min(3, len(recs))
    rows = int(np.ceil(len(recs) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 4.2 * rows), squeeze=False)
    for ax, r in zip(axes.ravel(), recs):
        mpcc = _mpcc_of(r)
        verdict = "valid" if r.get("success") else "INVALID"
        faithful = (r.get("metrics") or {}).get("faithful")
        who = r["config"]["solver"] if len({q["config"]["solver"] for q in recs}) > 1 else r["config"]["scenario"]
        label = f"{who} / {r['config']['schedule']['name']}: {verdict}" + (", faithful" if faithful else "")
        draw_plan(ax, mpcc, np.asarray(r["x"], float), label)
        ax.grid(alpha=0.3)
    for ax in axes.ravel()[len(recs) :]:
        ax.axis("off")
    fig.suptitle(title, fontsize=10)
    return _png(fig)


def convergence(iters: pd.DataFrame, stages: pd.DataFrame, title: str) -> bytes | None:
    if iters.empty and stages.empty:
        return None
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    if not iters.empty and "inf_pr" in iters:
        for solver, d in iters.groupby("solver"):
            y = d["inf_pr"].astype(float).to_numpy()
            a.semilogy(np.arange(len(y)), np.maximum(y, 1e-16), lw=1, label=solver)
    a.set_xlabel("iteration (all stages)")
    a.set_ylabel("primal infeasibility")
    a.legend(fontsize=7)
    a.grid(alpha=0.3)
    if not stages.empty:
        for sch, d in stages.groupby("schedule"):
            d = d[d["kind"] != "polish"]
            b.semilogy(d["index"], np.maximum(d["complementarity"].astype(float), 1e-16), "o-", ms=3, lw=1, label=sch)
    b.axhline(1e-6, color="k", ls=":", lw=0.8)
    b.set_xlabel("relaxation stage")
    b.set_ylabel("complementarity residual")
    b.legend(fontsize=7, ncol=2)
    b.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    return _png(fig)


def profiles(prof: pd.DataFrame, by: str, title: str) -> bytes | None:
    if prof.empty:
        return None
    fig, ax = plt.subplots(figsize=(6, 4))
    for name, d in prof.groupby(by):
        ax.step(d["tau"], d["share"], where="post", label=str(name))
    ax.set_xscale("log")
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("tau (time / best time)")
    ax.set_ylabel("share of problems solved")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    ax.set_title(title, fontsize=10)
    return _png(fig)


def fitted_slope(n: np.ndarray, y: np.ndarray) -> float:
    """Least-squares slope of log y against log n."""
    ok = np.isfinite(y) & (y > 0)
    if ok.sum() < 2:
        return float("nan")
    return float(np.polyfit(np.log(n[ok]), np.log(y[ok]), 1)[0])


def scaling(df: pd.DataFrame, title: str) -> tuple[bytes | None, pd.DataFrame]:
    """Time per run, time per iteration and iterations vs N per (solver, transcription), with slopes."""
    d = df[(df.status != "skipped") & df["knots"].notna()]
    groups = [(k, g) for k, g in d.groupby(["solver", "transcription"]) if g["knots"].nunique() >= 3]
    if not groups:
        return None, pd.DataFrame()
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    rows = []
    for (solver, tr), g in groups:
        g = g.groupby("knots").agg(
            wall_time=("wall_time", "median"), iterations=("iterations", "median"), success=("success", "mean")
        )
        n = g.index.to_numpy(float)
        per_iter = (g["wall_time"] / g["iterations"].clip(lower=1)).to_numpy(float)
        label = f"{solver}/{tr}"
        for ax, y in zip(axes, (g["wall_time"].to_numpy(float), per_iter, g["iterations"].to_numpy(float))):
            ax.loglog(n, y, "o-", ms=3, label=f"{label} (slope {fitted_slope(n, y):.2f})")
        rows.append(
            {
                "solver": solver,
                "transcription": tr,
                "N": ",".join(str(int(v)) for v in n),
                "slope_time": fitted_slope(n, g["wall_time"].to_numpy(float)),
                "slope_time_per_iteration": fitted_slope(n, per_iter),
                "slope_iterations": fitted_slope(n, g["iterations"].to_numpy(float)),
                "success_rate": float(g["success"].mean()),
            }
        )
    for ax, lab in zip(axes, ("wall time (s)", "time per iteration (s)", "iterations")):
        ax.set_xlabel("knots N")
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=6)
    fig.suptitle(title, fontsize=10)
    return _png(fig), pd.DataFrame(rows)


def single_shooting_jacobian(scenario, knots: int | None = None):
    """Sparsity of the constraints of a single-shooting formulation: states rolled out from the controls.

    Decision variables per knot: pusher acceleration and contact forces; the slider and pusher
    states are eliminated by the (explicit Euler, regularised-friction) roll-out, so every
    contact and goal row depends on all earlier decisions: a dense lower-triangular pattern.
    """
    import casadi as ca

    from problems.pushing.model import SliderModel

    sc = scenario.with_(knots=knots) if knots else scenario
    model = SliderModel(sc)
    N, M, h = sc.knots, model.M, sc.dt
    z = ca.SX.sym("z", N * (2 + 2 * M))
    x = ca.DM(np.r_[sc.start, sc.pusher_start, np.zeros(5)])
    rows = []
    for n in range(N):
        zn = z[n * (2 + 2 * M) : (n + 1) * (2 + 2 * M)]
        u, lam, ft = zn[0:2], zn[2 : 2 + M], zn[2 + M :]
        v = model.support_velocities(x)
        fdir = ca.vertcat(*[ca.horzcat(vi.T / ca.sqrt(ca.sumsqr(vi) + 1e-6)) for vi in v])
        a = model.acceleration(x, u, lam, ft, fdir)
        d, c, w = model.side_coordinates(x)
        rows += [d, c, w]
        x = ca.vertcat(x[0:5] + h * x[5:10], x[5:10] + h * a)
    rows.append(x[0:3])
    return ca.jacobian(ca.vertcat(*rows), z).sparsity()


def sparsity(scenario, knots: int = 10) -> bytes:
    from problems import build_pushing
    from problems.relaxation import relax

    mpcc = build_pushing(scenario, transcription="euler", knots=knots)
    nlp = relax(mpcc, "scholtes")
    direct = nlp.functions.jac_pattern
    single = single_shooting_jacobian(scenario, knots)
    fig, axes = plt.subplots(1, 2, figsize=(11, 5))
    for ax, sp_, name in ((axes[0], direct, "direct transcription (Euler)"), (axes[1], single, "single shooting")):
        r, c = np.array(sp_.get_triplet()[0]), np.array(sp_.get_triplet()[1])
        ax.plot(c, r, "s", ms=0.6, color="k")
        ax.set_xlim(-0.5, sp_.size2() - 0.5)
        ax.set_ylim(sp_.size1() - 0.5, -0.5)
        dens = sp_.nnz() / max(sp_.size1() * sp_.size2(), 1)
        ax.set_title(f"{name}\n{sp_.size1()} x {sp_.size2()}, {sp_.nnz()} nonzeros ({100 * dens:.1f}%)", fontsize=9)
        ax.set_xlabel("variable")
        ax.set_ylabel("constraint row")
    fig.suptitle(f"Constraint Jacobian sparsity, {scenario.name} task, N = {knots}", fontsize=10)
    return _png(fig)


def animation(rec: dict[str, Any], frames_per_knot: int = 4) -> bytes | None:
    """GIF of a plan: every slider and the pusher moving (states interpolated linearly between
    knots), with one slider the push force drawn as an arrow."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    from problems import geometry as geo
    from study.campaign.plots import SLIDER_COLOURS
    from study.verdict.validate import push_forces_body, pushing_trajectory

    if not rec.get("x"):
        return None
    mpcc = _mpcc_of(rec)
    sc = mpcc.meta["scenario"]
    traj = pushing_trajectory(mpcc, np.asarray(rec["x"], float))
    X, bodies = traj["X"], sc.bodies
    K = len(bodies)
    fb = None if sc.sliders else push_forces_body(sc, traj["lam"], traj["ft"])
    tt = np.linspace(0, len(X) - 1, (len(X) - 1) * frames_per_knot + 1)
    Xi = np.stack([np.interp(tt, np.arange(len(X)), X[:, k]) for k in range(X.shape[1])], axis=1)
    xs_cols, ys_cols = [3 * i for i in range(K + 1)], [3 * i + 1 for i in range(K + 1)]  # sliders, then the pusher
    fig, ax = plt.subplots(figsize=(5, 4.5))
    ax.set_xlim(X[:, xs_cols].min() - 0.08, X[:, xs_cols].max() + 0.08)
    ax.set_ylim(X[:, ys_cols].min() - 0.08, X[:, ys_cols].max() + 0.08)
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    outlines = []
    for i, b in enumerate(bodies):
        colour = plt.get_cmap(SLIDER_COLOURS[i % len(SLIDER_COLOURS)])(0.8) if K > 1 else "r"
        V = np.asarray(b.vertices)
        gp = np.asarray(b.goal[:2]) + V @ geo.rot(b.goal[2]).T
        ax.plot(*np.vstack([gp, gp[:1]]).T, "--", color="b" if K == 1 else colour, lw=1)
        outlines.append(ax.plot([], [], "-", color=colour, lw=1.5)[0])
    (pusher,) = ax.plot([], [], "o", ms=7, mfc="none", mec="tab:green")
    arrow = ax.annotate("", xy=(0, 0), xytext=(0, 0), arrowprops={"arrowstyle": "->", "color": "k"})
    label = ax.set_title("", fontsize=9)

    def frame(i):
        xs = Xi[i]
        for j, (b, outline) in enumerate(zip(bodies, outlines, strict=True)):
            q = xs[3 * j : 3 * j + 3]
            poly = q[:2] + np.asarray(b.vertices) @ geo.rot(q[2]).T
            outline.set_data(*np.vstack([poly, poly[:1]]).T)
        p = xs[3 * K : 3 * K + 2]
        pusher.set_data([p[0]], [p[1]])
        if fb is not None:
            k = min(int(tt[i]), len(fb) - 1)
            arrow.set_position(p)
            arrow.xy = p + geo.rot(xs[2]) @ fb[k] * 0.02
        label.set_text(f"{rec['config']['scenario']} / {rec['config']['solver']}: t = {tt[i] * sc.dt:.2f} s")
        return (*outlines, pusher, arrow, label)

    anim = FuncAnimation(fig, frame, frames=len(tt), blit=False)
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        p = Path(tmp) / "plan.gif"
        anim.save(p, writer=PillowWriter(fps=8))
        data = p.read_bytes()
    plt.close(fig)
    return data


def drift(df: pd.DataFrame, title: str) -> bytes | None:
    """Plan-fidelity drift (force replay vs plan, final position) against N per transcription/friction."""
    d = df[(df.scenario == "seed") & (df.solver == "ipopt") & (df.schedule == "scholtes") & df.drift_pos.notna()]
    if d["knots"].nunique() < 2:
        return None
    fig, ax = plt.subplots(figsize=(6, 4))
    for (tr, fr), g in d.groupby(["transcription", "friction"]):
        g = g.sort_values("knots")
        ax.loglog(g.knots, 1e3 * g.drift_pos.astype(float), "o-", label=f"{tr}, {fr} friction")
        bad = g[~g.success]
        ax.loglog(bad.knots, 1e3 * bad.drift_pos.astype(float), "x", color="k", ms=9)
    from study.verdict.validate import THRESHOLDS

    ax.axhline(1e3 * THRESHOLDS["drift_pos"], color="k", ls=":", lw=0.8, label="faithful threshold")
    ax.set_xlabel("knots N")
    ax.set_ylabel("final-position drift of the force replay (mm)")
    ax.set_title(title + " (x: plan not valid)", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3, which="both")
    return _png(fig)


def execution(frame: pd.DataFrame, outcomes: list, controller: str) -> bytes:
    """The planned slider path and angle (``trajectory.csv`` rows) against each executed
    trial's (``trajectory``, ``success``: a :class:`study.execution.simulator.Outcome` or a stored
    trial), overlaid; green trials succeeded. With several sliders (the plan's ``theta_<name>``
    columns), every slider's, in the order of the plan's columns and of the logged poses."""
    fig, (ax_xy, ax_th) = plt.subplots(1, 2, figsize=(10, 4.2))
    sliders = [c.removeprefix("theta_") for c in frame.columns if c.startswith("theta_")]
    cols = [(f"x_{n}", f"y_{n}", f"theta_{n}") for n in sliders]
    names = sliders if sliders != ["s"] else []
    for i, (cx, cy, ct) in enumerate(cols):
        label = None if i else "plan"
        ax_xy.plot(1e3 * frame[cx], 1e3 * frame[cy], "k-", lw=2, label=label)
        ax_th.plot(frame["t"], np.degrees(frame[ct]), "k-", lw=2, label=label)
        if names:
            ax_xy.annotate(names[i], (1e3 * frame[cx].iloc[0], 1e3 * frame[cy].iloc[0]), fontsize=8)
    for i, o in enumerate(outcomes):
        tr = o.trajectory
        colour = "tab:green" if o.success else "tab:red"
        for s in range(len(cols)):
            label = None if i or s else f"executed ({controller}; green: success)"
            x, y, th = tr[:, 1 + 3 * s], tr[:, 2 + 3 * s], tr[:, 3 + 3 * s]
            ax_xy.plot(1e3 * x, 1e3 * y, "-", color=colour, lw=0.8, alpha=0.7, label=label)
            ax_th.plot(tr[:, 0], np.degrees(th), "-", color=colour, lw=0.8, alpha=0.7, label=label)
    what = "slider centres" if names else "slider centre"
    ax_xy.set(xlabel="x (mm)", ylabel="y (mm)", title=what, aspect="equal")
    ax_th.set(xlabel="t (s)", ylabel="theta (deg)", title="slider angles" if names else "slider angle")
    ax_xy.legend(fontsize=8)
    return _png(fig)


def execution_success(summary: pd.DataFrame, controllers: list[str] | None = None) -> bytes | None:
    """Success rate against perturbation size, one panel per scenario, one line per controller
    (the mean over that scenario's plans; markers and dashes tell overlapping lines apart),
    each plan's own rate faint behind it."""
    if summary.empty:
        return None
    scenarios = list(dict.fromkeys(summary.scenario))
    order = [c for c in (controllers or []) if c in set(summary.controller)]
    order += sorted(set(summary.controller) - set(order))
    fig, axes = plt.subplots(1, len(scenarios), figsize=(5 * len(scenarios), 3.8), squeeze=False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    styles = [("o", "-"), ("s", "--"), ("^", ":"), ("D", "-.")]
    for ax, sc in zip(axes[0], scenarios, strict=True):
        d = summary[summary.scenario == sc]
        for i, controller in enumerate(order):
            dc = d[d.controller == controller]
            if dc.empty:
                continue
            colour, (marker, dash) = colours[i % len(colours)], styles[i % len(styles)]
            for _, plan in dc.groupby(["solver", "transcription", "friction"]):
                ax.plot(plan["size"], plan.success_rate, "-", color=colour, alpha=0.15, lw=1)
            mean = dc.groupby("size").success_rate.mean()
            n = dc.groupby("size").size().max()
            ax.plot(mean.index, mean.values, marker=marker, ls=dash, color=colour, label=f"{controller} ({n} plans)")
        ax.set(xlabel="perturbation size s", ylabel="success rate (mean over plans)", title=sc, ylim=(-0.05, 1.05))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return _png(fig)
