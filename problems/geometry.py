"""Planar convex-polygon geometry in the slider's body frame (units: m, kg).

Conventions: vertices are counter-clockwise (CCW); side ``k`` runs from vertex ``k`` to
vertex ``k+1`` (indices mod M); its unit tangent is ``t_k = (v_{k+1} - v_k)/L_k`` and its
outward unit normal is ``n_k = (t_{k,y}, -t_{k,x})`` (the tangent turned by -90 deg).
The 2-D cross product is ``a x b = a_x b_y - a_y b_x`` (signed, positive CCW).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

GRAVITY = 9.81  # m/s^2

Array = NDArray[np.float64]


def cross2(a: ArrayLike, b: ArrayLike) -> Array:
    """Signed 2-D cross product ``a_x b_y - a_y b_x`` (broadcasts over leading axes)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def signed_area(vertices: ArrayLike) -> float:
    """Shoelace area, positive for CCW vertex order (m^2)."""
    v = np.asarray(vertices, dtype=float)
    return 0.5 * float(np.sum(cross2(v, np.roll(v, -1, axis=0))))


def centroid(vertices: ArrayLike) -> Array:
    """Centroid of the uniform-density polygon (m)."""
    v = np.asarray(vertices, dtype=float)
    w = np.roll(v, -1, axis=0)
    c = cross2(v, w)
    a = 0.5 * np.sum(c)
    return np.array([np.sum((v[:, 0] + w[:, 0]) * c), np.sum((v[:, 1] + w[:, 1]) * c)]) / (6.0 * a)


def polar_inertia(vertices: ArrayLike, mass: float) -> float:
    """Moment of inertia (kg m^2) about the body origin of a uniform polygon of given mass.

    ``I = m / (6 A) * sum_k c_k (|v_k|^2 + v_k . v_{k+1} + |v_{k+1}|^2) / 2`` with
    ``c_k = v_k x v_{k+1}`` (standard polygon second moment, J_z = I_xx + I_yy).
    """
    v = np.asarray(vertices, dtype=float)
    w = np.roll(v, -1, axis=0)
    c = cross2(v, w)
    area = 0.5 * np.sum(c)
    j = np.sum(c * (np.sum(v * v, 1) + np.sum(v * w, 1) + np.sum(w * w, 1))) / 12.0
    return float(mass * j / area)


def side_frames(vertices: ArrayLike) -> tuple[Array, Array, Array]:
    """Per side k: unit tangents ``t`` (M,2), outward normals ``n`` (M,2), lengths ``L`` (M,)."""
    v = np.asarray(vertices, dtype=float)
    e = np.roll(v, -1, axis=0) - v
    length = np.linalg.norm(e, axis=1)
    t = e / length[:, None]
    n = np.stack([t[:, 1], -t[:, 0]], axis=1)
    return t, n, length


def is_strictly_convex_ccw(vertices: ArrayLike, tol: float = 1e-12) -> bool:
    """True when every turn is a strict left turn and the boundary winds exactly once.

    ``tol`` is relative: turns are measured on the polygon scaled to unit size, so a 0.2 um
    square and a 2 m one are judged alike."""
    v = np.asarray(vertices, dtype=float)
    size = float(np.abs(v).max())
    if size > 0:
        v = v / size
    e = np.roll(v, -1, axis=0) - v
    turns = cross2(e, np.roll(e, -1, axis=0))
    if np.any(turns <= tol):
        return False
    angles = np.arctan2(e[:, 1], e[:, 0])
    total = np.sum(np.mod(np.diff(np.append(angles, angles[0])), 2 * np.pi))
    return abs(total - 2 * np.pi) < 1e-6  # winding once: a star pentagon winds twice


