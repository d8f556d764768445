"""Each backend's status mapping, by forcing each failure: a tiny iteration limit, an
infeasible problem, a CPU-time limit. The statuses are those of ``solvers.base.STATUSES``."""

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
    res = solvers.get(name).solve(nlp, nlp.x0, nlp.p_value, options={"max_cpu_time": 30.0})
    assert res.status != "converged", res.raw_status
    assert res.status in ("infeasible", "error", "max_iter", "diverged"), res.raw_status
    assert nlp.constraint_violation(res.x) > 0.1  # and the point says so


@pytest.mark.parametrize("name", solvers.available())
def test_a_cpu_time_limit_is_reported_as_timeout(name):
    nlp = rosenbrock(200)
    res = solvers.get(name).solve(nlp, nlp.x0, nlp.p_value, options={"max_cpu_time": 1e-6})
    assert res.status == "timeout", (res.status, res.raw_status)


def test_a_schedule_counts_cpu_time_not_waiting(monkeypatch):
    # a backend that waits 0.3 s per stage without computing: under a 0.5 s limit counted in
    # CPU seconds every stage runs; counted in wall time, the second would be the last
    import time

    from problems.macmpec import PROBLEMS
    from solvers.base import BackendInfo, SolverResult
    from study.planning.schedules import Schedule, run

    def waiting(nlp, x0, p, **kw):
        time.sleep(0.3)
        return SolverResult("converged", "ok", np.asarray(x0, float), 0.0, 1, 0.3)

    monkeypatch.setitem(solvers.REGISTRY, "waiting", BackendInfo("waiting", waiting, "test: sleeps", False))
    mpcc = PROBLEMS["bard1"]()
    res = run(mpcc, "waiting", Schedule(max_stages=5, comp_tol=1e-300, polish=False), time_limit=0.5)
    assert len(res.stages) == 5


def test_no_solve_starts_with_its_time_used_up(monkeypatch):
    # a backend that overruns its limit (0.35 CPU s per call under a 0.3 s limit), with a
    # polish due after every stage: no call gets a max_cpu_time <= 0 (Ipopt rejects it)
    import time

    from problems.macmpec import PROBLEMS
    from solvers.base import BackendInfo, SolverResult
    from study.planning.schedules import Schedule, run

    limits = []

    def burning(nlp, x0, p, options=None, **kw):
        limits.append(float((options or {})["max_cpu_time"]))
        t0 = time.process_time()
        while time.process_time() - t0 < 0.35:
            pass
        return SolverResult("converged", "ok", np.asarray(x0, float), 0.0, 1, 0.35)

    monkeypatch.setitem(solvers.REGISTRY, "burning", BackendInfo("burning", burning, "test: burns CPU", False))
    mpcc = PROBLEMS["bard1"]()
    sch = Schedule(max_stages=5, comp_tol=1e-300, polish_each_stage=True)
    run(mpcc, "burning", sch, accept=lambda x: False, time_limit=0.3)
    assert limits and min(limits) > 0, limits
