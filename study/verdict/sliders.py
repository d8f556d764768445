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

import time
from types import SimpleNamespace
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

from problems import geometry as geo
from study.verdict.replay import ATOL, METHODS, REPLAY_TIME_LIMIT, RTOL, ReplayTimeout, SliderDynamics, lagrange3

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


# ----------------------------------------------------------------------------- the force replay
def slider_wrenches(scenario, X: np.ndarray, lam: np.ndarray, ft: np.ndarray, fpos, fneg) -> np.ndarray:
    """(rows, K, 3): each slider's planned contact wrench in its own body frame at the states
    ``X`` where the forces act: force (N, 2) and moment about its centre of mass (N m), from
    the pusher on its sides and from every vertex-side contact with another slider (the side's
    slider gets ``F_B = -lambda n_k + f t_k`` at the vertex, the vertex's slider the opposite)."""
    bodies, K = scenario.bodies, len(scenario.bodies)
    offsets = np.cumsum([0] + [len(b.vertices) for b in bodies])
    r = scenario.pusher_radius
    out = np.zeros((len(X), K, 3))
    frames = [geo.side_frames(np.asarray(b.vertices, float)) for b in bodies]
    for i in range(K):
        t, n, _ = frames[i]
        cols = slice(int(offsets[i]), int(offsets[i + 1]))
        fb = -lam[:, cols] @ n + ft[:, cols] @ t
        view = slider_view(X, i, K)
        pb = np.array([geo.rot(x[2]).T @ (x[3:5] - x[0:2]) for x in view])
        out[:, i, :2] = fb
        out[:, i, 2] = pb[:, 0] * fb[:, 1] - pb[:, 1] * fb[:, 0] - r * ft[:, cols].sum(1)
    for j, (a, vi, b, k) in enumerate(_combos(scenario)):
        t, n, _ = frames[b]
        va = np.asarray(bodies[a].vertices, float)[vi]
        normal, fric = fpos[:, j] + fneg[:, j], scenario.mu_slider * (fpos[:, j] - fneg[:, j])
        for row, x in enumerate(X):
            qa, qb = x[3 * a : 3 * a + 3], x[3 * b : 3 * b + 3]
            fb = -normal[row] * n[k] + fric[row] * t[k]
            Rb = geo.rot(qb[2])
            pb = Rb.T @ (qa[:2] + geo.rot(qa[2]) @ va - qb[:2])
            out[row, b] += [fb[0], fb[1], pb[0] * fb[1] - pb[1] * fb[0]]
            fa = -(geo.rot(qa[2]).T @ (Rb @ fb))
            out[row, a] += [fa[0], fa[1], va[0] * fa[1] - va[1] * fa[0]]
    return out


def plan_states(X: np.ndarray, count: int) -> np.ndarray:
    """(rows, 6K): the plan's slider states ``(x, y, theta, vx, vy, omega)`` slider after slider."""
    nq = 3 * count + 2
    return np.hstack([np.c_[X[:, 3 * i : 3 * i + 3], X[:, nq + 3 * i : nq + 3 * i + 3]] for i in range(count)])


def replay_sliders(scenario, traj: dict[str, Any]) -> np.ndarray:
    """(N+1, 6K): every slider replayed from its planned start under its planned contact wrench
    held in its body frame (:func:`slider_wrenches`), interpolated between knots as the
    transcription assumes: Euler's step n constant over the step, collocation's through knot,
    midpoint and knot (Lagrange). The sliders' replays are independent given the wrenches."""
    K, t = len(scenario.bodies), traj["t"]
    W = slider_wrenches(scenario, traj["XF"], traj["lam"], traj["ft"], traj["f_pos"], traj["f_neg"])
    Wc = None
    if traj["interpolation"] == "quadratic":
        Wc = slider_wrenches(scenario, traj["XC"], traj["lam_c"], traj["ft_c"], traj["f_pos_c"], traj["f_neg_c"])
    Y0 = plan_states(traj["X"][:1], K)[0]
    out = np.zeros((len(t), 6 * K))
    for i, body in enumerate(scenario.bodies):
        dyn = SliderDynamics(SimpleNamespace(**vars_of(body), mu_table=scenario.mu_table))
        failures = []
        for method in METHODS:
            try:
                out[:, 6 * i : 6 * i + 6] = _replay_one(
                    dyn, t, Y0[6 * i : 6 * i + 6], W[:, i], None if Wc is None else Wc[:, i], method
                )
                break
            except ReplayTimeout as exc:
                failures.append(str(exc))
        else:
            raise RuntimeError("; ".join(failures))
    return out


