"""Collocation with free interval lengths (switch detection): the layout keeps the fixed-mesh
problem as a prefix, the added pairs forbid a switch inside an interval, and a solved point
is judged on the fixed mesh of its solved lengths."""

import casadi as ca
import numpy as np
import pytest

from problems import build_pushing, load_scenario
from problems.pushing.transcription import MESH_RANGE


@pytest.fixture(scope="module")
def pair():
    sc = load_scenario("seed")
    fixed = build_pushing(sc, transcription="collocation", friction="complementarity")
    free = build_pushing(sc, transcription="collocation", friction="complementarity", switch_detection=True)
    return sc, fixed, free


def at(mpcc, x, expr):
    return ca.Function("e", [mpcc.x], [expr])(x).full().ravel()


def test_the_free_mesh_problem_is_the_fixed_one_plus_interval_lengths(pair):
    sc, fixed, free = pair
    assert list(free.blocks)[-1] == "hmesh" and free.nx == fixed.nx + sc.knots
    b = free.blocks["hmesh"]
    np.testing.assert_allclose(free.x0[b.start :], sc.dt)  # the lengths start at the given mesh
    np.testing.assert_allclose(free.lbx[b.start :], MESH_RANGE[0] * sc.dt)
    np.testing.assert_allclose(free.ubx[b.start :], MESH_RANGE[1] * sc.dt)
    rng = np.random.default_rng(1)
    x = fixed.x0 + 1e-3 * rng.standard_normal(fixed.nx)
    xf = np.r_[x, np.full(sc.knots, sc.dt)]
    # at the given mesh: same objective (no equilibration cost), same rows first, then sum h = T
    assert at(free, xf, free.f)[0] == pytest.approx(at(fixed, x, fixed.f)[0], rel=1e-12)
    g0, g1 = at(fixed, x, fixed.g), at(free, xf, free.g)
    np.testing.assert_allclose(g1[: len(g0)], g0, atol=1e-12)
    assert len(g1) == len(g0) + 1 and abs(g1[-1]) < 1e-12  # the row sum_n h_n - T
    # the fixed problem's pairs come first, unchanged
    G0, H0 = fixed.pair_values(x)
    G1, H1 = free.pair_values(xf)
    np.testing.assert_allclose(G1[: len(G0)], G0, atol=1e-14)
    np.testing.assert_allclose(H1[: len(H0)], H0, atol=1e-14)
    # the lengths enter the collocation rows: a longer first interval changes its defects
    xf2 = xf.copy()
    xf2[b.start] *= 1.2
    changed = np.abs(at(free, xf2, free.g) - g1) > 1e-12
    rows = np.array(free.meta["row_labels"])
    assert set(rows[changed]) == {"collocation[0]", "mesh"}
    assert at(free, xf2, free.f)[0] > at(free, xf, free.f)[0]


def test_a_switch_inside_an_interval_violates_only_the_cross_pairs(pair):
    """Force at knot 3 while the pusher is 1 cm off its side at knot 4 (contact breaks inside
    interval 3): the fixed mesh's own pairs allow it, the cross pair of interval 3 does not."""
    sc, fixed, free = pair
    x = fixed.x0.copy()
    M = len(sc.vertices)
    lam, gap, slip = fixed.blocks["lam"], fixed.blocks["gap"], fixed.blocks["slip"]
    for b in (lam, gap, slip):
        x[b.start : b.start + b.size] = 0.0
    x[lam.start + 3 * M] = 2.0  # side 0 pushes at knot 3 ...
    x[gap.start + 2 * 4 * M] = 0.01  # ... and is 1 cm away at knot 4 (contact point 8)
    xf = np.r_[x, np.full(sc.knots, sc.dt)]
    def contact_products(mpcc, x):
        G, H = mpcc.pair_values(x)
        labels = np.array(mpcc.pair_labels)
        keep = np.array(["contact" in lab or "noslip" in lab for lab in labels])
        return labels[keep], np.abs(G * H)[keep]

    _, p0 = contact_products(fixed, x)
    assert np.max(p0) == 0.0
    labels, p1 = contact_products(free, xf)
    assert set(labels[p1 > 0]) == {"cross-contact[3]"}
    assert np.max(p1) == pytest.approx(0.02)


def test_complementarity_friction_adds_stick_slip_pairs_only_between_moving_points(pair):
    sc, fixed, free = pair
    labels = free.pair_labels
    from problems.pushing.model import SliderModel

    S, N = SliderModel(sc).S, sc.knots
    # interval 0 starts at the rest knot 0: two moving points (midpoint, knot 1), 2 ordered pairs
    first = [lab for lab in labels if lab.startswith("cross-friction[0,")]
    inner = [lab for lab in labels if lab.startswith("cross-friction[1,")]
    last = [lab for lab in labels if lab.startswith(f"cross-friction[{N - 1},")]
    assert len(inner) == 6 * S  # three moving points, six ordered pairs, per support point
    assert len(first) == 2 * S
    assert len(last) == (2 if sc.rest_at_goal else 6) * S
    seed = build_pushing(sc, transcription="collocation", friction="seed", switch_detection=True)
    assert not any(lab.startswith("cross-friction") for lab in seed.pair_labels)


def test_a_free_mesh_point_is_validated_on_the_fixed_mesh_of_its_lengths(pair):
    from study.refine import on_solved_mesh

    sc, fixed, free = pair
    h = np.linspace(0.8, 1.2, sc.knots) * sc.dt
    h *= sc.horizon / h.sum()
    xf = np.r_[fixed.x0, h]
    plan, x = on_solved_mesh(free, xf)
    np.testing.assert_allclose(plan.meta["mesh"], h, rtol=1e-12)
    np.testing.assert_allclose(x, fixed.x0)
    assert not plan.meta["switch_detection"] and plan.nx == fixed.nx
    # the fixed-mesh rows at the solved lengths are the free rows at x
    np.testing.assert_allclose(at(plan, x, plan.g), at(free, xf, free.g)[: plan.g.numel()], atol=1e-12)


def test_switch_detection_is_for_collocation_only():
    with pytest.raises(ValueError, match="switch_detection: a free mesh is for transcription='collocation' only"):
        build_pushing(load_scenario("seed"), transcription="euler", switch_detection=True)
