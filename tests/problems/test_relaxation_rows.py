"""The rows ``relax()`` builds, evaluated at hand-picked points and sigma, against the formulas
of :mod:`problems.relaxation`'s docstring; and homotopies judged before any polish."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from problems.macmpec import PROBLEMS
from problems.mpcc import MPCC
from problems.relaxation import SCHEMES, relax
from study.planning.schedules import run


def one_pair() -> MPCC:
    """One pair whose sides are expressions (so no sign row is left to a variable bound):
    G = x0 + x1, H = x0 - x1, with no other row and objective x0^2 + x1^2."""
    x = ca.SX.sym("x", 2)
    return MPCC(x=x, f=ca.sumsqr(x), G=x[0] + x[1], H=x[0] - x[1], name="one_pair", lbx=-10, ubx=10)


# (G, H) points and sigma values: biactive, one side active, both inactive, one side negative
POINTS = [(0.0, 0.0), (0.3, 0.0), (0.2, 0.5), (-0.1, 0.4), (0.05, 0.05)]
SIGMAS = [1e-1, 1e-3]


def rows(scheme: str, G: float, H: float, sigma: float):
    """The relaxed NLP's rows (value, lower, upper) and objective at the x that gives (G, H)."""
    mpcc = one_pair()
    nlp = relax(mpcc, scheme)
    x = np.array([(G + H) / 2, (G - H) / 2])
    if nlp.nx > mpcc.nx:  # elastic-inf: its slack s, set to the product
        x = np.r_[x, max(G * H, 0.0)]
    F = ca.Function("F", [nlp.x, nlp.p], [nlp.g, nlp.f])
    g, f = (np.asarray(v, float).ravel() for v in F(x, np.r_[mpcc.p_value, sigma]))
    return g, nlp.lbg, nlp.ubg, float(f[0]), x


def expected(scheme: str, G: float, H: float, s: float) -> list[tuple[float, float, float]]:
    """(value, lower, upper) of each row, from the docstring's table."""
    inf = np.inf
    prod = G * H
    table = {
        "exact": [(G, 0, inf), (H, 0, inf), (prod, -inf, 0)],
        "seed": [(G, 0, inf), (H, 0, inf), (prod - s, -inf, 0), (prod, 0, inf)],
        "scholtes": [(G, 0, inf), (H, 0, inf), (prod - s, -inf, 0)],
        "smoothing": [(G, 0, inf), (H, 0, inf), (prod - s, 0, 0)],
        "fischer-burmeister": [(G + H - np.sqrt(G**2 + H**2 + s**2), 0, 0)],
        "penalty": [(G, 0, inf), (H, 0, inf)],
        "elastic-inf": [(G, 0, inf), (H, 0, inf), (prod - max(prod, 0.0), -inf, 0)],
        "kadrani": [(G + s, 0, inf), (H + s, 0, inf), ((G - s) * (H - s), -inf, 0)],
        "lin-fukushima": [(prod - s**2, -inf, 0), ((G + s) * (H + s) - s**2, 0, inf)],
    }
    return table[scheme]


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("G, H", POINTS)
@pytest.mark.parametrize("sigma", SIGMAS)
def test_relaxed_rows_are_the_documented_formulas(scheme, G, H, sigma):
    g, lbg, ubg, f, x = rows(scheme, G, H, sigma)
    want = expected(scheme, G, H, sigma)
    assert len(g) == len(want), (scheme, g)
    for (value, lo, hi), gi, li, ui in zip(want, g, lbg, ubg, strict=True):
        assert gi == pytest.approx(value, abs=1e-12), (scheme, G, H, sigma)
        assert (li, ui) == (lo, hi), scheme
    base = float(x[0] ** 2 + x[1] ** 2)
    if scheme == "penalty":
        assert f == pytest.approx(base + G * H / sigma)
    elif scheme == "elastic-inf":
        assert f == pytest.approx(base + max(G * H, 0.0) / sigma)
    else:
        assert f == pytest.approx(base)


