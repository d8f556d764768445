"""The pushing task as an MPCC: Euler direct transcription or Hermite-Simpson collocation.

Contact model (exact for any convex polygon; a point that satisfies it with zero
relaxation is physically valid), at every contact point c (Euler: the force of step n,
acting over [t_n, t_{n+1}], at the configuration x_{n+1}; collocation: knots 0..N and
interval midpoints, forces linear in time between knots), for every side k:

    lambda_k >= 0,  |f_k| <= mu_p lambda_k                        (friction cone)
    gap_k >= |d_k|,  gap_k >= |c_k| - L_k/2                      (gap_k = 0  <=>  on segment k)
    slip_k >= h |w_k|                           (sliding distance over a knot spacing h, m)
    0 <= lambda_k  perp  gap_k >= 0,   0 <= lambda_k  perp  slip_k >= 0

so a side can push only while the pusher lies on that side's segment and does not slide
along it (seed III.C-D). Non-penetration at every knot (and midpoint): the pusher is
outside the convex polygon iff ``max_k d_k >= 0``, written exactly and smoothly with
simplex weights ``w >= 0, sum_k w_k = 1, sum_k w_k d_k >= 0``. The slacks ``gap`` and
``slip`` have finite upper bounds (:func:`workspace_bounds`): a workspace limit.

Table friction at support point i, ``f_i = -mu_t N_i d_i`` with direction variables
``d_i`` (world frame) tied to the point velocity v_i:

* ``friction="seed"`` (seed VI.A): ``v_i = d_i s_i, |d_i|^2 <= 1, s_i = |v_i|_delta``. The
  row ``|d_i|^2 <= 1`` is implied (``|v|_delta >= |v|``, so ``|d_i| = |v_i| / s_i <= 1``). With
  ``"sqrt"`` it is never active (``|d_i| < 1``) and is kept. With ``"huber"`` it is not
  written: it would be active whenever ``|v_i| >= delta``, and its gradient is then
  ``-(2 / s_i) (vhat_i' grad(v_i - d_i s_i) + grad(s_i - |v_i|))``: LICQ and MFCQ fail and the
  multipliers have an unbounded ray (``tests/planning/test_solve.py`` checks the rank). The seed's
  ``|v_i|`` is not differentiable at 0, and the exact alternatives ``s_i^2 = |v_i|^2`` (zero
  gradient at rest) and ``s_i = d_i . v_i`` (an unrelaxed complementarity in disguise) fail
  (docs/modelling.md).
  So the seed formulation smooths the speed, ``d_i = v_i / |v_i|_delta`` (the regularised
  Coulomb law, exact as delta -> 0; creep below ~delta, no true sticking), in one of two
  shapes (:func:`smoothed_speed`, ``smoothing=``):

  - ``"sqrt"``: ``|v|_delta = sqrt(|v|^2 + delta^2)`` (default with Euler);
  - ``"huber"``: ``|v|`` for ``|v| >= delta``, ``(|v|^2 + delta^2) / (2 delta)`` below
    (default with collocation): exact Coulomb above delta, so the plan's friction is the
    replay's wherever the slider moves faster than delta.

  With Euler ``"sqrt"`` is the default: ``"huber"`` took several times the Ipopt iterations
  there (docs/modelling.md). Default delta = ``SPEED_SMOOTHING`` = 1e-3 m/s.
* ``friction="complementarity"`` (maximum dissipation): ``v_i = gamma_i d_i``,
  ``0 <= gamma_i perp 1 - |d_i|^2 >= 0``; these pairs join the MPCC's pairs.

With complementarity ``v_i != 0`` forces ``d_i = v_i/|v_i|`` and ``v_i = 0`` leaves ``d_i``
anywhere in the unit disk (static friction). Where the task fixes the slider's velocity to zero
(the start, and the goal with ``rest_at_goal``) the link rows would have zero gradient and
the friction would be free in its disk, which the optimiser uses to push. So friction is
tied to the velocity it acts against over the step: with Euler the friction of step n is
tied to the velocity at the END of the step, ``v_{n+1}`` (as time-stepping methods do; the
last step, ending at rest by constraint, keeps static friction ``|d_i|^2 <= 1``); with
collocation a rest knot takes the friction of the adjacent midpoint (the one-sided limit
of the motion next to it); free friction at the rest knots gives valid plans that drift
in the force replay (docs/modelling.md).

At a collocation midpoint the contact force is the mean of the two knot forces; its pairs
are written per knot force, ``lambda_n perp gap_c`` and ``lambda_{n+1} perp gap_c`` (the same
condition, as both are >= 0, without redundant sign rows that make the relaxed NLP degenerate).

Dynamics. Euler (seed IV.A), with friction implicit in velocity and the contact at the end
of the step::

    q_{n+1}  = q_n + h v_n,               p_{n+1} = p_n + h vp_n
    v_{n+1}  = v_n + h a_s(q_{n+1}, F_n; friction(v_{n+1})),   vp_{n+1} = vp_n + h u_n

with F_n's complementarity, cone and no-slip rows written at x_{n+1}, as time-stepping
methods impose contact at the new configuration. With the seed's contact at x_n
(``euler_contact="start"``: ``a_s(q_n, F_n; ...)`` with the friction's lever arms at q_{n+1},
rows at x_n) the force of a step is checked only where the step starts, so the optimiser
kicks the slider with a standing pusher; such plans are still the better start for
collocation (docs/modelling.md). With ``substitute_next_state`` the rows of step n are
written at the dynamics' right-hand side ``F(x_n, u_n)`` instead of at the variable x_{n+1}
(the stage form FATROP reads, with ``layout="stages"``; docs/modelling.md).

Hermite-Simpson collocation, separated form, on intervals of lengths ``h_n`` (``mesh``;
default N equal ones). Knots n = 0..N carry states x_n, controls u_n and forces F_n; the
midpoint of interval n carries its own state x_c and its own control u_c (piecewise-quadratic
control, Kelly 2017 sec. 4), and the force F_c = (F_n + F_{n+1})/2::

    x_c    = (x_n + x_{n+1})/2 + h_n (f_n - f_{n+1})/8
    xdot_c = 3 (x_{n+1} - x_n)/(2 h_n) - (f_n + f_{n+1})/4  =  f(x_c, u_c, F_c)

with ``f_n = f(x_n, u_n, F_n)``. A midpoint control of its own is what lets sticking contact
on a turning slider be consistent: with the seed's first-order hold ``u_c = (u_n + u_{n+1})/2``
sticking at both knots and the midpoint leaves one condition per interval on the slider's
contact-point acceleration that no contact force can meet
(``tests/problems/test_collocation_contact.py`` solves such a push only with ``u_c`` free).
(The seed's printed cubic coefficient ``b`` is inconsistent with these midpoint formulas,
which follow from the Hermite conditions; we use the midpoint formulas.)

Several sliders (:class:`~problems.pushing.model.PushingModel`). The pusher's rows above are
written for every slider's sides, and its non-penetration with one simplex per slider. At every
contact point c each pair (a, b) of sliders has a separating line ``(phi, c_line, c_other)``,
contact weights ``alpha`` (a's vertices) and ``beta`` (b's), cone-edge forces ``f+, f- >= 0``
(at the force knots, means at midpoints) and slacks::

    c_line - n.P >= 0 (P of a),   n.P - c_line >= 0 (P of b)          (apart, at c)
    the same with c_other at the other end of the motion (Euler: the step's other knot;
    collocation: the next point), so that no slider passes through another between points
    sum alpha = sum beta = 1,   gap >= |y_a - y_b|,   s+ - s- = h w
    0 <= f+- perp gap >= 0,   0 <= f+ perp s+ >= 0,   0 <= f- perp s- >= 0

with ``y_a = sum alpha_i P_i(a)``, ``y_b = sum beta_i P_i(b)`` and ``w`` b's sliding velocity
past a along the line's tangent; the force ``(f+ + f-) n + mu_s (f+ - f-) t`` acts on b at
``y_b`` and its opposite on a at ``y_a``. The cost sums every slider's pose error. With one
slider none of these rows is written.

Cost (seed IV.A): ``sum_{n<N} (e_n'Q e_n + u_n'R u_n) h + e_N'Q e_N`` with ``e_n`` the slider
pose error to the goal (Euler); collocation integrates the same running cost by Simpson's
rule, ``sum_n h_n/6 (l_n + 4 l_c + l_{n+1})``, plus the same terminal term. Start state fixed;
final pose inside the goal tolerance box; with ``rest_at_goal`` the slider's final velocity is zero.
"""

