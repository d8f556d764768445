"""The SQP's QP layer (solvers/sqp/qp.py): OSQP and Clarabel against an independently built
cvxpy QP, and the fallback rules for stalled and unpolished OSQP solves."""

from __future__ import annotations

import numpy as np
import pytest

from solvers import get
from solvers.sqp.hessian import ConvexifiedHessian
from solvers.sqp.qp import ClarabelQP, CvxpyQP, OsqpQP, Pattern


def _sampled_subproblems():
    """QPs of real problems at SQP iterates: the seed pushing task (start and a few steps in) and kth3."""
    from problems import build_pushing, load_scenario
    from problems.macmpec import PROBLEMS
    from problems.relaxation import relax
    from solvers.sqp.method import sqp

    out = []
    for mpcc, sigma in ((build_pushing(load_scenario("seed")), 1e-2), (PROBLEMS["kth3"](), 1e-2)):
        nlp = relax(mpcc, "scholtes")
        p = np.r_[mpcc.p_value, sigma]
        xs = [nlp.x0]
        run = sqp(nlp, nlp.x0, p, options={"max_iter": 3})
        xs.append(run["x"])
        for x in xs:
            F = nlp.functions
            H = F.hessian(x, p, 1.0, np.zeros(nlp.ng))
            J = F.jacobian(x, p)
            model = ConvexifiedHessian(H, floor=1e-2)
            pat = Pattern(model.rows, model.cols, J)
            g = F.constraints(x, p)
            args = (pat.p_values(model.values(H.data)), F.gradient(x, p), J.data, nlp.lbg - g, nlp.ubg - g)
            out.append((pat, args + (np.maximum(nlp.lbx - x, -1.0), np.minimum(nlp.ubx - x, 1.0))))
    return out


def _qp_objective(pat: Pattern, args, res, rho: float) -> float:
    import scipy.sparse as sp

    U = sp.csc_matrix((args[0], pat.P0.indices, pat.P0.indptr), shape=pat.P0.shape)
    B = U + sp.triu(U, 1).T
    return float(0.5 * res.d @ (B @ res.d) + args[1] @ res.d + rho * res.slack)


@pytest.mark.parametrize("case", [0, pytest.param(1, marks=pytest.mark.slow), 2, 3])  # case 1 is the long one
def test_osqp_and_clarabel_subproblems_match_cvxpy(case):
    """Catches a wrong matrix assembly (pattern maps, signs of multipliers) that an outer loop would hide.

    cvxpy builds the QP from B and J independently; Clarabel's own API must agree with it to
    solver accuracy. OSQP (ADMM) does not reach that accuracy on the pushing QPs (measured:
    200000 iterations at eps 1e-9 do not converge), so it is held to the QP's optimal value.
    """
    pat, args = _sampled_subproblems()[case]
    rho = 10.0
    ref = CvxpyQP(pat).solve(*args, elastic=True, rho=rho)
    assert ref.status == "solved"
    clar = ClarabelQP(pat).solve(*args, elastic=True, rho=rho)
    assert clar.status == "solved"
    f_ref = _qp_objective(pat, args, ref, rho)
    # the optimal value is well conditioned; the minimiser only to ~sqrt(tolerance / curvature)
    assert _qp_objective(pat, args, clar, rho) == pytest.approx(f_ref, rel=1e-6, abs=1e-9)
    np.testing.assert_allclose(clar.d, ref.d, atol=1e-3)
    assert clar.slack == pytest.approx(ref.slack, abs=1e-5)
    osqp_res = OsqpQP(pat, {"eps_abs": 1e-7, "eps_rel": 1e-7, "max_iter": 200000}).solve(*args, elastic=True, rho=rho)
    assert osqp_res.status in ("solved", "solved_inaccurate", "max_iter")
    assert _qp_objective(pat, args, osqp_res, rho) == pytest.approx(f_ref, rel=1e-3, abs=1e-6)


def test_osqp_failure_falls_back_to_clarabel_and_still_solves_hs71(hs71):
    nlp = hs71
    res = get("sqp").solve(nlp, nlp.x0, nlp.p_value, options={"qp": {"osqp": {"max_iter": 1}}})  # ADMM cannot finish
    assert res.status == "converged"
    assert any(t.get("qp_fallback_from") == "max_iter" for t in res.trace[:-1])
    # after two stalls in a row (qp.stalls) the next qp.skip solves skip OSQP, then OSQP is tried again
    sources = [t.get("qp_fallback_from") for t in res.trace[:-1]]
    assert sources[:2] == ["max_iter", "max_iter"] and sources[2] == "skipped"
    once = get("sqp").solve(nlp, nlp.x0, nlp.p_value, options={"qp": {"osqp": {"max_iter": 1}, "skip": 1}})
    sources = [t.get("qp_fallback_from") for t in once.trace[:-1]]
    assert "max_iter" in sources[sources.index("skipped") :]  # OSQP was tried again
    assert once.status == "converged"
    np.testing.assert_allclose(res.objective, 17.0140173, rtol=1e-6)
    off = get("sqp").solve(
        nlp, nlp.x0, nlp.p_value, options={"qp": {"osqp": {"max_iter": 1}, "fallback": None}, "max_iter": 30}
    )
    assert off.status != "converged" or not np.isclose(off.objective, 17.0140173, rtol=1e-6)


