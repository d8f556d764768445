"""Model-predictive control about a plan: the linearised pushing problem re-solved as a QP.

At every control instant t_n the controller measures the state x and solves, over the next
H control periods (``MPCSettings.horizon``, in knots of the controller's grid of period
``Tracking.period``), the quadratic program

    minimise    sum_{k<H} (dx_k' Q dx_k + du_k' R du_k) + dx_H' P_{n+H} dx_H
    subject to  dx_0 = x - x_plan(t_n)                      (the measured deviation)
                dx_{k+1} = A_{n+k} dx_k + B_{n+k} du_k      (the plan's linearisation)
                -u_max <= u_plan(t_{n+k}) + du_k <= u_max    (the pusher's acceleration bound)

where ``A, B`` are the zero-order-hold discretisation of the plan's contact-mode dynamics
(:class:`study.execution.control.ModeDynamics`: free, or sticking with the contact force that keeps the
contact, as in Posa et al. 2016), ``Q, R`` the tracking weights and ``P`` the time-varying
LQR cost-to-go of the same model (:func:`study.execution.lqr.tvlqr_gains`), so that without active
bounds the first move equals the TVLQR gain's. This is the pushing MPCC linearised about the
plan with its complementarity fixed to the plan's contact schedule: a convex QP. It is
condensed onto the moves (the dynamics substituted: 2H variables with bounds only, dense) and
solved exactly by DAQP (a dual active-set method, through CasADi's ``conic``; the plan is the
linearisation point). The first move du_0 is applied for one period; the QP's solve time is recorded. A
failed solve applies the previous solution's next move instead and is counted.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from problems.fields import check_field_types
from problems.scenario import Scenario
from study.execution.control import TVLQR, Tracking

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
        self.U_control = np.array([self.plan_at(t)[1] for t in self.times])  # u_plan at the control instants
        self._A_all, self._B_all = np.stack(self.A_d), np.stack(self.B_d)  # per instant, as one array
        self._qps: dict[int, ca.Function] = {}  # per horizon length: the condensed QP's solver (stateless)

    def reset(self) -> None:
        """A trial's state, new (:meth:`TVLQR.reset`); the condensed QPs' solvers are stateless and shared."""
        super().reset()
        self.solve_times: list[float] = []
        self.fallbacks = 0
        self._previous: tuple[int, np.ndarray] | None = None  # (instant, moves du_0..du_{H-1})

    def solve(self, n: int, dx0: np.ndarray) -> tuple[np.ndarray | None, float]:
        """The QP's moves (H x 2) at control instant n from the deviation ``dx0``, or None if
        the solver does not report a solution; and the QP solver's time (s).

        Condensed onto the moves ``du = [du_0; ...; du_{H-1}]``: ``dx_k = z_k + G_k du`` with the
        free response ``z_{k+1} = A_{n+k} z_k`` (``z_0 = dx0``) and ``G_{k+1} = A_{n+k} G_k +
        [0 .. B_{n+k} .. 0]``, so the cost is ``du' (sum_k G_k' W_k G_k + R) du + 2 du' sum_k G_k' W_k z_k``
        plus a constant (``W_k = Q``, ``W_H = P_{n+H}``) and the bounds are bounds on du."""
        H = min(self.settings.horizon, len(self.A_d) - n)
        nx, nu = 10, 2
        Q = self.tracking.Q()
        z, G = np.asarray(dx0, float), np.zeros((nx, nu * H))
        hess, grad = self.tracking.r * np.eye(nu * H), np.zeros(nu * H)
        for k in range(H):
            z = self._A_all[n + k] @ z
            G = self._A_all[n + k] @ G
            G[:, nu * k : nu * (k + 1)] += self._B_all[n + k]
            WG = (Q if k + 1 < H else self.P[n + H]) @ G
            hess += G.T @ WG
            grad += WG.T @ z
        u_plan = self.U_control[n : n + H].ravel()
        qp = self._qps.get(H)
        if qp is None:
            qp = self._qps[H] = ca.conic(
                "mpc", "daqp", {"h": ca.Sparsity.dense(nu * H, nu * H), "a": ca.Sparsity(0, nu * H)}
            )
        t0 = time.perf_counter()
        solution = qp(h=hess, g=grad, lbx=-self.scenario.u_max - u_plan, ubx=self.scenario.u_max - u_plan)
        elapsed = time.perf_counter() - t0
        if not qp.stats()["success"]:
            return None, elapsed
        return np.asarray(solution["x"], float).reshape(H, nu), elapsed

    def correction(self, t: float, x_measured: np.ndarray) -> np.ndarray:
        """``u - u_plan`` (m/s^2) at time t: the QP's first move, or on a failed solve the
        previous solution's move for this instant (zero if it has none)."""
        if t >= self.t_plan[-1]:
            return np.zeros(2)
        n, u_plan, dx = self.deviation(t, x_measured)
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
        u = np.minimum(np.maximum(u_plan + du, -self.scenario.u_max), self.scenario.u_max)
        return u - u_plan


__all__ = ["MPC", "MPCSettings"]
