"""The MPC's condensed QP is the receding-horizon QP of study/execution/mpc.py.

Oracle: cvxpy, given the uncondensed problem (states and moves as variables, the dynamics as
equality rows), solved by its own choice of solver. The condensed QP substitutes the dynamics
and is solved by DAQP; both must find the same moves, with the acceleration bound active.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from problems import load_scenario
from study.execution.mpc import MPC, MPCSettings

cp = pytest.importorskip("cvxpy")
SCENARIO = replace(load_scenario("seed"), u_max=0.5)  # m/s^2: a bound the moves can reach


def _plan() -> dict[str, np.ndarray]:
    """A pusher moving towards the square, never touching it: the free mode throughout."""
    t = np.linspace(0.0, 0.4, 5)
    rows = {"t": t, "x_s": np.zeros(5), "y_s": np.zeros(5), "theta_s": np.zeros(5)}
    rows |= {"x_p": -0.2 + 0.1 * t, "y_p": np.full(5, 0.01), "vx_p": np.full(5, 0.1), "vy_p": np.zeros(5)}
    rows |= {c: np.zeros(5) for c in ("vx_s", "vy_s", "omega_s", "ux", "uy")}
    return rows | {f"{c}_{k}": np.zeros(5) for c in ("fn", "ft") for k in range(4)}


def _reference(mpc: MPC, n: int, dx0: np.ndarray, H: int) -> np.ndarray:
    nx, nu = 10, 2
    dx, du = cp.Variable((H + 1, nx)), cp.Variable((H, nu))
    Q, r, P = mpc.tracking.Q(), mpc.tracking.r, mpc.P[n + H]
    u_plan = np.array([mpc.plan_at(mpc.times[n + k])[1] for k in range(H)])
    cost = sum(cp.quad_form(dx[k], Q) + r * cp.sum_squares(du[k]) for k in range(H)) + cp.quad_form(dx[H], P)
    rows = [dx[0] == dx0]
    rows += [dx[k + 1] == mpc.A_d[n + k] @ dx[k] + mpc.B_d[n + k] @ du[k] for k in range(H)]
    rows += [cp.abs(u_plan + du) <= SCENARIO.u_max]
    cp.Problem(cp.Minimize(cost), rows).solve(solver=cp.CLARABEL)  # an interior point, not an active set
    return du.value


@pytest.mark.parametrize("speed", [0.0, 2.0])
def test_the_condensed_qp_finds_the_moves_of_the_full_qp(speed):
    mpc = MPC(SCENARIO, _plan(), MPCSettings(horizon=8))
    n = 20
    dx0 = np.r_[0.0, 0.0, 0.0, 2e-3, -2e-3, 0.0, 0.0, 0.0, speed, -speed]  # the pusher off its path (m, m/s)
    moves, seconds = mpc.solve(n, dx0)
    assert moves is not None and seconds > 0
    want = _reference(mpc, n, dx0, 8)
    np.testing.assert_allclose(moves, want, atol=1e-4 * SCENARIO.u_max)
    u = np.array([mpc.plan_at(mpc.times[n + k])[1] for k in range(8)]) + moves
    bound_active = np.isclose(np.abs(u), SCENARIO.u_max, atol=1e-6).any()
    assert bound_active == (speed > 0)  # the fast pusher saturates the acceleration, the slow one does not
