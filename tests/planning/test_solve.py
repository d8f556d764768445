"""End to end: the generic MPCC contract, and the seed task solved (Ipopt; our SQP where Ipopt fails) and validated."""

import casadi as ca
import numpy as np
import pytest

from problems import MPCC
from study import solve


def test_user_mpcc_in_a_few_lines():
    x = ca.SX.sym("x", 2)
    mpcc = MPCC(
        x=x,
        f=(x[0] - 1) ** 2 + x[1] ** 2,
        lbx=[-np.inf, 0],
        ubx=[np.inf, np.inf],
        x0=[0, 0],
        G=x[1],
        H=x[1] - x[0],
        name="jr1",
    )
    rec = solve(mpcc, solver="ipopt", schedule="scholtes")
    assert rec.success
    assert rec.objective == pytest.approx(0.5, abs=1e-6)
    assert np.allclose(rec.x, [0.5, 0.5], atol=1e-5)
    assert rec.stages and all(s["sigma"] >= 0 for s in rec.stages)


def test_solve_from_a_given_start_point():
    # the given x0 is the one used: the problem's own start reproduces the run exactly, another
    # start changes the path; a start of the wrong length is refused, naming the field
    from problems.macmpec import PROBLEMS

    jr1 = PROBLEMS["jr1"]
    ref = solve(jr1(), solver="ipopt", schedule="scholtes")
    same = solve(jr1(), solver="ipopt", schedule="scholtes", x0=jr1().x0)
    assert same.objective == ref.objective and np.array_equal(same.x, ref.x)
    moved = solve(jr1(), solver="ipopt", schedule="scholtes", x0=[3.0, 3.0])
    assert moved.iterations != ref.iterations  # the start point was used
    with pytest.raises(ValueError, match="x0: 3 values, but the MPCC has 2 variables"):
        solve(jr1(), solver="ipopt", x0=[0.0, 0.0, 0.0])


def test_mpcc_rejects_mismatched_pairs():
    x = ca.SX.sym("x", 2)
    with pytest.raises(ValueError, match="equal length"):
        MPCC(x=x, f=x[0], G=x, H=x[0])


@pytest.mark.parametrize(
    "transcription, friction, solver",
    [
        ("euler", "seed", "ipopt"),
        ("euler", "complementarity", "ipopt"),
        ("collocation", "seed", "ipopt"),
        ("collocation", "complementarity", "ipopt"),
    ],
)
@pytest.mark.slow
def test_seed_task_succeeds(transcription, friction, solver):
    rec = solve("seed", solver=solver, schedule="scholtes", transcription=transcription, friction=friction)
    m = rec.metrics
    assert rec.success, m["failed_checks"]
    assert m["constraint_violation"] <= 1e-6 and m["complementarity"] <= 1e-6
    assert m["penetration"] <= 1e-6 and m["goal_excess"] <= 1e-6
    assert m["max_normal_force"] > 0.1  # it really pushes
    # the slider ends inside the goal box
    X = rec.mpcc.unpack(rec.x)["X"]
    assert np.all(np.abs(X[-1, :3] - [0.1, 0.1, 0.0]) <= [1e-3 + 1e-6, 1e-3 + 1e-6, 1e-2 + 1e-6])
    if transcription == "collocation":  # the Euler start and the refinement give a faithful plan
        assert rec.metrics["start"] == "euler"
        assert rec.faithful, (rec.metrics["drift_pos"], rec.metrics["drift_theta"])
        assert rec.metrics["drift_pos"] <= 1e-3 and rec.metrics["drift_theta"] <= np.radians(0.5)
        assert rec.metrics["knots_final"] == rec.mpcc.meta["knots"] >= 10
        assert np.sum(rec.mpcc.meta["mesh"]) == pytest.approx(1.5)


@pytest.mark.slow
def test_euler_drift_shrinks_as_the_mesh_grows():
    # first order: the replay drift falls with N (about halving per doubling; each N's plan is
    # its own local solution, so at least 1.5x), and at the scenario's own N = 10 it is outside
    # the fidelity limit (which is why collocation is refined instead)
    drift, faithful = {}, {}
    for n in (10, 20, 40):
        rec = solve("seed", solver="ipopt", transcription="euler", friction="seed", knots=n)
        assert rec.success, rec.metrics["failed_checks"]
        drift[n], faithful[n] = rec.metrics["drift_pos"], rec.faithful
    assert drift[10] > 1.5 * drift[20] > 1.5**2 * drift[40]
    assert drift[10] > 1e-3 and not faithful[10] and faithful[40]


def test_huber_speed_is_exact_above_delta_and_c1():
    from problems.pushing.transcription import smoothed_speed

    delta = 1e-3
    v = np.array([0.0, 0.5e-3, 1e-3, 2e-3, 0.3])
    s = smoothed_speed(v**2, delta, "huber")
    assert np.allclose(s[2:], v[2:], rtol=0, atol=1e-15)  # |v| itself from delta up
    assert s[0] == pytest.approx(delta / 2)  # > 0 at rest: the link rows v = d s keep full rank
    assert np.all(s >= v)  # so |d| = |v|/s <= 1 is consistent
    eps = 1e-9  # value and slope continuous at |v| = delta
    lo, hi = smoothed_speed((delta - eps) ** 2, delta, "huber"), smoothed_speed((delta + eps) ** 2, delta, "huber")
    assert (hi - lo) / (2 * eps) == pytest.approx(1.0, rel=1e-5)
    # the same function on CasADi symbols
    q = ca.SX.sym("q")
    f = ca.Function("s", [q], [smoothed_speed(q, delta, "huber")])
    assert np.allclose([float(f(x**2)) for x in v], s)
    # sqrt smoothing is never exact: 0.986 of Coulomb's direction at 6 mm/s
    assert 6e-3 / smoothed_speed(6e-3**2, delta, "sqrt") == pytest.approx(0.9864, abs=1e-4)