from __future__ import annotations

import copy
from collections import OrderedDict
from typing import Literal

import casadi as ca
import numpy as np

from problems.mpcc import MPCC
from problems.pushing.friction import SMOOTHINGS, SPEED_SMOOTHING, smoothed_speed
from problems.pushing.guess import initial_guess
from problems.pushing.model import PushingModel
from problems.scenario import Scenario
from problems.stages import row_order, variable_order
from problems.variables import VariableLayout

Transcription = Literal["euler", "collocation"]
Friction = Literal["seed", "complementarity"]
TRANSCRIPTIONS = ("euler", "collocation")
FRICTIONS = ("seed", "complementarity")
EulerContact = Literal["end", "start"]
EULER_CONTACTS = ("end", "start")
Layout = Literal["blocks", "stages"]
LAYOUTS = ("blocks", "stages")
DEFAULT_SMOOTHING = {"euler": "sqrt", "collocation": "huber"}  # measured choices, see module docstring


class _Constraints:
    """Accumulates constraint rows with their bounds and complementarity pairs."""

    def __init__(self) -> None:
        self.g: list[ca.SX] = []
        self.lb: list[float] = []
        self.ub: list[float] = []
        self.G: list[ca.SX] = []
        self.H: list[ca.SX] = []
        self.labels: list[str] = []
        self.rows: list[str] = []  # one label per constraint row, for diagnostics
        self.tag = ""

    def eq(self, e: ca.SX) -> None:
        self.add(e, 0.0, 0.0)

    def geq(self, e: ca.SX, lo: float = 0.0) -> None:
        self.add(e, lo, np.inf)

    def add(self, e: ca.SX, lo: float, hi: float) -> None:
        e = ca.vec(e)
        self.g.append(e)
        self.lb += [lo] * e.numel()
        self.ub += [hi] * e.numel()
        self.rows += [self.tag] * e.numel()

    def pair(self, G: ca.SX, H: ca.SX, label: str) -> None:
        G, H = ca.vec(G), ca.vec(H)
        self.G.append(G)
        self.H.append(H)
        self.labels += [label] * G.numel()


