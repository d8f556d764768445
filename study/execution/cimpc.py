"""Contact-implicit MPC: the pushing MPCC itself re-solved over a receding horizon.

At every re-plan instant ``t_k = k h`` (``h`` the horizon's knot spacing, ``CIMPCSettings.knot``)
the controller fixes the start of the tracking MPCC (:func:`problems.pushing.transcription.build`
with ``tracking=True``: Euler, ``H`` knots, one slider) to the measured state and solves

    minimise    sum_{n<H} h (|q_n - q_plan(t_k + n h)|_Q^2 + |u_n - u_plan(t_k + n h)|_R^2)
                + |q_H - q_plan(t_k + H h)|_Q^2
    subject to  x_0 = the measured state, and the Euler transcription's dynamics, contact,
                friction and non-penetration rows with their complementarity pairs

with the pairs relaxed by ``scholtes`` at a fixed sigma (``CIMPCSettings.sigma``): one Ipopt
solve, no schedule and no polish. Nothing fixes the contact: each solve chooses the face, the
point and the mode (sticking, sliding, apart) anew. The plan's poses and controls are the
MPCC's parameters, so that from the plan's own state the plan is the solution. The start point
is the previous solve's, shifted by one knot (the first: the plan's). The first move ``u_0`` is
applied until the next instant; a solve that does not converge keeps the previous solve's
next move (a ``fallback``). Time stands still in the simulation while a solve runs; its wall
time is recorded per solve (``solve_times``).
"""

from __future__ import annotations

import bisect
import time
from dataclasses import dataclass, replace

import numpy as np

from problems.fields import check_field_types
from problems.scenario import Scenario
from study.execution.control import TVLQR, Tracking

DEFAULT_KNOT = 0.05  # s between re-plans, the horizon's knot spacing


@dataclass(frozen=True)
class CIMPCSettings:
    """``horizon``: knots of the re-solved MPCC; ``knot`` (s): their spacing and the re-plan period;
    ``sigma``: the scholtes relaxation of its pairs; ``friction``: its friction model;
    ``max_iter``: Ipopt's iteration limit per solve."""

    horizon: int = 10
    knot: float = DEFAULT_KNOT
    sigma: float = 1e-4
    scheme: str = "scholtes"
    friction: str = "seed"
    max_iter: int = 100
    pusher_weight: float = 10.0  # 1/m^2: the pusher's position against the plan's, as Q weighs the slider's
    start_velocity_weight: float = 1e6  # s^2/m^2: the soft start row's weight on |v_0 - v_measured|^2

    def __post_init__(self) -> None:
        check_field_types(self, "cimpc")
        if isinstance(self.horizon, bool) or self.horizon < 2:
            raise ValueError(f"cimpc.horizon: a number of knots >= 2, got {self.horizon!r}")
        for name in ("knot", "sigma", "start_velocity_weight", "pusher_weight"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"cimpc.{name}: must be a positive number, got {value!r}")
        if self.max_iter < 1:
            raise ValueError(f"cimpc.max_iter: >= 1, got {self.max_iter!r}")


