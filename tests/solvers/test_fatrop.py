"""FATROP reads the seed task in the stage layout and returns a plan the validator accepts;
what it cannot read is an error that says why."""

from __future__ import annotations

import numpy as np
import pytest

import solvers
from problems import build_pushing, load_scenario
from problems.relaxation import relax
from study import solve

pytestmark = pytest.mark.skipif("fatrop" not in solvers.available(), reason="no fatrop plugin in this CasADi")


def test_fatrop_plans_the_seed_task_under_its_default_schedule():
    rec = solve("seed", solver="fatrop", time_limit=120)
    assert rec.config["schedule"]["scheme"] == "penalty"
    assert rec.success, rec.summary()
    assert rec.mpcc.meta["layout"] == "stages"
    # the report reads a stored FATROP point in the layout it was solved in
    from study.report.figures import _mpcc_of

    sc = load_scenario("seed")
    stored = {
        "config": {"solver": "fatrop", "transcription": "euler", "friction": "seed", "scenario_data": sc.to_dict()}
    }
    X = _mpcc_of(stored).unpack(rec.x)["X"]
    np.testing.assert_allclose(X[0], np.r_[sc.start, sc.pusher_start, np.zeros(5)], atol=1e-9)
    np.testing.assert_allclose(X[-1, :3], sc.goal, atol=np.max(sc.goal_tolerance) + 1e-6)


def test_fatrop_refuses_a_variable_shared_by_all_stages():
    nlp = relax(build_pushing(load_scenario("seed"), substitute_next_state=True, layout="stages"), "elastic-inf")
    res = solvers.get("fatrop").solve(nlp, nlp.x0, np.r_[nlp.p_value[:-1], 1e-2])
    assert res.status == "error"
    assert "outside the stages" in res.message


def test_fatrop_multipliers_map_back_to_the_nlp_rows(independent_kkt):
    # a stage-ordered NLP with every row kind (dynamics, path, fixed start): FATROP's
    # multipliers, put back in the NLP's row order, satisfy stationarity computed independently
    import casadi as ca

    from problems.mpcc import NLP
    from problems.stages import variable_order

    N, h = 6, 0.2
    x = ca.SX.sym("x", 3 * (N + 1))  # per stage: position, velocity, then the control
    order, stages = variable_order(np.repeat(np.arange(N + 1), 3), np.tile([True, True, False], N + 1))
    p, v, u = x[0::3], x[1::3], x[2::3]
    g = [ca.vertcat(p[k + 1] - p[k] - h * v[k], v[k + 1] - v[k] - h * u[k]) for k in range(N)]
    f = ca.sumsqr(u) + 10 * ((p[N] - 1) ** 2 + v[N] ** 2)
    lbx = np.full(x.numel(), -np.inf)
    ubx = np.full(x.numel(), np.inf)
    lbx[2::3], ubx[2::3] = -2.0, 2.0
    lbx[:2] = ubx[:2] = 0.0  # x_0 fixed by its bounds
    rows = ca.vertcat(*g, u[0:N] ** 2)  # the dynamics, then one path row per stage
    nlp = NLP(
        x=x, f=f, g=rows, lbg=np.r_[np.zeros(2 * N), np.full(N, -np.inf)], ubg=np.r_[np.zeros(2 * N), np.full(N, 3.0)],
        lbx=lbx, ubx=ubx, meta={"layout": "stages", "stages": stages},
    )  # fmt: skip
    assert np.array_equal(order, np.arange(x.numel()))
    res = solvers.get("fatrop").solve(nlp, nlp.x0, nlp.p_value)
    assert res.status == "converged", res.message
    ipopt = solvers.get("ipopt").solve(nlp, nlp.x0, nlp.p_value)
    np.testing.assert_allclose(res.x, ipopt.x, atol=1e-6)  # a convex problem: one optimum
    assert independent_kkt(nlp, res.x, res.lam_g, res.lam_x) <= 1e-6
