"""A sensible start point: the pusher reaches the slider, then pushes it from behind to the goal.

During the first third of the horizon the pusher eases from its start to the point of the
slider's boundary opposite the direction of travel, while the slider waits; then the
slider's pose follows the smoothstep ``s(tau) = 3 tau^2 - 2 tau^3`` from start to goal (at
rest at both ends) with the pusher on that boundary point. Velocities are the
forward differences of positions, controls the forward differences of pusher velocities
(clipped to u_max). Contact forces start at zero; the auxiliary variables (gaps, slips,
simplex weights, friction directions and speeds) are set consistently with that motion.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from problems import geometry as geo
from problems.mpcc import MPCC
from problems.pushing.friction import smoothed_speed
from problems.pushing.model import PushingModel, SliderModel

APPROACH_FRACTION = 1 / 3  # share of the horizon the pusher spends reaching the slider
GAMMA_FLOOR = 1e-3  # m/s, smallest start value of the complementarity friction's speed gamma


def _behind_point(model: SliderModel, direction_body: np.ndarray) -> np.ndarray:
    """Boundary point of the polygon along ``-direction_body`` from the centre of mass (m), or
    for a pusher of radius r the centre of the disk touching the polygon there."""
    ray = -direction_body / np.linalg.norm(direction_body)
    rho, k = min(
        (float(model.n[k] @ model.V[k]) / float(model.n[k] @ ray), k)
        for k in range(model.M)
        if model.n[k] @ ray > 1e-12
    )
    return rho * ray + model.radius * model.n[k] if model.radius else rho * ray


def _driven(model: PushingModel) -> int:
    """The slider the guess's pusher pushes: the first whose goal differs from its start."""
    for s in model.sliders:
        if np.linalg.norm(np.subtract(s.body.goal, s.body.start)) > 1e-12:
            return s.index
    return 0


def slider_and_pusher_path(model: SliderModel | PushingModel, times: np.ndarray | None = None) -> np.ndarray:
    """Knot states (N+1, nx) of the eased motion described in the module docstring, at the knot
    ``times`` (s; default N equal intervals). With several sliders each eases from its start to
    its goal over the same phase, and the pusher rides behind the first that moves."""
    model = model if isinstance(model, PushingModel) else PushingModel(model.scenario)
    sc = model.scenario
    N = sc.knots
    times = np.linspace(0.0, sc.horizon, N + 1) if times is None else np.asarray(times, float)
    h = np.diff(times)[:, None]
    tau = times / sc.horizon
    phase = APPROACH_FRACTION
    push = np.clip((tau - phase) / (1 - phase), 0.0, 1.0)  # slider waits while the pusher approaches
    ease = 3 * push**2 - 2 * push**3
    X = np.zeros((N + 1, model.nx))
    for s in model.sliders:
        start, goal = np.asarray(s.body.start), np.asarray(s.body.goal)
        X[:, s.q] = start + ease[:, None] * (goal - start)
    lead = model.sliders[_driven(model)]
    start, goal = np.asarray(lead.body.start), np.asarray(lead.body.goal)
    pose = X[:, lead.q]
    travel = goal[:2] - start[:2]
    if np.linalg.norm(travel) < 1e-9:  # pure rotation: approach from where the pusher starts
        travel = start[:2] - np.asarray(sc.pusher_start)
        if np.linalg.norm(travel) < 1e-9:
            travel = np.array([1.0, 0.0])
    behind = np.empty((N + 1, 2))
    for n in range(N + 1):
        R = geo.rot(pose[n, 2])
        behind[n] = pose[n, :2] + R @ _behind_point(lead, R.T @ travel)
    approach = np.clip(tau / phase, 0.0, 1.0)
    a = (3 * approach**2 - 2 * approach**3)[:, None]
    X[:, model.p] = np.where(tau[:, None] < phase, (1 - a) * np.asarray(sc.pusher_start) + a * behind[0], behind)
    q, v = slice(0, model.nq), slice(model.nq, model.nx)
    X[:-1, v] = np.diff(X[:, q], axis=0) / h
    X[-1, v] = 0.0
    for s in model.sliders:  # the last knot's slider velocities: at rest, or the last step's
        X[-1, s.v] = 0.0 if sc.rest_at_goal else X[-2, s.v]
    return X


