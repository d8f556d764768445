"""Every failed run carries its cause: records made to fail on purpose get the right category
(``study.verdict.failures``) and the full message of the solve that ended them."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import solvers
from problems.mpcc import MPCC
from solvers.base import BackendInfo, SolverResult
from study.campaign import runner
from study.planning.api import solve
from study.verdict import failures


def stored(rec, tmp_path, time_limit: float = 60.0) -> dict:
    """The record as the study runner stores it (category and message added on save)."""
    store = runner.Store(tmp_path)
    store.save({"key": "k", "config": {"time_limit": time_limit}} | runner.record_of(rec))
    return store.load("k")


def test_an_iteration_limit_is_max_iter(tmp_path):
    rec = solve("seed", "ipopt", options={"max_iter": 2}, time_limit=60)
    doc = stored(rec, tmp_path)
    assert not doc["success"] and doc["category"] == "max_iter"
    assert doc["message"] == "Maximum_Iterations_Exceeded"  # Ipopt's own words


def test_an_infeasible_problem_is_local_infeasibility(tmp_path):
    # one complementarity pair a perp b, and c^2 <= 1 with c >= 3: no point is feasible
    x = ca.SX.sym("x", 3)
    mpcc = MPCC(
        x=x,
        f=ca.sumsqr(x),
        g=ca.vertcat(x[2] ** 2, x[2]),
        lbg=[-np.inf, 3.0],
        ubg=[1.0, np.inf],
        lbx=[0.0, 0.0, -10.0],
        ubx=[10.0, 10.0, 10.0],
        x0=[1.0, 1.0, 0.5],
        G=x[0:1],
        H=x[1:2],
        name="infeasible",
    )
    doc = stored(solve(mpcc, "ipopt", time_limit=60), tmp_path)
    assert doc["category"] == "local_infeasibility", doc["stages"][-1]["raw_status"]


def test_a_time_limit_is_timeout(tmp_path):
    rec = solve("seed", "ipopt", time_limit=1e-3)
    doc = stored(rec, tmp_path, time_limit=1e-3)
    assert not doc["success"] and doc["category"] == "timeout"


def test_a_failed_qp_is_qp_failure_with_the_whole_message(tmp_path, capfd):
    if "casadi-sqp" in solvers.MISSING:
        pytest.skip("casadi-sqp not available")
    doc = stored(solve("seed", "casadi-sqp", time_limit=60), tmp_path)
    assert len(capfd.readouterr().err) < 2000  # CasADi's dump of each failing QP stays off the console
    assert doc["category"] == "qp_failure"
    last = doc["stages"][-1]
    assert last["raw_status"].startswith("qp_failure: OsqpInterface")
    assert "conic process failed" in doc["message"]  # CasADi's own words, not cut


@pytest.fixture
def start_point_backend():
    def lazy(nlp, x0, p, **kw):  # says converged, returns where it started
        return SolverResult("converged", "Solve_Succeeded", np.asarray(x0, float), float("nan"), 1, 0.0)

    solvers.REGISTRY["lazy"] = BackendInfo("lazy", lazy, "test: returns its start point", False)
    yield "lazy"
    del solvers.REGISTRY["lazy"]


def test_a_converged_backend_the_validator_refuses_is_invalid_point(tmp_path, start_point_backend):
    doc = stored(solve("seed", start_point_backend, time_limit=60), tmp_path)
    assert doc["status"] == "converged" and not doc["success"]
    assert doc["category"] == "invalid_point"


def test_categories_are_the_documented_ones():
    assert failures.category({"success": True}) == ""
    assert failures.category({"success": False, "status": "skipped", "stages": []}) == "skipped"
    assert failures.category({"success": False, "status": "timeout", "raw_status": "killed at the hard limit 4 s"}) == (
        "timeout"
    )
    assert failures.category({"success": False, "status": "error", "raw_status": "child exit -11"}) == "error"
    stage = {"status": "error", "cause": "linear_algebra", "raw_status": "SNOPT info 84"}
    assert failures.category({"success": False, "status": "converged", "stages": [stage]}) == "linear_algebra"
