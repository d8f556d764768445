"""Our Hermite-Simpson transcription against Drake's ``DirectCollocation`` on a smooth system.

The system is the pusher alone with a smooth nonlinear drag (no contact, so both methods
see the same smooth problem): ``p' = v, v' = u - c v |v|_d`` with ``|v|_d = sqrt(|v|^2 + d^2)``,
state (p in R^2, v in R^2), control u in R^2. Task: rest to rest from 0 to ``goal`` in T
seconds with N intervals, minimising the trapezoidal sum of ``|u|^2`` over the knots.

* ours: the separated Hermite-Simpson form of ``problems.pushing.transcription`` (its
  ``hermite_midpoint`` and ``hermite_midpoint_slope``), first-order-hold controls, solved by
  Ipopt through :func:`problems.NLP` and ``solvers``;
* Drake: ``pydrake.planning.DirectCollocation`` on a
  ``SymbolicVectorSystem`` of the same dynamics, fixed time steps, the same running cost
  (Drake integrates it with the trapezoidal rule), solved by SNOPT.

Both are the same discretisation (cubic Hermite states, linear controls, collocation at
the interval midpoints), so they must reach the same optimum (measured: knot states agree
to 5e-12, controls to 7e-11, N = 10). Neither reproduces the continuous closed form exactly
(the trapezoidal cost of linear controls is not the integral of u^2), and both miss it by
the same amount.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from problems.mpcc import NLP
from problems.pushing.transcription import hermite_midpoint, hermite_midpoint_slope

DRAG = 2.0  # 1/m
SMOOTH = 1e-2  # m/s


def dynamics(x, u, drag: float = DRAG, lib=ca):
    v = x[2:4]  # state: position (m) x[0:2], velocity (m/s) x[2:4]
    speed = lib.sqrt(v[0] ** 2 + v[1] ** 2 + SMOOTH**2)
    if lib is ca:
        return ca.vertcat(v, u - drag * v * speed)
    return np.concatenate([v, u - drag * v * speed])


def ours(goal=(0.1, 0.05), T: float = 1.0, N: int = 10, drag: float = DRAG) -> dict[str, np.ndarray]:
    """Knot states (N+1, 4) and controls (N+1, 2) of our separated Hermite-Simpson transcription."""
    from solvers import get

    h = T / N
    X = ca.SX.sym("X", 4, N + 1)
    XC = ca.SX.sym("XC", 4, N)
    U = ca.SX.sym("U", 2, N + 1)
    f = [dynamics(X[:, k], U[:, k], drag) for k in range(N + 1)]
    g = []
    for k in range(N):
        uc = (U[:, k] + U[:, k + 1]) / 2
        g.append(XC[:, k] - hermite_midpoint(X[:, k], X[:, k + 1], f[k], f[k + 1], h))
        g.append(hermite_midpoint_slope(X[:, k], X[:, k + 1], f[k], f[k + 1], h) - dynamics(XC[:, k], uc, drag))
    start, end = np.zeros(4), np.r_[goal, 0.0, 0.0]
    g += [X[:, 0] - start, X[:, N] - end]
    cost = sum(h / 2 * (ca.sumsqr(U[:, k]) + ca.sumsqr(U[:, k + 1])) for k in range(N))
    z = ca.vertcat(ca.vec(X), ca.vec(XC), ca.vec(U))
    gg = ca.vertcat(*g)
    tau = np.linspace(0, 1, N + 1)
    x0 = np.r_[(np.outer(np.r_[goal, 0, 0], tau)).T.ravel(), np.zeros(4 * N + 2 * (N + 1))]
    nlp = NLP(x=z, f=cost, g=gg, lbg=np.zeros(gg.numel()), ubg=np.zeros(gg.numel()), x0=x0, name="hs_crosscheck")
    res = get("ipopt").solve(nlp, nlp.x0, nlp.p_value, options={"tol": 1e-12})
    sol = res.x
    nX = 4 * (N + 1)
    return {
        "X": sol[:nX].reshape(N + 1, 4),
        "U": sol[nX + 4 * N :].reshape(N + 1, 2),
        "cost": float(res.objective),
        "status": res.status,
    }


def drake(goal=(0.1, 0.05), T: float = 1.0, N: int = 10, drag: float = DRAG) -> dict[str, np.ndarray]:
    """The same task through Drake's DirectCollocation (SNOPT)."""
    from pydrake.planning import DirectCollocation
    from pydrake.solvers import SnoptSolver
    from pydrake.symbolic import Variable, sqrt
    from pydrake.systems.primitives import SymbolicVectorSystem

    xs = [Variable(f"x{i}") for i in range(4)]
    us = [Variable(f"u{i}") for i in range(2)]
    speed = sqrt(xs[2] ** 2 + xs[3] ** 2 + SMOOTH**2)
    xdot = [xs[2], xs[3], us[0] - drag * xs[2] * speed, us[1] - drag * xs[3] * speed]
    system = SymbolicVectorSystem(state=xs, input=us, dynamics=xdot)
    context = system.CreateDefaultContext()
    h = T / N
    dc = DirectCollocation(system, context, num_time_samples=N + 1, minimum_time_step=h, maximum_time_step=h)
    prog = dc.prog()
    u = dc.input()
    dc.AddRunningCost(u[0] * u[0] + u[1] * u[1])
    prog.AddBoundingBoxConstraint(np.zeros(4), np.zeros(4), dc.initial_state())
    end = np.r_[goal, 0.0, 0.0]
    prog.AddBoundingBoxConstraint(end, end, dc.final_state())
    for k in range(N + 1):
        prog.SetInitialGuess(dc.state(k), end * k / N)
    solver = SnoptSolver()
    for name, v in (("Major optimality tolerance", 1e-10), ("Major feasibility tolerance", 1e-10)):
        prog.SetSolverOption(solver.solver_id(), name, v)
    res = solver.Solve(prog)
    X = np.array([res.GetSolution(dc.state(k)) for k in range(N + 1)])
    U = np.array([res.GetSolution(dc.input(k)) for k in range(N + 1)])
    return {
        "X": X,
        "U": U,
        "cost": float(res.get_optimal_cost()),
        "status": "converged" if res.is_success() else "error",
    }