def initial_guess(mpcc: MPCC, model: SliderModel, overrides: dict[str, np.ndarray] | None = None) -> np.ndarray:
    """Full start vector for ``mpcc``; ``overrides`` replaces named blocks (e.g. ``{"X": ...}``)."""
    meta, blocks = mpcc.meta, mpcc.blocks
    N, colloc = meta["knots"], meta["transcription"] == "collocation"
    times = np.asarray(meta["times"], float) if "times" in meta else np.arange(N + 1) * meta["dt"]
    h = np.diff(times)[:, None]
    overrides = dict(overrides or {})
    unknown = set(overrides) - set(blocks)
    if unknown:
        raise ValueError(f"guess: unknown block(s) {sorted(unknown)}; blocks are {sorted(blocks)}")
    model = model if isinstance(model, PushingModel) else PushingModel(model.scenario)
    X = np.asarray(overrides.get("X", slider_and_pusher_path(model, times)), float)
    x0 = np.zeros(mpcc.nx)

    def put(name: str, value: np.ndarray) -> None:
        b = blocks[name]
        x0[b.indices] = np.broadcast_to(value, b.shape).ravel()

    put("X", X)
    U = np.clip(np.diff(X[:, model.vp], axis=0) / h, -model.scenario.u_max, model.scenario.u_max)
    put("U", np.vstack([U, U[-1:]]) if colloc else U)
    if colloc:
        put("UC", U)

    xsym = ca.SX.sym("x", model.nx)
    d, c, w = model.side_coordinates(xsym)
    geom = ca.Function("geom", [xsym], [d, c, w])
    vel = ca.Function("vel", [xsym], [ca.horzcat(*model.support_velocities(xsym)).T])
    mids = (X[:-1] + X[1:]) / 2
    if colloc:
        put("XC", np.asarray(overrides.get("XC", mids), float))
        cp = np.empty((2 * N + 1, model.nx))
        cp[0::2], cp[1::2] = X, mids
        fric, nonpen = cp, cp
    else:
        cp, fric, nonpen = X[:-1], X[1:], X
    gaps, slips = [], []
    for x in cp:
        dd, cc, ww = (np.asarray(v).ravel() for v in geom(x))
        gaps.append(np.maximum(np.abs(dd), np.abs(cc) - model.L / 2))
        slips.append(np.abs(ww))
    put("gap", np.array(gaps))
    put("slip", np.array(slips))
    weights = np.zeros((len(nonpen), model.M))
    for j, x in enumerate(nonpen):
        d = np.asarray(geom(x)[0]).ravel()
        for sl in model.sliders:  # each slider's simplex on its side farthest from the pusher
            cols = model.sides(sl.index)
            weights[j, cols.start + int(np.argmax(d[cols]))] = 1.0
    put("w", weights)
    if model.P:
        _slider_contacts(put, model, meta, X, cp, float(np.diff(times).mean()))
    # friction: seed s = max(|v|, delta) > 0 ("sqrt"; "huber": its own |v|_delta) (so the link rows v = d s have full rank), d = v / s;
    # complementarity: v = gamma d with gamma >= GAMMA_FLOOR, d = v/gamma (at rest: d = 0, gamma small)
    delta = meta.get("speed_smoothing", 1e-3)
    dirs, speeds = [], []
    for x in fric:
        v = np.asarray(vel(x))
        if meta["friction"] == "seed" and meta.get("smoothing") == "huber":
            s = smoothed_speed(np.sum(v**2, axis=1), delta, "huber")  # >= delta/2 > 0
        elif meta["friction"] == "seed":
            s = np.maximum(np.linalg.norm(v, axis=1), delta)
        else:
            s = np.maximum(np.linalg.norm(v, axis=1), GAMMA_FLOOR)
        dirs.append((v / s[:, None]).ravel())
        speeds.append(s)
    put("fdir", np.array(dirs))
    put("speed", np.array(speeds))
    for name, value in overrides.items():
        put(name, np.asarray(value, float))
    return np.clip(x0, mpcc.lbx, mpcc.ubx)


def _slider_contacts(put, model: PushingModel, meta: dict, X: np.ndarray, cp: np.ndarray, h: float) -> None:
    """Start values of the contacts between sliders at their points (Euler: where step n's force
    acts; collocation: every knot and midpoint): no force; each pair's separating line normal to
    the line between the two centres, halfway between the polygons' extreme vertices along it;
    its contact points the two vertices nearest that line; gaps and slides as they give them.
    A point's line is offset halfway between the polygons at it (c) and at the next point (c_other)."""
    if meta["transcription"] == "euler":  # each point's line also separates the step's other end
        end = meta["euler_contact"] == "end"
        cp, other = (X[1:], X[:-1]) if end else (X[:-1], X[1:])
    else:
        other = np.vstack([cp[1:], cp[-1:]])  # the last point's c_other is fixed (0)
    lines, alphas, betas, gaps, spos, sneg = [], [], [], [], [], []
    for x, y in zip(cp, other, strict=True):
        line, alpha, beta, gap, slide = [], [], [], [], []
        for a, b in model.pairs:
            A, B = model.sliders[a], model.sliders[b]
            qa, qb, va, vb = x[A.q], x[B.q], x[A.v], x[B.v]
            n = qb[:2] - qa[:2]
            n = n / max(np.linalg.norm(n), 1e-12)
            Pa, Pb = qa[:2] + A.V @ geo.rot(qa[2]).T, qb[:2] + B.V @ geo.rot(qb[2]).T
            Qa, Qb = y[A.q][:2] + A.V @ geo.rot(y[A.q][2]).T, y[B.q][:2] + B.V @ geo.rot(y[B.q][2]).T
            ia, ib = int(np.argmax(Pa @ n)), int(np.argmin(Pb @ n))
            phi, c, c_other = (
                float(np.arctan2(n[1], n[0])),
                ((Pa @ n).max() + (Pb @ n).min()) / 2,
                ((Qa @ n).max() + (Qb @ n).min()) / 2,
            )
            line += [phi, float(c), float(c_other)]
            alpha += list(np.eye(A.M)[ia])
            beta += list(np.eye(B.M)[ib])
            gap.append(float(np.max(np.abs(Pa[ia] - Pb[ib]))))
            t = np.array([-n[1], n[0]])
            vel_b = vb[:2] + vb[2] * np.array([-(Pb[ib] - qb[:2])[1], (Pb[ib] - qb[:2])[0]])
            vel_a = va[:2] + va[2] * np.array([-(Pa[ia] - qa[:2])[1], (Pa[ia] - qa[:2])[0]])
            slide.append(h * float(t @ (vel_b - vel_a)))
        lines.append(line)
        alphas.append(alpha)
        betas.append(beta)
        gaps.append(gap)
        spos.append(np.maximum(slide, 0.0))
        sneg.append(np.maximum(np.negative(slide), 0.0))
    put("line", np.array(lines))
    put("alpha", np.array(alphas))
    put("beta", np.array(betas))
    put("s_gap", np.array(gaps))
    put("s_pos", np.array(spos))
    put("s_neg", np.array(sneg))
