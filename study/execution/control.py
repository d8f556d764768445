"""Feedback about a plan: time-varying LQR on the plan's contact modes.

The plan is the rows of ``trajectory.csv`` (time t, state x and control u of
:mod:`problems.pushing.model`, normal force ``fn_k`` per side). Its positions (slider pose,
pusher) are interpolated by the cubic Hermite through the rows' positions and velocities and
its velocities are that curve's derivative, so the reference is consistent (``qdot = v``);
a linear interpolation of both is not, and shows millimetres of phantom error mid-step that
the feedback would fight. The reference control is that curve's pusher acceleration, the
acceleration of the open-loop command; an Euler plan's own u is not (its positions follow
``p_{n+1} = p_n + h v_n``, so integrating its u gives another path, centimetres apart). Its contact mode at time t is the side with the largest planned normal force of the
last row at or before t, if that force exceeds ``FORCE_ON`` (N), else "no contact".
Sticking at a point is the same constraint whichever side carries it (the side's normal and
tangent span the plane), so the model has two modes, ``FREE`` and ``STICK``; the side matters
for the friction cone, which the linear model does not see.

Model per mode (the pusher's acceleration u is the input, as in the plan):

* no contact: the slider under table friction alone, ``xddot_p = u``;
* sticking: the pusher's position in the slider frame stays fixed, ``d^2 p_B / dt^2 = 0``.
  That row is affine in the contact force F_B (body frame), so the force that keeps the
  contact is the solution of a 2 x 2 linear system in x and u; the slider's acceleration
  follows with it. This is the
  linearisation consistent with the contact constraints (Posa, Kuindersma & Tedrake 2016):
  the constraint manifold of the mode is invariant under the linear model.

At a planned corner push the command has a corner mode (:meth:`TVLQR._corner`): the sphere
is not pinned across the push direction there, as the sticking model has it, so across that
direction the command follows the measured corner and only its part along it is the
feedback's. Across it the sphere drags the corner: a sideways speed relative to the corner
gives a sideways friction force of up to ``mu_p lambda``, which a second LQR, on the slider
alone with that force as its input, asks for. A first push at a corner is approached in the
slider's measured frame.

Table friction is the smoothed Coulomb law ``f_i = -mu_t N_i v_i / sqrt(|v_i|^2 + delta^2)``
(``SPEED_SMOOTHING``), which a linearisation needs. Along the plan the model is linearised,
``A = df/dx``, ``B = df/du``, and discretised over the control period ``dt`` with a zero-order
hold on u (the matrix exponential of ``[[A, B], [0, 0]] dt``); :func:`study.execution.lqr.tvlqr_gains`
gives the gains. The command is ``u = u_plan(t) - K(t) (x - x_plan(t))``, clipped to the
scenario's ``u_max``; the pusher's commanded motion is the plan's plus the double integral of
the correction ``u - u_plan``, so with zero gains it is the open-loop command exactly.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.interpolate import CubicHermiteSpline
from scipy.linalg import expm

from problems.fields import check_field_types
from problems.geometry import closest_boundary_point, wrap_angle
from problems.pushing.friction import SPEED_SMOOTHING
from problems.pushing.model import J, SliderModel, cross, rot
from problems.scenario import Scenario
from study.execution.contact import FORCE_ON, contact_normals, plan_offset
from study.execution.lqr import tvlqr_gains

FREE, STICK = 0, 1  # modes
STATE_COLUMNS = ("x_s", "y_s", "theta_s", "x_p", "y_p", "vx_s", "vy_s", "omega_s", "vx_p", "vy_p")


@dataclass(frozen=True)
class Tracking:
    """TVLQR weights on the deviation from the plan and the control period.

    ``q_pose`` weighs the slider's (x, y, theta) error (1/m^2, 1/m^2, 1/rad^2), ``q_velocity``
    its velocity error (s^2/m^2, ..., s^2/rad^2), ``q_pusher`` the pusher's position and
    velocity error; ``r`` the pusher acceleration correction (s^4/m^2); the final
    state weight is ``final_factor`` times the running one; ``period`` (s) is the control period.
    The corner mode's drag (:meth:`TVLQR._corner`): ``corner_q_pose`` weighs the slider's pose
    error and ``corner_r`` (1/N^2) the sideways force at the corner in its LQR, and
    ``corner_speed`` (m/s) is the sphere's sideways speed relative to the corner that asks for
    the full friction force ``mu_p lambda``."""

    q_pose: tuple[float, float, float] = (1e3, 1e3, 10.0)
    q_velocity: tuple[float, float, float] = (10.0, 10.0, 1.0)
    q_pusher: tuple[float, float] = (1.0, 0.1)
    r: float = 0.1
    final_factor: float = 10.0
    period: float = 0.002
    corner_q_pose: tuple[float, float, float] = (1e4, 1e4, 10.0)
    corner_r: float = 1e-2
    corner_speed: float = 0.01

    def __post_init__(self) -> None:
        check_field_types(self, "tracking")
        for name in ("q_pose", "q_velocity", "q_pusher", "corner_q_pose"):
            values = getattr(self, name)
            if not all(isinstance(v, int | float) and math.isfinite(v) and v >= 0 for v in values):
                raise ValueError(f"tracking.{name}: entries >= 0, got {values!r}")
        for name in ("r", "final_factor", "period", "corner_r", "corner_speed"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"tracking.{name}: must be > 0, got {v!r}")

    def Q(self) -> np.ndarray:
        p, v = self.q_pusher
        return np.diag([*self.q_pose, p, p, *self.q_velocity, v, v])


class ModeDynamics:
    """``xdot = f_mode(x, u)`` and its Jacobians for the modes ``FREE`` and ``STICK``."""

    def __init__(self, scenario: Scenario, speed_smoothing: float = SPEED_SMOOTHING) -> None:
        model = SliderModel(scenario)
        self.model = model
        x, u = ca.SX.sym("x", 10), ca.SX.sym("u", 2)
        vel = model.support_velocities(x)
        fdir = ca.vertcat(*[(v / ca.sqrt(ca.sumsqr(v) + speed_smoothing**2)).T for v in vel])  # S x 2
        zeros = ca.SX.zeros(model.M)

        def xdot(lam: ca.SX, ft: ca.SX) -> ca.SX:
            return model.state_derivative(x, u, lam, ft, fdir)

        def accel_pb(lam: ca.SX, ft: ca.SX) -> ca.SX:
            """d^2 p_B / dt^2 along xdot(lam, ft)."""
            vb = model.pusher_velocity_in_body(x)
            return ca.jacobian(vb, x) @ xdot(lam, ft)

        # sticking: F_B = (lambda_0, f_0) in side 0's frame (any side gives the same F_B space)
        f = ca.SX.sym("f", 2)
        e = ca.DM.zeros(model.M, 1)
        e[0] = 1
        lam, ft = e * f[0], e * f[1]
        row = accel_pb(lam, ft)  # affine in f
        G = ca.jacobian(row, f)
        f_stick = -ca.solve(G, ca.substitute(row, f, ca.DM.zeros(2)))
        modes = {FREE: xdot(zeros, zeros), STICK: ca.substitute(xdot(lam, ft), f, f_stick)}
        self._stick_force = ca.Function(
            "stick_force", [x, u], [ca.substitute(model.push_force_body(lam, ft), f, f_stick)]
        )
        # the slider alone, xs = (x, y, theta, vx, vy, omega), under a world force F at the body
        # point pb (a corner push's vertex): m a = F + sum_i f_i, I alpha = (R pb) x F + sum_i (R r_i) x f_i
        xs, force_w, pb = ca.SX.sym("xs", 6), ca.SX.sym("F", 2), ca.SX.sym("pb", 2)
        R = rot(xs[2])
        force, torque = force_w, cross(R @ pb, force_w)
        for ri, Ni in zip(model.r, model.N, strict=True):
            vi = xs[3:5] + xs[5] * (J @ (R @ ca.DM(ri)))
            fi = -model.mu_t * Ni * vi / ca.sqrt(ca.sumsqr(vi) + speed_smoothing**2)
            force, torque = force + fi, torque + cross(R @ ca.DM(ri), fi)
        xsdot = ca.vertcat(xs[3:6], force / model.m, torque / model.I)
        self._pushed = ca.Function(
            "pushed", [xs, force_w, pb], [xsdot, ca.jacobian(xsdot, xs), ca.jacobian(xsdot, force_w)]
        )
        self.functions = {
            k: ca.Function(f"mode_{k}", [x, u], [fx, ca.jacobian(fx, x), ca.jacobian(fx, u)]) for k, fx in modes.items()
        }

    def stick_force(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """F_B (N, body frame): the pusher's force on the slider that keeps the sticking contact
        at state x under the pusher acceleration u."""
        return np.asarray(self._stick_force(x, u)).ravel()

    def pushed(self, xs: np.ndarray, force: np.ndarray, point: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(f, A, B) of the slider alone (xs = x, y, theta, vx, vy, omega) under the world force
        ``force`` (N) at the body point ``point`` (m): ``xs_dot = f``, A = df/dxs, B = df/dF."""
        f, A, B = self._pushed(xs, force, point)
        return np.asarray(f).ravel(), np.asarray(A), np.asarray(B)

    def linear(self, mode: int, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(f, A, B) of ``mode`` at (x, u)."""
        f, A, B = self.functions[mode](x, u)
        return np.asarray(f).ravel(), np.asarray(A), np.asarray(B)


def plan_arrays(rows: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t, X, U, mode) from trajectory rows: X the 10 state columns, U (ux, uy) with the last
    row's missing control taken from the row before, mode ``STICK`` where a side carries more
    than ``FORCE_ON``, else ``FREE``."""
    t = np.asarray(rows["t"], float)
    X = np.column_stack([np.asarray(rows[c], float) for c in STATE_COLUMNS])
    U = np.column_stack([np.asarray(rows[c], float) for c in ("ux", "uy")])
    for j in range(len(U)):
        if not np.all(np.isfinite(U[j])):
            U[j] = U[j - 1] if j else 0.0
    sides = sorted((c for c in rows if c.startswith("fn_")), key=lambda c: int(c[3:]))
    fn = np.column_stack([np.nan_to_num(np.asarray(rows[c], float)) for c in sides])
    mode = np.where(fn.max(axis=1) > FORCE_ON, STICK, FREE)
    return t, X, U, mode


class TVLQR:
    """Time-varying LQR about a plan (see module docstring); ``command`` gives the pusher's
    desired state [x, y, vx, vy] at time t from the measured state x (10 entries)."""

    name = "tvlqr"

    def __init__(self, scenario: Scenario, rows: dict[str, np.ndarray], tracking: Tracking | None = None) -> None:
        self.scenario = scenario
        self.tracking = tr = tracking or Tracking()
        self.t_plan, self.X_plan, self.U_plan, self.mode_plan = plan_arrays(rows)
        self._q = CubicHermiteSpline(self.t_plan, self.X_plan[:, 0:5], self.X_plan[:, 5:10], axis=0)
        self._plan_memo: tuple[float, tuple[np.ndarray, np.ndarray, int]] | None = None
        self._v = self._q.derivative()
        self._a = self._v.derivative()
        dyn = ModeDynamics(scenario)
        self._model = dyn.model
        T = self.t_plan[-1]
        self.times = np.arange(0.0, T - 1e-12, tr.period)  # control instants
        self.A_d, self.B_d = [], []  # the discretised linear model per control instant
        nx, nu = 10, 2
        for t in self.times:
            x, u, mode = self.plan_at(t)
            _, A, B = dyn.linear(mode, x, u)
            M = np.zeros((nx + nu, nx + nu))
            M[:nx, :nx], M[:nx, nx:] = A, B
            E = expm(M * tr.period)
            self.A_d.append(E[:nx, :nx])
            self.B_d.append(E[:nx, nx:])
        Q = tr.Q()
        self.K, self.P = tvlqr_gains(self.A_d, self.B_d, Q, tr.r * np.eye(nu), tr.final_factor * Q)
        # corner pushes: rows where more than one side carries the planned force, the direction of
        # the sphere's centre from the plan's point (world), and whether the first push is one
        n_rows = len(self.t_plan)
        fn, ft = (
            np.column_stack(
                [np.nan_to_num(np.asarray(rows.get(f"{c}_{k}", np.zeros(n_rows)), float)) for k in range(dyn.model.M)]
            )
            for c in ("fn", "ft")
        )
        self.corner_row = (fn > FORCE_ON).sum(axis=1) > 1
        self.normals = contact_normals(scenario, rows)
        pushing = np.flatnonzero(fn.max(axis=1) > FORCE_ON)
        self.first_push = self.t_plan[pushing[0]] if len(pushing) else np.inf
        self.corner_first = bool(len(pushing) and self.corner_row[pushing[0]])
        self._corner_gains(dyn, fn, ft)
        self.reset()

    def _corner_gains(self, dyn: ModeDynamics, fn: np.ndarray, ft: np.ndarray) -> None:
        """The corner drag's LQR: the slider alone (:meth:`ModeDynamics.pushed`) under the plan's
        force at the corner plus a sideways force ``f_s`` (N) along ``(-n_y, n_x)``, the input,
        zero-order hold over the control period, no input off the corner rows; its gains
        ``K_corner`` (1 x 6 per control instant) and the plan's push force ``push_force`` (N)."""
        tr, model = self.tracking, dyn.model
        self.push_force = np.zeros(len(self.times))
        if not self.corner_row.any():  # no corner push: no drag
            self.K_corner = np.zeros((len(self.times), 1, 6))
            return
        A_d, B_d = [], []
        for i, t in enumerate(self.times):
            x, row = self.plan_at(t)[0], self.row_at(t)
            R = _rot(x[2])
            force = R @ (ft[row] @ model.t - fn[row] @ model.n) if self.corner_row[row] else np.zeros(2)
            _, A, B_force = dyn.pushed(x[[0, 1, 2, 5, 6, 7]], force, R.T @ (x[3:5] - x[0:2]))
            n = self.normals[:, row]
            B = B_force @ np.array([[-n[1]], [n[0]]]) if self.corner_row[row] else np.zeros((6, 1))
            self.push_force[i] = float(np.linalg.norm(force))
            M = np.zeros((7, 7))
            M[:6, :6], M[:6, 6:] = A, B
            E = expm(M * tr.period)
            A_d.append(E[:6, :6])
            B_d.append(E[:6, 6:])
        Q = np.diag([*tr.corner_q_pose, *tr.q_velocity])
        self.K_corner, _ = tvlqr_gains(A_d, B_d, Q, tr.corner_r * np.eye(1), tr.final_factor * Q)

    def reset(self) -> None:
        """A trial's state, new. Trials run on shallow copies of one built controller
        (:func:`study.execution.simulator.trials`), so everything a step changes is set here and
        replaced, never changed in place."""
        self.dp = np.zeros(2)  # the command's offset from the plan's pusher path (m, m/s)
        self.dv = np.zeros(2)
        self._at_corner = False
        self.slip = 0.0  # m: the sphere's sideways offset from the corner that the drag built up
        self.last_t = 0.0
        self.effort = 0.0  # integral of |u - u_plan|^2 dt (m^2/s^3)

    def offset(self) -> np.ndarray:
        """The pusher command's offset from the plan's path for the coming period:
        [dx, dy, dvx, dvy] (m, m/s)."""
        return np.concatenate((self.dp, self.dv))

    def row_at(self, t: float) -> int:
        """The last plan row at or before time t (clipped to the plan)."""
        return min(max(bisect.bisect_right(self.t_plan, t) - 1, 0), len(self.t_plan) - 1)

    def plan_at(self, t: float) -> tuple[np.ndarray, np.ndarray, int]:
        """Planned state (Hermite in time between rows), control (its pusher acceleration) and
        mode at time t."""
        t = min(max(float(t), float(self.t_plan[0])), float(self.t_plan[-1]))
        if self._plan_memo is not None and self._plan_memo[0] == t:  # a control step asks 2-3 times
            x, u, mode = self._plan_memo[1]
            return x.copy(), u.copy(), mode
        x = np.concatenate([self._q(t), self._v(t)])
        u = np.asarray(self._a(t), float)[3:5]
        mode = int(self.mode_plan[self.row_at(t)])
        self._plan_memo = (t, (x.copy(), u.copy(), mode))
        return x, u, mode

    def deviation(self, t: float, x_measured: np.ndarray) -> tuple[int, np.ndarray, np.ndarray]:
        """(control instant n, planned control u_plan, deviation x - x_plan with the angle's
        wrapped to [-pi, pi)) at time t."""
        n = min(int(t / self.tracking.period + 1e-9), len(self.A_d) - 1)
        x_plan, u_plan, _ = self.plan_at(t)
        dx = np.asarray(x_measured, float) - x_plan
        dx[2] = wrap_angle(dx[2])
        return n, u_plan, dx

    def correction(self, t: float, x_measured: np.ndarray) -> np.ndarray:
        """``u - u_plan`` (m/s^2) at time t: ``-K (x - x_plan)``, with u clipped to u_max."""
        if t >= self.t_plan[-1]:
            return np.zeros(2)
        n, u_plan, dx = self.deviation(t, x_measured)
        u = np.minimum(np.maximum(u_plan - self.K[n] @ dx, -self.scenario.u_max), self.scenario.u_max)
        return u - u_plan

    def contact_point(self, x: np.ndarray, radius: float) -> np.ndarray:
        """The measured state with the pusher's centre replaced by the point of the slider's
        boundary closest to it, if the centre is within ``2 radius`` of the boundary (the
        model's pusher is a point: the sphere touches the slider there); farther away, the
        centre moved ``radius`` towards that point."""
        x = np.asarray(x, float).copy()
        if radius <= 0:
            return x
        c, s = np.cos(x[2]), np.sin(x[2])
        R = np.array([[c, -s], [s, c]])
        pb = R.T @ (x[3:5] - x[0:2])
        best, dist = closest_boundary_point(self._model.V, pb)
        if dist > 2 * radius:
            best = pb + radius * (best - pb) / dist
        x[3:5] = x[0:2] + R @ best
        return x

    def step(self, t: float, x_measured: np.ndarray) -> np.ndarray:
        """Advance the command over one control period from t; returns the correction applied."""
        if t >= self.t_plan[-1]:  # after the plan: hold the offset the feedback reached
            self.dv = np.zeros(2)
            return np.zeros(2)
        du = self.correction(t, x_measured)
        dt = self.tracking.period
        self.dp = self.dp + self.dv * dt + du * dt**2 / 2
        self.dv = self.dv + du * dt
        self.effort += float(du @ du) * dt
        self._corner(t, np.asarray(x_measured, float))
        return du

    def _corner(self, t: float, x: np.ndarray) -> None:
        """The corner mode of the command. At a corner the sphere is not pinned across the push
        direction n, as the sticking model has it (docs/execution.md). So while the plan pushes
        at a corner the offset keeps the feedback's part along n and follows the measured corner
        across it, plus a drag: the sphere moves sideways relative to the corner at

            v_s = corner_speed * clip(f_s / (mu_p |F_plan|), -1, 1),   f_s = -K_corner e_slider,

        so that its friction pulls the corner sideways with up to ``mu_p lambda`` where the
        corner LQR (:meth:`_corner_gains`) asks for the sideways force f_s; its integral is
        ``slip``. Before a first push at a corner the pusher aims at the plan's point on the
        measured slider; leaving a corner it keeps its place and drops the offset's speed."""
        row = self.row_at(t)
        x_plan = self.plan_at(t)[0]
        at_corner = bool(self.corner_row[row])
        if at_corner:
            n = self.normals[:, row]
            across = np.array([-n[1], n[0]])
            if not self._at_corner:
                self.slip = 0.0
            k, _, dx = self.deviation(t, x)
            f_side = -float((self.K_corner[k] @ dx[[0, 1, 2, 5, 6, 7]])[0])  # the slider's deviation
            cap = self.scenario.mu_pusher * max(self.push_force[k], FORCE_ON)
            v_side = self.tracking.corner_speed * min(max(f_side / cap, -1.0), 1.0)
            self.slip += v_side * self.tracking.period
            self.dp = (self.dp @ n) * n + ((x[3:5] - x_plan[3:5]) @ across + self.slip) * across
            self.dv = (self.dv @ n) * n + ((x[8:10] - x_plan[8:10]) @ across + v_side) * across
        elif self._at_corner:
            self.dv = np.zeros(2)
        elif self.corner_first and t < self.first_push:
            th, th_plan = x[2], x_plan[2]
            on_slider = _rot(th_plan).T @ (x_plan[3:5] - x_plan[0:2])  # the plan's pusher point, body frame
            normal = self.normals[:, row]
            self.dp = (
                x[0:2] + _rot(th) @ on_slider - x_plan[3:5] + plan_offset(self.scenario) * (_rot(th - th_plan) @ normal - normal)
            )
            self.dv = np.zeros(2)
        self._at_corner = at_corner


def _rot(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


__all__ = ["FORCE_ON", "FREE", "STICK", "ModeDynamics", "TVLQR", "Tracking", "plan_arrays"]
