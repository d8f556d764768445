"""The verdict's checks of a plan with several sliders, recomputed in numpy from the unpacked
trajectory (not with the transcription's CasADi expressions).

The pusher against each slider: the one-slider checks of :func:`study.verdict.validate.contact_metrics`
on that slider's own view of the state ``(q_i, p, v_i, v_p)`` and its sides' forces. Between
sliders, at every state where forces act (and every knot and midpoint for overlap):

* ``slider_overlap`` (m): the penetration depth of every two polygons (separating axes);
* ``slider_force_gap`` (N m): each vertex-side combo's normal force ``f+ + f-`` times the
  vertex's distance from the side's segment;
* ``slider_cone`` (N): the most negative cone-edge force;
* ``slider_slip`` (N m): the force on the cone edge that sliding forbids times the sliding
  distance over a knot spacing, ``h (max(w, 0) f- + max(-w, 0) f+)``.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np

from problems import geometry as geo

SLIDER_TOLS = {"slider_overlap": 1e-6, "slider_force_gap": 1e-6, "slider_cone": 1e-6, "slider_slip": 1e-6}


def slider_view(X: np.ndarray, index: int, count: int) -> np.ndarray:
    """Slider ``index``'s one-slider state rows ``(x, y, theta, x_p, y_p, vx, vy, omega, vx_p, vy_p)``."""
    nq = 3 * count + 2
    cols = [*range(3 * index, 3 * index + 3), 3 * count, 3 * count + 1]
    cols += [nq + c for c in cols]
    return X[:, cols]


def _world(body, pose: np.ndarray) -> np.ndarray:
    return pose[:2] + np.asarray(body.vertices, float) @ geo.rot(pose[2]).T


def _combos(scenario) -> list[tuple[int, int, int, int]]:
    """The vertex-side combos in the model's order (:class:`problems.pushing.model.PushingModel`)."""
    bodies = scenario.bodies
    K = len(bodies)
    return [
        (i, vi, j, k)
        for a in range(K)
        for b in range(a + 1, K)
        for i, j in ((a, b), (b, a))
        for vi in range(len(bodies[i].vertices))
        for k in range(len(bodies[j].vertices))
    ]


def combo_kinematics(scenario, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per state row and combo: the vertex's distance from the side's segment (m) and its
    sliding velocity along the side (m/s)."""
    bodies, K = scenario.bodies, len(scenario.bodies)
    nq = 3 * K + 2
    dist = np.zeros((len(X), len(_combos(scenario))))
    slide = np.zeros_like(dist)
    for j, (a, i, b, k) in enumerate(_combos(scenario)):
        Va, Vb = np.asarray(bodies[a].vertices, float), np.asarray(bodies[b].vertices, float)
        t, _, _ = geo.side_frames(Vb)
        for r, x in enumerate(X):
            qa, qb = x[3 * a : 3 * a + 3], x[3 * b : 3 * b + 3]
            va, vb = x[nq + 3 * a : nq + 3 * a + 3], x[nq + 3 * b : nq + 3 * b + 3]
            ra = geo.rot(qa[2]) @ Va[i]
            Rb = geo.rot(qb[2])
            pb = Rb.T @ (qa[:2] + ra - qb[:2])
            vel = Rb.T @ (va[:2] + va[2] * np.array([-ra[1], ra[0]]) - vb[:2]) - vb[2] * np.array([-pb[1], pb[0]])
            dist[r, j] = geo.point_segment_distance(pb, Vb[k], Vb[(k + 1) % len(Vb)])
            slide[r, j] = t[k] @ vel
    return dist, slide


def overlap(scenario, X: np.ndarray) -> float:
    """The deepest overlap of two sliders over the state rows (m; <= 0 where all are apart)."""
    bodies, K = scenario.bodies, len(scenario.bodies)
    depth = -np.inf
    for x in X:
        for a in range(K):
            for b in range(a + 1, K):
                pa, pb = _world(bodies[a], x[3 * a : 3 * a + 3]), _world(bodies[b], x[3 * b : 3 * b + 3])
                depth = max(depth, geo.polygon_overlap(pa, pb))
    return float(depth)


def several_slider_metrics(scenario, traj: dict[str, Any], h: float, contact_metrics) -> dict[str, float]:
    """The checks of the module docstring, and each slider's goal error (the largest)."""
    bodies, K = scenario.bodies, len(scenario.bodies)
    offsets = np.cumsum([0] + [len(b.vertices) for b in bodies])
    m: dict[str, float] = {}
    groups = [(traj["X"], traj["XF"], traj["lam"], traj["ft"], traj.get("f_pos"), traj.get("f_neg"))]
    if "XC" in traj:
        groups.append((traj["XC"], traj["XC"], traj["lam_c"], traj["ft_c"], traj.get("f_pos_c"), traj.get("f_neg_c")))
    for X, XF, lam, ft, fpos, fneg in groups:
        for i, b in enumerate(bodies):
            view = SimpleNamespace(
                vertices=b.vertices, pusher_radius=scenario.pusher_radius, mu_pusher=scenario.mu_pusher
            )
            cols = slice(int(offsets[i]), int(offsets[i + 1]))
            one = contact_metrics(view, slider_view(X, i, K), lam[:, cols], ft[:, cols], h, slider_view(XF, i, K))
            m |= {key: max(m.get(key, -np.inf), v) for key, v in one.items()}
        dist, slide = combo_kinematics(scenario, XF)
        normal = fpos + fneg
        part = {
            "slider_overlap": max(0.0, overlap(scenario, X)),
            "slider_force_gap": float(np.max(np.abs(normal) * dist, initial=0.0)),
            "slider_cone": float(max(0.0, -np.min(fpos, initial=0.0), -np.min(fneg, initial=0.0))),
            "slider_slip": float(
                np.max(h * (np.maximum(slide, 0) * np.abs(fneg) + np.maximum(-slide, 0) * np.abs(fpos)), initial=0.0)
            ),
            "max_slider_force": float(np.max(normal, initial=0.0)),
        }
        m |= {key: max(m.get(key, -np.inf), v) for key, v in part.items()}
    final = traj["X"][-1]
    err = np.array([np.abs(final[3 * i : 3 * i + 3] - np.asarray(b.goal)) for i, b in enumerate(bodies)])
    m["goal_error_pos"] = float(np.max(np.hypot(err[:, 0], err[:, 1])))
    m["goal_error_theta"] = float(np.max(err[:, 2]))
    m["goal_excess"] = float(np.max(err - np.array([b.goal_tolerance for b in bodies])))
    return m
