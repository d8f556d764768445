"""The SQP iteration (solvers/sqp/method.py): known NLPs and their KKT points, one-step QPs,
elastic recovery, the penalty, line search and second-order correction, option checks."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from problems import NLP
from solvers import get


def test_rosenbrock(rosenbrock):
    nlp = rosenbrock
    res = get("sqp").solve(nlp, nlp.x0, nlp.p_value)
    assert res.status == "converged"
    np.testing.assert_allclose(res.x, [1.0, 1.0], atol=1e-6)


@pytest.mark.parametrize("qp", ["osqp", "clarabel"])
def test_hs71_and_its_kkt_point(qp, hs71, independent_kkt):
    nlp = hs71
    opts = {"qp": {"solver": qp}}
    res = get("sqp").solve(nlp, nlp.x0, nlp.p_value, options=opts)
    assert res.status == "converged", res.raw_status
    assert res.objective == pytest.approx(17.0140173, rel=1e-7)
    np.testing.assert_allclose(res.x, [1.0, 4.7429994, 3.8211503, 1.3794082], atol=1e-5)
    assert independent_kkt(nlp, res.x, res.lam_g, res.lam_x) <= 1e-5
    # multipliers have the right signs: the product row is active at its lower bound, x1 at its lower bound
    assert res.lam_g[0] < 0 and res.lam_x[0] < 0


def test_equality_constrained_qp_in_one_step():
    # min 1/2 x'Qx + c'x s.t. Ax = b: the first SQP step is the exact solution (no proximal term)
    x = ca.SX.sym("x", 3)
    Q = np.array([[4.0, 1.0, 0.0], [1.0, 3.0, 0.5], [0.0, 0.5, 2.0]])
    c = np.array([1.0, -2.0, 0.5])
    A = np.array([[1.0, 1.0, 1.0], [1.0, -1.0, 2.0]])
    b = np.array([1.0, 0.5])
    nlp = NLP(x=x, f=0.5 * ca.bilin(Q, x) + ca.dot(c, x), g=ca.mtimes(A, x), lbg=b, ubg=b, x0=[5.0, -3.0, 2.0])
    res = get("sqp").solve(nlp, nlp.x0, nlp.p_value, options={"prox_init": 0.0, "prox_min": 0.0})
    K = np.block([[Q, A.T], [A, np.zeros((2, 2))]])
    sol = np.linalg.solve(K, np.r_[-c, b])
    assert res.status == "converged" and res.iterations == 1
    np.testing.assert_allclose(res.x, sol[:3], atol=1e-8)
    np.testing.assert_allclose(res.lam_g, sol[3:], atol=1e-6)


def test_infeasible_linearisation_recovers_through_the_elastic_qp():
    # at (0, 0) the rows x2 - x1^2 = 0 and x2 + x1^2 - 2 = 0 linearise to d2 = 0 and d2 = 2
    x = ca.SX.sym("x", 2)
    nlp = NLP(
        x=x,
        f=(x[0] - 2) ** 2 + x[1] ** 2,
        g=ca.vertcat(x[1] - x[0] ** 2, x[1] + x[0] ** 2 - 2),
        lbg=0,
        ubg=0,
        x0=[0.0, 0.0],
    )
    res = get("sqp").solve(nlp, nlp.x0, nlp.p_value)
    assert res.trace[0]["elastic"] and res.trace[0]["qp_first"] == "primal_infeasible"
    assert res.status == "converged"
    np.testing.assert_allclose(res.x, [1.0, 1.0], atol=1e-7)


def test_trace_and_time_breakdown_are_complete(hs71):
    nlp = hs71
    res = get("sqp").solve(nlp, nlp.x0, nlp.p_value)
    keys = {"merit", "alpha", "penalty", "inf_pr", "inf_du", "qp_status", "qp_iter", "t_eval", "t_qp_solve"}
    assert all(keys <= set(t) for t in res.trace[:-1])
    parts = ("eval", "convexify", "qp_setup", "qp_solve", "overhead", "build")
    assert sum(res.timings[k] for k in parts) == pytest.approx(res.timings["total"], rel=1e-6)


@pytest.mark.parametrize(
    "opts",
    [
        {"hessian_multiplier_cap": 0.05},
        {"mirror_scale": 1.0},
        {"augment_equalities": False},
        {"qp": {"projection": False}},
    ],
)
def test_hessian_model_variants_reach_the_same_kkt_point_of_hs71(opts, hs71, independent_kkt):
    # the model B only shapes the steps: with the multipliers in B capped below HS71's own
    # (|lam| = 0.55, 0.16), with the full mirror, without the row augmentation or without the
    # step projection, the run ends at the same KKT point (the acceptable-level stop is off:
    # the full tolerances must be met)
    nlp = hs71
    res = get("sqp").solve(nlp, nlp.x0, nlp.p_value, options=opts | {"acceptable_iter": 0})
    assert res.status == "converged", res.raw_status
    np.testing.assert_allclose(res.x, [1.0, 4.7429994, 3.8211503, 1.3794082], atol=1e-5)
    assert independent_kkt(nlp, res.x, res.lam_g, res.lam_x) <= 1e-5


def test_row_augmentation_solves_an_indefinite_equality_qp_in_one_step():
    # min x0^2 + 4 x0 x1 + x1^2 s.t. x1 = 1: H is indefinite, its reduced Hessian is 2 > 0;
    # solution x = (-2, 1), multiplier from 4 x0 + 2 x1 + lam = 0: lam = 6
    x = ca.SX.sym("x", 2)
    nlp = NLP(x=x, f=x[0] ** 2 + 4 * x[0] * x[1] + x[1] ** 2, g=x[1], lbg=1, ubg=1, x0=[3.0, -2.0])
    opts = {"prox_init": 0.0, "prox_min": 0.0}
    res = get("sqp").solve(nlp, nlp.x0, nlp.p_value, options=opts | {"augment_equalities": True})
    assert res.status == "converged" and res.iterations == 1
    np.testing.assert_allclose(res.x, [-2.0, 1.0], atol=1e-8)
    np.testing.assert_allclose(res.lam_g, [6.0], atol=1e-6)
    # the plain mirror has curvature 4 instead of 2 along x0: more than one step
    mirrored = get("sqp").solve(nlp, nlp.x0, nlp.p_value, options=opts | {"augment_equalities": False})
    assert mirrored.status == "converged" and mirrored.iterations > 1


def test_least_norm_projection_puts_violated_and_equality_rows_on_their_bounds():
    import scipy.sparse as sp

    from solvers.sqp.method import _project_linearised

    rng = np.random.default_rng(11)
    n = 8
    Jd = rng.normal(size=(5, n))
    J = sp.csc_matrix(Jd)
    x = ca.SX.sym("x", n)
    lbg, ubg = [1, -1, 0, 0, -np.inf], [1, -1, np.inf, np.inf, 2]  # 2 equalities, 2 lower, 1 upper
    nlp = NLP(x=x, f=ca.sumsqr(x), g=ca.mtimes(ca.DM(Jd), x), lbg=lbg, ubg=ubg)
    g = np.zeros(5)
    d = np.linalg.lstsq(Jd, [0.5, -1.2, -0.3, 2.0, 3.0], rcond=None)[0]  # rows 0, 1, 2, 4 off their bounds
    out = _project_linearised(nlp, g, J, d)
    np.testing.assert_allclose((g + J @ out)[[0, 1, 2, 4]], [1, -1, 0, 2], atol=1e-10)
    # least norm: the correction lies in the span of the corrected rows
    delta = out - d
    S = Jd[[0, 1, 2, 4]]
    np.testing.assert_allclose(S.T @ np.linalg.lstsq(S.T, delta, rcond=None)[0], delta, atol=1e-10)
    # a step that keeps every linearised row is returned unchanged
    np.testing.assert_allclose(_project_linearised(nlp, g, J, out), out, atol=1e-10)


@pytest.mark.parametrize("name", ["kth1", "kth2", "kth3", "jr1", "scale1", "scholtes3", "bard1", "desilva"])
def test_macmpec_subset_under_scholtes(name):
    from problems.macmpec import PROBLEMS, classify
    from study import solve

    mpcc = PROBLEMS[name]()
    rec = solve(mpcc, solver="sqp", schedule={"scheme": "scholtes", "sigma0": 1.0})
    assert classify(mpcc, rec.x, rec.objective, rec.success) == "solved", (rec.objective, rec.metrics)


@pytest.mark.slow
def test_seed_scenario_result_is_what_the_validator_says():
    from study import solve
    from study.verdict.validate import validate

    rec = solve("seed", solver="sqp", schedule={"scheme": "scholtes", "max_stages": 2}, options={"max_iter": 40})
    assert rec.stages
    again = validate(rec.mpcc, rec.x, with_fidelity=False)
    assert rec.success == again["success"]
    assert all(s["raw_status"] for s in rec.stages)


def test_acceptable_level_stops_a_run_whose_tolerances_cannot_be_met(hs71):
    nlp = hs71
    strict = {"tol_du": 0.0, "max_iter": 200}  # stationarity exactly zero: never met in floating point
    res = get("sqp").solve(nlp, nlp.x0, nlp.p_value, options=strict)
    assert res.status == "converged" and res.raw_status.startswith("acceptable level")
    np.testing.assert_allclose(res.objective, 17.0140173, rtol=1e-6)
    res_off = get("sqp").solve(nlp, nlp.x0, nlp.p_value, options=strict | {"acceptable_iter": 0})
    assert res_off.status != "converged"  # without it the run ends at a limit or a failed line search


def test_penalty_descends_the_merit_on_hs71(hs71):
    """N&W (18.36): with nu >= (grad'd + d'Bd/2) / ((1 - 0.1) |c|_1) every QP step descends the
    l1 merit (D < 0)."""
    nlp = hs71
    res = get("sqp").solve(nlp, nlp.x0, nlp.p_value)
    assert res.status == "converged", res.raw_status
    steps = [t for t in res.trace[:-1] if not t["elastic"] and t["viol1"] > 0]
    assert steps and all(t["dir_deriv"] < 0 for t in steps)


def test_bad_options_are_named(hs71):
    nlp = hs71
    for key, bad in (
        ("hessian_multiplier_cap", 0.0),
        ("prox_increase", 0.5),
        ("second_order_correction", True),
        ("steering_weight", 0.0),
        ("elastic_weight", -1.0),
        ("mirror_scale", 0.0),
        ("block_max", 0),
        ("qp", "cvxpy"),
    ):
        with pytest.raises(ValueError, match=key):
            get("sqp").solve(nlp, nlp.x0, nlp.p_value, options={key: bad})
    # the QP layer is one table; a bad entry is named by its path
    for bad, where in (
        ({"solver": "cvxpy"}, "options.qp.solver"),
        ({"skp": 1}, "options.qp.skp"),
        ({"stalls": 1.5}, "options.qp.stalls"),
        ({"fallback": "osqp"}, "options.qp.fallback"),
    ):
        with pytest.raises(ValueError, match=where.replace(".", r"\.")):
            get("sqp").solve(nlp, nlp.x0, nlp.p_value, options={"qp": bad})


def maratos() -> NLP:
    """Nocedal & Wright, Example 15.4: min 2(x1^2 + x2^2 - 1) - x1 s.t. x1^2 + x2^2 = 1; x* = (1, 0), lambda* = -3/2."""
    x = ca.SX.sym("x", 2)
    th = 0.3
    return NLP(x=x, f=2 * (ca.sumsqr(x) - 1) - x[0], g=ca.sumsqr(x) - 1, lbg=0, ubg=0, x0=[np.cos(th), np.sin(th)])


def test_projected_second_order_correction_removes_the_maratos_effect():
    import scipy.sparse as sp

    from solvers.sqp.method import _soc_projection

    # on the circle, the Newton step of N&W 15.4 is d = (s^2, -s c): tangent, so c(x + d) = |d|^2 = s^2
    # and the l1 merit rises however large the penalty; the correction puts x + d back on the circle
    nlp = maratos()
    c, s = nlp.x0
    x, d = np.array([c, s]), np.array([s**2, -s * c])
    J = sp.csc_matrix(np.array([[2 * c, 2 * s]]))
    con = lambda z: float(z @ z - 1)  # noqa: E731
    phi = lambda z: 2 * con(z) - z[0] + 2.0 * abs(con(z))  # noqa: E731 (nu = 2 > |lambda*|)
    assert con(x + d) == pytest.approx(s**2) and phi(x + d) > phi(x)
    d_soc = _soc_projection(nlp, x, np.zeros(1), np.array([con(x + d)]), J, d, np.array([-1.5]), 1e-9)
    assert abs(con(x + d_soc)) < 0.05 * s**2 and phi(x + d_soc) < phi(x)
    # in a run: without a correction the second step backtracks; with either kind it is taken in full
    runs = {
        soc: get("sqp").solve(nlp, nlp.x0, nlp.p_value, options={"second_order_correction": soc, "prox_init": 0.0})
        for soc in ("off", "qp", "projection")
    }
    for soc, res in runs.items():
        assert res.status == "converged", (soc, res.raw_status)
        np.testing.assert_allclose(res.x, [1.0, 0.0], atol=1e-7)
    assert min(t["alpha"] for t in runs["off"].trace) < 1.0 and not any(t["soc"] for t in runs["off"].trace)
    for soc in ("qp", "projection"):
        assert all(t["alpha"] == 1.0 for t in runs[soc].trace) and any(t["soc"] for t in runs[soc].trace)


def test_steering_weight_lets_the_feasibility_qp_see_removable_violation():
    # rows 0 and 1 linearise to d2 = 0 and d2 = 2 at the start (2 units cannot be removed); row 2,
    # x3 = 1, can be removed, but the objective's curvature in x3 is 2000: with slack weight 1 the
    # steering rule's feasibility QP stops at d3 = 1/2000, sees nothing removable and keeps nu = 1
    x = ca.SX.sym("x", 3)
    nlp = NLP(
        x=x,
        f=1e3 * x[2] ** 2 + (x[0] - 2) ** 2,
        g=ca.vertcat(x[1] - x[0] ** 2, x[1] + x[0] ** 2 - 2, x[2]),
        lbg=[0, 0, 1],
        ubg=[0, 0, 1],
        x0=[0.0, 0.0, 0.0],
    )
    one = {
        w: get("sqp").solve(nlp, nlp.x0, nlp.p_value, options={"steering_weight": w, "max_iter": 1}) for w in (1.0, 1e6)
    }
    assert all(r.trace[0]["elastic"] for r in one.values())
    assert one[1.0].trace[0]["penalty"] == 1.0 and one[1.0].x[2] < 1e-3
    assert one[1e6].trace[0]["penalty"] >= 100.0 and one[1e6].x[2] > 0.3
    for w in (1.0, 1e6):
        res = get("sqp").solve(nlp, nlp.x0, nlp.p_value, options={"steering_weight": w})
        assert res.status == "converged"
        np.testing.assert_allclose(res.x, [1.0, 1.0, 1.0], atol=1e-7)
