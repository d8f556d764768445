"""End to end: the generic MPCC contract, and the seed task solved by Ipopt and validated."""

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
    "transcription, friction",
    [("euler", "seed"), ("euler", "complementarity"), ("collocation", "seed"), ("collocation", "complementarity")],
)
def test_seed_task_succeeds(transcription, friction):
    rec = solve("seed", solver="ipopt", schedule="scholtes", transcription=transcription, friction=friction)
    m = rec.metrics
    assert rec.success, m["failed_checks"]
    assert m["constraint_violation"] <= 1e-6 and m["complementarity"] <= 1e-6
    assert m["penetration"] <= 1e-6 and m["goal_excess"] <= 1e-6
    assert m["max_normal_force"] > 0.1  # it really pushes
    # the slider ends inside the goal box
    X = rec.mpcc.unpack(rec.x)["X"]
    assert np.all(np.abs(X[-1, :3] - [0.1, 0.1, 0.0]) <= [1e-3 + 1e-6, 1e-3 + 1e-6, 1e-2 + 1e-6])


def test_seed_task_at_40_knots_is_faithful():
    rec = solve("seed", solver="ipopt", transcription="euler", friction="seed", knots=40)
    assert rec.success, rec.metrics["failed_checks"]
    assert rec.faithful, (rec.metrics["drift_pos"], rec.metrics["drift_theta"])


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