def hermite_midpoint(xn, xn1, fn, fn1, h):
    """State of the cubic Hermite interpolant at mid-interval: (x_n + x_{n+1})/2 + h (f_n - f_{n+1})/8."""
    return (xn + xn1) / 2 + h * (fn - fn1) / 8


def hermite_midpoint_slope(xn, xn1, fn, fn1, h):
    """Slope of that interpolant at mid-interval: 3 (x_{n+1} - x_n)/(2h) - (f_n + f_{n+1})/4."""
    return 3 * (xn1 - xn) / (2 * h) - (fn + fn1) / 4


def workspace_bounds(scenario: Scenario) -> tuple[float, float]:
    """Upper bounds of the gap and slip slacks (both m): the pusher's reach.

    An interior-point barrier drives a slack bounded on one side only to infinity, so each
    gets a generous finite bound. ``reach`` bounds every |d_k| and |c_k|: the pusher stays
    within ``reach`` of each side's line (a workspace limit far beyond any push here);
    the slip slack (sliding distance per knot spacing) gets the same bound.
    """
    bodies = scenario.bodies
    radius = max(float(np.max(np.linalg.norm(np.asarray(b.vertices), axis=1))) for b in bodies)
    travel = max(float(np.linalg.norm(np.subtract(b.goal[:2], b.start[:2]))) for b in bodies)
    offset = max(float(np.linalg.norm(np.subtract(scenario.pusher_start, b.start[:2]))) for b in bodies)
    reach = 2.0 * (2 * radius + travel + offset)
    return reach, reach


def build(
    scenario: Scenario,
    transcription: Transcription = "euler",
    friction: Friction = "seed",
    knots: int | None = None,
    guess: dict[str, np.ndarray] | None = None,
    speed_smoothing: float = SPEED_SMOOTHING,
    smoothing: str | None = None,
    mesh: np.ndarray | None = None,
    euler_contact: EulerContact = "end",
    substitute_next_state: bool = False,
    layout: Layout = "blocks",
) -> MPCC:
    """Build the pushing MPCC of a scenario. ``guess`` overrides blocks of the start point;
    ``speed_smoothing`` is delta (m/s) of the seed friction's ``|v|_delta`` and ``smoothing``
    its shape (``"sqrt"`` or ``"huber"``; default per transcription, ``DEFAULT_SMOOTHING``).
    ``mesh`` (collocation only) gives the N interval lengths h_n (s, summing to the horizon);
    default: N equal intervals. ``euler_contact`` (Euler only): where step n's force acts and
    meets its contact rows, ``"end"`` (x_{n+1}, default) or ``"start"`` (x_n, the seed's; the
    start point :func:`study.planning.api.solve` builds for collocation). ``substitute_next_state``
    (Euler only): write step n's friction and contact rows at ``F(x_n, u_n)``, the right-hand
    side of its dynamics, instead of at the variable x_{n+1} (the same feasible set; the stage
    form x_{n+1} = F(x_n, u_n) with path rows in (x_n, u_n) only). ``layout`` orders the same
    variables and rows: ``"blocks"`` (default) block after block (all X, then all U, ...);
    ``"stages"`` (Euler with ``substitute_next_state``) stage after stage, x_n then step n's
    other variables, rows ``dynamics_n`` then step n's other rows (:mod:`problems.stages`,
    FATROP's form)."""
    smoothing = DEFAULT_SMOOTHING.get(transcription, "sqrt") if smoothing is None else smoothing
    mesh_key = None if mesh is None else tuple(np.asarray(mesh, float).ravel().tolist())
    key = (scenario, transcription, friction, knots, speed_smoothing, smoothing, mesh_key, euler_contact)
    key += (substitute_next_state, layout)
    if guess is None and key in _BUILT:
        _BUILT.move_to_end(key)
        return copy.copy(_BUILT[key])
    _check_options(transcription, friction, speed_smoothing, smoothing, euler_contact, substitute_next_state, layout)
    if mesh is not None:
        knots = len(_checked_mesh(mesh, scenario, transcription))
    if knots is not None:
        scenario = scenario.with_(knots=int(knots))
    t = _Transcription(scenario, transcription, friction, speed_smoothing, smoothing, mesh, euler_contact)
    t.variables()
    if transcription == "collocation":
        t.collocation_dynamics()
    else:
        t.euler_dynamics(substitute_next_state)
    mpcc = t.mpcc(t.objective(), substitute_next_state)
    mpcc.x0 = initial_guess(mpcc, t.model, overrides=guess)
    mpcc = mpcc if layout == "blocks" else _stage_ordered(mpcc)
    if guess is None:
        _BUILT[key] = mpcc
        while len(_BUILT) > BUILT_CACHE:
            _BUILT.popitem(last=False)
        return copy.copy(mpcc)
    return mpcc