class CIMPC(TVLQR):
    """The receding-horizon contact-implicit MPC of the module docstring, with the interface of
    :class:`TVLQR` (``step``, ``offset``, ``effort``) plus ``solve_times`` (s per re-solve),
    ``iterations`` (Ipopt's per re-solve) and ``fallbacks``."""

    name = "cimpc"

    def __init__(
        self,
        scenario: Scenario,
        rows: dict[str, np.ndarray],
        settings: CIMPCSettings | None = None,
        tracking: Tracking | None = None,
    ) -> None:
        from problems.pushing.transcription import build
        from problems.relaxation import relax

        self.settings = st = settings or CIMPCSettings()
        super().__init__(scenario, rows, tracking)
        H, h = st.horizon, st.knot
        horizon = scenario.with_(knots=H, horizon=H * h)
        self.mpcc = build(horizon, "euler", st.friction, tracking=True)
        self.nlp = relax(self.mpcc, st.scheme)
        from problems.pushing.model import PushingModel

        self._guess_model = PushingModel(self.mpcc.meta["scenario"])  # the start points' geometry
        self._x_block = self.mpcc.blocks["X"]
        self._rows = {k: np.asarray(v, float) for k, v in rows.items()}
        self._times = np.asarray(rows["t"], float)

    def reset(self) -> None:
        """A trial's state, new; the MPCC and its solver are shared by every copy."""
        super().reset()
        self.solve_times: list[float] = []
        self.iterations: list[int] = []
        self.fallbacks = 0
        self.statuses: list[str] = []
        self._k = -1
        self._solution: np.ndarray | None = None  # the last converged solve's point (MPCC variables)
        self._path = None  # its pusher path (scipy CubicHermiteSpline) and the instant it starts at
        self._moves_from = 0

    # ------------------------------------------------------------------ the plan at the horizon's knots
    def _row_forces(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The plan's side forces (normal, tangential; N) on the row at or before time t."""
        j = min(max(bisect.bisect_right(self._times, t) - 1, 0), len(self._times) - 1)
        M = len(self.scenario.vertices)
        fn = np.array([np.nan_to_num(self._rows.get(f"fn_{k}", np.zeros(len(self._times)))[j]) for k in range(M)])
        ft = np.array([np.nan_to_num(self._rows.get(f"ft_{k}", np.zeros(len(self._times)))[j]) for k in range(M)])
        return fn, ft

    def reference(self, t: float, x_measured: np.ndarray) -> np.ndarray:
        """The MPCC's parameters at re-plan time t: the plan's poses at the H + 1 knots and its
        controls at the first H (held at the plan's end beyond it), the measured velocities and
        their weight, then sigma."""
        H, h = self.settings.horizon, self.settings.knot
        knots = [self.plan_at(t + n * h) for n in range(H + 1)]
        poses = np.array([x[0:5] for x, _, _ in knots])  # the slider's pose and the pusher's position
        controls = np.array(
            [u if t + n * h < self.t_plan[-1] else np.zeros(2) for n, (_, u, _) in enumerate(knots[:H])]
        )
        st = self.settings
        return np.r_[
            poses.ravel(), controls.ravel(), st.pusher_weight, x_measured[5:], st.start_velocity_weight, st.sigma
        ]

    def _start_point(self, t: float, x_measured: np.ndarray) -> np.ndarray:
        """The solve's start: the previous solution shifted by one knot, else the plan at the
        horizon's knots, with x_0 the measured state."""
        from problems.pushing.guess import initial_guess

        H, h = self.settings.horizon, self.settings.knot
        if self._solution is not None and self._k == self._moves_from + 1:  # the last instant's solve converged
            blocks = self.mpcc.unpack(self._solution)
            shifted = {k: np.vstack([v[1:], v[-1:]]) for k, v in blocks.items() if k in ("X", "U", "lam", "ft")}
        else:
            X = np.array([self.plan_at(t + n * h)[0] for n in range(H + 1)])
            U = np.array([self.plan_at(t + n * h)[1] for n in range(H)])
            forces = [self._row_forces(t + n * h) for n in range(H)]
            shifted = {"X": X, "U": U, "lam": np.array([f[0] for f in forces]), "ft": np.array([f[1] for f in forces])}
        shifted["X"] = np.vstack([x_measured, shifted["X"][1:]])
        return initial_guess(self.mpcc, self._guess_model, overrides=shifted)

    # ------------------------------------------------------------------ the re-solve
    def solve(self, t: float, x_measured: np.ndarray):
        """The re-solve at time t from the measured state: its pusher path (a cubic Hermite in
        time through the knots' pusher positions and velocities) or None if Ipopt did not
        converge, its wall time (s) and its iterations."""
        from scipy.interpolate import CubicHermiteSpline

        import solvers

        x0 = self._start_point(t, x_measured)
        lbx, ubx = self.mpcc.lbx.copy(), self.mpcc.ubx.copy()
        start = self._x_block.indices[: len(x_measured)]  # knot 0: positions fixed, velocities the soft row's
        lbx[start[:5]] = ubx[start[:5]] = x_measured[:5]
        lbx[start[5:]], ubx[start[5:]] = -np.inf, np.inf
        nlp = self.nlp.with_bounds(
            lbx=np.r_[lbx, self.nlp.lbx[self.mpcc.nx :]], ubx=np.r_[ubx, self.nlp.ubx[self.mpcc.nx :]]
        )
        x0 = np.r_[np.clip(x0, lbx, ubx), self.nlp.x0[self.mpcc.nx :]]
        t0 = time.perf_counter()
        res = solvers.get("ipopt").solve(
            nlp,
            x0,
            self.reference(t, x_measured),
            options={"max_iter": self.settings.max_iter, "tol": 1e-6, "print_level": 0},
        )
        elapsed = time.perf_counter() - t0
        self.statuses.append(res.raw_status)
        if res.status != "converged" or not np.all(np.isfinite(res.x)):
            return None, elapsed, res.iterations
        self._solution = res.x[: self.mpcc.nx]
        X = self.mpcc.unpack(self._solution)["X"]
        times = t + self.settings.knot * np.arange(len(X))
        return CubicHermiteSpline(times, X[:, 3:5], X[:, 8:10], axis=0), elapsed, res.iterations

    def step(self, t: float, x_measured: np.ndarray) -> np.ndarray:
        """Advance the command over one control period from t: at a knot instant a re-solve; then
        the command's offset is the last converged solve's pusher path (a cubic Hermite through
        its knots' positions and velocities) less the plan's. The solve's states, not its Euler
        controls, make the command: explicit Euler moves the pusher h^2 u / 2 less per knot than
        the same controls do. Returns the acceleration added to the plan's."""
        if t >= self.t_plan[-1]:  # after the plan: hold the offset reached
            self.dv = np.zeros(2)
            return np.zeros(2)
        k = int(t / self.settings.knot + 1e-9)
        if k != self._k:
            self._k = k
            path, elapsed, iterations = self.solve(t, np.asarray(x_measured, float))
            self.solve_times.append(elapsed)
            self.iterations.append(iterations)
            if path is None:
                self.fallbacks += 1
            else:
                self._path, self._moves_from = path, k
        if self._path is None:
            return np.zeros(2)
        x_plan, u_plan, _ = self.plan_at(t)
        tq = min(t, self._path.x[-1])
        self.dp = self._path(tq) - x_plan[3:5]
        self.dv = self._path(tq, 1) - x_plan[8:10]
        du = self._path(tq, 2) - u_plan
        self.effort += float(du @ du) * self.tracking.period
        return du

    def _corner(self, t: float, x: np.ndarray) -> None:
        """No corner mode: the re-solve places the contact itself."""


def settings_for(horizon: int | None = None, period: float | None = None) -> CIMPCSettings:
    """The settings with ``horizon`` knots (None: the default) and knot spacing ``period``."""
    st = CIMPCSettings()
    return replace(st, **({"horizon": horizon} if horizon else {}), **({"knot": period} if period else {}))


__all__ = ["CIMPC", "CIMPCSettings", "settings_for"]
