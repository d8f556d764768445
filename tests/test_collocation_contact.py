"""Collocation with a midpoint control of its own: sticking contact on a rotating slider is
consistent, the replay follows the transcription's interpolation, and the mesh refinement."""

import casadi as ca
import numpy as np
import pytest

from problems import build_pushing, load_scenario
from problems.mpcc import NLP
from solvers import get
from study.relaxation import branch_nlp


def sticking_branch(mpcc, side: int) -> NLP:
    """The branch NLP of 'the pusher sticks to ``side`` throughout': gap = slip = 0 there,
    no force on the other sides (pairs chosen by their labels and side order)."""
    base = branch_nlp(mpcc)
    m, M = mpcc.ng, mpcc.meta["scenario"].vertices.__len__()
    ubg = base.ubg.copy()
    sides = np.arange(mpcc.npairs) % M  # every label's pairs come in side order 0..M-1
    on_side = sides == side
    ubg[m : m + mpcc.npairs][~on_side] = 0.0  # G = lambda = 0 off the side
    ubg[m + mpcc.npairs :][on_side] = 0.0  # H = gap = 0 and slip = 0 on it
    return base.with_bounds(ubg=ubg)


def tied_midpoint_control(mpcc, nlp: NLP) -> NLP:
    """The same NLP with the first-order-hold control of the former transcription,
    ``u_c = (u_n + u_{n+1}) / 2``, added as rows."""
    b = mpcc.blocks
    U = ca.reshape(mpcc.x[b["U"].start : b["U"].start + b["U"].size], b["U"].shape[1], b["U"].shape[0]).T
    UC = ca.reshape(mpcc.x[b["UC"].start : b["UC"].start + b["UC"].size], b["UC"].shape[1], b["UC"].shape[0]).T
    tie = ca.vec(UC - (U[:-1, :] + U[1:, :]) / 2)
    k = tie.numel()
    return NLP(
        x=nlp.x,
        f=nlp.f,
        g=ca.vertcat(nlp.g, tie),
        lbg=np.r_[nlp.lbg, np.zeros(k)],
        ubg=np.r_[nlp.ubg, np.zeros(k)],
        lbx=nlp.lbx,
        ubx=nlp.ubx,
        x0=nlp.x0,
        p=nlp.p,
        p_value=nlp.p_value,
        name=nlp.name + "/tied",
        blocks=nlp.blocks,
        meta=nlp.meta,
    )


@pytest.fixture(scope="module")
def turning_push():
    """The pusher starts on the left side, 3 cm below the centre, and must turn the slider by
    0.05..0.25 rad while sticking there: an off-centre push from rest (friction turns on)."""
    sc = load_scenario("seed").with_(
        pusher_start=(-0.05, -0.03),
        goal=(0.03, 0.0, 0.15),
        goal_tolerance=(0.05, 0.05, 0.1),
        rest_at_goal=False,
        horizon=1.0,
        knots=6,
    )
    return build_pushing(sc, transcription="collocation", friction="seed")


def test_sticking_push_on_a_turning_slider_is_feasible_only_with_a_midpoint_control(turning_push):
    mpcc = turning_push
    nlp = sticking_branch(mpcc, side=1)
    ipopt = get("ipopt")
    free = ipopt.solve(nlp, nlp.x0, mpcc.p_value, options={"max_iter": 500})
    assert free.status == "converged", free.raw_status
    assert nlp.constraint_violation(free.x, mpcc.p_value) <= 1e-8
    X = mpcc.unpack(free.x)["X"]
    assert X[-1, 2] >= 0.05 - 1e-8  # the slider really turns, with the pusher stuck to it
    assert np.max(mpcc.unpack(free.x)["lam"]) > 0.1
    tied = tied_midpoint_control(mpcc, nlp)
    old = ipopt.solve(tied, tied.x0, mpcc.p_value, options={"max_iter": 500})
    # first-order hold: one consistency condition per interval that no contact force can meet
    assert old.status != "converged" or tied.constraint_violation(old.x, mpcc.p_value) > 1e-6