def _held(value: np.ndarray):
    return lambda s: value


def vars_of(body) -> dict[str, Any]:
    """A slider's mass data as :class:`study.verdict.replay.SliderDynamics` reads them."""
    return {
        "support_points": body.support_points,
        "support_loads": body.support_loads,
        "mass": body.mass,
        "inertia": body.inertia,
    }


def _replay_one(dyn, t: np.ndarray, y0: np.ndarray, W: np.ndarray, Wc: np.ndarray | None, method: str) -> np.ndarray:
    """One slider's states at the knots under the wrench rows ``W`` (and midpoints ``Wc``)."""
    deadline = time.perf_counter() + REPLAY_TIME_LIMIT
    y, out = np.asarray(y0, float), [np.asarray(y0, float)]
    zero = (0.0, 0.0)
    for n in range(len(t) - 1):
        w = _held(W[n]) if Wc is None else lagrange3(W[n], Wc[n], W[n + 1], t[n], t[n + 1])

        def rhs(s: float, yy: np.ndarray, w=w) -> np.ndarray:
            if time.perf_counter() > deadline:
                raise ReplayTimeout(f"replay integration ({method}) exceeded {REPLAY_TIME_LIMIT} s")
            f = w(s)
            return dyn(yy, (f[0], f[1]), zero, f[2])

        sol = solve_ivp(rhs, (t[n], t[n + 1]), y, method=method, rtol=RTOL, atol=ATOL)
        if not sol.success:
            raise RuntimeError(f"replay integration failed: {sol.message}")
        y = sol.y[:, -1]
        out.append(y)
    return np.array(out)


def pair_forces(scenario, X: np.ndarray, fpos: np.ndarray, fneg: np.ndarray) -> dict[str, np.ndarray]:
    """Per pair ``"<a>_<b>"``: rows ``(fx, fy, cx, cy)``, the force a exerts on b (N, world) and
    the mean of the touching vertices weighted by their normal forces (m, world; NaN without
    force), at the states ``X`` where the forces act."""
    bodies = scenario.bodies
    out: dict[str, np.ndarray] = {}
    combos = _combos(scenario)
    for a in range(len(bodies)):
        for b in range(a + 1, len(bodies)):
            out[f"{bodies[a].name}_{bodies[b].name}"] = np.zeros((len(X), 4))
    weights = {key: np.zeros(len(X)) for key in out}
    for j, (i, vi, k_body, k) in enumerate(combos):
        lo, hi = min(i, k_body), max(i, k_body)
        key = f"{bodies[lo].name}_{bodies[hi].name}"
        t, n, _ = geo.side_frames(np.asarray(bodies[k_body].vertices, float))
        normal, fric = fpos[:, j] + fneg[:, j], scenario.mu_slider * (fpos[:, j] - fneg[:, j])
        for row, x in enumerate(X):
            qv, qs = x[3 * i : 3 * i + 3], x[3 * k_body : 3 * k_body + 3]
            f_on_side = geo.rot(qs[2]) @ (-normal[row] * n[k] + fric[row] * t[k])  # world
            point = qv[:2] + geo.rot(qv[2]) @ np.asarray(bodies[i].vertices[vi], float)
            out[key][row, :2] += f_on_side if k_body == hi else -f_on_side  # the force lo exerts on hi
            out[key][row, 2:] += normal[row] * point
            weights[key][row] += normal[row]
    for key, w in weights.items():
        with np.errstate(invalid="ignore", divide="ignore"):
            out[key][:, 2:] = np.where(w[:, None] > 1e-9, out[key][:, 2:] / w[:, None], np.nan)
    return out
