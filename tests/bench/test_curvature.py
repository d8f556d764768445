"""The degeneracy count of ``make bench``'s curvature section, on a cone apex worked by hand."""

from __future__ import annotations

import casadi as ca
import numpy as np

from problems.mpcc import MPCC
from study.bench.curvature import active_rank


def _cone(mu: float = 0.5) -> MPCC:
    """A pusher's force ``lam >= 0`` with ``|ft| <= mu lam`` as two rows, ``lam perp gap``."""
    x = ca.SX.sym("x", 3)  # lam, ft, gap
    lam, ft, gap = x[0], x[1], x[2]
    return MPCC(
        x=x,
        f=(ft - 0.1) ** 2 + gap,
        g=ca.vertcat(mu * lam - ft, mu * lam + ft),
        lbg=[0.0, 0.0],
        ubg=[np.inf, np.inf],
        lbx=[0.0, -np.inf, 0.0],
        ubx=[np.inf, np.inf, np.inf],
        G=lam,
        H=gap,
        meta={"row_labels": ["cone[0]", "cone[0]"]},
    )


def test_the_cone_apex_has_one_dependent_constraint():
    # out of contact (gap 1): the branch fixes lam = 0; both cone rows hold at ft = 0, and the
    # three gradients (mu, -1, 0), (mu, 1, 0), (1, 0, 0) span only the (lam, ft) plane
    info = active_rank(_cone(), np.array([0.0, 0.0, 1.0]))
    assert info["active"] == 3 and info["rank"] == 2
    assert sum(info["dependent"].values()) == 1
    assert set(info["dependent"]) <= {"cone", "bound"}  # rows by their label, bounds of an unnamed block as such


def test_inside_the_cone_nothing_is_dependent():
    # in contact (lam 1, |ft| < mu lam): the branch fixes gap = 0, the only active constraint
    info = active_rank(_cone(), np.array([1.0, 0.1, 0.0]))
    assert info["active"] == 1 and info["rank"] == 1 and info["dependent"] == {}
