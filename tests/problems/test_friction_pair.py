"""The complementarity friction's pair ``0 <= gamma_i  perp  1 - |d_i|^2 >= 0`` at a sliding and
a sticking support point, in both transcriptions: the pair is in the MPCC, its sides are the
speed and the direction's distance to the unit circle, and a support that moves with less than
full friction (|d_i| < 1, gamma_i > 0) violates it (maximum dissipation)."""

from __future__ import annotations

import numpy as np
import pytest

from problems import build_pushing, load_scenario


def _with(mpcc, x, j: int, i: int, direction, speed) -> np.ndarray:
    """``x`` with support i's friction direction (world frame) and speed at point j replaced."""
    x = np.array(x, float)
    b = mpcc.blocks
    d = b["fdir"].take(x)
    d[j, 2 * i : 2 * i + 2] = direction
    s = b["speed"].take(x)
    s[j, i] = speed
    x[b["fdir"].indices] = d.ravel()
    x[b["speed"].indices] = s.ravel()
    return x


def _pair(mpcc, x, j: int, i: int) -> tuple[float, float]:
    labels = list(mpcc.pair_labels)
    k = labels.index(f"friction[{j},{i}]")
    g, h = mpcc.pair_values(x)
    return float(g[k]), float(h[k])


@pytest.mark.parametrize("transcription", ["euler", "collocation"])
def test_the_friction_pair_holds_sliding_and_sticking_and_refuses_partial_friction_while_moving(transcription):
    mpcc = build_pushing(load_scenario("seed"), transcription=transcription, friction="complementarity", knots=4)
    j, i = 1, 2  # a point away from the rest knots, and one support
    S = mpcc.meta["scenario"]
    # a pair per support at every friction point but those at rest (static friction there)
    assert sum(lab.startswith("friction[") for lab in mpcc.pair_labels) >= (4 - 1) * len(S.support_points)

    sliding = _with(mpcc, mpcc.x0, j, i, [0.6, 0.8], 0.2)  # moving at 0.2 m/s with full friction, |d| = 1
    g, h = _pair(mpcc, sliding, j, i)
    assert g == pytest.approx(0.2) and h == pytest.approx(0.0, abs=1e-12)

    sticking = _with(mpcc, mpcc.x0, j, i, [0.3, 0.0], 0.0)  # at rest, static friction inside the disk
    g, h = _pair(mpcc, sticking, j, i)
    assert g == 0.0 and h == pytest.approx(1 - 0.09)

    partial = _with(mpcc, mpcc.x0, j, i, [0.3, 0.4], 0.2)  # moving with half the friction force
    g, h = _pair(mpcc, partial, j, i)
    assert min(g, h) == pytest.approx(0.2)
    assert mpcc.complementarity_residual(partial)["min"] >= 0.2 - 1e-12
