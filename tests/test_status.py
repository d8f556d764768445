"""Each backend's status mapping, by forcing each failure: a tiny iteration limit, an
infeasible problem, a wall-time limit. The statuses are those of ``solvers.base.STATUSES``."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import solvers
from problems.mpcc import NLP

ITERATION_LIMIT = {"snopt": {"major_iterations": 1}}  # others: max_iter


def rosenbrock(n: int = 30) -> NLP:
    """An unconstrained chained Rosenbrock from x = -1.2 (many iterations; optimum at x = 1)."""
    x = ca.SX.sym("x", n)
    f = sum(100 * (x[i + 1] - x[i] ** 2) ** 2 + (1 - x[i]) ** 2 for i in range(n - 1))
    return NLP(x=x, f=f, g=ca.SX(0, 1), x0=np.full(n, -1.2), lbx=-10, ubx=10, name="rosenbrock")


def infeasible() -> NLP:
    """x0^2 + x1^2 <= 1 and x0 + x1 >= 3: no point satisfies both."""
    x = ca.SX.sym("x", 2)
    return NLP(
        x=x,
        f=ca.sumsqr(x),
        g=ca.vertcat(ca.sumsqr(x), x[0] + x[1]),
        lbg=[-np.inf, 3],
        ubg=[1, np.inf],
        x0=[0.1, 0.2],
        lbx=-10,
        ubx=10,
        name="infeasible",
    )


@pytest.mark.parametrize("name", solvers.available())
def test_an_iteration_limit_is_reported_as_max_iter(name):
    nlp = rosenbrock()
    opts = ITERATION_LIMIT.get(name, {"max_iter": 2})
    res = solvers.get(name).solve(nlp, nlp.x0, nlp.p_value, options=opts)
    assert res.status == "max_iter", (res.status, res.raw_status)
    assert np.max(np.abs(res.x - 1.0)) > 1e-3  # it really stopped short


@pytest.mark.parametrize("name", solvers.available())
def test_an_infeasible_problem_is_never_converged(name):
    nlp = infeasible()
    res = solvers.get(name).solve(nlp, nlp.x0, nlp.p_value, options={"max_wall_time": 30.0})
    assert res.status != "converged", res.raw_status
    assert res.status in ("infeasible", "error", "max_iter", "diverged"), res.raw_status
    assert nlp.constraint_violation(res.x) > 0.1  # and the point says so


@pytest.mark.parametrize("name", solvers.available())
def test_a_wall_time_limit_is_reported_as_timeout(name):
    nlp = rosenbrock(200)
    res = solvers.get(name).solve(nlp, nlp.x0, nlp.p_value, options={"max_wall_time": 1e-6})
    assert res.status == "timeout", (res.status, res.raw_status)
