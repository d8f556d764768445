"""Where the executed pusher touches a plan: the sphere's radius and the plan's contact normals.

Shared by the simulator (:mod:`study.execution.simulator`, which puts the sphere's centre a radius out from
the plan's pusher point) and the feedback (:mod:`study.execution.control`), below both.
"""

from __future__ import annotations

import numpy as np

from problems import geometry as geo
from problems.scenario import Scenario

PUSHER_RADIUS = 2e-3  # m, the executed sphere of a plan whose pusher is a point
FORCE_ON = 1e-2  # N: a planned normal force above this marks the side in contact


def sphere_radius(scenario: Scenario) -> float:
    """The executed sphere's radius (m): the plan's pusher radius, or ``PUSHER_RADIUS`` when the
    plan's pusher is the paper's point."""
    return float(scenario.pusher_radius) or PUSHER_RADIUS


def plan_offset(scenario: Scenario) -> float:
    """How far out along :func:`contact_normals` the sphere's centre sits from the plan's pusher
    point (m): ``PUSHER_RADIUS`` for a point pusher (the point is where the sphere touches), 0 for
    a pusher of the model's own radius (the plan's point is the centre)."""
    return 0.0 if scenario.pusher_radius else PUSHER_RADIUS


def contact_normals(scenario: Scenario, rows: dict[str, np.ndarray]) -> np.ndarray:
    """2 x R world directions in which the sphere's centre sits from the plan's pusher point:
    where the plan pushes, the normals of the sides weighted by their planned normal forces
    (a corner push takes the force-weighted bisector); elsewhere the direction from the
    boundary to the point, or, for a point on the boundary without force, the direction of
    the nearest row in time that has one (none if no row has one)."""
    V = np.asarray(scenario.vertices, float)
    tangents, normals, _ = geo.side_frames(V)
    n_rows = len(rows["t"])

    def forces(prefix: str) -> np.ndarray:  # rows x sides, 0 where the plan has no value
        cols = [f"{prefix}{k}" for k in range(len(V))]
        if not all(c in rows for c in cols):
            return np.zeros((n_rows, len(V)))
        return np.column_stack([np.nan_to_num(np.asarray(rows[c], float)) for c in cols])

    fn, ft = forces("fn_"), forces("ft_")
    body = np.full((n_rows, 2), np.nan)
    for j in range(n_rows):
        th = rows["theta_s"][j]
        R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
        pb = R.T @ np.array([rows["x_p"][j] - rows["x_s"][j], rows["y_p"][j] - rows["y_s"][j]])
        on = fn[j] > FORCE_ON
        if on.sum() == 1:  # a side: the centre sits on its normal
            body[j] = normals[int(np.argmax(fn[j]))]
        elif on.sum() > 1:  # a corner: the centre sits opposite the planned force on the slider
            body[j] = fn[j] @ normals - ft[j] @ tangents
        else:
            q, d = geo.closest_boundary_point(V, pb)
            if d > 1e-6:
                body[j] = pb - q
    pushed = np.flatnonzero(np.isfinite(body[:, 0]))
    out = np.zeros((2, n_rows))
    if not len(pushed):
        return out
    for j in range(n_rows):
        b = body[j] if np.isfinite(body[j, 0]) else body[pushed[np.argmin(np.abs(rows["t"][pushed] - rows["t"][j]))]]
        th = rows["theta_s"][j]
        R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
        out[:, j] = R @ (b / np.linalg.norm(b))
    return out


__all__ = ["FORCE_ON", "PUSHER_RADIUS", "contact_normals", "plan_offset", "sphere_radius"]
