"""The hand-written SQP: known NLPs, one-step QP, elastic recovery, QP cross-check, independent KKT check."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from problems import NLP
from solvers import get
from solvers.sqp.hessian import BlockBFGS, ConvexifiedHessian, positive_definite
from solvers.sqp.qp import ClarabelQP, CvxpyQP, OsqpQP, Pattern


@pytest.mark.parametrize("hessian", ["exact", "block-bfgs", "bfgs"])
def test_rosenbrock(hessian, rosenbrock):
    nlp = rosenbrock
    res = get("sqp").solve(nlp, nlp.x0, nlp.p_value, options={"hessian": hessian})
    assert res.status == "converged"
    np.testing.assert_allclose(res.x, [1.0, 1.0], atol=1e-6)


@pytest.mark.parametrize("globalization", ["merit", "filter"])
@pytest.mark.parametrize("hessian", ["exact", "block-bfgs", "bfgs"])
@pytest.mark.parametrize("qp", ["osqp", "clarabel"])
def test_hs71_and_its_kkt_point(hessian, qp, globalization, hs71, independent_kkt):
    nlp = hs71
    opts = {"hessian": hessian, "qp": qp, "globalization": globalization}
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


@pytest.mark.parametrize("globalization", ["merit", "filter"])
def test_infeasible_linearisation_recovers_through_the_elastic_qp(globalization):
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
    res = get("sqp").solve(nlp, nlp.x0, nlp.p_value, options={"globalization": globalization})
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


def test_convexified_hessian_is_positive_definite_and_keeps_convex_blocks():
    rng = np.random.default_rng(3)
    import scipy.sparse as sp

    blocks = []
    for k in range(6):
        M = rng.normal(size=(4, 4))
        blocks.append(M + M.T if k % 2 else M @ M.T + np.eye(4))  # alternately indefinite / convex
    H = sp.block_diag(blocks, format="csc")
    model = ConvexifiedHessian(H)
    U = sp.csc_matrix((model.values(H.data), (model.rows, model.cols)), shape=H.shape)
    B = (U + sp.triu(U, 1).T).toarray()
    assert positive_definite(sp.csc_matrix(B))
    for k in range(0, 6, 2):  # convex blocks are untouched
        np.testing.assert_allclose(B[4 * k : 4 * k + 4, 4 * k : 4 * k + 4], blocks[k], atol=1e-10)


def test_clipped_hessian_blocks_keep_the_positive_eigenvalues_and_floor_the_negative_ones():
    import scipy.sparse as sp

    rng = np.random.default_rng(7)
    M = rng.normal(size=(5, 5))
    H = sp.csc_matrix(M + M.T)
    w, V = np.linalg.eigh(H.toarray())
    assert w.min() < 0 < w.max()
    for negative, expect in (("mirror", np.abs(w)), ("clip", np.maximum(w, 1e-3))):
        model = ConvexifiedHessian(H, floor=1e-3, negative=negative)
        U = sp.csc_matrix((model.values(H.data), (model.rows, model.cols)), shape=H.shape)
        B = (U + sp.triu(U, 1).T).toarray()
        np.testing.assert_allclose(B, (V * np.maximum(expect, 1e-3)) @ V.T, atol=1e-12)


@pytest.mark.parametrize(
    "opts",
    [
        {"hessian_multiplier_cap": 0.05},
        {"negative_curvature": "clip", "trust_radius": 1.0},
        {"augment_equalities": False},
        {"qp_projection": False},
    ],
)
def test_hessian_model_variants_reach_the_same_kkt_point_of_hs71(opts, hs71, independent_kkt):
    # the model B only shapes the steps: with the multipliers in B capped below HS71's own
    # (|lam| = 0.55, 0.16), with clipped curvature, without the row augmentation or without the
    # step projection, the run ends at the same KKT point (the acceptable-level stop is off:
    # the full tolerances must be met)
    nlp = hs71
    res = get("sqp").solve(nlp, nlp.x0, nlp.p_value, options=opts | {"acceptable_iter": 0})
    assert res.status == "converged", res.raw_status
    np.testing.assert_allclose(res.x, [1.0, 4.7429994, 3.8211503, 1.3794082], atol=1e-5)
    assert independent_kkt(nlp, res.x, res.lam_g, res.lam_x) <= 1e-5


def test_equality_rows_inside_a_block_convexify_it_without_changing_its_reduced_hessian():
    import scipy.sparse as sp

    # block {x0, x1}: H indefinite (eigenvalues 6, -2), PD on the null space of its equality
    # row x1 = const; block {x2}: convex, with an inequality row only (not attached)
    H = sp.csc_matrix(np.array([[2.0, 4.0, 0.0], [4.0, 2.0, 0.0], [0.0, 0.0, 3.0]]))
    J = sp.csc_matrix(np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]))
    model = ConvexifiedHessian(H)
    model.attach_rows(J, np.array([True, False]))
    U = sp.csc_matrix((model.values(H.data, 0.0, None, J.data), (model.rows, model.cols)), shape=H.shape)
    B = (U + sp.triu(U, 1).T).toarray()
    # the smallest grid rho that makes [[2, 4], [4, 2 + rho]] positive definite is 10: B = H + 10 e1 e1'
    np.testing.assert_allclose(model.row_rho, [10.0, 0.0])
    np.testing.assert_allclose(B, H.toarray() + np.diag([0.0, 10.0, 0.0]), atol=1e-12)
    # without the rows, the mirror changes the curvature along x0 (the null-space direction)
    U0 = sp.csc_matrix((ConvexifiedHessian(H).values(H.data), (model.rows, model.cols)), shape=H.shape)
    assert (U0 + sp.triu(U0, 1).T).toarray()[0, 0] == pytest.approx(4.0)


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


def test_block_bfgs_keeps_the_blocks_positive_definite_and_meets_the_secant_equation():
    import scipy.sparse as sp

    rng = np.random.default_rng(5)
    sizes = (3, 5, 2, 5)
    blocks = []
    for m in sizes:
        M = rng.normal(size=(m, m))
        blocks.append(M + M.T)  # indefinite: the model starts from the mirrored blocks
    H = sp.block_diag(blocks, format="csc")
    n = H.shape[0]
    model = BlockBFGS(ConvexifiedHessian(H))

    def dense() -> np.ndarray:
        U = sp.csc_matrix((model.values(H.data), (model.conv.rows, model.conv.cols)), shape=H.shape)
        return (U + sp.triu(U, 1).T).toarray()

    B0 = dense()
    for b, m in zip(range(len(sizes)), sizes):  # the start is V |w| V' per block
        i = int(sum(sizes[:b]))
        w, V = np.linalg.eigh(blocks[b])
        np.testing.assert_allclose(B0[i : i + m, i : i + m], (V * np.abs(w)) @ V.T, atol=1e-10)
    A = rng.normal(size=(n, n))
    G = A @ A.T + np.eye(n)  # a convex "true" Hessian: curvature pairs y = G s with s'y > 0
    G = np.where(B0 != 0, G, 0.0)  # with the same block structure
    for _ in range(6):
        s = rng.normal(size=n)
        model.update(s, G @ s)
        B = dense()
        assert positive_definite(sp.csc_matrix(B))
        assert np.all(B[B0 == 0] == 0)  # no coupling between blocks appears
        for b, m in zip(range(len(sizes)), sizes):  # undamped (s'y >= 0.2 s'Bs): B_b s_b = y_b
            i = int(sum(sizes[:b]))
            sb, yb = s[i : i + m], (G @ s)[i : i + m]
            np.testing.assert_allclose(B[i : i + m, i : i + m] @ sb, yb, rtol=1e-8, atol=1e-10)
    assert model.damped == 0
    s = rng.normal(size=n)  # negative curvature is damped, never taken: still positive definite
    model.update(s, -G @ s)
    assert model.damped == len(sizes)
    assert positive_definite(sp.csc_matrix(dense()))


def _sampled_subproblems():
    """QPs of real problems at SQP iterates: the seed pushing task (start and a few steps in) and kth3."""
    from problems import build_pushing, load_scenario
    from problems.macmpec import PROBLEMS
    from solvers.sqp.method import sqp
    from study.relaxation import relax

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


@pytest.mark.parametrize("case", range(4))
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
    from study.validate import validate

    rec = solve("seed", solver="sqp", schedule={"scheme": "scholtes", "max_stages": 2}, options={"max_iter": 40})
    assert rec.stages
    again = validate(rec.mpcc, rec.x, with_fidelity=False)
    assert rec.success == again["success"]
    assert all(s["raw_status"] for s in rec.stages)


@pytest.mark.parametrize("backend", ["casadi-sqp", "casadi-sqp-qrqp"])
def test_casadi_sqpmethod_peer_on_hs71(backend, hs71):
    nlp = hs71
    res = get(backend).solve(nlp, nlp.x0, nlp.p_value)
    assert res.status == "converged"
    assert res.objective == pytest.approx(17.0140173, rel=1e-6)


@pytest.mark.parametrize("large", ["gershgorin", "shift"])
def test_large_hessian_components_are_convexified(large):
    """A chain-coupled indefinite Hessian (one component larger than block_max, as collocation
    gives) becomes positive definite; the Gershgorin rule shifts each variable on its own."""
    import scipy.sparse as sp

    rng = np.random.default_rng(7)
    n = 40
    main = rng.normal(size=n)
    off = rng.normal(size=n - 1)
    H = sp.diags([off, main, off], [-1, 0, 1], format="csc")
    model = ConvexifiedHessian(H, block_max=8, large=large)
    U = sp.csc_matrix((model.values(H.data), (model.rows, model.cols)), shape=H.shape)
    B = U + sp.triu(U, 1).T
    assert positive_definite(B.tocsc())
    if large == "gershgorin":  # diagonal dominance, and a row already dominant is left alone
        Bd = B.toarray()
        assert np.all(np.diag(Bd) >= np.sum(np.abs(Bd), 1) - np.abs(np.diag(Bd)) - 1e-12)
        dominant = main - np.r_[np.abs(off), 0] - np.r_[0, np.abs(off)] > 1e-8
        np.testing.assert_allclose(np.diag(Bd)[dominant], main[dominant])


def test_hessian_supports_are_the_rows_second_order_variables():
    x = ca.SX.sym("x", 4)
    g = ca.vertcat(x[0] * x[1], ca.sin(x[2]) + x[0], x[3] + x[1])  # supports {0,1}, {2}, {} (linear)
    nlp = NLP(x=x, f=x[3] ** 2 + x[0] * x[2], g=g, lbg=0, ubg=0)
    rows, obj = nlp.functions.hessian_supports()
    assert [sorted(rows[k].indices.tolist()) for k in range(3)] == [[0, 1], [2], []]
    assert sorted(zip(*obj.nonzero())) == [(0, 2), (2, 0), (3, 3)]


def collocation_seed_hessian():
    from problems import build_pushing, load_scenario

    nlp = build_pushing(load_scenario("seed"), transcription="collocation").nlp_part()
    F, p = nlp.functions, nlp.p_value
    H0 = F.hessian(nlp.x0, p, 1.0, np.zeros(nlp.ng))
    return nlp, F, p, H0


@pytest.mark.parametrize("negative", ["mirror", "clip"])
def test_element_convexification_of_collocation_is_the_hessian_plus_psd(negative):
    """Hermite-Simpson couples the whole trajectory into one Hessian component. Element by
    element: the colour evaluations sum to the exact Hessian, and B - H is positive semidefinite
    (every group only gains curvature), B positive definite, and B - H much smaller than the
    Gershgorin shift gives. A convex Hessian (lam = 0: a sum of squares objective) comes back
    as H + floor I."""
    import scipy.sparse as sp

    nlp, F, p, H0 = collocation_seed_hessian()
    model = ConvexifiedHessian(
        H0, block_max=64, large="elements", negative=negative, mirror_scale=0.1, supports=F.hessian_supports()
    )
    eb = model.elements
    assert eb.groups > 1 and eb.s <= 64 and 2 <= eb.colours <= 10
    rng = np.random.default_rng(3)
    x = nlp.x0 + 0.1 * rng.standard_normal(nlp.nx)
    lam = rng.standard_normal(nlp.ng)

    def dense(vals, mod):
        U = sp.coo_matrix((vals, (mod.rows, mod.cols)), shape=H0.shape).toarray()
        return U + np.triu(U, 1).T

    parts = [F.hessian(x, p, sg, lam * mk).data for sg, mk in eb.evaluations]
    H = F.hessian(x, p, 1.0, lam)
    np.testing.assert_allclose(np.sum(parts, axis=0), H.data, atol=1e-9)
    B = dense(model.values(H.data, 0.0, parts=parts), model)
    Hd = H.toarray()
    assert np.linalg.eigvalsh(Hd).min() < -1.0  # the test is not vacuous
    assert np.linalg.eigvalsh(B).min() > 0.0
    assert np.linalg.eigvalsh(B - Hd).min() > -1e-8 * np.abs(Hd).max()
    gersh = ConvexifiedHessian(H0, block_max=64, large="gershgorin")
    Bg = dense(gersh.values(H.data, 0.0), gersh)
    assert np.trace(B - Hd) < 0.5 * np.trace(Bg - Hd)
    # on the large component, a positive semidefinite Hessian is left as it is (plus the floor)
    parts0 = [F.hessian(x, p, sg, 0.0 * mk).data for sg, mk in eb.evaluations]
    H0x = F.hessian(x, p, 1.0, np.zeros(nlp.ng)).toarray()
    assert np.linalg.eigvalsh(H0x).min() > -1e-12
    B0 = dense(model.values(np.sum(parts0, axis=0), 0.0, parts=parts0), model)
    big = np.ix_(model.big_index, model.big_index)
    assert model.big_index.size > 0.5 * nlp.nx
    np.testing.assert_allclose(B0[big], H0x[big] + model.floor * np.eye(model.big_index.size), atol=1e-10)


def test_element_model_solves_hs71_when_its_hessian_is_one_large_component(hs71, independent_kkt):
    nlp = hs71
    opts = {"large_blocks": "elements", "block_max": 2, "element_max": 3}
    res = get("sqp").solve(nlp, nlp.x0, nlp.p_value, options=opts)
    assert res.status == "converged"
    assert res.objective == pytest.approx(17.0140173, rel=1e-6)
    assert independent_kkt(nlp, res.x, res.lam_g, res.lam_x) < 1e-5
    # one Hessian evaluation per colour of constraint groups, plus the objective's
    assert res.evaluations["hess_lag"] >= 2 * res.iterations


def test_osqp_failure_falls_back_to_clarabel_and_still_solves_hs71(hs71):
    nlp = hs71
    res = get("sqp").solve(nlp, nlp.x0, nlp.p_value, options={"osqp": {"max_iter": 1}})  # ADMM cannot finish
    assert res.status == "converged"
    assert any(t.get("qp_fallback_from") == "max_iter" for t in res.trace[:-1])
    # after two stalls in a row (qp_stalls) the next qp_skip solves skip OSQP, then OSQP is tried again
    sources = [t.get("qp_fallback_from") for t in res.trace[:-1]]
    assert sources[:2] == ["max_iter", "max_iter"] and sources[2] == "skipped"
    once = get("sqp").solve(nlp, nlp.x0, nlp.p_value, options={"osqp": {"max_iter": 1}, "qp_skip": 1})
    sources = [t.get("qp_fallback_from") for t in once.trace[:-1]]
    assert "max_iter" in sources[sources.index("skipped") :]  # OSQP was tried again
    assert once.status == "converged"
    np.testing.assert_allclose(res.objective, 17.0140173, rtol=1e-6)
    off = get("sqp").solve(
        nlp, nlp.x0, nlp.p_value, options={"osqp": {"max_iter": 1}, "qp_fallback": None, "max_iter": 30}
    )
    assert off.status != "converged" or not np.isclose(off.objective, 17.0140173, rtol=1e-6)


def test_an_unpolished_osqp_solution_is_resolved_by_the_fallback(hs71, rosenbrock):
    """OSQP's ``solved`` without a successful polish is only ADMM-accurate: with
    ``qp_require_polish`` (default) it goes to Clarabel like a stall; without, it is used."""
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
    res = get("sqp").solve(nlp, nlp.x0, nlp.p_value, options={"osqp": {"polishing": False}})
    sources = [t["qp_fallback_from"] for t in res.trace[:-1]]
    assert sources[:2] == ["unpolished", "unpolished"] and sources[2] == "skipped"  # the stall rule applies
    kept = get("sqp").solve(
        nlp, nlp.x0, nlp.p_value, options={"osqp": {"polishing": False}, "qp_require_polish": False}
    )
    assert "unpolished" not in [t["qp_fallback_from"] for t in kept.trace]
    # "auto" (default) requires the polish only when no Hessian block is too large to convexify exactly
    shifted = get("sqp").solve(nlp, nlp.x0, nlp.p_value, options={"osqp": {"polishing": False}, "block_max": 2})
    assert "unpolished" not in [t["qp_fallback_from"] for t in shifted.trace]
    assert shifted.status == "converged" and shifted.objective == pytest.approx(17.0140173, rel=1e-6)
    for r in (default, res, kept):
        assert r.status == "converged" and r.objective == pytest.approx(17.0140173, rel=1e-6)
    # OSQP failing again right after a skip period doubles the next one (1, 2, 4, ... solves)
    rb = rosenbrock
    back = get("sqp").solve(rb, rb.x0, rb.p_value, options={"osqp": {"polishing": False}, "qp_skip": 1})
    marks = "".join(t["qp_fallback_from"][0] for t in back.trace[:-1])
    assert marks.startswith("uusussussssu") and back.status == "converged"


def test_acceptable_level_stops_a_run_whose_tolerances_cannot_be_met(hs71):
    nlp = hs71
    strict = {"tol_du": 0.0, "max_iter": 200}  # stationarity exactly zero: never met in floating point
    res = get("sqp").solve(nlp, nlp.x0, nlp.p_value, options=strict)
    assert res.status == "converged" and res.raw_status.startswith("acceptable level")
    np.testing.assert_allclose(res.objective, 17.0140173, rtol=1e-6)
    res_off = get("sqp").solve(nlp, nlp.x0, nlp.p_value, options=strict | {"acceptable_iter": 0})
    assert res_off.status != "converged"  # without it the run ends at a limit or a failed line search


@pytest.mark.parametrize("rule", ["descent-decay", "descent", "multipliers"])
def test_penalty_rules_solve_hs71_and_descent_rules_give_descent_directions(rule, hs71):
    """N&W (18.36): with nu >= (grad'd + d'Bd/2) / ((1 - 0.1) |c|_1) every QP step descends the
    l1 merit (D < 0); the multiplier rule does not promise that, only exactness."""
    nlp = hs71
    res = get("sqp").solve(nlp, nlp.x0, nlp.p_value, options={"penalty_rule": rule})
    assert res.status == "converged", res.raw_status
    assert res.objective == pytest.approx(17.0140173, rel=1e-7)
    steps = [t for t in res.trace[:-1] if not t["elastic"] and t["viol1"] > 0]
    assert steps
    if rule != "multipliers":
        assert all(t["dir_deriv"] < 0 for t in steps)
    penalties = [t["penalty"] for t in res.trace[:-1]]
    if rule != "descent-decay":
        assert penalties == sorted(penalties)  # monotone rules never lower nu


def test_penalty_rule_and_globalization_are_checked(hs71):
    nlp = hs71
    for key, bad in (
        ("penalty_rule", "powell"),
        ("globalization", "trust"),
        ("hessian", "sr1"),
        ("negative_curvature", "flip"),
        ("hessian_multiplier_cap", 0.0),
        ("prox_increase", 0.5),
        ("second_order_correction", True),
        ("steering_weight", 0.0),
        ("elastic_weight", -1.0),
        ("mirror_scale", 0.0),
        ("large_blocks", "dense"),
        ("element_max", 0),
    ):
        with pytest.raises(ValueError, match=key):
            get("sqp").solve(nlp, nlp.x0, nlp.p_value, options={key: bad})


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


def test_mirror_scale_sets_the_curvature_given_to_negative_eigenvalues():
    import scipy.sparse as sp

    Q = np.array([[1.0, 1.0], [1.0, -1.0]]) / np.sqrt(2.0)  # eigenvectors of H
    H = Q @ np.diag([2.0, -4.0]) @ Q.T
    Hs = sp.csc_matrix(H)
    for scale, expected in ((1.0, [2.0, 4.0]), (0.1, [2.0, 0.4])):
        model = ConvexifiedHessian(Hs, mirror_scale=scale)
        B = sp.coo_matrix((model.values(Hs.data), (model.rows, model.cols)), shape=(2, 2)).toarray()
        B = B + np.triu(B, 1).T
        np.testing.assert_allclose(Q.T @ B @ Q, np.diag(expected), atol=1e-12)
