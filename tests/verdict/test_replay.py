"""The force replay against closed forms in which the force between knots matters.

Each plan here has a push whose value at the interval midpoints differs from the mean of
its knot values, on unequal intervals, so a replay that replaces the midpoint force (or the
midpoint contact point) by the mean of the knots', or that integrates over the wrong
interval length, ends somewhere else than the closed form. With the knot and midpoint values
sampled from a quadratic, the ``quadratic`` interpolation is exact, and ``previous`` and
``linear`` give their own closed forms (sums over the intervals).
"""

from __future__ import annotations

import numpy as np
import pytest

from problems import geometry as geo
from problems import load_scenario
from study.verdict.replay import replay

TIMES = np.array([0.0, 0.2, 0.5, 0.6, 1.0])  # s, unequal intervals
A0, A1, A2 = 0.4, 1.5, -2.0  # N, N/s, N/s^2: the push along the body x axis, F(t) = A0 + A1 t + A2 t^2


def _push(t):
    return A0 + A1 * t + A2 * t**2


def _scenario(mu_table: float):
    return load_scenario("seed").with_(mu_table=mu_table)


def _states(v0: float = 0.0) -> np.ndarray:
    """The plan's states: only the first row (the start) is read by the replay."""
    X = np.zeros((len(TIMES), 10))
    X[0, 5] = v0
    return X


def _plan(kind: str, points=None):
    """Body-frame forces (and points) per knot and, for ``quadratic``, per midpoint."""
    knots = TIMES if kind != "previous" else TIMES[:-1]
    force = np.column_stack([_push(knots), np.zeros(len(knots))])
    point = np.zeros_like(force) if points is None else points(knots)
    mids = None
    if kind == "quadratic":
        tc = (TIMES[:-1] + TIMES[1:]) / 2
        mids = (
            np.column_stack([_push(tc), np.zeros(len(tc))]),
            np.zeros((len(tc), 2)) if points is None else points(tc),
        )
    return force, point, mids


def _impulse_and_moment(kind: str) -> tuple[float, float]:
    """(int_0^T F dt, int_0^T int_0^t F ds dt) of F as ``kind`` interpolates it between knots (N s, N s^2)."""
    T = TIMES[-1]
    if kind == "quadratic":  # exact for a quadratic
        return A0 * T + A1 * T**2 / 2 + A2 * T**3 / 3, A0 * T**2 / 2 + A1 * T**3 / 6 + A2 * T**4 / 12
    impulse = moment = 0.0
    for t0, t1 in zip(TIMES[:-1], TIMES[1:]):
        h = t1 - t0
        f0, f1 = _push(t0), (_push(t0) if kind == "previous" else _push(t1))
        # over [t0, t1] the force is f0 + (f1 - f0) s / h
        moment += impulse * h + f0 * h**2 / 2 + (f1 - f0) * h**2 / 6
        impulse += (f0 + f1) * h / 2
    return impulse, moment


@pytest.mark.parametrize("kind", ["previous", "linear", "quadratic"])
def test_a_free_body_moves_by_the_double_integral_of_the_interpolated_force(kind):
    sc = _scenario(0.0)
    force, point, mids = _plan(kind)
    Y = replay(sc, TIMES, _states(), force, point, kind, midpoints=mids)
    impulse, moment = _impulse_and_moment(kind)
    assert Y[-1, 3] == pytest.approx(impulse / sc.mass, abs=1e-8)  # vx (m/s)
    assert Y[-1, 0] == pytest.approx(moment / sc.mass, abs=1e-8)  # x (m)
    np.testing.assert_allclose(Y[-1, [1, 2, 4, 5]], 0.0, atol=1e-10)  # a push through the centre does not turn


def test_the_three_interpolations_give_three_different_answers():
    finals = {k: _impulse_and_moment(k)[1] for k in ("previous", "linear", "quadratic")}
    values = sorted(finals.values())
    assert min(np.diff(values)) > 1e-3  # m s^2 / kg: far above the replay's tolerance above


def test_a_body_sliding_one_way_under_coulomb_friction_and_a_quadratic_push():
    """m vdot = F(t) - mu m g while v > 0: v(T) = v0 + impulse/m - mu g T, x(T) = v0 T + moment/m - mu g T^2 / 2."""
    mu, v0 = 0.3, 4.0  # v stays positive: the friction takes 2.9 m/s over the second
    sc = _scenario(mu)
    force, point, mids = _plan("quadratic")
    Y = replay(sc, TIMES, _states(v0), force, point, "quadratic", midpoints=mids)
    impulse, moment = _impulse_and_moment("quadratic")
    T, g = TIMES[-1], geo.GRAVITY
    assert Y[-1, 3] == pytest.approx(v0 + impulse / sc.mass - mu * g * T, abs=1e-6)
    assert Y[-1, 0] == pytest.approx(v0 * T + moment / sc.mass - mu * g * T**2 / 2, abs=1e-6)


def test_the_midpoint_contact_point_sets_the_torque():
    """A constant body-x force F at the body point (0, y(t)), y quadratic in t and no friction:
    I omegadot = -F y(t), so omega(T) = -F/I int y and theta(T) = -F/I int int y, which the
    midpoint points decide (they are not the mean of the knots')."""
    sc = _scenario(0.0)
    F, b0, b1, b2 = 0.5, 0.01, 0.03, -0.05  # N; m, m/s, m/s^2

    def points(t):
        return np.column_stack([np.zeros(len(t)), b0 + b1 * t + b2 * t**2])

    tc = (TIMES[:-1] + TIMES[1:]) / 2
    force = np.column_stack([np.full(len(TIMES), F), np.zeros(len(TIMES))])
    mids = (np.column_stack([np.full(len(tc), F), np.zeros(len(tc))]), points(tc))
    Y = replay(sc, TIMES, _states(), force, points(TIMES), "quadratic", midpoints=mids)
    T = TIMES[-1]
    int_y = b0 * T + b1 * T**2 / 2 + b2 * T**3 / 3
    int_int_y = b0 * T**2 / 2 + b1 * T**3 / 6 + b2 * T**4 / 12
    assert Y[-1, 5] == pytest.approx(-F / sc.inertia * int_y, rel=1e-7)
    assert Y[-1, 2] == pytest.approx(-F / sc.inertia * int_int_y, rel=1e-7)