def point_polygon_signed_distance(point: ArrayLike, vertices: ArrayLike) -> Array:
    """Exact signed Euclidean distance from points (..., 2) to a convex polygon (m).

    Positive outside, negative inside (minus the distance to the boundary).
    """
    p = np.asarray(point, dtype=float)
    v = np.asarray(vertices, dtype=float)
    t, n, length = side_frames(v)
    rel = p[..., None, :] - v  # (..., M, 2)
    s = np.clip(np.sum(rel * t, -1), 0.0, length)
    closest = v + s[..., None] * t
    dist = np.min(np.linalg.norm(p[..., None, :] - closest, axis=-1), axis=-1)
    inside = np.all(np.sum(rel * n, -1) <= 0.0, axis=-1)
    return np.where(inside, -dist, dist)


def point_segment_distance(point: ArrayLike, a: ArrayLike, b: ArrayLike) -> Array:
    """Euclidean distance from points (..., 2) to the segment [a, b] (m)."""
    p = np.asarray(point, dtype=float)
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    ab = b - a
    s = np.clip(np.sum((p - a) * ab, -1) / np.dot(ab, ab), 0.0, 1.0)
    return np.linalg.norm(p - (a + s[..., None] * ab), axis=-1)


def default_support_loads(points: ArrayLike, mass: float, g: float = GRAVITY) -> Array:
    """Minimum-norm normal loads N_i (N) with sum N_i = m g and centre of pressure at the origin.

    Solves ``min |N|^2  s.t.  sum N_i = m g,  sum N_i r_i = 0`` (unique for a tripod).
    Raises ValueError when the loads cannot all be non-negative (origin outside the hull).
    """
    r = np.asarray(points, dtype=float)
    a = np.vstack([np.ones(len(r)), r[:, 0], r[:, 1]])
    b = np.array([mass * g, 0.0, 0.0])
    loads, *_ = np.linalg.lstsq(a, b, rcond=None)
    loads = a.T @ np.linalg.solve(a @ a.T, b) if np.linalg.matrix_rank(a) == 3 else loads
    if not np.allclose(a @ loads, b, atol=1e-9 * max(1.0, mass * g)):
        raise ValueError("support points cannot carry the weight with the centre of pressure at the centre of mass")
    if np.any(loads < -1e-12):
        raise ValueError(
            "default support loads would be negative: the centre of mass lies outside the support points' hull"
        )
    return np.maximum(loads, 0.0)


def rot(theta: float) -> Array:
    """Rotation matrix R(theta) taking body-frame vectors to the world frame."""
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


def wrap_angle(angle: float) -> float:
    """The angle (rad) wrapped to [-pi, pi)."""
    return (angle + np.pi) % (2 * np.pi) - np.pi


def closest_boundary_point(vertices: np.ndarray, point: np.ndarray) -> tuple[np.ndarray, float]:
    """The point of a polygon's boundary closest to ``point`` (same frame) and its distance (m)."""
    V = np.asarray(vertices, float).tolist()
    px, py = float(point[0]), float(point[1])
    best, dist = np.asarray(point, float), math.inf
    for (ax, ay), (bx, by) in zip(V, V[1:] + V[:1]):  # scalar arithmetic: a control step calls this
        ex, ey = bx - ax, by - ay
        s = min(max(((px - ax) * ex + (py - ay) * ey) / (ex * ex + ey * ey), 0.0), 1.0)
        qx, qy = ax + s * ex, ay + s * ey
        d = math.sqrt((px - qx) ** 2 + (py - qy) ** 2)
        if d < dist:
            best, dist = np.array([qx, qy]), d
    return best, dist


def polygon_overlap(a: ArrayLike, b: ArrayLike) -> float:
    """Penetration depth of two convex polygons given in one frame (m): by the separating-axis
    theorem, the smallest overlap of their projections on the side normals of both; > 0 where
    they overlap, <= 0 where some side's normal separates them (then minus a lower bound of
    their distance)."""
    A, B = np.asarray(a, float), np.asarray(b, float)
    depth = math.inf
    for P in (A, B):
        _, n, _ = side_frames(P)
        pa, pb = A @ n.T, B @ n.T  # projections (points x normals)
        overlap = np.minimum(pa.max(0), pb.max(0)) - np.maximum(pa.min(0), pb.min(0))
        depth = min(depth, float(overlap.min()))
    return depth
