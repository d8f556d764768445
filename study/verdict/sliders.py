"""The verdict's checks of a plan with several sliders, recomputed in numpy from the unpacked
trajectory (not with the transcription's CasADi expressions).

The pusher against each slider: the one-slider checks of :func:`study.verdict.validate.contact_metrics`
on that slider's own view of the state ``(q_i, p, v_i, v_p)`` and its sides' forces. Between
every two sliders, at every state where their forces act (every knot and midpoint for overlap):

* ``slider_overlap`` (m): the penetration depth of the two polygons (separating axes);
* ``slider_sweep`` (m): their overlap along the plan's own motion between knots beyond what
  its curvature allows (:func:`sweep_overlap`);
* ``slider_force_gap`` (N m): the normal force ``f+ + f-`` times the largest of the distance
  between the plan's two contact points and the distances of its point from either boundary;
* ``slider_normal`` (N m): the normal force times how far either polygon reaches across the
  line through the contact point normal to the force (the force must push the two apart);
* ``slider_cone`` (N): the most negative cone-edge force;
* ``slider_slip`` (N m): the force on the cone edge that sliding forbids times the sliding
  distance over a knot spacing, ``h (max(w, 0) f+ + max(-w, 0) f-)``.

The force replay (:func:`replay_sliders`) integrates each slider under its planned contact
wrench held in its body frame.
"""

from __future__ import annotations

import time
from types import SimpleNamespace
from typing import Any

import numpy as np

from problems import geometry as geo
from study.verdict.replay import METHODS, REPLAY_TIME_LIMIT, ReplayTimeout, integrate, lagrange3

CONTACT_KEYS = ("f_pos", "f_neg", "line", "alpha", "beta")  # a trajectory's forces and contact geometry between sliders
SLIDER_TOLS = {
    "slider_overlap": 1e-6,  # m
    "slider_sweep": 1e-6,  # m
    "slider_force_gap": 1e-6,  # N m
    "slider_normal": 1e-6,  # N m
    "slider_cone": 1e-6,  # N
    "slider_slip": 1e-6,  # N m
}


def slider_view(X: np.ndarray, index: int, count: int) -> np.ndarray:
    """Slider ``index``'s one-slider state rows ``(x, y, theta, x_p, y_p, vx, vy, omega, vx_p, vy_p)``."""
    nq = 3 * count + 2
    cols = [*range(3 * index, 3 * index + 3), 3 * count, 3 * count + 1]
    cols += [nq + c for c in cols]
    return X[:, cols]


def _world(body, pose: np.ndarray) -> np.ndarray:
    return pose[:2] + np.asarray(body.vertices, float) @ geo.rot(pose[2]).T


def _pairs(K: int) -> list[tuple[int, int]]:
    return [(a, b) for a in range(K) for b in range(a + 1, K)]


def pair_geometry(scenario, X: np.ndarray, line: np.ndarray, alpha: np.ndarray, beta: np.ndarray):
    """Per state row and pair (a, b): the contact points ``y_a``, ``y_b`` (m, world), the line's
    normal n and tangent t, the sliding velocity ``w = t.(v_b(y_b) - v_a(y_a))`` (m/s) and the
    two polygons (world): the plan's contact variables read in numpy."""
    bodies, K = scenario.bodies, len(scenario.bodies)
    nq = 3 * K + 2
    pairs = _pairs(K)
    oa = np.cumsum([0] + [len(bodies[a].vertices) for a, _ in pairs])
    ob = np.cumsum([0] + [len(bodies[b].vertices) for _, b in pairs])
    out = []
    for r, x in enumerate(X):
        row = []
        for j, (a, b) in enumerate(pairs):
            qa, qb = x[3 * a : 3 * a + 3], x[3 * b : 3 * b + 3]
            va, vb = x[nq + 3 * a : nq + 3 * a + 3], x[nq + 3 * b : nq + 3 * b + 3]
            Pa, Pb = _world(bodies[a], qa), _world(bodies[b], qb)
            ya, yb = alpha[r, oa[j] : oa[j + 1]] @ Pa, beta[r, ob[j] : ob[j + 1]] @ Pb
            n = np.array([np.cos(line[r, 3 * j]), np.sin(line[r, 3 * j])])
            t = np.array([-n[1], n[0]])
            ra, rb = ya - qa[:2], yb - qb[:2]
            w = t @ ((vb[:2] + vb[2] * np.array([-rb[1], rb[0]])) - (va[:2] + va[2] * np.array([-ra[1], ra[0]])))
            row.append((ya, yb, n, t, float(w), Pa, Pb))
        out.append(row)
    return pairs, out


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


