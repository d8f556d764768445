"""Collocation plans that solve and are faithful: the Euler start and mesh refinement.

Start. A collocation solve starts from the Euler plan of the same task and mesh, solved by
the same backend and schedule (:func:`euler_start`): knots, forces and controls from the
Euler plan, midpoints their means. It fixes the contact-mode sequence close to a consistent
one; from the default guess the relaxed collocation stages take far more iterations.

Refinement.

Hermite-Simpson is fourth order where the dynamics are smooth, but a pushing plan has
switches inside its intervals: the slider breaking away from static friction, coming to
rest, a friction direction turning. No fixed-mesh polynomial follows those, and the plan
drifts from the continuous dynamics by millimetres at the scenarios' own N. Refinement
finds the intervals that cause the drift and bisects them:

1. solve the collocation MPCC on the mesh ``h_0 .. h_{N-1}``;
2. replay the plan under its interpolated forces (:func:`study.verdict.validate.replay_plan`) and charge each
   interval n what it adds to the replay's error at the knots, ``d_n = e_{n+1} - e_n``;
3. weigh it by its effect on the end pose: ``E_n = |d_pos| + |d_vel| (T - t_{n+1})``
   (m; the same for the angle with omega, rad);
4. stop when the whole replay ends within ``tol_pos`` / ``tol_theta`` of the plan;
   otherwise bisect every interval with ``E_n > share * tol`` (at least the worst one), start
   from the plan interpolated onto the new mesh (states and controls quadratic through knot,
   midpoint, knot; forces linear) and solve again.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from problems.mpcc import MPCC
from problems.pushing.transcription import build
from study.verdict.replay import lagrange3
from study.verdict.sliders import plan_states, replay_sliders
from study.verdict.validate import FIDELITY_POS, FIDELITY_THETA, pushing_trajectory, replay_plan


@dataclass(frozen=True)
class Refinement:
    """When and how far a collocation mesh is refined (see module docstring)."""

    tol_pos: float = FIDELITY_POS  # m, replayed final position within this of the plan's
    tol_theta: float = FIDELITY_THETA  # rad, replayed final angle within this
    max_rounds: int = 4  # re-solves after the first solve
    max_knots: int = 80  # no refinement beyond this many intervals
    share: float = 0.25  # bisect intervals whose weighted defect exceeds share * tol

    def __post_init__(self) -> None:
        for key in ("tol_pos", "tol_theta", "share"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int | float) or not (math.isfinite(v) and v > 0):
                raise ValueError(f"refinement.{key}: must be a positive number, got {v!r}")
        for key in ("max_rounds", "max_knots"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"refinement.{key}: must be a non-negative integer, got {v!r}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _interpolants(traj: dict[str, Any]):
    """Piecewise interpolants of a collocation plan: x(t), u(t) quadratic, the forces (lam, ft and
    those between sliders) linear."""
    t = traj["t"]

    def quad(knot: np.ndarray, mid: np.ndarray):
        def at(s: float) -> np.ndarray:
            n = int(np.clip(np.searchsorted(t, s, side="right") - 1, 0, len(t) - 2))
            return lagrange3(knot[n], mid[n], knot[n + 1], t[n], t[n + 1])(s)

        return at

    def lin(knot: np.ndarray):
        return lambda s: np.array([np.interp(s, t, knot[:, j]) for j in range(knot.shape[1])])

    forces = {key: lin(traj[key]) for key in ("lam", "ft", "f_pos", "f_neg") if key in traj}
    return {"X": quad(traj["X"], traj["XC"]), "U": quad(traj["U"], traj["UC"])} | forces


def interpolate_plan(traj: dict[str, Any], times: np.ndarray) -> dict[str, np.ndarray]:
    """Start blocks (X, XC, U, UC and the forces) for the knot ``times`` from a collocation plan."""
    f = _interpolants(traj)
    mids = (times[:-1] + times[1:]) / 2
    knots = {key: np.array([f[key](s) for s in times]) for key in f}
    return knots | {"XC": np.array([f["X"](s) for s in mids]), "UC": np.array([f["U"](s) for s in mids])}


def interval_defects(mpcc: MPCC, x: np.ndarray) -> np.ndarray:
    """(N, 2): weighted replay defects ``E_n`` (m, rad) of the intervals of a collocation point.

    One replay of the whole plan (:func:`study.verdict.validate.replay_plan`) gives the error
    ``e_k = y(t_k) - y_k`` at every knot; interval n is charged what it adds,
    ``d_n = e_{n+1} - e_n``, weighted by the time left:
    ``E_n = |d_pos| + |d_vel| (T - t_{n+1})`` (and the same for the angle with omega).
    """
    traj = pushing_trajectory(mpcc, x)
    t, X, sc = traj["t"], traj["X"], mpcc.meta["scenario"]
    if sc.sliders:  # several sliders: each one's defects, the largest charged
        K = len(sc.bodies)
        err = (replay_sliders(sc, traj) - plan_states(X, K)).reshape(len(t), K, 6)
    else:
        err = (replay_plan(sc, traj) - np.c_[X[:, 0:3], X[:, 5:8]])[:, None, :]
    d = np.diff(err, axis=0)
    rest = (t[-1] - t[1:])[:, None]
    return np.c_[
        np.max(np.hypot(d[..., 0], d[..., 1]) + np.hypot(d[..., 3], d[..., 4]) * rest, axis=1),
        np.max(np.abs(d[..., 2]) + np.abs(d[..., 5]) * rest, axis=1),
    ]


def refined_mesh(mesh: np.ndarray, defects: np.ndarray, ref: Refinement) -> np.ndarray:
    """Bisect the intervals whose defect exceeds ``share * tol`` (at least the worst one)."""
    scaled = np.max(defects / np.array([ref.tol_pos, ref.tol_theta]), axis=1)
    split = scaled > ref.share
    split[int(np.argmax(scaled))] = True
    return np.concatenate([[h / 2, h / 2] if s else [h] for h, s in zip(mesh, split, strict=True)])


def refined_problem(mpcc: MPCC, x: np.ndarray, mesh: np.ndarray) -> MPCC:
    """The same collocation MPCC on ``mesh``, starting from the plan ``x`` interpolated onto it."""
    meta = mpcc.meta
    times = np.r_[0.0, np.cumsum(mesh)]
    guess = interpolate_plan(pushing_trajectory(mpcc, x), times)
    return build(
        meta["scenario"],
        transcription="collocation",
        friction=meta["friction"],
        mesh=mesh,
        guess=guess,
        speed_smoothing=meta["speed_smoothing"],
        smoothing=meta["smoothing"],
    )


def euler_start(plan: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Collocation start blocks from the blocks of an Euler plan on the same mesh with
    ``euler_contact="start"``: knot states as they are, controls and forces (the pusher's and
    those between sliders) with the last one repeated (step n's force acts at knot n); midpoint states and controls the means of their
    neighbours."""
    X, U = plan["X"], plan["U"]
    forces = {key: np.vstack([plan[key], plan[key][-1:]]) for key in ("lam", "ft", "f_pos", "f_neg") if key in plan}
    return {"X": X, "XC": (X[:-1] + X[1:]) / 2, "U": np.vstack([U, U[-1:]]), "UC": U} | forces


__all__ = ["Refinement", "euler_start", "interpolate_plan", "interval_defects", "refined_mesh", "refined_problem"]
