"""The SQP's Hessian model (solvers/sqp/hessian.py): block convexification, mirrored curvature,
the equality-row augmentation and the Gershgorin shift of large components."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from problems import NLP
from solvers.sqp.hessian import ConvexifiedHessian, positive_definite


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


def test_mirrored_hessian_blocks_keep_the_positive_eigenvalues_and_scale_the_negative_ones():
    import scipy.sparse as sp

    rng = np.random.default_rng(7)
    M = rng.normal(size=(5, 5))
    H = sp.csc_matrix(M + M.T)
    w, V = np.linalg.eigh(H.toarray())
    assert w.min() < 0 < w.max()
    for scale in (1.0, 0.1):
        expect = np.where(w < 0, scale * np.abs(w), w)
        model = ConvexifiedHessian(H, floor=1e-3, mirror_scale=scale)
        U = sp.csc_matrix((model.values(H.data), (model.rows, model.cols)), shape=H.shape)
        B = (U + sp.triu(U, 1).T).toarray()
        np.testing.assert_allclose(B, (V * np.maximum(expect, 1e-3)) @ V.T, atol=1e-12)


def test_equality_rows_inside_a_block_convexify_it_without_changing_its_reduced_hessian():
    import scipy.sparse as sp

    # block {x0, x1}: H indefinite (eigenvalues 6, -2), PD on the null space of its equality
    # row x1 = const; block {x2}: convex, with an inequality row only (not attached)
    H = sp.csc_matrix(np.array([[2.0, 4.0, 0.0], [4.0, 2.0, 0.0], [0.0, 0.0, 3.0]]))
    J = sp.csc_matrix(np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]))
    model = ConvexifiedHessian(H, mirror_scale=1.0)
    model.attach_rows(J, np.array([True, False]))
    U = sp.csc_matrix((model.values(H.data, 0.0, J.data), (model.rows, model.cols)), shape=H.shape)
    B = (U + sp.triu(U, 1).T).toarray()
    # the smallest grid rho that makes [[2, 4], [4, 2 + rho]] positive definite is 10: B = H + 10 e1 e1'
    np.testing.assert_allclose(model.row_rho, [10.0, 0.0])
    np.testing.assert_allclose(B, H.toarray() + np.diag([0.0, 10.0, 0.0]), atol=1e-12)
    # without the rows, the mirror changes the curvature along x0 (the null-space direction)
    U0 = sp.csc_matrix(
        (ConvexifiedHessian(H, mirror_scale=1.0).values(H.data), (model.rows, model.cols)), shape=H.shape
    )
    assert (U0 + sp.triu(U0, 1).T).toarray()[0, 0] == pytest.approx(4.0)


def test_each_blocks_row_weight_is_the_smallest_on_the_grid_within_twice_the_largest_ones_negative_mass():
    import scipy.sparse as sp

    rng = np.random.default_rng(11)
    blocks, rows = [], []
    for _ in range(8):  # indefinite 3x3 blocks, each with one equality row inside it
        M = rng.normal(size=(3, 3))
        blocks.append(M + M.T)
        rows.append(rng.normal(size=3))
    H = sp.block_diag(blocks, format="csc")
    J = sp.block_diag([r[None, :] for r in rows], format="csc")
    model = ConvexifiedHessian(H, mirror_scale=1.0)
    model.attach_rows(J, np.ones(len(rows), bool))
    model.values(H.data, 0.0, J.data)

    def negative_mass(D):
        return np.minimum(np.linalg.eigvalsh(D), 0.0).sum()

    grid = model.rho_grid
    for b, (D, a) in enumerate(zip(blocks, rows, strict=True)):
        top = negative_mass(D + grid[-1] * np.outer(a, a))
        want = next(r for r in grid if negative_mass(D + r * np.outer(a, a)) >= 2.0 * top - 1e-12 * (1 + abs(top)))
        assert model.row_rho[b] == want
    assert len(set(model.row_rho)) > 1  # the blocks stop at different weights


def test_large_hessian_components_are_convexified():
    """A chain-coupled indefinite Hessian (one component larger than block_max, as collocation
    gives) becomes positive definite; the Gershgorin rule shifts each variable on its own."""
    import scipy.sparse as sp

    rng = np.random.default_rng(7)
    n = 40
    main = rng.normal(size=n)
    off = rng.normal(size=n - 1)
    H = sp.diags([off, main, off], [-1, 0, 1], format="csc")
    model = ConvexifiedHessian(H, block_max=8)
    U = sp.csc_matrix((model.values(H.data), (model.rows, model.cols)), shape=H.shape)
    B = U + sp.triu(U, 1).T
    assert positive_definite(B.tocsc())
    Bd = B.toarray()  # diagonal dominance, and a row already dominant is left alone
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