SWEEP_SAMPLES = 8  # states per interval at which the overlap of the plan's own motion between points is checked


def _poses_between(traj: dict[str, Any], count: int, n: int, s: float) -> np.ndarray:
    """The sliders' positions (rows of q) at fraction s of interval n of the plan's own motion:
    Euler's straight steps ``q_n + s (q_{n+1} - q_n)``; collocation's cubic Hermite through
    ``q_n, v_n, q_{n+1}, v_{n+1}``."""
    t, X = traj["t"], traj["X"]
    nq = 3 * count + 2
    h = t[n + 1] - t[n]
    q0, q1, v0, v1 = X[n, :nq], X[n + 1, :nq], X[n, nq:], X[n + 1, nq:]
    if traj["interpolation"] != "quadratic":
        return q0 + s * (q1 - q0)
    q = (2 * s**3 - 3 * s**2 + 1) * q0 + (s**3 - 2 * s**2 + s) * h * v0
    return q + (-2 * s**3 + 3 * s**2) * q1 + (s**3 - s**2) * h * v1


def sweep_overlap(scenario, traj: dict[str, Any]) -> float:
    """How far two sliders overlap along the plan's own motion between its knots beyond what
    the motion's curvature allows (m): the transcription keeps every pair apart along the chord
    between consecutive points (each polygon's vertices moving on straight lines, exact for
    translations), so at each sample the overlap may reach the two polygons' largest vertex
    distance from their chord positions, and no more (the chords: Euler's steps, collocation's
    half intervals). A slider passed through another between knots overlaps by centimetres; a
    turning one by micrometres at most."""
    bodies, K = scenario.bodies, len(scenario.bodies)
    X = traj["X"]
    worst = 0.0
    # the chords: Euler's steps; collocation's half intervals (knot, midpoint, knot)
    chords = [(n, 0.0, 1.0, X[n], X[n + 1]) for n in range(len(X) - 1)]
    if "XC" in traj:
        XC = traj["XC"]
        chords = [c for n in range(len(X) - 1) for c in ((n, 0.0, 0.5, X[n], XC[n]), (n, 0.5, 1.0, XC[n], X[n + 1]))]
    for n, s0, s1, *ends in chords:
        for f in np.linspace(0.0, 1.0, SWEEP_SAMPLES + 1)[1:-1]:
            q, s = _poses_between(traj, K, n, s0 + f * (s1 - s0)), f
            for a in range(K):
                for b in range(a + 1, K):
                    polys, slack = [], 0.0
                    for i in (a, b):
                        P = _world(bodies[i], q[3 * i : 3 * i + 3])
                        chord = (1 - s) * _world(bodies[i], ends[0][3 * i : 3 * i + 3]) + s * _world(
                            bodies[i], ends[1][3 * i : 3 * i + 3]
                        )
                        polys.append(P)
                        slack += float(np.max(np.linalg.norm(P - chord, axis=1)))
                    worst = max(worst, geo.polygon_overlap(*polys) - slack)
    return float(worst)


