"""A pusher of radius r (``[pusher] radius``): contact, sliding and moment against closed forms,
the scenario field, and the validator's and replay's use of it."""

import casadi as ca
import numpy as np
import pytest

from problems import geometry as geo
from problems import load_scenario
from problems.pushing.model import SliderModel
from problems.scenario import Scenario, ScenarioError, validate
from study.verdict.validate import contact_metrics, force_points_body, push_forces_body

R = 0.004  # m, a radius no shipped scenario uses


@pytest.fixture(params=["seed", "triangle", "hexagon"])
def disk_scenario(request):
    return load_scenario(request.param).with_(pusher_radius=R)


def _numbers(model: SliderModel, x: np.ndarray):
    xs = ca.SX.sym("x", 10)
    d, c, w = model.side_coordinates(xs)
    f = ca.Function("f", [xs], [d, c, w])
    return (np.asarray(v).ravel() for v in f(x))


def _state(pose, pusher_body, slider_vel=(0.0, 0.0, 0.0), pusher_vel=(0.0, 0.0)):
    th = pose[2]
    p = np.asarray(pose[:2]) + geo.rot(th) @ np.asarray(pusher_body)
    return np.r_[pose, p, slider_vel, pusher_vel]


def test_a_disk_touching_a_side_has_zero_clearance_there(disk_scenario):
    model = SliderModel(disk_scenario)
    V, t, n = model.V, model.t, model.n
    for k in range(model.M):
        touch = (V[k] + V[(k + 1) % model.M]) / 2 + 0.1 * model.L[k] * t[k]  # a point on side k
        x = _state((0.02, -0.01, 0.4), touch + R * n[k])
        d, c, _ = _numbers(model, x)
        assert d[k] == pytest.approx(0.0, abs=1e-12)
        assert abs(c[k]) < model.L[k] / 2
        # the point pusher's model puts the same centre a radius from the side
        d0, _, _ = _numbers(SliderModel(disk_scenario.with_(pusher_radius=0.0)), x)
        assert d0[k] == pytest.approx(R, abs=1e-12)


def test_a_disk_fixed_in_the_slider_frame_slides_at_r_omega(disk_scenario):
    """A disk that translates with the slider's centre of mass while the slider turns at omega:
    its centre is fixed in the slider frame, but its surface point slides on the side at r omega."""
    model = SliderModel(disk_scenario)
    omega = 1.7
    k = 0
    touch = (model.V[0] + model.V[1]) / 2
    pb = touch + R * model.n[k]
    th = 0.3
    # world velocity of the body point pb: v_s + omega J R pb
    v_s = np.array([0.05, -0.02])
    v_p = v_s + omega * np.array([[0.0, -1.0], [1.0, 0.0]]) @ geo.rot(th) @ pb
    x = _state((0.0, 0.0, th), pb, (*v_s, omega), v_p)
    _, _, w = _numbers(model, x)
    assert w[k] == pytest.approx(R * omega, rel=1e-9)


def test_the_moment_is_that_of_the_force_at_the_touching_point(disk_scenario):
    """alpha I = (p_B - r n_k) x F_k: the force acts where the disk touches side k."""
    model = SliderModel(disk_scenario)
    k = 1 % model.M
    touch = model.V[k] + 0.3 * model.L[k] * model.t[k]
    lam, ft = np.zeros(model.M), np.zeros(model.M)
    lam[k], ft[k] = 2.0, 0.4
    x = _state((0.0, 0.0, 0.2), touch + R * model.n[k])
    a = model.acceleration(ca.DM(x), ca.DM.zeros(2), ca.DM(lam), ca.DM(ft), ca.DM.zeros(model.S, 2))
    F = -lam[k] * model.n[k] + ft[k] * model.t[k]
    moment = touch[0] * F[1] - touch[1] * F[0]
    assert float(a[2]) * model.I == pytest.approx(moment, rel=1e-12)
    # and the replay's point of application gives the same moment
    q = force_points_body(disk_scenario, x[None, :], lam[None, :], ft[None, :])[0]
    fb = push_forces_body(disk_scenario, lam[None, :], ft[None, :])[0]
    assert q[0] * fb[1] - q[1] * fb[0] == pytest.approx(moment, rel=1e-12)


def test_the_validator_measures_penetration_and_force_gap_from_the_disk(disk_scenario):
    model = SliderModel(disk_scenario)
    touch = (model.V[0] + model.V[1]) / 2
    lam, ft = np.zeros((1, model.M)), np.zeros((1, model.M))
    lam[0, 0] = 1.0
    at = _state((0.0, 0.0, 0.0), touch + R * model.n[0])[None, :]
    m = contact_metrics(disk_scenario, at, lam, ft, 0.1)
    assert m["penetration"] == pytest.approx(0.0, abs=1e-12) and m["force_gap"] == pytest.approx(0.0, abs=1e-12)
    inside = _state((0.0, 0.0, 0.0), touch + 0.25 * R * model.n[0])[None, :]
    m = contact_metrics(disk_scenario, inside, lam, ft, 0.1)
    assert m["penetration"] == pytest.approx(0.75 * R, rel=1e-9)
    assert m["force_gap"] == pytest.approx(0.75 * R, rel=1e-9)


def test_the_radius_field_defaults_to_the_point_and_round_trips():
    sc = load_scenario("seed")
    assert sc.pusher_radius == 0.0 and "pusher_radius" not in sc.to_dict()
    disk = sc.with_(pusher_radius=R)
    assert Scenario.from_dict(disk.to_dict()).pusher_radius == R
    assert SliderModel(sc).radius == 0.0


@pytest.mark.parametrize(
    ("radius", "clearance", "field"),
    [(-1e-3, None, "pusher.radius"), (0.2, None, "pusher.radius"), ("2mm", None, "pusher.radius"), (R, R / 2, "pusher.start")],
)
def test_bad_radius_is_refused_naming_the_field(radius, clearance, field):
    sc = load_scenario("seed")
    raw = _raw(sc)
    raw["pusher"]["radius"] = radius
    if clearance is not None:  # the pusher's centre this far left of the square's left side
        left = min(v[0] for v in sc.vertices)
        raw["pusher"]["start"] = [sc.start[0] + left - clearance, sc.start[1]]
    with pytest.raises(ScenarioError, match=field.replace(".", r"\.")):
        validate(raw)


def _raw(sc: Scenario) -> dict:
    from dataclasses import asdict

    from problems.scenario import _to_raw

    return _to_raw(asdict(sc))
