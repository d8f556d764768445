"""Slider mechanics against closed forms, and the CasADi model against the independent replay."""

import casadi as ca
import numpy as np
import pytest

from problems import geometry as geo
from problems import load_scenario
from problems.pushing.model import SliderModel
from study.verdict.replay import integrate, slider_rhs

G = geo.GRAVITY


@pytest.fixture(params=["seed", "triangle", "hexagon", "rectangle"])
def scenario(request):
    return load_scenario(request.param)


def test_sliding_decelerates_at_mu_g(scenario):
    y = np.array([0, 0, 0.3, 0.2, -0.1, 0.0])
    a = slider_rhs(y, np.zeros(2), np.zeros(2), scenario)[3:6]
    v = y[3:5] / np.linalg.norm(y[3:5])
    assert np.allclose(a[:2], -scenario.mu_table * G * v, rtol=1e-9)
    assert abs(a[2]) < 1e-9  # symmetric loads: no torque from pure translation


def test_translation_stops_after_v2_over_2mug():
    sc = load_scenario("translate")
    v0 = 0.4
    t_stop = v0 / (sc.mu_table * G)
    y = integrate(np.array([0, 0, 0, v0, 0, 0]), (0, 2 * t_stop), np.zeros(2), np.zeros(2), sc)
    assert y[0] == pytest.approx(v0**2 / (2 * sc.mu_table * G), abs=1e-6)
    assert abs(y[3]) < 1e-6  # and stays at rest


def test_spin_decelerates_at_mu_sum_N_r_over_I(scenario):
    omega0 = 2.0
    r = np.asarray(scenario.support_points)
    alpha = (
        scenario.mu_table * np.sum(np.asarray(scenario.support_loads) * np.linalg.norm(r, axis=1)) / scenario.inertia
    )
    y = np.array([0, 0, 0.1, 0, 0, omega0])
    d = slider_rhs(y, np.zeros(2), np.zeros(2), scenario)
    assert d[5] == pytest.approx(-alpha, rel=1e-9)
    assert np.allclose(d[3:5], 0, atol=1e-9)
    # integrated: the spin stops at t = omega0/alpha after turning omega0^2 / (2 alpha)
    y_end = integrate(y, (0, 1.5 * omega0 / alpha), np.zeros(2), np.zeros(2), scenario)
    assert y_end[2] - 0.1 == pytest.approx(omega0**2 / (2 * alpha), abs=1e-6)


def test_push_through_com_of_symmetric_slider_does_not_rotate():
    sc = load_scenario("seed")
    y = integrate(np.zeros(6), (0, 0.5), np.array([5.0, 0.0]), np.array([-0.05, 0.0]), sc)
    assert abs(y[2]) < 1e-9 and abs(y[5]) < 1e-9 and abs(y[1]) < 1e-9
    # and it accelerates at (F - mu m g) / m
    assert y[3] == pytest.approx((5.0 - sc.mu_table * sc.mass * G) / sc.mass * 0.5, rel=1e-6)


def test_off_centre_push_turns_the_right_way():
    sc = load_scenario("seed")
    # pushing +x on the left side above the centre of mass turns the slider clockwise
    d = slider_rhs(np.zeros(6), np.array([5.0, 0.0]), np.array([-0.05, 0.03]), sc)
    assert d[5] < 0
    d = slider_rhs(np.zeros(6), np.array([5.0, 0.0]), np.array([-0.05, -0.03]), sc)
    assert d[5] > 0


def test_casadi_model_matches_independent_replay(scenario):
    """Two implementations (transcription's CasADi model, validator's numpy replay) agree."""
    model = SliderModel(scenario)
    rng = np.random.default_rng(0)
    x = ca.SX.sym("x", 10)
    lam, ft = ca.SX.sym("lam", model.M), ca.SX.sym("ft", model.M)
    fdir = ca.SX.sym("d", model.S, 2)
    acc = ca.Function("a", [x, lam, ft, fdir], [model.acceleration(x, ca.DM.zeros(2), lam, ft, fdir)])
    vel = ca.Function("v", [x], [ca.horzcat(*model.support_velocities(x)).T])
    t, n, _ = geo.side_frames(np.asarray(scenario.vertices))
    for _ in range(5):
        xv = rng.normal(size=10) * 0.2
        lv, fv = rng.uniform(0, 3, model.M), rng.normal(size=model.M)
        v = np.asarray(vel(xv))
        d = v / np.linalg.norm(v, axis=1, keepdims=True)
        a = np.asarray(acc(xv, lv, fv, d)).ravel()
        pb = geo.rot(xv[2]).T @ (xv[3:5] - xv[0:2])
        fb = -lv @ n + fv @ t
        ref = slider_rhs(np.r_[xv[0:3], xv[5:8]], fb, pb, scenario)[3:6]
        assert np.allclose(a[:3], ref, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("method", ["LSODA", "BDF", "Radau"])
def test_every_replay_method_stops_a_slide_at_v2_over_2mug(method):
    # the replay falls back from one implicit method to the next: each is Coulomb's law
    sc = load_scenario("translate")
    v0 = 0.4
    t_stop = v0 / (sc.mu_table * G)
    y = integrate(np.array([0, 0, 0, v0, 0, 0]), (0, 2 * t_stop), np.zeros(2), np.zeros(2), sc, method=method)
    assert y[0] == pytest.approx(v0**2 / (2 * sc.mu_table * G), abs=1e-6)
    assert abs(y[3]) < 1e-6