def several_slider_metrics(scenario, traj: dict[str, Any], h: float, contact_metrics) -> dict[str, float]:
    """The checks of the module docstring, and each slider's goal error (the largest)."""
    bodies, K = scenario.bodies, len(scenario.bodies)
    offsets = np.cumsum([0] + [len(b.vertices) for b in bodies])
    m: dict[str, float] = {}
    keys = CONTACT_KEYS
    groups = [(traj["X"], traj["XF"], traj["lam"], traj["ft"], *(traj[k] for k in keys))]
    if "XC" in traj:
        groups.append((traj["XC"], traj["XC"], traj["lam_c"], traj["ft_c"], *(traj[f"{k}_c"] for k in keys)))
    for X, XF, lam, ft, fpos, fneg, line, alpha, beta in groups:
        for i, b in enumerate(bodies):
            view = SimpleNamespace(
                vertices=b.vertices, pusher_radius=scenario.pusher_radius, mu_pusher=scenario.mu_pusher
            )
            cols = slice(int(offsets[i]), int(offsets[i + 1]))
            one = contact_metrics(view, slider_view(X, i, K), lam[:, cols], ft[:, cols], h, slider_view(XF, i, K))
            m |= {key: max(m.get(key, -np.inf), v) for key, v in one.items()}
        part = _pair_checks(scenario, XF, fpos, fneg, line, alpha, beta, h)
        part["slider_overlap"] = max(0.0, overlap(scenario, X))
        m |= {key: max(m.get(key, -np.inf), v) for key, v in part.items()}
    m["slider_sweep"] = max(0.0, sweep_overlap(scenario, traj))
    final = traj["X"][-1]
    err = np.array([np.abs(final[3 * i : 3 * i + 3] - np.asarray(b.goal)) for i, b in enumerate(bodies)])
    m["goal_error_pos"] = float(np.max(np.hypot(err[:, 0], err[:, 1])))
    m["goal_error_theta"] = float(np.max(err[:, 2]))
    m["goal_excess"] = float(np.max(err - np.array([b.goal_tolerance for b in bodies])))
    return m


def _pair_checks(scenario, XF, fpos, fneg, line, alpha, beta, h: float) -> dict[str, float]:
    """Force at a distance, force not normal to a common tangent, cone and slide, per pair."""
    _, geometry = pair_geometry(scenario, XF, line, alpha, beta)
    gap = normal_err = slip = 0.0
    for r, row in enumerate(geometry):
        for j, (ya, yb, n, _, w, Pa, Pb) in enumerate(row):
            lam = abs(fpos[r, j]) + abs(fneg[r, j])
            on_both = max(
                float(np.linalg.norm(ya - yb)),
                *(abs(float(geo.point_polygon_signed_distance(yb, P))) for P in (Pa, Pb)),
            )
            gap = max(gap, lam * on_both)
            # the force's direction n must separate the two polygons at its point
            normal_err = max(normal_err, lam * max(0.0, float(np.max((Pa - yb) @ n)), float(np.max(-(Pb - yb) @ n))))
            slip = max(slip, h * (max(w, 0.0) * abs(fpos[r, j]) + max(-w, 0.0) * abs(fneg[r, j])))
    return {
        "slider_force_gap": float(gap),
        "slider_normal": float(normal_err),
        "slider_cone": float(max(0.0, -np.min(fpos, initial=0.0), -np.min(fneg, initial=0.0))),
        "slider_slip": float(slip),
        "max_slider_force": float(np.max(fpos + fneg, initial=0.0)),
    }


