"""The validator's checks between sliders catch the faults they are for: a slider passed
through another between knots, a force between sliders that are apart, a slide against its
friction, an overlap at a knot; the overlap and force-gap checks draw their lines at their
thresholds; and the force replay of several sliders decelerates them as Coulomb says."""

from __future__ import annotations

import numpy as np
import pytest

from problems import build_pushing, load_scenario
from problems.pushing.guess import initial_guess
from problems.pushing.model import PushingModel
from study.verdict.validate import validate


def _plan(name: str, **overrides):
    sc = load_scenario(name)
    mpcc = build_pushing(sc, transcription="euler")
    x = initial_guess(mpcc, PushingModel(sc), overrides=overrides) if overrides else mpcc.x0
    return mpcc, x


def test_a_slider_passed_through_another_between_knots_is_caught():
    # pass_by's mover jumps 25 cm in one step, straight through the slider that stays
    mpcc, x0 = _plan("pass_by")
    X = mpcc.unpack(x0)["X"].copy()
    X[:, 0:3] = 0.0
    X[6:, 0] = 0.25
    m = validate(
        mpcc, initial_guess(mpcc, PushingModel(mpcc.meta["scenario"]), overrides={"X": X}), with_fidelity=False
    )
    assert m["slider_overlap"] == 0.0  # apart at every knot
    assert m["slider_sweep"] > 0.005 and "slider_sweep" in m["failed_checks"]


def test_an_overlap_at_a_knot_is_caught():
    mpcc, x0 = _plan("convoy")
    X = mpcc.unpack(x0)["X"].copy()
    X[5, 0] = X[5, 3] - 0.09  # a 1 cm into b at knot 5
    m = validate(
        mpcc, initial_guess(mpcc, PushingModel(mpcc.meta["scenario"]), overrides={"X": X}), with_fidelity=False
    )
    assert abs(m["slider_overlap"] - 0.01) < 1e-9 and "slider_overlap" in m["failed_checks"]


def test_a_force_between_sliders_apart_or_against_the_slide_is_caught():
    mpcc, x0 = _plan("convoy")  # in the guess the two squares stay 2 cm apart
    b = mpcc.unpack(x0)
    fpos = b["f_pos"].copy()
    fpos[4] = 1.0
    m = validate(
        mpcc, initial_guess(mpcc, PushingModel(mpcc.meta["scenario"]), overrides={"f_pos": fpos}), with_fidelity=False
    )
    assert m["slider_force_gap"] > 0.01 and "slider_force_gap" in m["failed_checks"]
    # the same force on touching squares, b sliding along +t past a: only the - edge may push
    X = b["X"].copy()
    X[:, 0] = X[:, 3] - 0.1
    nq = 3 * 2 + 2
    X[:, nq + 4] = 0.05  # b moves along +y, a does not: b slides along t = (0, 1) past a
    alpha, beta = b["alpha"].copy(), b["beta"].copy()
    alpha[:], beta[:] = 0.0, 0.0
    alpha[:, 3], beta[:, 2] = 1.0, 1.0  # a's vertex (0.05, -0.05) on b's vertex (-0.05, -0.05)
    over = {"X": X, "f_pos": fpos, "alpha": alpha, "beta": beta}
    m = validate(mpcc, initial_guess(mpcc, PushingModel(mpcc.meta["scenario"]), overrides=over), with_fidelity=False)
    assert m["slider_force_gap"] < 1e-9 and m["slider_slip"] > 1e-4 and "slider_slip" in m["failed_checks"]
    fneg = np.zeros_like(fpos)
    fneg[4] = 1.0
    over |= {"f_pos": np.zeros_like(fpos), "f_neg": fneg}
    m = validate(mpcc, initial_guess(mpcc, PushingModel(mpcc.meta["scenario"]), overrides=over), with_fidelity=False)
    assert m["slider_slip"] == 0.0 and m["slider_normal"] < 1e-9


def test_the_overlap_and_the_force_gap_checks_draw_their_lines_at_their_thresholds():
    # b pressed into a at knot 5 by just under and just over the overlap threshold; then a force
    # between the squares at a distance whose product with it is just under and just over its own
    from study.verdict.sliders import SLIDER_TOLS

    mpcc, x0 = _plan("convoy")
    model = PushingModel(mpcc.meta["scenario"])
    b = mpcc.unpack(x0)
    for depth, caught in ((0.9, False), (1.1, True)):
        X = b["X"].copy()
        X[5, 0] = X[5, 3] - 0.1 + depth * SLIDER_TOLS["slider_overlap"]
        m = validate(mpcc, initial_guess(mpcc, model, overrides={"X": X}), with_fidelity=False)
        assert m["slider_overlap"] == pytest.approx(depth * SLIDER_TOLS["slider_overlap"], rel=1e-6)
        assert ("slider_overlap" in m["failed_checks"]) is caught, (depth, m["slider_overlap"])
    for factor, caught in ((0.9, False), (1.1, True)):
        X = b["X"].copy()
        X[:, 0] = X[:, 3] - 0.1 - 1e-3  # 1 mm apart at every knot
        fpos = np.zeros_like(b["f_pos"])
        fpos[4] = factor * SLIDER_TOLS["slider_force_gap"] / 1e-3  # N: force x 1 mm just under / over
        m = validate(mpcc, initial_guess(mpcc, model, overrides={"X": X, "f_pos": fpos}), with_fidelity=False)
        assert m["slider_force_gap"] == pytest.approx(factor * SLIDER_TOLS["slider_force_gap"], rel=1e-6)
        assert ("slider_force_gap" in m["failed_checks"]) is caught, (factor, m["slider_force_gap"])


def test_two_squares_released_together_decelerate_at_mu_g_in_the_replay():
    # Oracle: Coulomb. Both squares of the convoy at 0.2 m/s along +x, touching, no force on
    # either: each stops after v0^2 / (2 mu g), and they stay touching
    from study.verdict.sliders import replay_sliders
    from study.verdict.validate import pushing_trajectory

    mpcc, x0 = _plan("convoy")
    sc = mpcc.meta["scenario"]
    X = mpcc.unpack(x0)["X"].copy()
    nq, v0 = 3 * 2 + 2, 0.2
    X[:] = X[0]
    X[:, 3] = X[:, 0] + 0.1  # b touching a's face x = 5 cm
    X[0, nq] = X[0, nq + 3] = v0
    zeros = {k: np.zeros(mpcc.blocks[k].shape) for k in ("lam", "ft", "f_pos", "f_neg")}
    x = initial_guess(mpcc, PushingModel(sc), overrides={"X": X} | zeros)
    x[mpcc.blocks["X"].indices] = X.ravel()  # the start's velocity, outside the task's bounds
    Y = replay_sliders(sc, pushing_trajectory(mpcc, x))
    stop = v0**2 / (2 * sc.mu_table * 9.81)
    for i in range(2):  # each slider's (x, y, theta, vx, vy, omega) from knot 1 on: at rest, moved `stop`
        np.testing.assert_allclose(Y[1:, 6 * i] - X[0, 3 * i], stop, rtol=1e-4)
        np.testing.assert_allclose(Y[1:, 6 * i + 3 : 6 * i + 6], 0.0, atol=1e-6)
    np.testing.assert_allclose(Y[:, 6] - Y[:, 0], 0.1, atol=1e-7)  # still touching
