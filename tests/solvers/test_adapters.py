"""Every registered backend, checked the same way: from a start that is not the solution it
reaches a published optimum, judged from the returned point alone (an adapter that returns
its start point, or a stale point with a good flag, fails)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import solvers
from problems.macmpec import PROBLEMS
from study import solve

# Hock & Schittkowski problem 71: optimum f* = 17.0140173 at x* below (Hock & Schittkowski 1981)
HS71_X = np.array([1.0, 4.74299963, 3.82114998, 1.37940829])
HS71_F = 17.0140173


@pytest.mark.parametrize("name", solvers.available())
def test_each_backend_reaches_the_hs71_optimum_from_its_standard_start(name, hs71):
    nlp = hs71
    res = solvers.get(name).solve(nlp, nlp.x0, nlp.p_value, options={"max_cpu_time": 60.0})
    assert res.status == "converged", res.raw_status
    np.testing.assert_allclose(res.x, HS71_X, atol=2e-4)
    f = float(ca.Function("f", [nlp.x], [nlp.f])(res.x))
    assert f == pytest.approx(HS71_F, abs=1e-5)  # the objective of the returned point, not the reported one
    assert nlp.constraint_violation(res.x) <= 1e-6


@pytest.mark.parametrize("name", [n for n in solvers.available() if n != "slsqp"])  # scipy's SLSQP returns none
def test_returned_multipliers_satisfy_an_independent_kkt_check(name, hs71, independent_kkt):
    # stationarity from a fresh CasADi graph, not the solver's: a start point returned as
    # "converged" or multipliers of the wrong sign fail it
    res = solvers.get(name).solve(hs71, hs71.x0, hs71.p_value, options={"max_cpu_time": 60.0})
    assert res.status == "converged", res.raw_status
    assert independent_kkt(hs71, res.x, res.lam_g, res.lam_x) <= 1e-5


@pytest.mark.parametrize("name", solvers.available())
def test_each_backend_stops_at_the_common_iteration_limit(name, hs71):
    # HS71 from its standard start takes every method here more than 2 iterations; with the
    # common ``max_iter`` (a schedule's polish uses it) the backend stops short and says so
    nlp = hs71
    short = solvers.get(name).solve(nlp, nlp.x0, nlp.p_value, options={"max_cpu_time": 60.0, "max_iter": 2})
    assert short.status == "max_iter", short.raw_status
    assert np.abs(short.x - HS71_X).max() > 1e-3


@pytest.mark.parametrize("name", solvers.available())
def test_each_backend_solves_bard1_whose_start_is_not_the_solution(name):
    """bard1 (MacMPEC, f* = 17 at x = 1, y = 0, l = (3.5, 0, 0)): validated from the returned point."""
    mpcc = PROBLEMS["bard1"]()
    assert np.linalg.norm(mpcc.x0 - [1, 0, 3.5, 0, 0]) > 1
    rec = solve(mpcc, solver=name, schedule="scholtes", time_limit=120)
    assert rec.success, rec.summary()
    assert rec.objective == pytest.approx(17.0, abs=1e-4)


@pytest.mark.parametrize("backend", ["casadi-sqp", "casadi-sqp-qrqp"])
def test_casadi_sqpmethod_peer_on_hs71(backend, hs71):
    nlp = hs71
    res = solvers.get(backend).solve(nlp, nlp.x0, nlp.p_value)
    assert res.status == "converged"
    assert res.objective == pytest.approx(17.0140173, rel=1e-6)
