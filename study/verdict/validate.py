"""Independent validation of a returned point: residuals recomputed, verdicts decided here.

``success``: the point solves the MPCC, every residual within its threshold below.
``faithful``: (pushing only) the plan's forces, replayed on the continuous dynamics
(:mod:`study.verdict.replay`), end within ``FIDELITY_POS`` and ``FIDELITY_THETA`` of the plan.
The pushing metrics are recomputed with plain numpy geometry from the unpacked
trajectory, not with the transcription's CasADi expressions.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from problems import geometry as geo
from problems.mpcc import MPCC
from study.verdict.sliders import SLIDER_TOLS, plan_states, replay_sliders, several_slider_metrics

CONSTRAINT_TOL = 1e-6  # max violation of any row or bound (units of the row)
COMPLEMENTARITY_TOL = 1e-6  # max_i min(|G_i|, |H_i|) and sign violation
PENETRATION_TOL = 1e-6  # m, pusher inside the slider
FORCE_GAP_TOL = 1e-6  # N m, normal force times distance to its side's segment
CONE_TOL = 1e-6  # N, |f_t| - mu_p lambda and -lambda
SLIP_TOL = 1e-6  # N m, normal force times sliding distance over a knot spacing (lambda |w| h)
GOAL_SLACK = 1e-6  # added to each goal tolerance (rad or m)
FIDELITY_POS = 1e-3  # m, replayed final position within 1 mm of the plan's
FIDELITY_THETA = math.radians(0.5)  # rad, replayed final angle within half a degree


def pushing_trajectory(mpcc: MPCC, x: np.ndarray) -> dict[str, Any]:
    """Knot times, states, controls and forces of a pushing MPCC point.

    With collocation also the interval midpoints: times ``tc``, states ``XC``, controls ``UC``
    and forces ``lam_c``, ``ft_c`` (the mean of the two knot forces).
    """
    b = mpcc.unpack(x)
    meta = mpcc.meta
    N, h = meta["knots"], meta["dt"]
    t = np.asarray(meta["times"], float) if "times" in meta else np.arange(N + 1) * h
    traj = {
        "t": t,
        "X": b["X"],
        "U": b["U"],
        "lam": b["lam"],
        "ft": b["ft"],
        "interpolation": meta["force_interpolation"],
        # the states at which the forces act: Euler's step n at x_{n+1} (or x_n), collocation's at its knots
        "XF": b["X"]
        if meta["transcription"] == "collocation"
        else b["X"][1:]
        if meta["euler_contact"] == "end"
        else b["X"][:-1],
    }
    edges = ("f_pos", "f_neg") if "f_pos" in b else ()  # the forces between sliders
    traj |= {key: b[key] for key in edges}
    if edges:  # and their contact geometry at the points where they act (line: also the last knot's)
        colloc = meta["transcription"] == "collocation"
        geometry = {key: b[key][0::2] if colloc else b[key] for key in ("line", "alpha", "beta")}
        traj |= geometry
        if colloc:
            traj |= {f"{key}_c": b[key][1::2] for key in ("line", "alpha", "beta")}
    if "XC" in b:
        traj |= {
            "tc": (t[:-1] + t[1:]) / 2,
            "XC": b["XC"],
            "UC": b["UC"],
            "lam_c": (b["lam"][:-1] + b["lam"][1:]) / 2,
            "ft_c": (b["ft"][:-1] + b["ft"][1:]) / 2,
        }
        traj |= {f"{key}_c": (b[key][:-1] + b[key][1:]) / 2 for key in edges}
    return traj


def contact_metrics(
    scenario, X: np.ndarray, lam: np.ndarray, ft: np.ndarray, h: float, XF: np.ndarray | None = None
) -> dict[str, float]:
    """Penetration (at every state of ``X``), force-at-a-distance, cone and slip violations
    (at the states ``XF`` where the forces act, default ``X``) recomputed in numpy. A pusher of
    radius r penetrates when its centre is closer than r to the polygon, touches a side at
    distance r, and slides on it at ``t_k . dp_B/dt + r omega`` (:mod:`problems.pushing.model`)."""
    V = np.asarray(scenario.vertices, float)
    t, n, length = geo.side_frames(V)
    r = scenario.pusher_radius
    K = len(lam)
    sd = geo.point_polygon_signed_distance(contact_points_body(X), V)
    out = {"penetration": float(max(0.0, r - sd.min()))}
    X = X if XF is None else XF
    pb = contact_points_body(X)
    dist = np.stack([geo.point_segment_distance(pb[:K], V[k], V[(k + 1) % len(V)]) for k in range(len(V))], 1)
    dist = np.abs(dist - r)  # from touching: the disk's surface on the side
    out["force_gap"] = float(np.max(np.abs(lam) * dist, initial=0.0))
    out["cone"] = float(max(np.max(np.abs(ft) - scenario.mu_pusher * lam, initial=0.0), np.max(-lam, initial=0.0), 0.0))
    slip = []
    for j in range(K):
        x = X[j]
        R = geo.rot(x[2])
        vb = R.T @ (x[8:10] - x[5:7]) - x[7] * np.array([-pb[j, 1], pb[j, 0]])
        slip.append(np.abs(t @ vb + r * x[7]))
    out["slip"] = float(np.max(np.abs(lam) * np.array(slip) * h, initial=0.0)) if K else 0.0
    out["max_normal_force"] = float(np.max(lam, initial=0.0))
    return out


def contact_points_body(X: np.ndarray) -> np.ndarray:
    """Pusher position in the slider frame, p_B = R(theta)^T (p - s), per row of X (m)."""
    return np.array([geo.rot(x[2]).T @ (x[3:5] - x[0:2]) for x in X]).reshape(-1, 2)


def force_points_body(scenario, X: np.ndarray, lam: np.ndarray, ft: np.ndarray) -> np.ndarray:
    """A point in the slider frame at which the pusher's force F_B has its moment (m): the
    pusher's position, or for a pusher of radius r the point ``p_B + delta`` with
    ``delta x F_B = -r sum_k f_k`` (the moment of the forces at ``p_B - r n_k``,
    :mod:`problems.pushing.model`), ``delta`` perpendicular to F_B (0 where F_B = 0)."""
    pb = contact_points_body(X)
    r = scenario.pusher_radius
    if not r:
        return pb
    fb = push_forces_body(scenario, lam, ft)
    f2 = np.sum(fb**2, axis=1)
    scale = np.divide(-r * np.sum(ft, axis=1), f2, out=np.zeros_like(f2), where=f2 > 1e-24)
    return pb + scale[:, None] * np.c_[fb[:, 1], -fb[:, 0]]


def push_forces_body(scenario, lam: np.ndarray, ft: np.ndarray) -> np.ndarray:
    """F_B = sum_k (-lambda_k n_k + f_k t_k) per knot (N, body frame)."""
    t, n, _ = geo.side_frames(np.asarray(scenario.vertices, float))
    return -lam @ n + ft @ t


def replay_plan(scenario, traj: dict[str, Any]) -> np.ndarray:
    """Slider states (N+1, 6) at the knots, replayed under the plan's forces and contact
    points, interpolated between knots as the transcription assumes (:mod:`study.verdict.replay`)."""
    from study.verdict.replay import replay

    X, lam, ft = traj["X"], traj["lam"], traj["ft"]
    fb = push_forces_body(scenario, lam, ft)
    pb = force_points_body(scenario, traj["XF"], lam, ft)
    mid = None
    if traj["interpolation"] == "quadratic":
        mid = (
            push_forces_body(scenario, traj["lam_c"], traj["ft_c"]),
            force_points_body(scenario, traj["XC"], traj["lam_c"], traj["ft_c"]),
        )
    return replay(scenario, traj["t"], X, fb, pb, traj["interpolation"], midpoints=mid)


def fidelity(scenario, traj: dict[str, Any]) -> dict[str, float]:
    """Final-pose drift of the force replay from the plan (m and rad)."""
    X, Y = traj["X"], replay_plan(scenario, traj)
    d = Y[-1, 0:3] - X[-1, 0:3]
    return {
        "drift_pos": float(np.hypot(d[0], d[1])),
        "drift_theta": float(abs(d[2])),
        "replay_final": Y[-1, 0:3].tolist(),
    }


def sliders_fidelity(scenario, traj: dict[str, Any]) -> dict[str, float]:
    """Final-pose drift of the several sliders' force replay from the plan (m and rad; the
    largest over the sliders)."""
    K = len(scenario.bodies)
    Y, P = replay_sliders(scenario, traj), plan_states(traj["X"], K)
    d = (Y[-1] - P[-1]).reshape(K, 6)
    return {
        "drift_pos": float(np.max(np.hypot(d[:, 0], d[:, 1]))),
        "drift_theta": float(np.max(np.abs(d[:, 2]))),
        "replay_final": Y[-1].reshape(K, 6)[:, 0:3].tolist(),
    }


def _fidelity_checked(compute) -> dict[str, Any]:
    """The fidelity metrics and the ``faithful`` verdict; an integration failure is a finding, not a crash."""
    try:
        m = compute()
        return m | {"faithful": m["drift_pos"] <= FIDELITY_POS and m["drift_theta"] <= FIDELITY_THETA}
    except Exception as exc:  # noqa: BLE001
        return {"faithful": False, "fidelity_error": str(exc)}


def validate(mpcc: MPCC, x: np.ndarray, with_fidelity: bool = True) -> dict[str, Any]:
    """All metrics and the two verdicts for a point of ``mpcc`` (in its own variables)."""
    x = np.asarray(x, float).ravel()[: mpcc.nx]
    m: dict[str, Any] = {}
    if not np.all(np.isfinite(x)):
        return {"success": False, "faithful": False, "reason": "non-finite point"}
    m["constraint_violation"] = mpcc.constraint_violation(x)
    comp = mpcc.complementarity_residual(x)
    m["complementarity"] = max(comp["min"], comp["sign"])
    m["complementarity_product"] = comp["product"]
    m["objective_check"] = mpcc.functions.objective(x, mpcc.p_value)
    checks = {"constraint_violation": CONSTRAINT_TOL, "complementarity": COMPLEMENTARITY_TOL}
    if mpcc.meta.get("kind") == "pushing" and mpcc.meta["scenario"].sliders:
        sc = mpcc.meta["scenario"]
        m |= several_slider_metrics(sc, pushing_trajectory(mpcc, x), mpcc.meta["dt"], contact_metrics)
        checks |= {key: THRESHOLDS[key] for key in (*PUSHER_CHECKS, *SLIDER_TOLS)}
        if with_fidelity:
            m |= _fidelity_checked(lambda: sliders_fidelity(sc, pushing_trajectory(mpcc, x)))
    elif mpcc.meta.get("kind") == "pushing":
        sc = mpcc.meta["scenario"]
        traj = pushing_trajectory(mpcc, x)
        m |= contact_metrics(sc, traj["X"], traj["lam"], traj["ft"], mpcc.meta["dt"], traj["XF"])
        if "XC" in traj:  # the midpoints carry contact conditions of their own
            mid = contact_metrics(sc, traj["XC"], traj["lam_c"], traj["ft_c"], mpcc.meta["dt"])
            m |= {k: max(m[k], v) for k, v in mid.items()}
        err = np.abs(traj["X"][-1, 0:3] - np.asarray(sc.goal))
        m["goal_error_pos"] = float(np.hypot(err[0], err[1]))
        m["goal_error_theta"] = float(err[2])
        m["goal_excess"] = float(np.max(err - np.asarray(sc.goal_tolerance)))
        checks |= {
            "penetration": PENETRATION_TOL,
            "force_gap": FORCE_GAP_TOL,
            "cone": CONE_TOL,
            "slip": SLIP_TOL,
            "goal_excess": GOAL_SLACK,
        }
        if with_fidelity:
            m |= _fidelity_checked(lambda: fidelity(sc, traj))
    failed = [k for k, tol in checks.items() if not m[k] <= tol]
    m["success"] = not failed
    m["failed_checks"] = failed
    return m


THRESHOLDS = {
    "constraint_violation": CONSTRAINT_TOL,
    "complementarity": COMPLEMENTARITY_TOL,
    "penetration": PENETRATION_TOL,
    "force_gap": FORCE_GAP_TOL,
    "cone": CONE_TOL,
    "slip": SLIP_TOL,
    "goal_excess": GOAL_SLACK,
    "drift_pos": FIDELITY_POS,
    "drift_theta": FIDELITY_THETA,
} | SLIDER_TOLS
PUSHER_CHECKS = ("penetration", "force_gap", "cone", "slip", "goal_excess")
