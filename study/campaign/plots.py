"""Figures (matplotlib, Agg): the seed's Fig. 4 picture of a push plan."""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from problems import geometry as geo  # noqa: E402
from problems.mpcc import MPCC  # noqa: E402
from study.verdict.validate import push_forces_body, pushing_trajectory  # noqa: E402


def draw_plan(ax, mpcc: MPCC, x: np.ndarray, label: str | None = None) -> None:
    """Slider poses (red outlines, darker later), pusher (green), push forces (black arrows)."""
    sc = mpcc.meta["scenario"]
    traj = pushing_trajectory(mpcc, x)
    if sc.sliders:
        _draw_several(ax, sc, traj, label)
        return
    X, lam, ft = traj["X"], traj["lam"], traj["ft"]
    V = np.asarray(sc.vertices)
    fb = push_forces_body(sc, lam, ft)
    n = len(X)
    scale = 0.02  # m per N
    for j, xs in enumerate(X):
        R = geo.rot(xs[2])
        poly = xs[:2] + V @ R.T
        ax.fill(*np.vstack([poly, poly[:1]]).T, fc="none", ec=plt.cm.Reds(0.3 + 0.7 * j / max(n - 1, 1)), lw=1.2)
        ax.plot(*xs[3:5], "o", ms=6, mfc="none", mec="tab:green")
        if j < len(fb) and np.linalg.norm(fb[j]) > 1e-6:
            f = R @ fb[j]
            ax.annotate(
                "", xy=xs[3:5] + scale * f, xytext=xs[3:5], arrowprops={"arrowstyle": "->", "color": "k", "lw": 1.2}
            )
    goal = np.asarray(sc.goal)
    gpoly = goal[:2] + V @ geo.rot(goal[2]).T
    ax.plot(*np.vstack([gpoly, gpoly[:1]]).T, "b--", lw=1, label="goal")
    ax.plot(X[:, 3], X[:, 4], "-", color="tab:green", lw=0.6, alpha=0.6)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if label:
        ax.set_title(label, fontsize=8)


SLIDER_COLOURS = ("Reds", "Blues", "Purples", "Oranges", "Greys")  # one colour map per slider, in turn


def _draw_several(ax, sc, traj, label: str | None) -> None:
    """:func:`draw_plan` for several sliders: each in its own colour, darker later, its goal
    dashed; the pusher (green) and its path; no force arrows."""
    X, K = traj["X"], len(sc.bodies)
    n = len(X)
    for i, b in enumerate(sc.bodies):
        cmap = plt.get_cmap(SLIDER_COLOURS[i % len(SLIDER_COLOURS)])
        V = np.asarray(b.vertices)
        for j, xs in enumerate(X):
            q = xs[3 * i : 3 * i + 3]
            poly = q[:2] + V @ geo.rot(q[2]).T
            ax.fill(*np.vstack([poly, poly[:1]]).T, fc="none", ec=cmap(0.3 + 0.7 * j / max(n - 1, 1)), lw=1.2)
        goal = np.asarray(b.goal)
        gpoly = goal[:2] + V @ geo.rot(goal[2]).T
        ax.plot(*np.vstack([gpoly, gpoly[:1]]).T, "--", color=cmap(0.9), lw=1, label=f"goal {b.name}")
    ax.plot(X[:, 3 * K], X[:, 3 * K + 1], "o-", ms=5, mfc="none", color="tab:green", lw=0.6)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if label:
        ax.set_title(label, fontsize=8)


def plot_plan(mpcc: MPCC, x: np.ndarray, title: str | None = None) -> bytes:
    """PNG bytes of :func:`draw_plan` on a fresh figure."""
    fig, ax = plt.subplots(figsize=(6, 5.5))
    draw_plan(ax, mpcc, x, title)
    ax.grid(alpha=0.3)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()