def test_a_sign_row_of_a_bounded_variable_is_left_to_its_bound():
    x = ca.SX.sym("x", 2)
    mpcc = MPCC(x=x, f=ca.sumsqr(x - 1), G=x[0], H=x[1], name="bounded", lbx=0, ubx=10)
    nlp = relax(mpcc, "scholtes")
    assert nlp.ng == 1  # only G H <= sigma: G >= 0 and H >= 0 are the bounds lbx = 0


@pytest.mark.parametrize("scheme", [s for s in SCHEMES if s != "exact"])
def test_the_relaxed_stages_approach_complementarity_as_sigma_falls(scheme):
    """Judged before any polish (``polish: false``): the last relaxed stage's complementarity
    falls with sigma, from a start that is not the solution (bard1's start is x = 0).
    The homotopy of each scheme is what is tested, so Ipopt runs with its own regularisation
    (``perturb_always_cd`` off): with the adapter's always-on delta_c the smoothing path ends
    its last relaxed stage at bard1's other stationary value 25 (the polish then decides), and
    the penalty path is complementary to 1e-8 from its first stage on."""
    mpcc = PROBLEMS["bard1"]()
    out = run(
        mpcc,
        "ipopt",
        {"scheme": scheme, "sigma0": 1.0, "kappa": 0.1, "max_stages": 6, "polish": False, "comp_tol": 1e-14},
        options={"perturb_always_cd": "no"},
    )
    stages = [s for s in out.stages if s.kind == "relax" and s.accepted]
    assert len(stages) >= 4, [(s.sigma, s.status) for s in out.stages]
    comp = [s.complementarity for s in stages]
    assert comp[-1] < 1e-2 * comp[0] or comp[-1] < 1e-8, comp
    assert comp[-1] <= 10 * stages[-1].sigma, (comp, [s.sigma for s in stages])
    assert abs(out.objective - mpcc.meta["f_star"]) < 1e-2 * max(1.0, abs(mpcc.meta["f_star"])) or scheme == "penalty"


def test_exact_solves_a_strictly_complementary_problem():
    """min (x-1)^2 + (y+1)^2, 0 <= x perp y >= 0: the solution (1, 0) is strictly complementary
    (G = 1 > 0), and the unrelaxed NLP reaches it."""
    x = ca.SX.sym("x", 2)
    mpcc = MPCC(x=x, f=(x[0] - 1) ** 2 + (x[1] + 1) ** 2, G=x[0], H=x[1], name="strict", lbx=0, ubx=10, x0=[0.5, 0.5])
    out = run(mpcc, "ipopt", "exact")
    np.testing.assert_allclose(out.x, [1.0, 0.0], atol=1e-6)
    assert out.objective == pytest.approx(1.0, abs=1e-6)


def test_a_branch_fixes_variable_sides_by_bounds_and_the_others_by_rows():
    from problems.relaxation import Branches

    x = ca.SX.sym("x", 3)
    G = ca.vertcat(x[0], x[0])  # one variable in two pairs
    H = ca.vertcat(x[1] + x[2], x[2])
    mpcc = MPCC(x=x, f=ca.sumsqr(x), G=G, H=H, name="branches", lbx=0, ubx=10)
    b = Branches(mpcc)
    first = b.nlp([True, False])  # G_0 = x0 = 0, H_1 = x2 = 0
    np.testing.assert_array_equal(first.ubx, [0, 10, 0])
    assert first.ng == mpcc.ng + 1  # only x1 + x2 is a row, left free: >= 0
    assert (first.lbg[-1], first.ubg[-1]) == (0.0, np.inf)
    second = b.nlp([False, True])  # H_0 = x1 + x2 = 0 (a row), G_1 = x0 = 0
    np.testing.assert_array_equal(second.ubx, [0, 10, 10])
    assert (second.lbg[-1], second.ubg[-1]) == (0.0, 0.0)
