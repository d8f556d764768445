"""Planar pusher-slider mechanics as CasADi expressions (SI units).

Frames and symbols
------------------
World frame W, slider body frame B with origin at the centre of mass, rotated by
``theta``: ``R(theta) = [[c, -s], [s, c]]`` maps B-vectors to W. ``J = [[0, -1], [1, 0]]``
so that ``omega x r = omega J r`` in the plane. Cross products are signed:
``a x b = a_x b_y - a_y b_x``.

State ``x = [x_s, y_s, theta_s, x_p, y_p, vx_s, vy_s, omega_s, vx_p, vy_p]`` (m, rad, m/s,
rad/s); control ``u = [ux, uy]`` is the pusher's acceleration (m/s^2).

Slider dynamics (Newton-Euler, correcting the seed's errata by keeping signs)::

    m  a_s   = R F_B + sum_i f_i                              (N)
    I  alpha = (p_B x F_B) + sum_i (R r_i) x f_i                 (N m)
    f_i      = -mu_t N_i v_i / |v_i|,   v_i = v_s + omega J R r_i  (Coulomb, support i)

where ``F_B = sum_k (-lambda_k n_k + f_k t_k)`` is the pusher force in B on side k (normal
``lambda_k >= 0`` pushing inward, tangential ``f_k`` along the side tangent ``t_k``), applied
at the pusher's body-frame position ``p_B = R^T (p - s)``. The seed wrote
``|r x F|`` and ``r_perp |theta_dot|``, which lose the sign of the torque and of the
rotational velocity; here both are signed.

Pusher radius r (``[pusher] radius``, default 0: the paper's point). The pusher is a disk of
radius r that translates without turning; ``p`` is its centre. On side k it touches the side at
``p_B - r n_k``, so (with ``t_k . J n_k = 1`` and ``n_k x t_k = 1`` for the outward normal
``n_k = (t_ky, -t_kx)`` of a CCW polygon):

* the clearance from side k's line is ``d_k = n_k . (p_B - v_k) - r``;
* the disk's surface slides along the side at ``w_k = t_k . dp_B/dt + r omega`` (a disk whose
  centre is fixed in B slides when B turns);
* the moment about the centre of mass is ``(p_B - r n_k) x F_k = p_B x F_k - r f_k``.

With r = 0 the expressions are the point pusher's, term for term.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

J = ca.DM([[0.0, -1.0], [1.0, 0.0]])

# state indices
POSE = slice(0, 3)
PUSHER = slice(3, 5)
VEL = slice(5, 8)
PUSHER_VEL = slice(8, 10)
STATE_NAMES = ("x_s", "y_s", "theta_s", "x_p", "y_p", "vx_s", "vy_s", "omega_s", "vx_p", "vy_p")


def rot(theta: ca.SX) -> ca.SX:
    """R(theta) as a CasADi 2x2 matrix."""
    c, s = ca.cos(theta), ca.sin(theta)
    return ca.vertcat(ca.horzcat(c, -s), ca.horzcat(s, c))


def cross(a: ca.SX, b: ca.SX) -> ca.SX:
    """Signed planar cross product ``a_x b_y - a_y b_x``."""
    return a[0] * b[1] - a[1] * b[0]


class SliderModel:
    """Geometry and mass data of one scenario, with the expressions the transcriptions use."""

    def __init__(self, scenario) -> None:
        from problems import geometry as geo

        self.scenario = scenario
        self.V = np.asarray(scenario.vertices, float)
        self.t, self.n, self.L = geo.side_frames(self.V)
        self.r = np.asarray(scenario.support_points, float)
        self.N = np.asarray(scenario.support_loads, float)
        self.m = scenario.mass
        self.I = scenario.inertia
        self.mu_t = scenario.mu_table
        self.mu_p = scenario.mu_pusher
        self.radius = scenario.pusher_radius  # m
        self.M = len(self.V)  # sides
        self.S = len(self.r)  # support points

    # ------------------------------------------------------------------ contact geometry
    def pusher_in_body(self, x: ca.SX) -> ca.SX:
        """p_B = R(theta)^T (p - s) (m)."""
        return rot(x[2]).T @ (x[PUSHER] - x[0:2])

    def pusher_velocity_in_body(self, x: ca.SX) -> ca.SX:
        """d/dt p_B = R^T (v_p - v_s) - omega J p_B (m/s): the pusher's velocity seen from B."""
        return rot(x[2]).T @ (x[PUSHER_VEL] - x[5:7]) - x[7] * (J @ self.pusher_in_body(x))

    def side_coordinates(self, x: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
        """Per side k: the pusher's clearance from its line ``d_k = n_k.(p_B - v_k) - r`` (m, > 0
        outside), coordinate along it from its midpoint ``c_k = t_k.(p_B - v_k) - L_k/2`` (m), and
        the tangential sliding velocity of the pusher's surface ``w_k = t_k . dp_B/dt + r omega``
        (m/s); r is the pusher's radius (module docstring)."""
        pb = self.pusher_in_body(x)
        vb = self.pusher_velocity_in_body(x)
        d, c, w = [], [], []
        for k in range(self.M):
            rel = pb - self.V[k]
            d.append(ca.dot(ca.DM(self.n[k]), rel))
            c.append(ca.dot(ca.DM(self.t[k]), rel) - self.L[k] / 2)
            w.append(ca.dot(ca.DM(self.t[k]), vb))
            if self.radius:  # the disk's surface, not its centre (the point pusher: no terms)
                d[-1] = d[-1] - self.radius
                w[-1] = w[-1] + self.radius * x[7]
        return ca.vertcat(*d), ca.vertcat(*c), ca.vertcat(*w)

    def push_force_body(self, lam: ca.SX, ft: ca.SX) -> ca.SX:
        """F_B = sum_k (-lambda_k n_k + f_k t_k) (N, body frame)."""
        return ca.DM(-self.n.T) @ lam + ca.DM(self.t.T) @ ft

    # ------------------------------------------------------------------ table friction
    def support_velocities(self, x: ca.SX) -> list[ca.SX]:
        """v_i = v_s + omega J R r_i (m/s, world frame) for each support point i."""
        R = rot(x[2])
        return [x[5:7] + x[7] * (J @ (R @ ca.DM(ri))) for ri in self.r]

    def acceleration(
        self, x: ca.SX, u: ca.SX, lam: ca.SX, ft: ca.SX, fdir: ca.SX, x_fric: ca.SX | None = None
    ) -> ca.SX:
        """[a_s (2), alpha, a_p (2)]: slider and pusher accelerations.

        ``fdir`` (S x 2) are the friction direction variables ``d_i`` (world frame), so that
        ``f_i = -mu_t N_i d_i``; the lever arms ``R r_i`` use ``x_fric`` (default ``x``), the
        configuration whose velocity the friction opposes.
        """
        xf = x if x_fric is None else x_fric
        R = rot(x[2])
        Rf = rot(xf[2])
        fb = self.push_force_body(lam, ft)
        force = R @ fb
        torque = cross(self.pusher_in_body(x), fb)
        if self.radius:  # each side's force acts at p_B - r n_k (module docstring)
            torque = torque - self.radius * ca.sum1(ft)
        for i in range(self.S):
            fi = -self.mu_t * self.N[i] * fdir[i, :].T
            force = force + fi
            torque = torque + cross(Rf @ ca.DM(self.r[i]), fi)
        return ca.vertcat(force / self.m, torque / self.I, u)

    def state_derivative(self, x: ca.SX, u: ca.SX, lam: ca.SX, ft: ca.SX, fdir: ca.SX) -> ca.SX:
        """xdot = f(x, u, forces) for the continuous-time model."""
        a = self.acceleration(x, u, lam, ft, fdir)
        return ca.vertcat(x[5:8], x[8:10], a[0:3], a[3:5])
