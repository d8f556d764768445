"""Collocation with a midpoint control of its own: sticking contact on a rotating slider is
consistent, the replay follows the transcription's interpolation, and the mesh refinement."""

import casadi as ca
import numpy as np
import pytest

from problems import build_pushing, load_scenario
from problems.mpcc import NLP
from solvers import get


def sticking_branch(mpcc, side: int) -> NLP:
    """The branch NLP of 'the pusher sticks to ``side`` throughout': gap = slip = 0 there,
    no force on the other sides (pairs chosen by their labels and side order), every pair
    side written as a row ``[G; H]`` with its bounds choosing the branch."""
    M = len(mpcc.meta["scenario"].vertices)
    on_side = np.arange(mpcc.npairs) % M == side  # every label's pairs come in side order 0..M-1
    k = mpcc.npairs
    ubg = np.r_[mpcc.ubg, np.where(on_side, np.inf, 0.0), np.where(on_side, 0.0, np.inf)]
    return NLP(
        x=mpcc.x,
        f=mpcc.f,
        g=ca.vertcat(mpcc.g, mpcc.G, mpcc.H),  # G = lambda = 0 off the side, H = gap = slip = 0 on it
        lbg=np.r_[mpcc.lbg, np.zeros(2 * k)],
        ubg=ubg,
        lbx=mpcc.lbx,
        ubx=mpcc.ubx,
        x0=mpcc.x0,
        p=mpcc.p,
        p_value=mpcc.p_value,
        name=f"{mpcc.name}/sticking",
        blocks=mpcc.blocks,
        meta=mpcc.meta,
    )


def tied_midpoint_control(mpcc, nlp: NLP) -> NLP:
    """The same NLP with the first-order-hold control of the former transcription,
    ``u_c = (u_n + u_{n+1}) / 2``, added as rows."""
    b = mpcc.blocks
    U = ca.reshape(mpcc.x[b["U"].start : b["U"].start + b["U"].size], b["U"].shape[1], b["U"].shape[0]).T
    UC = ca.reshape(mpcc.x[b["UC"].start : b["UC"].start + b["UC"].size], b["UC"].shape[1], b["UC"].shape[0]).T
    tie = ca.vec(UC - (U[:-1, :] + U[1:, :]) / 2)
    k = tie.numel()
    return NLP(
        x=nlp.x,
        f=nlp.f,
        g=ca.vertcat(nlp.g, tie),
        lbg=np.r_[nlp.lbg, np.zeros(k)],
        ubg=np.r_[nlp.ubg, np.zeros(k)],
        lbx=nlp.lbx,
        ubx=nlp.ubx,
        x0=nlp.x0,
        p=nlp.p,
        p_value=nlp.p_value,
        name=nlp.name + "/tied",
        blocks=nlp.blocks,
        meta=nlp.meta,
    )


@pytest.fixture(scope="module")
def turning_push():
    """The pusher starts on the left side, 3 cm below the centre, and must turn the slider by
    0.05..0.25 rad while sticking there: an off-centre push from rest (friction turns on)."""
    sc = load_scenario("seed").with_(
        pusher_start=(-0.05, -0.03),
        goal=(0.03, 0.0, 0.15),
        goal_tolerance=(0.05, 0.05, 0.1),
        rest_at_goal=False,
        horizon=1.0,
        knots=6,
    )
    return build_pushing(sc, transcription="collocation", friction="seed")


@pytest.mark.slow
def test_sticking_push_on_a_turning_slider_is_feasible_only_with_a_midpoint_control(turning_push):
    mpcc = turning_push
    nlp = sticking_branch(mpcc, side=1)
    ipopt = get("ipopt")
    free = ipopt.solve(nlp, nlp.x0, mpcc.p_value, options={"max_iter": 500})
    assert free.status == "converged", free.raw_status
    assert nlp.constraint_violation(free.x, mpcc.p_value) <= 1e-8
    X = mpcc.unpack(free.x)["X"]
    assert X[-1, 2] >= 0.05 - 1e-8  # the slider really turns, with the pusher stuck to it
    assert np.max(mpcc.unpack(free.x)["lam"]) > 0.1
    tied = tied_midpoint_control(mpcc, nlp)
    old = ipopt.solve(tied, tied.x0, mpcc.p_value, options={"max_iter": 500})
    # first-order hold: one consistency condition per interval that no contact force can meet
    assert old.status != "converged" or tied.constraint_violation(old.x, mpcc.p_value) > 1e-6


def resting_collocation_plan(knots: int = 4):
    """Nothing moves: slider at rest at its goal, pusher waiting at its start (exactly valid)."""
    from problems.pushing.guess import initial_guess
    from problems.pushing.model import SliderModel

    sc = load_scenario("seed").with_(goal=(0.0, 0.0, 0.0), knots=knots)
    mpcc = build_pushing(sc, transcription="collocation", friction="complementarity")
    X = np.zeros((knots + 1, 10))
    X[:, 3:5] = sc.pusher_start
    overrides = {"X": X, "XC": (X[:-1] + X[1:]) / 2, "speed": np.zeros(mpcc.blocks["speed"].shape)}
    return mpcc, initial_guess(mpcc, SliderModel(sc), overrides=overrides)


def test_lagrange_interpolant_is_exact_on_quadratics():
    from study.verdict.replay import lagrange3

    def q(t):
        return np.array([1.0 - 2.0 * t + 3.0 * t**2, 0.5 * t**2])

    t0, t1 = 0.2, 0.5
    f = lagrange3(q(t0), q((t0 + t1) / 2), q(t1), t0, t1)
    for t in np.linspace(t0, t1, 7):
        np.testing.assert_allclose(f(t), q(t), atol=1e-14)


