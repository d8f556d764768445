"""Model-predictive control about a plan: the linearised pushing problem re-solved as a QP.

At every control instant t_n the controller measures the state x and solves, over the next
H control periods (``MPCSettings.horizon``, in knots of the controller's grid of period
``Tracking.period``), the quadratic program

    minimise    sum_{k<H} (dx_k' Q dx_k + du_k' R du_k) + dx_H' P_{n+H} dx_H
    subject to  dx_0 = x - x_plan(t_n)                      (the measured deviation)
                dx_{k+1} = A_{n+k} dx_k + B_{n+k} du_k      (the plan's linearisation)
                -u_max <= u_plan(t_{n+k}) + du_k <= u_max    (the pusher's acceleration bound)

where ``A, B`` are the zero-order-hold discretisation of the plan's contact-mode dynamics
(:class:`study.control.ModeDynamics`: free, or sticking with the contact force that keeps the
contact, as in Posa et al. 2016), ``Q, R`` the tracking weights and ``P`` the time-varying
LQR cost-to-go of the same model (:func:`study.lqr.tvlqr_gains`), so that without active
bounds the first move equals the TVLQR gain's. This is the pushing MPCC linearised about the
plan with its complementarity fixed to the plan's contact schedule: a convex QP, solved by
Clarabel (an interior-point method: it takes no warm start; the plan is the linearisation
point). The first move du_0 is applied for one period; the QP's solve time is recorded. A
failed solve applies the previous solution's next move instead and is counted.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp

from problems.fields import check_field_types
from problems.scenario import Scenario
from study.control import TVLQR, Tracking

DEFAULT_PERIOD = Tracking().period  # s: the control period, the QP's knot spacing


@dataclass(frozen=True)
class MPCSettings:
    """``horizon``: knots of the QP (each one control period long); ``period`` (s)."""

    horizon: int = 10
    period: float = DEFAULT_PERIOD

    def __post_init__(self) -> None:
        check_field_types(self, "mpc")
        if isinstance(self.horizon, bool) or self.horizon < 1:
            raise ValueError(f"mpc.horizon: a number of knots >= 1, got {self.horizon!r}")
        if not (np.isfinite(self.period) and self.period > 0):
            raise ValueError(f"mpc.period: a time step > 0 (s), got {self.period!r}")


class MPC(TVLQR):
    """The receding-horizon QP of the module docstring; the interface of :class:`TVLQR`
    (``step``, ``dp``, ``dv``, ``effort``), plus ``solve_times`` (s per step) and ``fallbacks``."""

    name = "mpc"

    def __init__(
        self,
        scenario: Scenario,
        rows: dict[str, np.ndarray],
        settings: MPCSettings | None = None,
        tracking: Tracking | None = None,
    ) -> None:
        self.settings = settings or MPCSettings()
        super().__init__(scenario, rows, replace(tracking or Tracking(), period=self.settings.period))

    def reset(self) -> None:
        super().reset()
        self.solve_times: list[float] = []
        self.fallbacks = 0
        self._previous: tuple[int, np.ndarray] | None = None  # (instant, moves du_0..du_{H-1})

    def solve(self, n: int, dx0: np.ndarray) -> tuple[np.ndarray | None, float]:
        """The QP's moves (H x 2) at control instant n from the deviation ``dx0``, or None if
        the solver does not report a solution; and the solve time (s)."""
        import clarabel

        H = min(self.settings.horizon, len(self.A_d) - n)
        nx, nu = 10, 2
        NX, NU = nx * (H + 1), nu * H
        Q, R = self.tracking.Q(), self.tracking.r * np.eye(nu)
        P = sp.block_diag([sp.kron(sp.eye(H), Q), self.P[n + H], sp.kron(sp.eye(H), R)], format="csc")
        # equalities: dx_0 = dx0 and dx_{k+1} = A dx_k + B du_k
        dyn = sp.lil_matrix((NX, NX + NU))
        dyn[:nx, :nx] = np.eye(nx)
        for k in range(H):
            j = n + k
            rows = slice(nx * (k + 1), nx * (k + 2))
            dyn[rows, nx * k : nx * (k + 1)] = self.A_d[j]
            dyn[rows, nx * (k + 1) : nx * (k + 2)] = -np.eye(nx)
            dyn[rows, NX + nu * k : NX + nu * (k + 1)] = self.B_d[j]
        b_dyn = np.r_[dx0, np.zeros(nx * H)]
        # inequalities: du_k <= u_max - u_plan and -du_k <= u_max + u_plan
        u_plan = np.concatenate([self.plan_at(self.times[n + k])[1] for k in range(H)])
        box = sp.hstack([sp.csc_matrix((NU, NX)), sp.eye(NU)])
        A = sp.vstack([dyn, box, -box], format="csc")
        b = np.r_[b_dyn, self.scenario.u_max - u_plan, self.scenario.u_max + u_plan]
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        cones = [clarabel.ZeroConeT(NX), clarabel.NonnegativeConeT(2 * NU)]
        t0 = time.perf_counter()
        solution = clarabel.DefaultSolver(sp.triu(P, format="csc"), np.zeros(NX + NU), A, b, cones, settings).solve()
        elapsed = time.perf_counter() - t0
        if str(solution.status) not in ("Solved", "AlmostSolved"):
            return None, elapsed
        return np.asarray(solution.x)[NX:].reshape(H, nu), elapsed

    def correction(self, t: float, x_measured: np.ndarray) -> np.ndarray:
        """``u - u_plan`` (m/s^2) at time t: the QP's first move, or on a failed solve the
        previous solution's move for this instant (zero if it has none)."""
        if t >= self.t_plan[-1]:
            return np.zeros(2)
        n = min(int(t / self.tracking.period + 1e-9), len(self.A_d) - 1)
        x_plan, u_plan, _ = self.plan_at(t)
        dx = np.asarray(x_measured, float) - x_plan
        dx[2] = (dx[2] + np.pi) % (2 * np.pi) - np.pi
        moves, elapsed = self.solve(n, dx)
        self.solve_times.append(elapsed)
        if moves is None:
            self.fallbacks += 1
            du = np.zeros(2)
            if self._previous is not None and 0 <= n - self._previous[0] < len(self._previous[1]):
                du = self._previous[1][n - self._previous[0]]
        else:
            self._previous = (n, moves)
            du = moves[0]
        u = np.clip(u_plan + du, -self.scenario.u_max, self.scenario.u_max)
        return u - u_plan


__all__ = ["MPC", "MPCSettings"]