def test_seed_friction_rows_have_full_rank_while_sliding():
    # v_i = d_i s_i with s_i = |v_i|_delta >= |v_i| already gives |d_i| <= 1, so the seed's row
    # |d_i|^2 <= 1 is not written: with huber smoothing it would be active whenever |v_i| >= delta,
    # and its gradient is then a combination of the other two rows' (LICQ and MFCQ fail, the
    # multipliers have an unbounded ray: our SQP's reached 7e7 on the seed task)
    from problems import build_pushing, load_scenario
    from problems.pushing.model import SliderModel
    from problems.pushing.transcription import SPEED_SMOOTHING

    sc = load_scenario("seed")
    mp = build_pushing(sc, transcription="collocation", smoothing="huber")
    n, j = 5, 10  # knot 5 is friction point 10 (knots and midpoints alternate)
    x = mp.x0.copy()
    X, D, S = mp.blocks["X"].start + 10 * n, mp.blocks["fdir"].start, mp.blocks["speed"].start
    x[X : X + 10] = [0.03, 0.02, 0.3, -0.1, 0.0, 0.2, 0.1, 0.5, 0.0, 0.0]  # sliding and spinning
    model = SliderModel(sc)
    for i, v in enumerate(model.support_velocities(ca.DM(x[X : X + 10]))):
        v = np.asarray(v, float).ravel()
        s = np.linalg.norm(v)  # > delta: huber is |v| itself
        assert s > 10 * SPEED_SMOOTHING
        x[D + 8 * j + 2 * i : D + 8 * j + 2 * i + 2], x[S + 4 * j + i] = v / s, s
    rows = np.flatnonzero(np.array(mp.meta["row_labels"]) == f"friction[{j}]")
    g = ca.Function("g", [mp.x], [mp.g])(x).full().ravel()
    assert rows.size == 12 and np.max(np.abs(g[rows])) < 1e-12  # 2 + 1 rows per support point, all satisfied
    J = ca.Function("J", [mp.x], [ca.jacobian(mp.g, mp.x)])(x).full()[rows]
    assert np.linalg.matrix_rank(J) == 12  # LICQ holds on these rows
    disk = np.zeros((4, mp.nx))  # the gradients of |d_i|^2 <= 1, active here (|d_i| = 1)
    for i in range(4):
        k = D + 8 * j + 2 * i
        disk[i, k : k + 2] = 2 * x[k : k + 2]
    assert np.linalg.matrix_rank(np.vstack([J, disk])) == 12  # they would add no rank: dependent


def test_collocation_falls_back_from_the_euler_plan_to_the_elastic_one_then_the_guess():
    """A backend that solves Euler NLPs (Ipopt) and fails every collocation NLP: collocation
    tries its start from the scholtes Euler plan (one stage: no recovery), then from the
    elastic-mode Euler plan (one stage), then the default guess under the full schedule."""
    import solvers
    from solvers.base import BackendInfo, failed

    ipopt = solvers.get("ipopt")

    def euler_only(nlp, x0, p, **kw):
        if "/collocation/" in nlp.name:
            return failed("collocation refused", np.full_like(np.asarray(x0, float), np.nan))
        return ipopt.solve(nlp, x0, p, **kw)

    solvers.REGISTRY["euler-only"] = BackendInfo("euler-only", euler_only, "test", True)
    try:
        rec = solve("seed", solver="euler-only", transcription="collocation", friction="seed", time_limit=60)
    finally:
        del solvers.REGISTRY["euler-only"]
    # in time order: an Euler plan (round -1, ending in its accepted polish), its collocation
    # try (round 0: one stage at sigma0 = 1e-4, no recovery), the elastic Euler plan, its try,
    # then the guess under the full schedule (sigma0 = 1e-2 and three recoveries)
    seq = [(s["round"], s["kind"], s["sigma"], s["accepted"]) for s in rec.stages]
    first_try = seq.index((0, "relax", 1e-4, False))
    assert {r for r, *_ in seq[:first_try]} == {-1} and seq[first_try - 1][1:] == ("polish", 0.0, True)
    second_try = seq.index((0, "relax", 1e-4, False), first_try + 1)
    assert {r for r, *_ in seq[first_try + 1 : second_try]} == {-1}
    assert seq[second_try - 1][1:] == ("polish", 0.0, True)
    assert seq[second_try + 1 :] == [(0, "relax", 1e-2, False)] + [
        (0, "recovery", pytest.approx(v), False) for v in (1e-1, 1.0, 10.0)
    ]
    assert rec.config["euler_start"]["elastic_schedule"]["scheme"] == "elastic-inf"
    assert not rec.success and rec.metrics["start"] == "guess"