# ----------------------------------------------------------------------------- the force replay
def slider_wrenches(
    scenario, X: np.ndarray, lam: np.ndarray, ft: np.ndarray, fpos, fneg, line, alpha, beta
) -> np.ndarray:
    """(rows, K, 3): each slider's planned contact wrench in its own body frame at the states
    ``X`` where the forces act: force (N, 2) and moment about its centre of mass (N m), from
    the pusher on its sides and from each pair's contact (``(f+ + f-) n + mu_s (f+ - f-) t`` on
    b at ``y_b``, the opposite on a at ``y_a``)."""
    bodies, K = scenario.bodies, len(scenario.bodies)
    offsets = np.cumsum([0] + [len(b.vertices) for b in bodies])
    r = scenario.pusher_radius
    out = np.zeros((len(X), K, 3))
    for i, body in enumerate(bodies):
        t, n, _ = geo.side_frames(np.asarray(body.vertices, float))
        cols = slice(int(offsets[i]), int(offsets[i + 1]))
        fb = -lam[:, cols] @ n + ft[:, cols] @ t
        view = slider_view(X, i, K)
        pb = np.array([geo.rot(x[2]).T @ (x[3:5] - x[0:2]) for x in view])
        out[:, i, :2] = fb
        out[:, i, 2] = pb[:, 0] * fb[:, 1] - pb[:, 1] * fb[:, 0] - r * ft[:, cols].sum(1)
    pairs, geometry = pair_geometry(scenario, X, line, alpha, beta)
    for row, (x, contacts) in enumerate(zip(X, geometry, strict=True)):
        for j, ((a, b), (ya, yb, n, t, _, _, _)) in enumerate(zip(pairs, contacts, strict=True)):
            force = (fpos[row, j] + fneg[row, j]) * n + scenario.mu_slider * (fpos[row, j] - fneg[row, j]) * t
            for index, point, f in ((b, yb, force), (a, ya, -force)):
                q = x[3 * index : 3 * index + 3]
                R = geo.rot(q[2])
                fb, arm = R.T @ f, R.T @ (point - q[:2])
                out[row, index] += [fb[0], fb[1], arm[0] * fb[1] - arm[1] * fb[0]]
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
    keys = CONTACT_KEYS
    W = slider_wrenches(scenario, traj["XF"], traj["lam"], traj["ft"], *(traj[k] for k in keys))
    Wc = None
    if traj["interpolation"] == "quadratic":
        Wc = slider_wrenches(scenario, traj["XC"], traj["lam_c"], traj["ft_c"], *(traj[f"{k}_c"] for k in keys))
    Y0 = plan_states(traj["X"][:1], K)[0]
    out = np.zeros((len(t), 6 * K))
    for i, body in enumerate(scenario.bodies):
        mass_data = SimpleNamespace(**vars_of(body), mu_table=scenario.mu_table)
        failures = []
        for method in METHODS:
            try:
                Wi = None if Wc is None else Wc[:, i]
                out[:, 6 * i : 6 * i + 6] = _replay_one(mass_data, t, Y0[6 * i : 6 * i + 6], W[:, i], Wi, method)
                break
            except ReplayTimeout as exc:
                failures.append(str(exc))
        else:
            raise RuntimeError("; ".join(failures))
    return out


def vars_of(body) -> dict[str, Any]:
    """A slider's mass data as :class:`study.verdict.replay.SliderDynamics` reads them."""
    return {
        "support_points": body.support_points,
        "support_loads": body.support_loads,
        "mass": body.mass,
        "inertia": body.inertia,
    }


def _replay_one(
    mass_data, t: np.ndarray, y0: np.ndarray, W: np.ndarray, Wc: np.ndarray | None, method: str
) -> np.ndarray:
    """One slider's states at the knots under the body-frame wrench rows ``W`` (force, moment;
    and midpoints ``Wc``), by :func:`study.verdict.replay.integrate` with the force at the centre
    of mass and the moment added."""
    deadline = time.perf_counter() + REPLAY_TIME_LIMIT
    y, out = np.asarray(y0, float), [np.asarray(y0, float)]
    for n in range(len(t) - 1):
        if Wc is None:
            force, torque = W[n, :2], W[n, 2]
        else:
            w = lagrange3(W[n], Wc[n], W[n + 1], t[n], t[n + 1])
            force, torque = (lambda s, w=w: w(s)[:2]), (lambda s, w=w: w(s)[2:])
        y = integrate(y, (t[n], t[n + 1]), force, (0.0, 0.0), mass_data, deadline, method, torque)
        out.append(y)
    return np.array(out)


def pair_forces(scenario, X: np.ndarray, fpos, fneg, line, alpha, beta) -> dict[str, np.ndarray]:
    """Per pair ``"<a>_<b>"``: rows ``(fx, fy, cx, cy)``, the force a exerts on b (N, world) and
    its point of application ``y_b`` (m, world; NaN without force), at the states ``X``."""
    bodies = scenario.bodies
    pairs, geometry = pair_geometry(scenario, X, line, alpha, beta)
    out = {f"{bodies[a].name}_{bodies[b].name}": np.full((len(X), 4), np.nan) for a, b in pairs}
    for row, contacts in enumerate(geometry):
        for j, ((a, b), (_, yb, n, t, _, _, _)) in enumerate(zip(pairs, contacts, strict=True)):
            normal = fpos[row, j] + fneg[row, j]
            force = normal * n + scenario.mu_slider * (fpos[row, j] - fneg[row, j]) * t
            point = yb if normal > 1e-9 else (np.nan, np.nan)
            out[f"{bodies[a].name}_{bodies[b].name}"][row] = [*force, *point]
    return out
