"""Plan fidelity: replay the planned push forces on the continuous slider dynamics.

Written independently of the transcriptions (plain Python and numpy): the slider state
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

import math
import time

import numpy as np
from scipy.integrate import solve_ivp

V_REG = 1e-6  # m/s (1e-7 made the stiff integrators crawl on resting bodies under load)
REPLAY_TIME_LIMIT = 10.0  # s of computing per replay method (all intervals); past it the next method is tried
RTOL, ATOL = 1e-10, 1e-12
METHODS = ("LSODA", "BDF", "Radau")  # tried in turn; the replay fails (unfaithful) when none finishes


class SliderDynamics:
    """dy/dt of the slider under a body-frame push force at a body-frame point (SI units), with
    the scenario's constants held as plain floats: the replay calls it tens of thousands of
    times, on a handful of support points, where scalar arithmetic is cheaper than numpy's."""

    def __init__(self, scenario) -> None:
        loads = np.asarray(scenario.support_loads, float)
        self.points = [
            (float(px), float(py), float(scenario.mu_table * load))
            for (px, py), load in zip(np.asarray(scenario.support_points, float), loads, strict=True)
        ]
        self.mass, self.inertia = float(scenario.mass), float(scenario.inertia)

    def __call__(self, y, force_body, point_body, torque: float = 0.0) -> np.ndarray:
        """dy/dt; ``torque`` (N m) is a moment about the centre of mass added to ``p_B x F_B``."""
        theta, vx, vy, omega = float(y[2]), float(y[3]), float(y[4]), float(y[5])
        c, s = math.cos(theta), math.sin(theta)
        fbx, fby = float(force_body[0]), float(force_body[1])
        force_x, force_y = c * fbx - s * fby, s * fbx + c * fby
        torque = float(torque) + float(point_body[0]) * fby - float(point_body[1]) * fbx
        reg2 = V_REG * V_REG
        for px, py, mu_load in self.points:
            rx, ry = c * px - s * py, s * px + c * py  # support point, world frame
            vix, viy = vx - omega * ry, vy + omega * rx
            scale = -mu_load / math.sqrt(vix * vix + viy * viy + reg2)  # f_i = -mu_t N_i v_i / |v_i|_reg
            fx, fy = scale * vix, scale * viy
            force_x += fx
            force_y += fy
            torque += rx * fy - ry * fx
        return np.array([vx, vy, omega, force_x / self.mass, force_y / self.mass, torque / self.inertia])


def slider_rhs(y: np.ndarray, force_body: np.ndarray, point_body: np.ndarray, scenario) -> np.ndarray:
    """dy/dt of the slider under a body-frame push force at a body-frame point (SI units)."""
    return SliderDynamics(scenario)(np.asarray(y, float), np.asarray(force_body, float), np.asarray(point_body, float))


def _constant(value):
    c = tuple(float(v) for v in np.asarray(value, float).ravel())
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
    torque=None,
) -> np.ndarray:
    """Integrate over t_span with force/point (and an added moment ``torque``, N m) given as
    constants or callables of t; raises ReplayTimeout after ``deadline`` (a
    ``time.perf_counter()`` value; default REPLAY_TIME_LIMIT from now)."""
    fb = force_body if callable(force_body) else _constant(force_body)
    pb = point_body if callable(point_body) else _constant(point_body)
    tq = torque if callable(torque) else _constant(0.0 if torque is None else torque)
    deadline = time.perf_counter() + REPLAY_TIME_LIMIT if deadline is None else deadline

    dynamics = SliderDynamics(scenario)

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        if time.perf_counter() > deadline:
            raise ReplayTimeout(f"replay integration ({method}) exceeded {REPLAY_TIME_LIMIT} s")
        return dynamics(y, fb(t), pb(t), tq(t)[0])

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


def _lagrange3_pair(a0, ac, a1, t0: float, t1: float):
    """:func:`lagrange3` for 2-vectors, as a pair of floats (the replay's force and point)."""
    (a0x, a0y), (acx, acy), (a1x, a1y) = (tuple(map(float, v)) for v in (a0, ac, a1))
    t0, inv = float(t0), 1.0 / (float(t1) - float(t0))

    def value(t: float) -> tuple[float, float]:
        s = (t - t0) * inv
        w0, wc, w1 = (2 * s - 1) * (s - 1), 4 * s * (1 - s), s * (2 * s - 1)
        return w0 * a0x + wc * acx + w1 * a1x, w0 * a0y + wc * acy + w1 * a1y

    return value


def _lerp_pair(a0, a1, t0: float, t1: float):
    """The straight line from (t0, a0) to (t1, a1) for 2-vectors, as a pair of floats."""
    (a0x, a0y), (a1x, a1y) = (tuple(map(float, v)) for v in (a0, a1))
    t0, inv = float(t0), 1.0 / (float(t1) - float(t0))

    def value(t: float) -> tuple[float, float]:
        s = (t - t0) * inv
        return a0x + s * (a1x - a0x), a0y + s * (a1y - a0y)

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
            fb = _lerp_pair(force_body[n], force_body[n + 1], t0, t1)
            pb = _lerp_pair(point_body[n], point_body[n + 1], t0, t1)
        else:
            fb = _lagrange3_pair(force_body[n], midpoints[0][n], force_body[n + 1], t0, t1)
            pb = _lagrange3_pair(point_body[n], midpoints[1][n], point_body[n + 1], t0, t1)
        y = integrate(y, (t0, t1), fb, pb, scenario, deadline, method)
        out.append(y)
    return np.array(out)
