"""The seed friction's smoothed speed ``|v|_delta`` (m/s), shared by the transcription and
the start point (:mod:`problems.pushing.transcription` explains the two shapes)."""

from __future__ import annotations

import casadi as ca
import numpy as np

SPEED_SMOOTHING = 1e-3  # m/s, delta of the seed friction's smoothed speed |v|_delta
SMOOTHINGS = ("sqrt", "huber")


def smoothed_speed(q, delta: float, kind: str):
    """Smoothed speed |v|_delta (m/s) from ``q = |v|^2``, for CasADi or numpy arguments.

    ``"sqrt"``: ``sqrt(q + delta^2)``. ``"huber"``: ``sqrt(q)`` for ``|v| >= delta`` and
    ``(q + delta^2) / (2 delta)`` below (C1 at ``|v| = delta``): exact Coulomb above delta.
    """
    symbolic = isinstance(q, (ca.SX, ca.MX))
    sqrt = ca.sqrt if symbolic else np.sqrt
    if kind == "sqrt":
        return sqrt(q + delta**2)
    if kind != "huber":
        raise ValueError(f"smoothing: {kind!r} is not one of {SMOOTHINGS}")
    below = (q + delta**2) / (2 * delta)
    if symbolic:
        return ca.if_else(q >= delta**2, ca.sqrt(ca.fmax(q, delta**2)), below)
    q = np.asarray(q, float)
    return np.where(q >= delta**2, np.sqrt(np.maximum(q, delta**2)), below)


__all__ = ["SMOOTHINGS", "SPEED_SMOOTHING", "smoothed_speed"]
