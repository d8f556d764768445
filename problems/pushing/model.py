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

Several sliders (:class:`PushingModel`). With K sliders the state is
``x = [q_1 .. q_K, p, v_1 .. v_K, v_p]`` (``q_i = (x_i, y_i, theta_i)``, ``v_i`` its rates): the
one-slider state is its K = 1 case. Slider i's :class:`SliderModel` reads its own slices. Two
sliders a and b are kept apart by a separating line and touch at one point of both, where the
force between them is normal to that line (:meth:`PushingModel.pair_contact`).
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


def state_slices(index: int, count: int) -> tuple[slice, slice, slice, slice]:
    """Slider ``index``'s pose and velocity and the pusher's position and velocity in the state
    of ``count`` sliders, ``[q_1 .. q_K, p, v_1 .. v_K, v_p]`` (module docstring)."""
    nq = 3 * count + 2
    return (
        slice(3 * index, 3 * index + 3),
        slice(nq + 3 * index, nq + 3 * index + 3),
        slice(3 * count, 3 * count + 2),
        slice(nq + 3 * count, nq + 3 * count + 2),
    )


class SliderModel:
    """Geometry and mass data of one slider of a scenario (``index`` among its ``bodies``), with
    the expressions the transcriptions use, on the state of all its sliders."""

    def __init__(self, scenario, index: int = 0) -> None:
        from problems import geometry as geo

        body = scenario.bodies[index]
        self.scenario, self.body, self.index = scenario, body, index
        self.name = body.name
        self.V = np.asarray(body.vertices, float)
        self.t, self.n, self.L = geo.side_frames(self.V)
        self.r = np.asarray(body.support_points, float)
        self.N = np.asarray(body.support_loads, float)
        self.m = body.mass
        self.I = body.inertia
        self.mu_t = scenario.mu_table
        self.mu_p = scenario.mu_pusher
        self.radius = scenario.pusher_radius  # m
        self.M = len(self.V)  # sides
        self.S = len(self.r)  # support points
        self.q, self.v, self.p, self.vp = state_slices(index, len(scenario.bodies))

    # ------------------------------------------------------------------ contact geometry
    def pusher_in_body(self, x: ca.SX) -> ca.SX:
        """p_B = R(theta)^T (p - s) (m)."""
        return rot(x[self.q][2]).T @ (x[self.p] - x[self.q][0:2])

    def pusher_velocity_in_body(self, x: ca.SX) -> ca.SX:
        """d/dt p_B = R^T (v_p - v_s) - omega J p_B (m/s): the pusher's velocity seen from B."""
        v = x[self.v]
        return rot(x[self.q][2]).T @ (x[self.vp] - v[0:2]) - v[2] * (J @ self.pusher_in_body(x))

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
                w[-1] = w[-1] + self.radius * x[self.v][2]
        return ca.vertcat(*d), ca.vertcat(*c), ca.vertcat(*w)

    def push_force_body(self, lam: ca.SX, ft: ca.SX) -> ca.SX:
        """F_B = sum_k (-lambda_k n_k + f_k t_k) (N, body frame)."""
        return ca.DM(-self.n.T) @ lam + ca.DM(self.t.T) @ ft

    # ------------------------------------------------------------------ table friction
    def support_velocities(self, x: ca.SX) -> list[ca.SX]:
        """v_i = v_s + omega J R r_i (m/s, world frame) for each support point i."""
        R, v = rot(x[self.q][2]), x[self.v]
        return [v[0:2] + v[2] * (J @ (R @ ca.DM(ri))) for ri in self.r]

    def acceleration(
        self,
        x: ca.SX,
        u: ca.SX,
        lam: ca.SX,
        ft: ca.SX,
        fdir: ca.SX,
        x_fric: ca.SX | None = None,
        wrench: tuple[ca.SX, ca.SX] | None = None,
    ) -> ca.SX:
        """[a_s (2), alpha, a_p (2)]: slider and pusher accelerations.

        ``fdir`` (S x 2) are the friction direction variables ``d_i`` (world frame), so that
        ``f_i = -mu_t N_i d_i``; the lever arms ``R r_i`` use ``x_fric`` (default ``x``), the
        configuration whose velocity the friction opposes. ``wrench`` (world force (N), torque
        about the centre of mass (N m)) adds the other sliders' contact forces.
        """
        xf = x if x_fric is None else x_fric
        R = rot(x[self.q][2])
        Rf = rot(xf[self.q][2])
        fb = self.push_force_body(lam, ft)
        force = R @ fb
        torque = cross(self.pusher_in_body(x), fb)
        if self.radius:  # each side's force acts at p_B - r n_k (module docstring)
            torque = torque - self.radius * ca.sum1(ft)
        for i in range(self.S):
            fi = -self.mu_t * self.N[i] * fdir[i, :].T
            force = force + fi
            torque = torque + cross(Rf @ ca.DM(self.r[i]), fi)
        if wrench is not None:
            force, torque = force + wrench[0], torque + wrench[1]
        return ca.vertcat(force / self.m, torque / self.I, u)

    def state_derivative(self, x: ca.SX, u: ca.SX, lam: ca.SX, ft: ca.SX, fdir: ca.SX) -> ca.SX:
        """xdot = f(x, u, forces) for the continuous-time model of one slider (several:
        :meth:`PushingModel.state_derivative`)."""
        a = self.acceleration(x, u, lam, ft, fdir)
        return ca.vertcat(x[self.v], x[self.vp], a[0:3], a[3:5])