# The last BUILT_CACHE MPCCs built without a guess, by build()'s arguments: a later build with the
# same arguments is a shallow copy of one, sharing its symbols, compiled functions and backend
# caches (the relaxed NLPs, Ipopt's solvers), as MPCC.with_bounds copies do.
BUILT_CACHE = 8
_BUILT: OrderedDict = OrderedDict()


def clear_built() -> None:
    """Forget the kept builds (the next build of any arguments builds anew)."""
    _BUILT.clear()


def _check_options(transcription, friction, speed_smoothing, smoothing, euler_contact, substitute_next_state, layout):
    """A ``ValueError`` naming the first of :func:`build`'s options that is out of its set."""
    if not speed_smoothing > 0:
        raise ValueError(f"speed_smoothing: must be > 0 m/s, got {speed_smoothing!r}")
    if smoothing not in SMOOTHINGS:
        raise ValueError(f"smoothing: {smoothing!r} is not one of {SMOOTHINGS}")
    if transcription not in TRANSCRIPTIONS:
        raise ValueError(f"transcription: {transcription!r} is not one of {TRANSCRIPTIONS}")
    if friction not in FRICTIONS:
        raise ValueError(f"friction: {friction!r} is not one of {FRICTIONS}")
    if euler_contact not in EULER_CONTACTS:
        raise ValueError(f"euler_contact: {euler_contact!r} is not one of {EULER_CONTACTS}")
    if layout not in LAYOUTS:
        raise ValueError(f"layout: {layout!r} is not one of {LAYOUTS}")
    colloc = transcription == "collocation"
    if layout == "stages" and colloc:
        raise ValueError(
            "layout: 'stages' is for transcription='euler' only; collocation's rows couple x_n, "
            "the midpoint x_c and x_{n+1}, which is not a stage form x_{n+1} = F(x_n, u_n)"
        )
    if substitute_next_state and colloc:
        raise ValueError("substitute_next_state: for transcription='euler' only")
    if layout == "stages" and not substitute_next_state:
        raise ValueError(
            "layout: 'stages' needs substitute_next_state=True; otherwise step n's friction and "
            "contact rows involve the variable x_{n+1}, which is not a stage form"
        )


def _checked_mesh(mesh, scenario: Scenario, transcription: str) -> np.ndarray:
    """The interval lengths h_n (s) of a collocation mesh, checked against the horizon."""
    hs = np.asarray(mesh, float).ravel()
    if transcription != "collocation":
        raise ValueError("mesh: a mesh of unequal intervals is for transcription='collocation' only")
    if len(hs) < 2 or not np.all(np.isfinite(hs)) or np.any(hs <= 0):
        raise ValueError(f"mesh: needs >= 2 positive finite interval lengths (s), got {hs.tolist()}")
    if not np.isclose(hs.sum(), scenario.horizon, rtol=1e-9, atol=1e-12):
        raise ValueError(f"mesh: the intervals sum to {hs.sum()} s, not the horizon {scenario.horizon} s")
    return hs


