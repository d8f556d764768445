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


def test_mpcc_rejects_mismatched_pairs():
    x = ca.SX.sym("x", 2)
    with pytest.raises(ValueError, match="equal length"):
        MPCC(x=x, f=x[0], G=x, H=x[0])


@pytest.mark.parametrize("friction", ["seed", "complementarity"])
def test_seed_task_euler_succeeds(friction):
    rec = solve("seed", solver="ipopt", schedule="scholtes", transcription="euler", friction=friction)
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
