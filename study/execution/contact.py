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


def pose_columns(scenario: Scenario) -> list[tuple[str, str, str]]:
    """The ``trajectory.csv`` columns of each slider's pose (x, y, theta): ``x_s, y_s, theta_s``
    for one slider, ``x_<name>, y_<name>, theta_<name>`` for several."""
    if not scenario.sliders:
        return [("x_s", "y_s", "theta_s")]
    return [(f"x_{b.name}", f"y_{b.name}", f"theta_{b.name}") for b in scenario.bodies]


def slider_rows(scenario: Scenario, rows: dict[str, np.ndarray], index: int) -> dict[str, np.ndarray]:
    """Slider ``index``'s view of a several-slider plan's rows in one slider's column names (its
    pose as ``x_s, y_s, theta_s``, the pusher's forces on its sides as ``fn_k, ft_k``)."""
    b = scenario.bodies[index]
    out = {k: rows[k] for k in ("t", "x_p", "y_p")}
    for one, own in zip(("x_s", "y_s", "theta_s"), pose_columns(scenario)[index], strict=True):
        out[one] = rows[own]
    for k in range(len(b.vertices)):
        for kind in ("fn", "ft"):
            if f"{kind}_{b.name}_{k}" in rows:
                out[f"{kind}_{k}"] = rows[f"{kind}_{b.name}_{k}"]
    return out


def contact_normals(scenario: Scenario, rows: dict[str, np.ndarray]) -> np.ndarray:
    """2 x R world directions in which the sphere's centre sits from the plan's pusher point:
    where the plan pushes, the normals of the sides weighted by their planned normal forces
    (a corner push takes the force-weighted bisector); elsewhere the direction from the
    boundary to the point, or, for a point on the boundary without force, the direction of
    the nearest row in time that has one (none if no row has one). With several sliders, each
    row takes the normal of the slider the plan pushes there (the largest planned normal force),
    or, without force, of the slider whose boundary is nearest the pusher point."""
    if scenario.sliders:
        return _several_normals(scenario, rows)
    return _normals(np.asarray(scenario.vertices, float), rows)


def _normals(V: np.ndarray, rows: dict[str, np.ndarray]) -> np.ndarray:
    """:func:`contact_normals` of one slider of vertices ``V`` (body frame)."""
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


def _several_normals(scenario: Scenario, rows: dict[str, np.ndarray]) -> np.ndarray:
    bodies = scenario.bodies
    views = [slider_rows(scenario, rows, i) for i in range(len(bodies))]
    normals = [_normals(np.asarray(b.vertices, float), v) for b, v in zip(bodies, views, strict=True)]
    n_rows = len(rows["t"])
    force = np.column_stack(  # rows x sliders: the planned normal force on each slider's sides
        [
            np.nan_to_num(np.column_stack([v.get(f"fn_{k}", np.zeros(n_rows)) for k in range(len(b.vertices))]))
            .astype(float)
            .sum(axis=1)
            for b, v in zip(bodies, views, strict=True)
        ]
    )
    distance = np.column_stack(
        [
            [
                geo.closest_boundary_point(
                    np.asarray(b.vertices, float),
                    geo.rot(v["theta_s"][j]).T @ np.array([v["x_p"][j] - v["x_s"][j], v["y_p"][j] - v["y_s"][j]]),
                )[1]
                for j in range(n_rows)
            ]
            for b, v in zip(bodies, views, strict=True)
        ]
    )
    which = np.where(force.max(axis=1) > FORCE_ON, np.argmax(force, axis=1), np.argmin(distance, axis=1))
    return np.column_stack([normals[i][:, j] for j, i in enumerate(which)])


__all__ = [
    "FORCE_ON",
    "PUSHER_RADIUS",
    "contact_normals",
    "plan_offset",
    "pose_columns",
    "slider_rows",
    "sphere_radius",
]