class _Transcription:
    """The MPCC of one scenario, section by section (the module docstring's equations): the
    variables, the contact rows and pairs at a point, non-penetration, the table friction's link
    rows, the dynamics of either transcription and the cost. Rows and pairs are appended in the
    order the sections are called."""

    def __init__(self, scenario, transcription, friction, speed_smoothing, smoothing, mesh, euler_contact) -> None:
        self.scenario, self.transcription, self.friction = scenario, transcription, friction
        self.speed_smoothing, self.smoothing, self.euler_contact = speed_smoothing, smoothing, euler_contact
        self.colloc = colloc = transcription == "collocation"
        self.model = PushingModel(scenario)
        N, self.M, self.S, self.h = scenario.knots, self.model.M, self.model.S, scenario.dt
        self.N = N
        self.hs = np.full(N, self.h) if mesh is None else np.asarray(mesh, float).ravel()  # h_n (s); h is their mean
        self.n_force = N + 1 if colloc else N  # knots carrying contact forces
        self.n_fric = 2 * N + 1 if colloc else N  # points carrying friction variables
        self.n_cp = 2 * N + 1 if colloc else N  # contact points (complementarity)
        self.n_np = 2 * N + 1 if colloc else N + 1  # non-penetration points
        self.C = _Constraints()

    # ------------------------------------------------------------------ variables
    def variables(self) -> None:
        """The blocks of x with their bounds: states (and midpoint states and controls with
        collocation), controls, forces, contact slacks, simplex weights, friction directions and
        speeds; the start fixed, the goal box, rest at the goal."""
        sc, N, M, S = self.scenario, self.N, self.M, self.S
        colloc = self.colloc
        model, nx = self.model, self.model.nx
        self.V = V = VariableLayout()
        self.X = V.add("X", N + 1, nx)
        self.XC = V.add("XC", N, nx) if colloc else None  # Hermite-Simpson midpoint states (separated form)
        self.U = V.add("U", N + 1 if colloc else N, 2, -sc.u_max, sc.u_max)
        self.UC = V.add("UC", N, 2, -sc.u_max, sc.u_max) if colloc else None  # midpoint controls
        self.LAM = V.add("lam", self.n_force, M, 0.0, np.inf)
        self.FT = V.add("ft", self.n_force, M)
        reach, slip_max = workspace_bounds(sc)
        self.GAP = V.add("gap", self.n_cp, M, 0.0, reach)
        self.SLIP = V.add("slip", self.n_cp, M, 0.0, slip_max)
        self.W = V.add("w", self.n_np, M, 0.0, 1.0)
        self.DIR = V.add("fdir", self.n_fric, 2 * S, -1.0, 1.0)
        self.SPD = V.add("speed", self.n_fric, S, 0.0, np.inf)
        if model.P:  # contacts between sliders (model.PushingModel): forces, lines, points, slacks
            self.FPOS = V.add("f_pos", self.n_force, model.P, 0.0, np.inf)
            self.FNEG = V.add("f_neg", self.n_force, model.P, 0.0, np.inf)
            # per pair: the separating line's phi (rad), its offset c at the point and c_other at the
            # other end of the motion the point starts or ends (m): Euler's step, collocation's next point
            self.LINE = V.add("line", self.n_cp, 3 * model.P)
            if colloc:  # the last point has no next one
                V.bound("line", (self.n_cp - 1, slice(2, None, 3)), 0.0, 0.0)
            self.ALPHA = V.add("alpha", self.n_cp, int(model.alpha_offsets[-1]), 0.0, 1.0)
            self.BETA = V.add("beta", self.n_cp, int(model.beta_offsets[-1]), 0.0, 1.0)
            self.SGAP = V.add("s_gap", self.n_cp, model.P, 0.0, reach)
            self.SPOS = V.add("s_pos", self.n_cp, model.P, 0.0, slip_max)
            self.SNEG = V.add("s_neg", self.n_cp, model.P, 0.0, slip_max)
        bodies = sc.bodies
        x_start = np.r_[np.concatenate([b.start for b in bodies]), sc.pusher_start, np.zeros(3 * model.K + 2)]
        V.bound("X", (0, slice(None)), x_start, x_start)
        self.goals = [np.asarray(b.goal) for b in bodies]
        self.goal = self.goals[0]
        for s, b in zip(model.sliders, bodies, strict=True):
            tol = np.asarray(b.goal_tolerance)
            V.bound("X", (N, s.q), np.asarray(b.goal) - tol, np.asarray(b.goal) + tol)
            if sc.rest_at_goal:
                V.bound("X", (N, s.v), 0.0, 0.0)
        self.xs = [self.X[n, :].T for n in range(N + 1)]

    # ------------------------------------------------------------------ contact, non-penetration
    def contact(self, c: int, x: ca.SX, lam: ca.SX, ft: ca.SX, pair_with: tuple[ca.SX, ...] | None = None) -> None:
        """Contact point c at state x: gap >= |d_k|, gap >= |c_k| - L_k/2, slip >= h |w_k|, the
        cone, and lambda perp gap, lambda perp slip."""
        model, C, h = self.model, self.C, self.h
        d, cc, w = model.side_coordinates(x)
        gap, slip = self.GAP[c, :].T, self.SLIP[c, :].T
        C.tag = f"contact[{c}]"
        C.geq(gap - d)
        C.geq(gap + d)
        C.geq(gap - cc + model.L / 2)
        C.geq(gap + cc + model.L / 2)
        C.geq(slip - h * w)
        C.geq(slip + h * w)
        C.geq(model.mu_p * lam - ft)
        C.geq(model.mu_p * lam + ft)
        # at a midpoint lam is the mean of two knot forces (>= 0): pair each knot force with the
        # midpoint's gap and slip instead (the same condition, without redundant sign rows)
        for lam_i in pair_with or (lam,):
            C.pair(lam_i, gap, f"contact[{c}]")
            C.pair(lam_i, slip, f"noslip[{c}]")

    def slider_contact(self, c: int, x: ca.SX, forces: tuple[ca.SX, ca.SX], pair_with=None) -> None:
        """Every pair of sliders at point c (:class:`~problems.pushing.model.PushingModel`):
        apart by its separating line; its contact points ``y_a``, ``y_b`` convex combinations of
        the vertices; ``gap >= |y_a - y_b|`` (per coordinate), ``s+ - s- = h w``; the cone-edge
        forces ``f+, f- >= 0`` act only where the points coincide (``f+- perp gap``) and slide
        only as Coulomb friction allows (``f+ perp s+``, ``f- perp s-``: b sliding along +t past
        a leaves only the - edge's force). ``pair_with``: a midpoint's two knot forces."""
        model, C, h = self.model, self.C, self.h
        C.tag = f"slider_contact[{c}]"
        for j in range(model.P):
            line = self.LINE[c, 3 * j : 3 * j + 2].T
            wa, wb = model.weights(j)
            alpha, beta = self.ALPHA[c, wa].T, self.BETA[c, wb].T
            ya, yb, _, _, w = model.pair_contact(x, j, line, alpha, beta)
            gap, spos, sneg = self.SGAP[c, j], self.SPOS[c, j], self.SNEG[c, j]
            for row in model.separation(x, j, line):
                C.geq(row)
            C.eq(ca.sum1(alpha) - 1.0)
            C.eq(ca.sum1(beta) - 1.0)
            C.geq(gap - (ya - yb))
            C.geq(gap + (ya - yb))
            C.eq(spos - sneg - h * w)
            for fpos, fneg in pair_with or (forces,):
                C.pair(fpos[j], gap, f"slider_contact[{c}]")
                C.pair(fneg[j], gap, f"slider_contact[{c}]")
                C.pair(fpos[j], spos, f"slider_slide[{c}]")
                C.pair(fneg[j], sneg, f"slider_slide[{c}]")

    def apart(self, j_line: int, x: ca.SX) -> None:
        """Every pair of sliders apart at x, the other end of the motion at point ``j_line``, by
        that point's separating lines moved to their offsets ``c_other``: two sliders that one
        line separates at the start of a motion and the same line, shifted, at its end are apart
        all along it (exact for translations), so a plan cannot pass one slider through another
        between its points."""
        self.C.tag = f"apart[{j_line}]"
        for j in range(self.model.P):
            line = ca.vertcat(self.LINE[j_line, 3 * j], self.LINE[j_line, 3 * j + 2])
            for row in self.model.separation(x, j, line):
                self.C.geq(row)

    def forces(self, n: int) -> tuple[ca.SX, ca.SX] | None:
        """The cone-edge forces ``(f+, f-)`` between sliders at force knot n (None: one slider)."""
        return (self.FPOS[n, :].T, self.FNEG[n, :].T) if self.model.P else None

    def contacts(self, c: int, forces: tuple[ca.SX, ca.SX] | None):
        """Per pair ``(line, alpha, beta, f+, f-)`` at contact point c, for the dynamics."""
        if forces is None:
            return None
        model = self.model
        out = []
        for j in range(model.P):
            wa, wb = model.weights(j)
            line = self.LINE[c, 3 * j : 3 * j + 2].T
            out.append((line, self.ALPHA[c, wa].T, self.BETA[c, wb].T, forces[0][j], forces[1][j]))
        return out

    def outside(self, j: int, x: ca.SX) -> None:
        """Non-penetration at point j: simplex weights w >= 0, sum w = 1, sum w_k d_k >= 0."""
        C, W, model = self.C, self.W, self.model
        C.tag = f"outside[{j}]"
        for s in model.sliders:  # the pusher outside every slider
            d, _, _ = s.side_coordinates(x)
            w = W[j, model.sides(s.index)].T
            C.geq(ca.dot(w, d))
            C.eq(ca.sum1(w) - 1.0)

    # ------------------------------------------------------------------ table friction
    def directions(self, j: int) -> ca.SX:
        """The friction direction variables d_i of point j, an S x 2 matrix (world frame)."""
        return ca.reshape(self.DIR[j, :], 2, self.S).T

    def friction_link(self, j: int, x: ca.SX, fdir: ca.SX, at_rest: bool = False) -> None:
        """v_i = d_i s_i with s_i = |v_i|_delta (seed) or s_i perp 1 - |d_i|^2 (complementarity)."""
        C, S, model = self.C, self.S, self.model
        C.tag = f"friction[{j}]"
        if at_rest:  # velocity fixed to 0 by the task: static friction anywhere in the disk
            self.V.bound("speed", (j, slice(None)), 0.0, 0.0)
            for i in range(S):
                C.add(ca.sumsqr(fdir[i, :]), -np.inf, 1.0)
            return
        for i, vi in enumerate(model.support_velocities(x)):
            di, si = fdir[i, :].T, self.SPD[j, i]
            C.eq(vi - di * si)
            if self.friction == "seed":
                if self.smoothing == "sqrt":  # |d_i| < 1 strictly: the implied row is never active, kept
                    C.add(ca.sumsqr(di), -np.inf, 1.0)
                C.eq(si - smoothed_speed(ca.sumsqr(vi), self.speed_smoothing, self.smoothing))
            else:
                C.pair(si, 1.0 - ca.sumsqr(di), f"friction[{j},{i}]")

    # ------------------------------------------------------------------ dynamics
    def euler_dynamics(self, substitute_next_state: bool) -> None:
        """Explicit Euler with friction implicit in velocity, step n's force at x_{n+1} (or x_n)."""
        N, h, model, C, xs = self.N, self.h, self.model, self.C, self.xs
        U, LAM, FT = self.U, self.LAM, self.FT
        end = self.euler_contact == "end"
        q, v = slice(0, model.nq), slice(model.nq, model.nx)  # positions and velocities
        for n in range(N):
            forces = self.forces(n)
            contacts = self.contacts(n, forces)
            xn, fdir = xs[n], self.directions(n)
            at_rest = n == N - 1 and self.scenario.rest_at_goal
            if not substitute_next_state:
                xn1 = xs[n + 1]
                # friction of step n opposes v_{n+1}
                self.friction_link(n, xn1, fdir, at_rest=at_rest)
                # the contact force of step n acts at x_{n+1} (or x_n) and meets its contact rows
                # there; the friction's lever arms are at q_{n+1}
                xf = xn1 if end else xn
                a = model.acceleration(xf, U[n, :].T, LAM[n, :].T, FT[n, :].T, fdir, x_fric=xn1, contacts=contacts)
                C.tag = f"dynamics[{n}]"
                C.eq(xn1[q] - (xn[q] + h * xn[v]))
                C.eq(xn1[v] - (xn[v] + h * a))
                self.contact(n, xf, LAM[n, :].T, FT[n, :].T)
                if forces is not None:
                    self.slider_contact(n, xf, forces)
                    self.apart(n, xn if end else xn1)  # the step's line separates both its ends
                continue
            # the same rows written at x_{n+1} = F(x_n, u_n, forces_n) instead of the variable
            # x_{n+1}: every row of step n but its dynamics then involves stage n's variables only
            q_next = xn[q] + h * xn[v]
            x_pos = ca.vertcat(q_next, xn[v])  # the positions of x_{n+1} (the acceleration uses positions only)
            xf = x_pos if end else xn
            a = model.acceleration(xf, U[n, :].T, LAM[n, :].T, FT[n, :].T, fdir, x_fric=x_pos, contacts=contacts)
            x_next = ca.vertcat(q_next, xn[v] + h * a)
            C.tag = f"dynamics[{n}]"
            C.eq(xs[n + 1] - x_next)
            self.friction_link(n, x_next, fdir, at_rest=at_rest)
            self.contact(n, x_next if end else xn, LAM[n, :].T, FT[n, :].T)
            if forces is not None:
                self.slider_contact(n, x_next if end else xn, forces)
                self.apart(n, xn if end else x_next)  # the step's line separates both its ends
        for n in range(N + 1):
            self.outside(n, xs[n])

    def collocation_dynamics(self) -> None:
        """Hermite-Simpson, separated form, with a midpoint control of its own."""
        N, C, xs, hs = self.N, self.C, self.xs, self.hs
        XC, U, UC, LAM, FT = self.XC, self.U, self.UC, self.LAM, self.FT
        # friction directions at every knot and midpoint; at a rest knot (velocity fixed to
        # zero) the friction is that of the adjacent motion, tied to the neighbouring
        # midpoint's velocity (the one-sided limit), so it cannot push a slider at rest.
        pts = [xs[j // 2] if j % 2 == 0 else XC[j // 2, :].T for j in range(2 * N + 1)]
        rest_knots = {0} | ({2 * N} if self.scenario.rest_at_goal else set())
        fdirs = {j: self.directions(j) for j in range(2 * N + 1) if j not in rest_knots}
        for j, fdir in fdirs.items():
            self.friction_link(j, pts[j], fdir)
        for j in rest_knots:
            self.V.bound("fdir", (j, slice(None)), 0.0, 0.0)  # unused: fixed
            self.V.bound("speed", (j, slice(None)), 0.0, 0.0)
            fdirs[j] = fdirs[1 if j == 0 else 2 * N - 1]

        def f_at(j: int, x: ca.SX, u: ca.SX, lam: ca.SX, ft: ca.SX, forces) -> ca.SX:
            return self.model.state_derivative(x, u, lam, ft, fdirs[j], self.contacts(j, forces))

        forces = [self.forces(n) for n in range(N + 1)]
        fk = [f_at(2 * n, xs[n], U[n, :].T, LAM[n, :].T, FT[n, :].T, forces[n]) for n in range(N + 1)]
        for n in range(N + 1):
            self.contact(2 * n, xs[n], LAM[n, :].T, FT[n, :].T)
            if forces[n] is not None:
                self.slider_contact(2 * n, xs[n], forces[n])
            self.outside(2 * n, xs[n])
        for n in range(N):
            xc = XC[n, :].T
            C.tag = f"collocation[{n}]"
            C.eq(xc - hermite_midpoint(xs[n], xs[n + 1], fk[n], fk[n + 1], hs[n]))
            lam_c = (LAM[n, :] + LAM[n + 1, :]).T / 2
            ft_c = (FT[n, :] + FT[n + 1, :]).T / 2
            uc = UC[n, :].T
            xdot_c = hermite_midpoint_slope(xs[n], xs[n + 1], fk[n], fk[n + 1], hs[n])
            forces_c = None
            if forces[n] is not None:
                forces_c = tuple((a + b) / 2 for a, b in zip(forces[n], forces[n + 1], strict=True))
            C.eq(xdot_c - f_at(2 * n + 1, xc, uc, lam_c, ft_c, forces_c))
            self.contact(2 * n + 1, xc, lam_c, ft_c, pair_with=(LAM[n, :].T, LAM[n + 1, :].T))
            if forces_c is not None:
                self.slider_contact(2 * n + 1, xc, forces_c, pair_with=(forces[n], forces[n + 1]))
                self.apart(2 * n, xc)  # each point's lines also separate the next point's sliders
                self.apart(2 * n + 1, xs[n + 1])
            self.outside(2 * n + 1, xc)

    # ------------------------------------------------------------------ objective
    def objective(self) -> ca.SX:
        """sum (e'Q e + u'R u) h + e_N'Q e_N; collocation by Simpson's rule with the midpoints."""
        sc, N, h, hs, xs = self.scenario, self.N, self.h, self.hs, self.xs
        U, XC, UC = self.U, self.XC, self.UC
        Q, R = np.diag(sc.Q), np.diag(sc.R)
        sliders = self.model.sliders

        def pose_cost(x: ca.SX) -> ca.SX:  # sum over sliders of e'Q e
            return sum(ca.bilin(Q, x[s.q] - g) for s, g in zip(sliders, self.goals, strict=True))

        if not self.colloc:
            return sum(h * (pose_cost(xs[n]) + ca.bilin(R, U[n, :].T)) for n in range(N)) + pose_cost(xs[N])

        def running(x, u):
            return pose_cost(x) + ca.bilin(R, u)

        return sum(
            hs[n]
            / 6
            * (running(xs[n], U[n, :].T) + 4 * running(XC[n, :].T, UC[n, :].T) + running(xs[n + 1], U[n + 1, :].T))
            for n in range(N)
        ) + pose_cost(xs[N])

    # ------------------------------------------------------------------ the MPCC
    def mpcc(self, f: ca.SX, substitute_next_state: bool) -> MPCC:
        """The MPCC of the rows and pairs collected, with its meta data."""
        C, V, sc, colloc = self.C, self.V, self.scenario, self.colloc
        return MPCC(
            x=V.x,
            f=f,
            g=ca.vertcat(*C.g),
            lbg=np.array(C.lb),
            ubg=np.array(C.ub),
            lbx=V.lbx,
            ubx=V.ubx,
            x0=V.x0,
            G=ca.vertcat(*C.G),
            H=ca.vertcat(*C.H),
            pair_labels=C.labels,
            name=f"{sc.name}/{self.transcription}/{self.friction}/N{self.N}",
            blocks=V.blocks,
            meta={
                "kind": "pushing",
                "scenario": sc,
                "transcription": self.transcription,
                "friction": self.friction,
                "knots": self.N,
                "dt": self.h,
                "mesh": self.hs,
                "times": np.r_[0.0, np.cumsum(self.hs)],
                "force_interpolation": "quadratic" if colloc else "previous",
                "euler_contact": None if colloc else self.euler_contact,
                "speed_smoothing": self.speed_smoothing,
                "smoothing": self.smoothing if self.friction == "seed" else None,
                "row_labels": C.rows,
                "layout": "blocks",
                "substitute_next_state": substitute_next_state,
                "sliders": [s.name for s in self.model.sliders],
            },
        )


def _stage_and_state(mpcc: MPCC) -> tuple[np.ndarray, np.ndarray]:
    """Stage and state flag of each Euler variable: stage n holds x_n (the state) and row n of
    every other block (step n's control, forces, slacks and friction; stage N its
    non-penetration weights)."""
    stage, state = np.empty(mpcc.nx, int), np.zeros(mpcc.nx, bool)
    for name, b in mpcc.blocks.items():
        stage[b.indices] = np.repeat(np.arange(b.shape[0]), b.shape[1])
        state[b.indices] = name == "X"
    return stage, state


def _stage_ordered(mpcc: MPCC) -> MPCC:
    """The Euler MPCC in stage order (:func:`_stage_and_state`, :mod:`problems.stages`)."""
    var_order, stages = variable_order(*_stage_and_state(mpcc))
    x_staged = mpcc.x[var_order.tolist()]
    rows, _ = row_order(mpcc.g, x_staged, stages, mpcc.meta["row_labels"])
    return mpcc.permuted(var_order, rows, meta={"layout": "stages", "stages": stages})