class PushingModel:
    """All sliders of a scenario on the state ``[q_1 .. q_K, p, v_1 .. v_K, v_p]``: the pusher's
    sides and supports in slider order, and the contacts between sliders (module docstring).

    The pusher's per-side quantities (``lam``, ``ft``, clearances) are concatenated slider after
    slider (``side_offsets``), the table's support points likewise (``support_offsets``); with
    one slider every expression is that slider's :class:`SliderModel` one.

    Every pair a < b of sliders (``pairs``) has, at each point where it is checked, a separating
    line ``n.y = c`` with ``n = (cos phi, sin phi)`` pointing from a to b, and one contact: a
    point ``y_a`` of a and a point ``y_b`` of b, convex combinations of their vertices with
    weights ``alpha`` and ``beta`` (columns ``alpha_offsets`` / ``beta_offsets`` per pair), and
    a force ``(f+ + f-) n + mu_s (f+ - f-) t`` on b at ``y_b`` (``t = J n``), the opposite on a
    at ``y_a``, that may act only where the two points coincide (the transcription's rows).
    """

    def __init__(self, scenario) -> None:
        self.scenario = scenario
        self.sliders = [SliderModel(scenario, i) for i in range(len(scenario.bodies))]
        self.K = len(self.sliders)
        self.nq = 3 * self.K + 2
        self.nx = 2 * self.nq
        self.p, self.vp = state_slices(0, self.K)[2:]
        self.side_offsets = np.cumsum([0] + [s.M for s in self.sliders])
        self.support_offsets = np.cumsum([0] + [s.S for s in self.sliders])
        self.M, self.S = int(self.side_offsets[-1]), int(self.support_offsets[-1])
        self.L = np.concatenate([s.L for s in self.sliders])
        self.mu_p, self.mu_s = scenario.mu_pusher, scenario.mu_slider
        self.pairs = [(a, b) for a in range(self.K) for b in range(a + 1, self.K)]
        self.P = len(self.pairs)
        self.alpha_offsets = np.cumsum([0] + [self.sliders[a].M for a, _ in self.pairs])
        self.beta_offsets = np.cumsum([0] + [self.sliders[b].M for _, b in self.pairs])

    def sides(self, index: int) -> slice:
        """Slider ``index``'s columns among the pusher's per-side quantities."""
        return slice(int(self.side_offsets[index]), int(self.side_offsets[index + 1]))

    def supports(self, index: int) -> slice:
        """Slider ``index``'s rows among the support points."""
        return slice(int(self.support_offsets[index]), int(self.support_offsets[index + 1]))

    def weights(self, j: int) -> tuple[slice, slice]:
        """Pair j's columns of the contact weights ``alpha`` (a's vertices) and ``beta`` (b's)."""
        oa, ob = self.alpha_offsets, self.beta_offsets
        return slice(int(oa[j]), int(oa[j + 1])), slice(int(ob[j]), int(ob[j + 1]))

    # ------------------------------------------------------------------ the pusher and the table
    def side_coordinates(self, x: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
        """``d_k, c_k, w_k`` of every slider's sides (:meth:`SliderModel.side_coordinates`)."""
        parts = [s.side_coordinates(x) for s in self.sliders]
        return tuple(ca.vertcat(*(p[j] for p in parts)) for j in range(3))  # type: ignore[return-value]

    def support_velocities(self, x: ca.SX) -> list[ca.SX]:
        """Every slider's support-point velocities (m/s, world), slider after slider."""
        return [v for s in self.sliders for v in s.support_velocities(x)]

    # ------------------------------------------------------------------ contacts between sliders
    def vertices_world(self, x: ca.SX, index: int) -> list[ca.SX]:
        """Slider ``index``'s vertices in the world frame (m)."""
        s = self.sliders[index]
        q = x[s.q]
        R = rot(q[2])
        return [q[0:2] + R @ ca.DM(v) for v in s.V]

    def point_velocity(self, x: ca.SX, index: int, y: ca.SX) -> ca.SX:
        """The velocity of slider ``index``'s material point at world point y (m/s)."""
        s = self.sliders[index]
        q, v = x[s.q], x[s.v]
        return v[0:2] + v[2] * (J @ (y - q[0:2]))

    def pair_contact(self, x: ca.SX, j: int, line: ca.SX, alpha: ca.SX, beta: ca.SX):
        """Pair j's contact at x: its points ``y_a = sum alpha_i P_i(a)``, ``y_b = sum beta_i
        P_i(b)`` (m, world), the line's normal n and tangent t, and the sliding velocity of b's
        point past a's along t, ``w = t.(v_b(y_b) - v_a(y_a))`` (m/s)."""
        a, b = self.pairs[j]
        phi = line[0]
        n = ca.vertcat(ca.cos(phi), ca.sin(phi))
        t = J @ n
        ya = sum(alpha[i] * P for i, P in enumerate(self.vertices_world(x, a)))
        yb = sum(beta[i] * P for i, P in enumerate(self.vertices_world(x, b)))
        w = ca.dot(t, self.point_velocity(x, b, yb) - self.point_velocity(x, a, ya))
        return ya, yb, n, t, w

    def separation(self, x: ca.SX, j: int, line: ca.SX) -> list[ca.SX]:
        """Pair j apart at x: ``c - n.P >= 0`` at every vertex P of a, ``n.P - c >= 0`` at every
        vertex of b (``line = (phi, c)``): two convex polygons are apart iff such a line exists."""
        a, b = self.pairs[j]
        n = ca.vertcat(ca.cos(line[0]), ca.sin(line[0]))
        return [line[1] - ca.dot(n, P) for P in self.vertices_world(x, a)] + [
            ca.dot(n, P) - line[1] for P in self.vertices_world(x, b)
        ]

    def contact_wrenches(self, x: ca.SX, contacts) -> list[tuple[ca.SX, ca.SX]]:
        """(world force (N), torque about the centre of mass (N m)) on each slider from the
        contacts between sliders; ``contacts`` holds per pair ``(line, alpha, beta, f+, f-)``:
        ``(f+ + f-) n + mu_s (f+ - f-) t`` on b at ``y_b``, the opposite on a at ``y_a``."""
        out = [(ca.SX.zeros(2), ca.SX.zeros(1)) for _ in range(self.K)]
        for j, (line, alpha, beta, fpos, fneg) in enumerate(contacts):
            a, b = self.pairs[j]
            ya, yb, n, t, _ = self.pair_contact(x, j, line, alpha, beta)
            force = (fpos + fneg) * n + self.mu_s * (fpos - fneg) * t
            qa, qb = x[self.sliders[a].q], x[self.sliders[b].q]
            out[b] = (out[b][0] + force, out[b][1] + cross(yb - qb[0:2], force))
            out[a] = (out[a][0] - force, out[a][1] - cross(ya - qa[0:2], force))
        return out

    # ------------------------------------------------------------------ dynamics
    def acceleration(
        self,
        x: ca.SX,
        u: ca.SX,
        lam: ca.SX,
        ft: ca.SX,
        fdir: ca.SX,
        x_fric: ca.SX | None = None,
        contacts=None,
    ) -> ca.SX:
        """``[a_1, alpha_1, .., a_K, alpha_K, a_p]``: each slider's :meth:`SliderModel.acceleration`
        under its sides' pusher forces, its supports' friction and the other sliders' contact
        forces (``contacts``, :meth:`contact_wrenches`) at ``x``."""
        wrenches = self.contact_wrenches(x, contacts) if contacts else [None] * self.K
        acc = []
        for s, wrench in zip(self.sliders, wrenches, strict=True):
            sides, sup = self.sides(s.index), self.supports(s.index)
            acc.append(s.acceleration(x, u, lam[sides], ft[sides], fdir[sup, :], x_fric, wrench)[0:3])
        return ca.vertcat(*acc, u)

    def state_derivative(self, x: ca.SX, u: ca.SX, lam: ca.SX, ft: ca.SX, fdir: ca.SX, contacts=None) -> ca.SX:
        """xdot = f(x, u, forces) for the continuous-time model."""
        a = self.acceleration(x, u, lam, ft, fdir, contacts=contacts)
        return ca.vertcat(x[self.nq : self.nx], a)