def test_an_unpolished_osqp_solution_is_resolved_by_the_fallback(hs71, rosenbrock):
    """OSQP's ``solved`` without a successful polish is only ADMM-accurate: with
    ``qp.require_polish`` (default) it goes to Clarabel like a stall; without, it is used."""
    nlp = hs71
    default = get("sqp").solve(nlp, nlp.x0, nlp.p_value)
    F, x = nlp.functions, default.x + 0.01  # near the solution: the linearisation is feasible
    qp = OsqpQP(Pattern(*np.triu_indices(nlp.nx), F.jacobian(x, nlp.p_value)))
    g = F.constraints(x, nlp.p_value)
    args = (
        np.eye(nlp.nx)[np.triu_indices(nlp.nx)],
        F.gradient(x, nlp.p_value),
        F.jacobian(x, nlp.p_value).data,
        nlp.lbg - g,
        nlp.ubg - g,
        nlp.lbx - x,
        nlp.ubx - x,
    )
    polished = qp.solve(*args, eps=1e-6)
    assert polished.status == "solved" and polished.polished
    unpolished = OsqpQP(qp.pat, {"polishing": False}).solve(*args, eps=1e-6)
    assert unpolished.status == "solved" and not unpolished.polished
    assert [t["qp_fallback_from"] for t in default.trace[:-1]] == [""] * (len(default.trace) - 1)  # all polished
    res = get("sqp").solve(nlp, nlp.x0, nlp.p_value, options={"qp": {"osqp": {"polishing": False}}})
    sources = [t["qp_fallback_from"] for t in res.trace[:-1]]
    assert sources[:2] == ["unpolished", "unpolished"] and sources[2] == "skipped"  # the stall rule applies
    kept = get("sqp").solve(
        nlp, nlp.x0, nlp.p_value, options={"qp": {"osqp": {"polishing": False}, "require_polish": False}}
    )
    assert "unpolished" not in [t["qp_fallback_from"] for t in kept.trace]
    # "auto" (default) requires the polish only when no Hessian block is too large to convexify exactly
    shifted = get("sqp").solve(nlp, nlp.x0, nlp.p_value, options={"qp": {"osqp": {"polishing": False}}, "block_max": 2})
    assert "unpolished" not in [t["qp_fallback_from"] for t in shifted.trace]
    assert shifted.status == "converged" and shifted.objective == pytest.approx(17.0140173, rel=1e-6)
    for r in (default, res, kept):
        assert r.status == "converged" and r.objective == pytest.approx(17.0140173, rel=1e-6)
    # OSQP failing again right after a skip period doubles the next one (1, 2, 4, ... solves)
    rb = rosenbrock
    back = get("sqp").solve(rb, rb.x0, rb.p_value, options={"qp": {"osqp": {"polishing": False}, "skip": 1}})
    marks = "".join(t["qp_fallback_from"][0] for t in back.trace[:-1])
    assert marks.startswith("uusussussssu") and back.status == "converged"


@pytest.mark.slow
def test_a_run_does_not_depend_on_the_run_before_it_on_the_same_problem():
    """Two runs from the same start on one relaxed NLP (which caches the QP's sparsity pattern):
    the second starts with fresh QP workspaces, so both take the same path to the bit.
    Collocation: its large Hessian blocks are shifted, OSQP's unpolished ADMM steps are used,
    and those depend on where ADMM starts."""
    from problems import build_pushing
    from problems.relaxation import relax

    mpcc = build_pushing("seed", transcription="collocation")
    nlp = relax(mpcc, "scholtes")
    p = np.r_[nlp.p_value[:-1], 1e-2] if nlp.p_value.size else nlp.p_value
    sqp = get("sqp")
    first = sqp.solve(nlp, nlp.x0, p, options={"max_iter": 8})
    other = sqp.solve(nlp, first.x, p, options={"max_iter": 8})  # leaves its own last QP behind
    again = sqp.solve(nlp, nlp.x0, p, options={"max_iter": 8})
    assert other.iterations > 0 and not np.array_equal(other.x, first.x)
    assert again.iterations == first.iterations
    np.testing.assert_array_equal(again.x, first.x)
