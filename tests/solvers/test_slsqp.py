"""SLSQP adapter: bound/row translation and known small NLPs."""

import casadi as ca
import numpy as np
import pytest

from problems import MPCC, NLP
from solvers import get
from solvers.slsqp import constraint_rows
from study import solve


def test_row_translation():
    lbg = np.array([0.0, -np.inf, 1.0, -2.0, -np.inf])
    ubg = np.array([0.0, 3.0, np.inf, 2.0, np.inf])
    eq, rows, sign, bound = constraint_rows(lbg, ubg)
    assert eq.tolist() == [0]
    # lower sides: rows 2, 3; upper sides: rows 1, 3; the free row 4 is dropped
    assert rows.tolist() == [2, 3, 1, 3] and sign.tolist() == [1, 1, -1, -1]
    assert bound.tolist() == [1.0, -2.0, 3.0, 2.0]


@pytest.mark.parametrize("mode", ["exact", "finite-difference"])
def test_hs71(mode, hs71):
    nlp = hs71
    res = get("slsqp").solve(nlp, nlp.x0, nlp.p_value, options={"derivatives": mode})
    assert res.status == "converged"
    assert res.objective == pytest.approx(17.0140173, rel=1e-6)
    assert np.allclose(res.x, [1.0, 4.7429994, 3.8211503, 1.3794082], atol=1e-4)


def test_equality_constrained_analytic():
    # min x^2 + 2 y^2 s.t. x + y = 1  ->  x = 2/3, y = 1/3
    x = ca.SX.sym("x", 2)
    nlp = NLP(x=x, f=x[0] ** 2 + 2 * x[1] ** 2, g=x[0] + x[1], lbg=1, ubg=1)
    res = get("slsqp").solve(nlp, nlp.x0, nlp.p_value)
    assert np.allclose(res.x, [2 / 3, 1 / 3], atol=1e-8)


def test_size_cap_is_skipped_not_crashed():
    x = ca.SX.sym("x", 5)
    nlp = NLP(x=x, f=ca.sumsqr(x))
    res = get("slsqp").solve(nlp, nlp.x0, nlp.p_value, options={"max_variables": 3})
    assert res.status == "skipped" and "size cap" in res.raw_status


def test_macmpec_kth3_under_scholtes():
    z = ca.SX.sym("z", 2)
    mpcc = MPCC(x=z, f=0.5 * (z[0] - 1) ** 2 + (z[1] - 1) ** 2, G=z[0], H=z[1], lbx=0, x0=[0.5, 0.5], name="kth3")
    rec = solve(mpcc, solver="slsqp", schedule="scholtes")
    assert rec.success and rec.objective == pytest.approx(0.5, abs=1e-6)


def test_bound_constrained_quadratic_is_clipped_target():
    # min sum (x_i - c_i)^2 on [0, 1]^3  ->  x = clip(c, 0, 1)
    c = np.array([-0.5, 0.3, 2.0])
    x = ca.SX.sym("x", 3)
    nlp = NLP(x=x, f=ca.sumsqr(x - c), lbx=0, ubx=1, x0=[0.5, 0.5, 0.5])
    res = get("slsqp").solve(nlp, nlp.x0, nlp.p_value)
    assert res.status == "converged"
    np.testing.assert_allclose(res.x, np.clip(c, 0, 1), atol=1e-8)


def test_finite_difference_mode_agrees_with_exact_mode(hs71):
    nlp = hs71
    a = get("slsqp").solve(nlp, nlp.x0, nlp.p_value, options={"derivatives": "exact"})
    b = get("slsqp").solve(nlp, nlp.x0, nlp.p_value, options={"derivatives": "finite-difference"})
    np.testing.assert_allclose(a.x, b.x, atol=1e-5)
    assert b.evaluations["f"] > a.evaluations["f"]  # scipy's differences cost objective evaluations


@pytest.mark.parametrize("name", ["kth1", "kth2", "jr1", "jr2", "scale1", "gauvin", "bard1", "nash1", "ralph2"])
def test_macmpec_subset_under_scholtes(name):
    from problems.macmpec import PROBLEMS, classify

    mpcc = PROBLEMS[name]()
    rec = solve(mpcc, solver="slsqp", schedule="scholtes")
    assert classify(mpcc, rec.x, rec.objective, rec.success) == "solved", (rec.objective, rec.metrics)


@pytest.mark.slow
def test_seed_scenario_result_is_what_the_validator_says():
    """A short SLSQP run on the seed task: whatever SLSQP reports, success is the validator's verdict."""
    from study.verdict.validate import validate

    rec = solve("seed", solver="slsqp", schedule={"scheme": "scholtes", "max_stages": 2}, options={"max_iter": 25})
    assert rec.stages and all(s["status"] in ("converged", "max_iter", "error", "infeasible") for s in rec.stages)
    again = validate(rec.mpcc, rec.x, with_fidelity=False)
    assert rec.success == again["success"]
    assert not rec.success  # 25 iterations cannot schedule the contacts; the record must not pretend
    assert rec.stages[0]["raw_status"]  # SLSQP's own exit mode is kept


def test_cpu_time_limit_ends_as_timeout():
    from problems import build_pushing, load_scenario
    from problems.relaxation import relax

    mpcc = build_pushing(load_scenario("seed"))
    nlp = relax(mpcc, "scholtes")
    res = get("slsqp").solve(nlp, nlp.x0, np.r_[mpcc.p_value, 1e-2], options={"max_cpu_time": 0.2})
    assert res.status == "timeout" and res.iterations >= 1 and np.all(np.isfinite(res.x))
