"""The stage layout is the block layout reordered: the same NLP up to a permutation of its
variables and rows, and each of its rows is a dynamics row or a path row of one stage."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from problems import build_pushing, load_scenario
from problems.stages import Stages, row_order, variable_order


def _names(x: ca.SX) -> list[str]:
    return [x[i].name() for i in range(x.numel())]


def _evaluate(m, x: np.ndarray) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    f, g, G, H = ca.Function("e", [m.x, m.p], [m.f, m.g, m.G, m.H])(x, m.p_value)
    return float(f), np.asarray(g).ravel(), np.asarray(G).ravel(), np.asarray(H).ravel()


@pytest.mark.parametrize(("friction", "contact"), [("seed", "end"), ("complementarity", "start")])
def test_the_stage_layout_is_the_block_layout_permuted(friction, contact):
    sc = load_scenario("rotate").with_(knots=6)
    a = build_pushing(sc, friction=friction, euler_contact=contact, substitute_next_state=True)
    b = build_pushing(sc, friction=friction, euler_contact=contact, substitute_next_state=True, layout="stages")
    assert (a.nx, a.ng, a.npairs) == (b.nx, b.ng, b.npairs)
    # the permutation is read off the symbols' names, not taken from the code that made it
    where = {name: i for i, name in enumerate(_names(a.x))}
    perm = np.array([where[name] for name in _names(b.x)])
    assert sorted(perm.tolist()) == list(range(a.nx))
    assert not np.array_equal(perm, np.arange(a.nx))  # the order did change
    np.testing.assert_array_equal(b.lbx, a.lbx[perm])
    np.testing.assert_array_equal(b.ubx, a.ubx[perm])
    np.testing.assert_array_equal(b.x0, a.x0[perm])
    rng = np.random.default_rng(0)
    for _ in range(3):
        xa = a.x0 + 0.1 * rng.standard_normal(a.nx)
        fa, ga, Ga, Ha = _evaluate(a, xa)
        fb, gb, Gb, Hb = _evaluate(b, xa[perm])
        assert fb == pytest.approx(fa, rel=1e-12)
        np.testing.assert_allclose(Gb, Ga, rtol=1e-12, atol=1e-14)  # pairs keep their order
        np.testing.assert_allclose(Hb, Ha, rtol=1e-12, atol=1e-14)
        # rows: the same (value, lower, upper) triples, in another order
        ra = np.lexsort((a.ubg, a.lbg, np.round(ga, 10)))
        rb = np.lexsort((b.ubg, b.lbg, np.round(gb, 10)))
        np.testing.assert_allclose(gb[rb], ga[ra], rtol=1e-10, atol=1e-12)
        np.testing.assert_array_equal(b.lbg[rb], a.lbg[ra])
        np.testing.assert_array_equal(b.ubg[rb], a.ubg[ra])
        for name in a.blocks:  # named blocks read the same values
            np.testing.assert_array_equal(b.unpack(xa[perm])[name], a.unpack(xa)[name])


def test_every_row_of_the_stage_layout_belongs_to_one_stage_in_order():
    b = build_pushing(load_scenario("seed").with_(knots=5), substitute_next_state=True, layout="stages")
    stages = b.meta["stages"]
    assert stages.states == (10,) * 6
    order, paths = row_order(b.g, b.x, stages)
    np.testing.assert_array_equal(order, np.arange(b.ng))  # already dyn_0, path_0, dyn_1, ...
    assert paths.sum() + 10 * 5 == b.ng


def test_a_row_that_skips_a_stage_is_refused_by_name():
    x = ca.SX.sym("x", 3)  # three stages of one state each
    order, stages = variable_order([0, 1, 2], [True, True, True])
    assert isinstance(stages, Stages)
    g = ca.vertcat(x[1] - x[0], x[2] - x[0])  # the second couples stage 0 with stage 2
    with pytest.raises(ValueError, match=r"row 1 \(skip\).*stages 0 and 2"):
        row_order(g, x[order.tolist()], stages, ["dyn", "skip"])


def test_collocation_has_no_stage_layout():
    with pytest.raises(ValueError, match="layout.*euler"):
        build_pushing(load_scenario("seed"), transcription="collocation", layout="stages")


def test_the_rows_at_x_next_do_not_make_a_stage_form():
    with pytest.raises(ValueError, match="substitute_next_state"):
        build_pushing(load_scenario("seed"), layout="stages")
    # the row check catches it too, naming a step-0 row written at x_1
    from problems.pushing import transcription

    m = build_pushing(load_scenario("seed").with_(knots=3))
    order, stages = variable_order(*transcription._stage_and_state(m))
    with pytest.raises(ValueError, match=r"row \d+ \((friction|contact)\[0\]\)"):
        row_order(m.g, m.x[order.tolist()], stages, m.meta["row_labels"])


def test_substituting_the_next_state_keeps_the_feasible_set():
    # on a point that meets the dynamics, the rows written at F(x_n, u_n) take the values of
    # the rows written at x_{n+1}
    sc = load_scenario("seed").with_(knots=4)
    a, b = build_pushing(sc), build_pushing(sc, substitute_next_state=True)
    x = a.x0.copy()
    X = a.blocks["X"]
    dyn = np.array([lab.startswith("dynamics") for lab in b.meta["row_labels"]])
    for n in range(sc.knots):  # roll the dynamics forward from x_0 so that they hold exactly
        gb = _evaluate(b, x)[1]
        rows = np.flatnonzero(dyn)[10 * n : 10 * n + 10]
        x[X.indices[10 * (n + 1) : 10 * (n + 2)]] -= gb[rows]
    fa, ga, *_ = _evaluate(a, x)
    fb, gb, *_ = _evaluate(b, x)
    assert np.abs(gb[dyn]).max() < 1e-12
    np.testing.assert_allclose(np.sort(gb), np.sort(ga), atol=1e-9)
