"""Several sliders: the [[sliders]] schema and its refusals, and the contact model between
sliders against closed-form mechanics (Newton's third law, the moment balance about any point,
kinematics by finite differences, separating axes)."""

from __future__ import annotations

import copy
import tomllib

import casadi as ca
import numpy as np
import pytest

from problems import ScenarioError, build_pushing, load_scenario
from problems import geometry as geo
from problems.pushing.model import PushingModel
from problems.scenario import SCENARIO_DIR, validate


def raw_convoy():
    return tomllib.loads((SCENARIO_DIR / "convoy.toml").read_text())


def test_a_several_slider_scenario_loads_and_round_trips():
    sc = load_scenario("convoy")
    assert [b.name for b in sc.bodies] == ["a", "b"] and sc.mu_slider == pytest.approx(0.3)
    assert sc.bodies[1].goal_tolerance == sc.goal_tolerance  # the task's default
    again = type(sc).from_dict(sc.to_dict())
    assert again == sc and again.with_(knots=20).bodies == sc.bodies
    assert "sliders" not in load_scenario("seed").to_dict()  # one slider keeps its form


def _refused(raw, *fragments):
    with pytest.raises(ScenarioError) as err:
        validate(raw)
    for fragment in fragments:
        assert fragment in str(err.value), str(err.value)


def test_bad_several_slider_input_is_refused_naming_the_slider():
    raw = raw_convoy()
    dup = copy.deepcopy(raw)
    dup["sliders"][1]["name"] = "a"
    _refused(dup, "sliders[a].name", "another slider")
    start = copy.deepcopy(raw)
    start["sliders"][1]["start"] = [0.05, 0.0, 0.0]
    _refused(start, "sliders[b].start", "overlaps sliders[a]")
    goal = copy.deepcopy(raw)
    goal["sliders"][1]["goal"] = [0.15, 0.0, 0.0]
    _refused(goal, "sliders[b].goal", "overlaps sliders[a]")
    inside = copy.deepcopy(raw)
    inside["pusher"]["start"] = [0.12, 0.0]
    _refused(inside, "pusher.start", "sliders[b]")
    missing = copy.deepcopy(raw)
    del missing["sliders"][0]["goal"]
    _refused(missing, "missing sliders[a].goal")
    both = copy.deepcopy(raw)
    both["slider"] = {"vertices": raw["sliders"][0]["vertices"], "mass": 1.0}
    _refused(both, "[slider]", "not both")
    task = copy.deepcopy(raw)
    task["task"]["start"] = [0.0, 0.0, 0.0]
    _refused(task, "task.start", "its [[sliders]] table")
    no_mu = copy.deepcopy(raw)
    del no_mu["friction"]["slider"]
    _refused(no_mu, "friction.slider")
    one = copy.deepcopy(raw)
    one["sliders"] = one["sliders"][:1]
    _refused(one, "two or more")
    name = copy.deepcopy(raw)
    name["sliders"][0]["name"] = "a-1"
    _refused(name, "sliders[0].name", "plain identifier")
    seed = tomllib.loads((SCENARIO_DIR / "seed.toml").read_text())
    seed["friction"]["slider"] = 0.3
    _refused(seed, "friction.slider", "two or more [[sliders]]")


def test_separating_axes_give_the_penetration_depth_of_two_squares():
    sq = np.array([[0.05, 0.05], [-0.05, 0.05], [-0.05, -0.05], [0.05, -0.05]])
    assert geo.polygon_overlap(sq, sq + [0.09, 0.02]) == pytest.approx(0.01)
    assert geo.polygon_overlap(sq, sq + [0.13, 0.0]) == pytest.approx(-0.03)
    diamond = sq @ geo.rot(np.pi / 4).T  # corner first: its corner reaches 0.0707 m
    assert geo.polygon_overlap(sq, diamond + [0.05 + 0.05 * np.sqrt(2) - 0.004, 0.0]) == pytest.approx(0.004)


@pytest.fixture
def model():
    return PushingModel(load_scenario("convoy"))


def _functions(model):
    x = ca.SX.sym("x", model.nx)
    fp, fn = ca.SX.sym("fp", model.P), ca.SX.sym("fn", model.P)
    wr = model.contact_wrenches(x, fp, fn)
    wrench = ca.Function("w", [x, fp, fn], [ca.vertcat(*(ca.vertcat(f, t) for f, t in wr))])
    geo_ = [model.vertex_on_side(x, c)[1:] for c in model.combos]
    kin = ca.Function("k", [x], [ca.vertcat(*(g[j] for g in geo_)) for j in range(3)])
    return wrench, kin


def test_contact_forces_between_sliders_balance_force_and_moment(model):
    # equal and opposite at one point: the total force and the moment about the origin vanish
    wrench, _ = _functions(model)
    rng = np.random.default_rng(3)
    for _ in range(5):
        x = rng.normal(scale=0.1, size=model.nx)
        w = np.asarray(wrench(x, rng.uniform(0, 2, model.P), rng.uniform(0, 2, model.P))).reshape(model.K, 3)
        force = w[:, :2].sum(0)
        moment = sum(w[i, 2] + geo.cross2(x[3 * i : 3 * i + 2], w[i, :2]) for i in range(model.K))
        assert np.abs(force).max() < 1e-12 and abs(moment) < 1e-12


def test_vertex_side_kinematics_match_finite_differences_and_plane_geometry(model):
    _, kin = _functions(model)
    rng = np.random.default_rng(4)
    x = rng.normal(scale=0.1, size=model.nx)
    d, c, w = (np.asarray(v).ravel() for v in kin(x))
    xdot = np.r_[x[model.nq :], np.zeros(model.nq)]  # positions move with the velocities
    eps = 1e-7
    _, c1, _ = (np.asarray(v).ravel() for v in kin(x + eps * xdot))
    _, c0, _ = (np.asarray(v).ravel() for v in kin(x - eps * xdot))
    np.testing.assert_allclose((c1 - c0) / (2 * eps), w, atol=1e-7)
    for j, (a, vi, b, k) in enumerate(model.combos):  # d: the vertex's distance from the side's line
        A, B = model.sliders[a], model.sliders[b]
        qa, qb = x[A.q], x[B.q]
        point = qa[:2] + geo.rot(qa[2]) @ A.V[vi]
        normal = geo.rot(qb[2]) @ B.n[k]
        assert d[j] == pytest.approx(normal @ (point - (qb[:2] + geo.rot(qb[2]) @ B.V[k])), abs=1e-12)


def test_the_guess_keeps_the_sliders_apart_on_a_separating_line():
    mpcc = build_pushing(load_scenario("convoy"), transcription="euler")
    rows = np.asarray(ca.Function("g", [mpcc.x], [mpcc.g])(mpcc.x0)).ravel()
    apart = np.array([label.startswith("apart") for label in mpcc.meta["row_labels"]])
    assert apart.sum() == (mpcc.meta["knots"] + 1) * 8 and rows[apart].min() >= -1e-12
