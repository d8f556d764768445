"""Plan fidelity: replay the planned push forces on the continuous slider dynamics.

Written independently of the transcriptions (plain numpy): the slider state
``y = [x, y, theta, vx, vy, omega]`` obeys ::

    m a     = R(theta) F_B(t) + sum_i f_i,     I alpha = p_B(t) x F_B(t) + sum_i (R r_i) x f_i
    f_i     = -mu_t N_i v_i / sqrt(|v_i|^2 + V_REG^2),   v_i = v + omega J R r_i

with the planned body-frame push force ``F_B`` applied at the planned body-frame contact
point ``p_B`` (a force-controlled pusher holding its contact point), interpolated between
knots as the transcription assumes ("previous": row n over [t_n, t_{n+1}]; "linear";
"quadratic": Lagrange through knot, midpoint and knot).
Coulomb friction is regularised only below ``V_REG`` = 1e-6 m/s and integrated at tight
tolerances, so the replay is Coulomb's law to within ~1e-6 m/s (a resting body under a load
below the friction limit creeps at most ~1e-6 m/s); a body at rest under no load stays at
rest. The near-discontinuous friction makes the stiffness of a plan hard to predict, and
no one implicit method is fast on every plan, so the replay tries ``METHODS`` in turn, each
with its own budget of computing time: LSODA (automatic stiff/non-stiff switching), then
BDF, then Radau. Where more than one finishes they agree to ~1e-10 m
(``tests/problems/test_physics.py``).
"""

from __future__ import annotations

import time

import numpy as np
from scipy.integrate import solve_ivp

from problems import geometry as geo

V_REG = 1e-6  # m/s (1e-7 made the stiff integrators crawl on resting bodies under load)
REPLAY_TIME_LIMIT = 10.0  # s of computing per replay method (all intervals); past it the next method is tried
RTOL, ATOL = 1e-10, 1e-12
METHODS = ("LSODA", "BDF", "Radau")  # tried in turn; the replay fails (unfaithful) when none finishes


def slider_rhs(y: np.ndarray, force_body: np.ndarray, point_body: np.ndarray, scenario) -> np.ndarray:
    """dy/dt of the slider under a body-frame push force at a body-frame point (SI units)."""
    theta, v, omega = y[2], y[3:5], y[5]
    R = geo.rot(theta)
    r_w = np.asarray(scenario.support_points, float) @ R.T  # (S, 2)
    v_i = v + omega * np.stack([-r_w[:, 1], r_w[:, 0]], axis=1)
    loads = np.asarray(scenario.support_loads, float)
    f_i = -scenario.mu_table * loads[:, None] * v_i / np.sqrt(np.sum(v_i**2, 1) + V_REG**2)[:, None]
    force = R @ force_body + f_i.sum(0)
    torque = geo.cross2(point_body, force_body) + np.sum(geo.cross2(r_w, f_i))
    return np.r_[v, omega, force / scenario.mass, torque / scenario.inertia]


def _constant(value):
    c = np.asarray(value, float)
    return lambda t: c


class ReplayTimeout(RuntimeError):
    """One integration method ran out of its computing budget."""


def integrate(
    y0: np.ndarray,
    t_span: tuple[float, float],
    force_body,
    point_body,
    scenario,
    deadline: float | None = None,
    method: str = METHODS[0],
) -> np.ndarray:
    """Integrate over t_span with force/point given as constants or callables of t; raises
    ReplayTimeout after ``deadline`` (a ``time.perf_counter()`` value; default
    REPLAY_TIME_LIMIT from now)."""
    fb = force_body if callable(force_body) else _constant(force_body)
    pb = point_body if callable(point_body) else _constant(point_body)
    deadline = time.perf_counter() + REPLAY_TIME_LIMIT if deadline is None else deadline

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        if time.perf_counter() > deadline:
            raise ReplayTimeout(f"replay integration ({method}) exceeded {REPLAY_TIME_LIMIT} s")
        return slider_rhs(y, fb(t), pb(t), scenario)

    sol = solve_ivp(rhs, t_span, y0, method=method, rtol=RTOL, atol=ATOL)
    if not sol.success:
        raise RuntimeError(f"replay integration failed: {sol.message}")
    return sol.y[:, -1]


def lagrange3(a0: np.ndarray, ac: np.ndarray, a1: np.ndarray, t0: float, t1: float):
    """Lagrange interpolant through (t0, a0), ((t0 + t1)/2, ac), (t1, a1)."""

    def value(t: float) -> np.ndarray:
        s = (t - t0) / (t1 - t0)
        return a0 * (2 * s - 1) * (s - 1) + ac * 4 * s * (1 - s) + a1 * s * (2 * s - 1)

    return value


def replay(
    scenario,
    times: np.ndarray,
    states: np.ndarray,
    force_body: np.ndarray,
    point_body: np.ndarray,
    interpolation: str,
    midpoints: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Slider states (len(times), 6) replayed from states[0] under the planned forces.

    ``force_body`` and ``point_body`` are (K, 2) per knot (K = N for "previous", N+1 for
    "linear" and "quadratic"); "quadratic" also needs ``midpoints = (force, point)``, (N, 2)
    each, at the interval midpoints (Lagrange through knot, midpoint, knot).
    """
    if interpolation == "quadratic" and midpoints is None:
        raise ValueError("interpolation 'quadratic' needs the midpoint forces and points")
    if interpolation not in ("previous", "linear", "quadratic"):
        raise ValueError(f"interpolation: {interpolation!r} is not 'previous', 'linear' or 'quadratic'")
    failures = []
    for method in METHODS:
        try:
            return _replay(scenario, times, states, force_body, point_body, interpolation, midpoints, method)
        except ReplayTimeout as exc:
            failures.append(str(exc))
    raise RuntimeError("; ".join(failures))


def _replay(scenario, times, states, force_body, point_body, interpolation, midpoints, method) -> np.ndarray:
    y = np.r_[states[0, 0:3], states[0, 5:8]].astype(float)
    out = [y]
    deadline = time.perf_counter() + REPLAY_TIME_LIMIT  # for the whole replay with this method
    for n in range(len(times) - 1):
        t0, t1 = times[n], times[n + 1]
        if interpolation == "previous":
            fb, pb = force_body[n], point_body[n]
        elif interpolation == "linear":

            def lerp(a, t0=t0, t1=t1, n=n):
                return lambda t: a[n] + (t - t0) / (t1 - t0) * (a[n + 1] - a[n])

            fb, pb = lerp(force_body), lerp(point_body)
        else:
            fb = lagrange3(force_body[n], midpoints[0][n], force_body[n + 1], t0, t1)
            pb = lagrange3(point_body[n], midpoints[1][n], point_body[n + 1], t0, t1)
        y = integrate(y, (t0, t1), fb, pb, scenario, deadline, method)
        out.append(y)
    return np.array(out)
