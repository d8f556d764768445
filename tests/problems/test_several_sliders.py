"""Several sliders: the [[sliders]] schema and its refusals, and the contact model between
sliders against closed-form mechanics (Newton's third law, the moment balance, kinematics by
finite differences, separating axes)."""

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


def _wrench_function(model):
    x, line = ca.SX.sym("x", model.nx), ca.SX.sym("line", 2)
    alpha, beta = ca.SX.sym("alpha", 4), ca.SX.sym("beta", 4)
    fp, fn = ca.SX.sym("fp"), ca.SX.sym("fn")
    wr = model.contact_wrenches(x, [(line, alpha, beta, fp, fn)])
    ya, yb, n, t, w = model.pair_contact(x, 0, line, alpha, beta)
    args = [x, line, alpha, beta, fp, fn]
    wrench = ca.Function("w", args, [ca.vertcat(*(ca.vertcat(f, tq) for f, tq in wr))])
    return wrench, ca.Function("k", [x, line, alpha, beta], [ya, yb, w])


def test_contact_forces_between_sliders_balance_force_and_moment(model):
    # equal and opposite: the total force vanishes, and the total moment about the origin is
    # (y_b - y_a) x F, which vanishes where the two contact points coincide
    wrench, kin = _wrench_function(model)
    rng = np.random.default_rng(3)
    for _ in range(5):
        x = rng.normal(scale=0.1, size=model.nx)
        line = rng.normal(size=2)
        alpha, beta = np.eye(4)[rng.integers(4)], np.eye(4)[rng.integers(4)]
        ya, _, _ = (np.asarray(v).ravel() for v in kin(x, line, alpha, beta))
        qb = x[model.sliders[1].q]  # b moved so that its chosen vertex sits on a's chosen vertex
        x[3:5] = ya - geo.rot(qb[2]) @ model.sliders[1].V[int(np.argmax(beta))]
        fp, fn = rng.uniform(0, 2, 2)
        w = np.asarray(wrench(x, line, alpha, beta, fp, fn)).reshape(model.K, 3)
        moment = sum(w[i, 2] + geo.cross2(x[3 * i : 3 * i + 2], w[i, :2]) for i in range(model.K))
        assert np.abs(w[:, :2].sum(0)).max() < 1e-12 and abs(moment) < 1e-12
        n = np.array([np.cos(line[0]), np.sin(line[0])])
        assert w[1, :2] @ n == pytest.approx(fp + fn)  # the normal force pushes b along n
        assert w[1, :2] @ np.array([-n[1], n[0]]) == pytest.approx(0.3 * (fp - fn))  # mu_s = 0.3


def test_the_sliding_velocity_is_the_contact_points_relative_velocity(model):
    # w = t.(d/dt y_b - d/dt y_a) with the weights held: finite differences along the motion
    _, kin = _wrench_function(model)
    rng = np.random.default_rng(4)
    x = rng.normal(scale=0.1, size=model.nx)
    line, alpha, beta = rng.normal(size=2), rng.dirichlet(np.ones(4)), rng.dirichlet(np.ones(4))
    xdot = np.r_[x[model.nq :], np.zeros(model.nq)]
    eps = 1e-7
    plus = [np.asarray(v).ravel() for v in kin(x + eps * xdot, line, alpha, beta)]
    minus = [np.asarray(v).ravel() for v in kin(x - eps * xdot, line, alpha, beta)]
    t = np.array([-np.sin(line[0]), np.cos(line[0])])
    rel = ((plus[1] - minus[1]) - (plus[0] - minus[0])) / (2 * eps)
    assert float(np.asarray(kin(x, line, alpha, beta)[2]).item()) == pytest.approx(t @ rel, abs=1e-7)


def test_no_separating_line_exists_for_overlapping_sliders(model):
    x, line = ca.SX.sym("x", model.nx), ca.SX.sym("line", 2)
    rows = ca.Function("s", [x, line], [ca.vertcat(*model.separation(x, 0, line))])
    state = np.zeros(model.nx)
    for b_at, apart in (([0.09, 0.03], False), ([0.11, 0.03], True)):
        state[3:5] = b_at
        best = -np.inf
        for phi in np.linspace(-np.pi, np.pi, 721):
            g = np.asarray(rows(state, [phi, 0.0])).ravel()  # c - n.P_a, n.P_b - c at c = 0
            best = max(best, (g[:4].min() + g[4:].min()) / 2)  # the best offset's smaller margin
        assert (best >= -1e-9) == apart


def test_the_guess_keeps_the_sliders_apart_on_a_separating_line():
    mpcc = build_pushing(load_scenario("convoy"), transcription="euler")
    rows = np.asarray(ca.Function("g", [mpcc.x], [mpcc.g])(mpcc.x0)).ravel()
    apart = np.array([label.startswith("apart") for label in mpcc.meta["row_labels"]])
    sep = np.array([label.startswith(("apart", "slider_contact")) for label in mpcc.meta["row_labels"]])
    assert apart.sum() == mpcc.meta["knots"] * 8 and rows[apart].min() >= -1e-12 and sep.sum() > apart.sum()