def test_the_replay_of_a_collocation_plan_is_quadratic_through_its_midpoints(monkeypatch):
    import study.verdict.replay
    from study.verdict.validate import validate

    mpcc, x = resting_collocation_plan()
    assert mpcc.meta["force_interpolation"] == "quadratic"
    seen = {}
    real = study.verdict.replay.replay

    def spy(*args, **kwargs):
        seen["interpolation"], seen["midpoints"] = args[5], kwargs.get("midpoints")
        return real(*args, **kwargs)

    monkeypatch.setattr(study.verdict.replay, "replay", spy)
    m = validate(mpcc, x)
    assert m["success"] and m["faithful"], m["failed_checks"]
    assert seen["interpolation"] == "quadratic"
    force_c, point_c = seen["midpoints"]
    assert force_c.shape == point_c.shape == (mpcc.meta["knots"], 2)
    np.testing.assert_allclose(point_c, [[-0.1, 0.0]] * mpcc.meta["knots"], atol=1e-12)  # p_B at XC
    with pytest.raises(ValueError, match="needs the midpoint forces"):
        real(mpcc.meta["scenario"], np.r_[0.0, 1.0], np.zeros((2, 10)), np.zeros((2, 2)), np.zeros((2, 2)), "quadratic")


def test_trajectory_csv_has_knot_and_midpoint_rows_in_time_order():
    from study.campaign.outputs import trajectory_frame
    from study.planning.api import RunRecord

    mpcc, x = resting_collocation_plan(knots=4)
    rec = RunRecord("p", "s", {}, "converged", "", True, True, 0.0, 0, 0.0, 0.0, 0.0, {}, x, mpcc=mpcc)
    df = trajectory_frame(rec)
    assert len(df) == 9 and list(df["point"]) == ["knot", "midpoint"] * 4 + ["knot"]
    assert np.all(np.diff(df["t"]) > 0) and df["t"].iloc[-1] == pytest.approx(1.5)
    assert df["t"].iloc[1] == pytest.approx(1.5 / 8)


def test_refined_mesh_bisects_the_intervals_that_drift():
    from study.planning.refine import Refinement, refined_mesh

    ref = Refinement(tol_pos=1e-3, tol_theta=1e-2, share=0.25)
    mesh = np.full(4, 0.25)
    defects = np.array([[1e-5, 0.0], [4e-4, 0.0], [1e-4, 5e-3], [2e-4, 1e-3]])  # intervals 1 and 2 above a quarter
    out = refined_mesh(mesh, defects, ref)
    np.testing.assert_allclose(out, [0.25, 0.125, 0.125, 0.125, 0.125, 0.25])
    assert out.sum() == pytest.approx(1.0)
    # the worst interval is always bisected, even below the share
    np.testing.assert_allclose(
        refined_mesh(mesh, np.array([[0, 0], [1e-6, 0], [0, 0], [0, 0]]), ref), [0.25, 0.125, 0.125, 0.25, 0.25]
    )
    with pytest.raises(ValueError, match="refinement.tol_pos"):
        Refinement(tol_pos=0.0)


def test_a_plan_interpolated_onto_a_bisected_mesh_keeps_its_knots_and_midpoints():
    from study.planning.refine import interpolate_plan
    from study.verdict.validate import pushing_trajectory

    mpcc, x = default_collocation_point()
    traj = pushing_trajectory(mpcc, x)
    t = traj["t"]
    times = np.sort(np.r_[t, traj["tc"][2]])  # interval 2 bisected: its midpoint becomes a knot
    new = interpolate_plan(traj, times)
    np.testing.assert_allclose(new["X"][:3], traj["X"][:3], atol=1e-12)
    np.testing.assert_allclose(new["X"][3], traj["XC"][2], atol=1e-12)
    np.testing.assert_allclose(new["X"][4:], traj["X"][3:], atol=1e-12)
    np.testing.assert_allclose(new["U"][3], traj["UC"][2], atol=1e-12)
    np.testing.assert_allclose(new["lam"][3], traj["lam_c"][2], atol=1e-12)
    np.testing.assert_allclose(new["XC"][5:], traj["XC"][4:], atol=1e-12)  # unsplit intervals keep theirs


def default_collocation_point():
    mpcc = build_pushing(load_scenario("seed"), transcription="collocation", friction="seed")
    rng = np.random.default_rng(0)
    return mpcc, mpcc.x0 + 1e-3 * rng.standard_normal(mpcc.nx)


def test_a_non_uniform_mesh_changes_only_the_interval_lengths():
    sc = load_scenario("seed")
    uniform = build_pushing(sc, transcription="collocation", friction="seed")
    same = build_pushing(sc, transcription="collocation", friction="seed", mesh=np.full(sc.knots, sc.dt))
    x = default_collocation_point()[1]
    g0 = ca.Function("g", [uniform.x], [uniform.g])(x).full()
    g1 = ca.Function("g", [same.x], [same.g])(x).full()
    np.testing.assert_allclose(g0, g1, atol=1e-14)
    with pytest.raises(ValueError, match="mesh: the intervals sum to"):
        build_pushing(sc, transcription="collocation", mesh=np.full(sc.knots, 0.1))
    with pytest.raises(ValueError, match="for transcription='collocation' only"):
        build_pushing(sc, transcription="euler", mesh=np.full(sc.knots, sc.dt))
