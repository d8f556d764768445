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

    def reset(self) -> None:
        super().reset()
        self.solve_times: list[float] = []
        self.fallbacks = 0
        self._previous: tuple[int, np.ndarray] | None = None  # (instant, moves du_0..du_{H-1})
        self._patterns: dict[int, _QPPattern] = {}  # per horizon length: the QP's sparsity

    def solve(self, n: int, dx0: np.ndarray) -> tuple[np.ndarray | None, float]:
        """The QP's moves (H x 2) at control instant n from the deviation ``dx0``, or None if
        the solver does not report a solution; and the solve time (s)."""
        import clarabel

        H = min(self.settings.horizon, len(self.A_d) - n)
        nx, nu = 10, 2
        NX, NU = nx * (H + 1), nu * H
        if H not in self._patterns:
            self._patterns[H] = _QPPattern(H, nx, nu)
        qp = self._patterns[H]
        Q, R = self.tracking.Q(), self.tracking.r * np.eye(nu)
        # cost: diag(Q, ..., Q, P_{n+H}, R, ..., R) over [dx_0..dx_H, du_0..du_{H-1}], upper triangle
        P = qp.cost(np.concatenate([np.tile(Q.ravel(), H), self.P[n + H].ravel(), np.tile(R.ravel(), H)]))
        # rows [0, NX): dx_0 = dx0 and A_k dx_k - dx_{k+1} + B_k du_k = 0;
        # rows [NX, NX + 2 NU): du_k <= u_max - u_plan and -du_k <= u_max + u_plan
        A = qp.constraints(self._A_all[n : n + H].ravel(), self._B_all[n : n + H].ravel())
        u_plan = self.U_control[n : n + H].ravel()
        b = np.r_[dx0, np.zeros(nx * H), self.scenario.u_max - u_plan, self.scenario.u_max + u_plan]
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        cones = [clarabel.ZeroConeT(NX), clarabel.NonnegativeConeT(2 * NU)]
        t0 = time.perf_counter()
        solution = clarabel.DefaultSolver(P, np.zeros(NX + NU), A, b, cones, settings).solve()
        elapsed = time.perf_counter() - t0
        if str(solution.status) not in ("Solved", "AlmostSolved"):
            return None, elapsed
        return np.asarray(solution.x)[NX:].reshape(H, nu), elapsed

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
        u = np.clip(u_plan + du, -self.scenario.u_max, self.scenario.u_max)
        return u - u_plan


class _QPPattern:
    """The sparsity of the MPC QP of horizon H, computed once: per step only the values of
    the blocks change. Entries whose value is 0 are dropped at each step, so the matrices are
    those :func:`scipy.sparse.csc_matrix` would build from the same triplets."""

    def __init__(self, H: int, nx: int, nu: int) -> None:
        NX, NU = nx * (H + 1), nu * H
        self.cost_shape = (NX + NU, NX + NU)
        self.cons_shape = (NX + 2 * NU, NX + NU)
        sizes = [nx] * (H + 1) + [nu] * H  # the cost's square blocks along the diagonal
        rows, cols, at = [], [], 0
        for m in sizes:
            i, j = np.divmod(np.arange(m * m), m)
            rows.append(at + i)
            cols.append(at + j)
            at += m
        self._cost = _CSCOrder(np.concatenate(rows), np.concatenate(cols))
        ii, jj = np.divmod(np.arange(nx * nx), nx)  # the entries of a 10 x 10 block
        ib, jb = np.divmod(np.arange(nx * nu), nu)  # of a 10 x 2 block
        k = np.arange(H)[:, None]
        parts = [  # (rows, columns, values; None: the step's A_k or B_k entries)
            (np.arange(nx), np.arange(nx), np.ones(nx)),  # dx_0
            ((nx * (k + 1) + ii).ravel(), (nx * k + jj).ravel(), None),  # A_k dx_k
            (nx + np.arange(nx * H), nx + np.arange(nx * H), -np.ones(nx * H)),  # -dx_{k+1}
            ((nx * (k + 1) + ib).ravel(), (NX + nu * k + jb).ravel(), None),  # B_k du_k
            (NX + np.arange(NU), NX + np.arange(NU), np.ones(NU)),  # du_k
            (NX + NU + np.arange(NU), NX + np.arange(NU), -np.ones(NU)),  # -du_k
        ]
        self._cons = _CSCOrder(np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]))
        self._cons_values = np.concatenate([np.zeros(p[0].size) if p[2] is None else p[2] for p in parts])
        ends = np.cumsum([p[0].size for p in parts])
        self._a_slice, self._b_slice = slice(ends[0], ends[1]), slice(ends[2], ends[3])

    def cost(self, blocks: np.ndarray) -> sp.csc_matrix:
        """The upper triangle of the block-diagonal cost whose blocks' entries (row-major,
        block after block) are ``blocks``."""
        return self._cost.matrix(blocks, self.cost_shape, upper=True)

    def constraints(self, a_blocks: np.ndarray, b_blocks: np.ndarray) -> sp.csc_matrix:
        """The constraint matrix with the A_k and B_k entries (row-major, k after k)."""
        vals = self._cons_values.copy()
        vals[self._a_slice], vals[self._b_slice] = a_blocks, b_blocks
        return self._cons.matrix(vals, self.cons_shape)


class _CSCOrder:
    """COO positions sorted once into compressed-column order (by column, then row)."""

    def __init__(self, rows: np.ndarray, cols: np.ndarray) -> None:
        self.order = np.lexsort((rows, cols))
        self.rows, self.cols = rows[self.order], cols[self.order]
        self.upper = self.rows <= self.cols

    def matrix(self, values: np.ndarray, shape: tuple[int, int], upper: bool = False) -> sp.csc_matrix:
        vals = np.asarray(values, float)[self.order]
        keep = vals != 0
        if upper:
            keep &= self.upper
        indptr = np.r_[0, np.cumsum(np.bincount(self.cols[keep], minlength=shape[1]))]
        return sp.csc_matrix((vals[keep], self.rows[keep], indptr), shape=shape)


__all__ = ["MPC", "MPCSettings"]
