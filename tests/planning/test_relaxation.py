"""Relaxation schemes and schedules: known MacMPEC solutions, the exact baseline, recovery, polish, records."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

import solvers
from problems.macmpec import PROBLEMS, classify
from problems.relaxation import SCHEMES
from solvers.base import BackendInfo, failed
from study import solve
from study.bench.macmpec_table import totals
from study.planning.schedules import Schedule, schedule_from
from study.verdict.validate import validate

RELAXING = [s for s in SCHEMES if s != "exact"]
# problems with a unique known solution point (PROBLEMS.md)
KNOWN_POINTS = {"kth1": [0.0, 0.0], "kth2": [0.0, 1.0], "kth3": [0.0, 1.0], "jr1": [0.5, 0.5]}
KNOWN_VALUE_ONLY = ["scholtes3", "scale1"]
STAGE_KEYS = {
    "index",
    "kind",
    "sigma",
    "status",
    "raw_status",
    "iterations",
    "build_time",
    "solve_time",
    "objective",
    "constraint_violation",
    "complementarity",
    "accepted",
}


@pytest.mark.parametrize("scheme", RELAXING)
@pytest.mark.parametrize("name", [*KNOWN_POINTS, *KNOWN_VALUE_ONLY])
def test_each_scheme_reaches_the_known_solution(scheme, name):
    mpcc = PROBLEMS[name]()
    x0 = np.asarray(mpcc.x0, float)
    if name in KNOWN_POINTS and np.linalg.norm(x0 - KNOWN_POINTS[name]) < 0.1:
        x0 = np.asarray(KNOWN_POINTS[name]) + 0.5  # kth1 starts at its solution: start elsewhere
    rec = solve(mpcc, solver="ipopt", schedule={"scheme": scheme, "sigma0": 1.0}, x0=x0)
    assert classify(mpcc, rec.x, rec.objective, rec.success) == "solved", (rec.objective, rec.metrics)
    if name in KNOWN_POINTS:
        np.testing.assert_allclose(rec.x, KNOWN_POINTS[name], atol=1e-4)
    relaxed = [s for s in rec.stages if s["kind"] != "polish"]
    sigmas = [s["sigma"] for s in relaxed if s["kind"] == "relax"]
    assert all(b < a for a, b in zip(sigmas, sigmas[1:])), sigmas  # sigma -> 0 along accepted stages
    assert rec.metrics["complementarity"] <= 1e-6


def test_exact_scheme_stalls_on_scholtes3_and_the_record_says_so():
    """Unrelaxed G.H <= 0 has no interior: Ipopt with its own regularisation stops in the
    (1e-4, 1e-4) area claiming convergence, and the record says it failed. (With the
    adapter's always-on regularisation of the constraint block, ``perturb_always_cd``, it
    reaches the solution.)"""
    mpcc = PROBLEMS["scholtes3"]()
    regularised = solve(mpcc, solver="ipopt", schedule="exact")
    assert regularised.success and classify(mpcc, regularised.x, regularised.objective, True) == "solved"
    rec = solve(mpcc, solver="ipopt", schedule="exact", options={"perturb_always_cd": "no"})
    assert len(rec.stages) == 1 and rec.stages[0]["kind"] == "relax"  # one solve, no polish
    assert not rec.success
    assert rec.metrics["complementarity"] > 1e-6
    assert classify(mpcc, rec.x, rec.objective, rec.success) == "failed"
    # the same problem relaxed is solved
    assert solve(mpcc, solver="ipopt", schedule="scholtes").success


@pytest.fixture
def flaky_backend():
    """Ipopt, except that its first solve at sigma = 1e-3 fails (garbage point, 'error'), as a
    cold-ish warm start can; from the recovery's closer point the same sigma then succeeds."""
    ipopt = solvers.get("ipopt")
    calls = []

    def solve_(nlp, x0, p, **kw):
        calls.append(float(p[-1]))
        if math.isclose(float(p[-1]), 1e-3) and sum(math.isclose(c, 1e-3) for c in calls) == 1:
            return failed("constructed failure", np.full_like(np.asarray(x0, float), np.nan))
        return ipopt.solve(nlp, x0, p, **kw)

    solvers.REGISTRY["flaky"] = BackendInfo("flaky", solve_, "test: fails at sigma=1e-3", True)
    yield calls
    del solvers.REGISTRY["flaky"]


def test_recovery_steps_sigma_back_up(flaky_backend):
    mpcc = PROBLEMS["kth3"]()
    rec = solve(mpcc, solver="flaky", schedule={"scheme": "scholtes", "sigma0": 1e-1, "kappa": 0.1})
    kinds = [s["kind"] for s in rec.stages]
    assert "recovery" in kinds
    failed_stage = next(s for s in rec.stages if not s["accepted"] and s["kind"] == "relax")
    assert math.isclose(failed_stage["sigma"], 1e-3)
    recovery = rec.stages[kinds.index("recovery")]
    assert math.isclose(recovery["sigma"], math.sqrt(1e-3 * 1e-2))  # geometric mean of failed and last good
    assert recovery["accepted"]
    # the path then passes the failed sigma again (kappa <- sqrt(kappa)), from the closer point
    assert sum(math.isclose(c, 1e-3) for c in flaky_backend) == 2
    assert rec.success and classify(mpcc, rec.x, rec.objective, rec.success) == "solved"


def test_recovery_is_bounded():
    """A backend that always fails (non-finite point) ends after 1 + max_recoveries stages, as a failure."""

    def broken(nlp, x0, p, **kw):
        return failed("always", np.full_like(np.asarray(x0, float), np.nan))

    solvers.REGISTRY["broken"] = BackendInfo("broken", broken, "test", False)
    try:
        mpcc = PROBLEMS["scholtes3"]()
        rec = solve(mpcc, solver="broken", schedule={"scheme": "scholtes", "max_recoveries": 2})
    finally:
        del solvers.REGISTRY["broken"]
    assert len(rec.stages) == 3 and [s["kind"] for s in rec.stages] == ["relax", "recovery", "recovery"]
    assert rec.status == "error" and not rec.success


def test_an_accepted_polish_sets_the_runs_status():
    """Relaxed stages that stop short (usable points, status max_iter) and a polish that converges
    and is accepted: the run's status and raw status are the polish's, not the last stage's."""
    ipopt = solvers.get("ipopt")

    def stalling(nlp, x0, p, **kw):
        res = ipopt.solve(nlp, x0, p, **kw)
        if not nlp.name.endswith("/branch"):
            res.status, res.raw_status = "max_iter", "Maximum_Iterations_Exceeded"
        return res

    solvers.REGISTRY["stalling"] = BackendInfo("stalling", stalling, "test: relaxed stages stop short", True)
    try:
        rec = solve(PROBLEMS["kth3"](), solver="stalling", schedule={"scheme": "scholtes", "max_stages": 2})
    finally:
        del solvers.REGISTRY["stalling"]
    assert [s["status"] for s in rec.stages] == ["max_iter", "max_iter", "converged"]
    assert rec.stages[-1]["kind"] == "polish" and rec.stages[-1]["accepted"] and rec.success
    assert (rec.status, rec.raw_status) == ("converged", "Solve_Succeeded")


def test_polish_fixes_the_branch_of_a_coarse_relaxed_point():
    """One scholtes stage at sigma = 1e-2 leaves kth3 about 1e-2 from complementarity; polish makes it exact."""
    mpcc = PROBLEMS["kth3"]()
    coarse = solve(mpcc, solver="ipopt", schedule={"scheme": "scholtes", "max_stages": 1, "polish": False})
    assert coarse.metrics["complementarity"] > 1e-4 and not coarse.success
    rec = solve(mpcc, solver="ipopt", schedule={"scheme": "scholtes", "max_stages": 1, "polish": True})
    assert [s["kind"] for s in rec.stages] == ["relax", "polish"]
    assert rec.stages[-1]["accepted"] and rec.success
    np.testing.assert_allclose(rec.x, KNOWN_POINTS["kth3"], atol=1e-8)


def test_polish_is_discarded_when_the_validator_rejects_it():
    from study.planning.schedules import run

    mpcc = PROBLEMS["kth3"]()
    out = run(mpcc, "ipopt", {"scheme": "scholtes", "max_stages": 1}, accept=lambda x: False)
    assert out.stages[-1].kind == "polish" and not out.stages[-1].accepted and not out.polished
    assert out.stages[-1].complementarity < out.stages[0].complementarity  # it was better, yet not kept
    np.testing.assert_allclose(out.x, run(mpcc, "ipopt", {"scheme": "scholtes", "max_stages": 1, "polish": False}).x)


def test_polish_each_stage_stops_at_the_first_accepted_polish():
    from study.planning.schedules import run

    mpcc = PROBLEMS["kth3"]()

    def accept(x):
        return bool(validate(mpcc, x)["success"])

    full = run(mpcc, "ipopt", {"scheme": "scholtes", "polish_stable": False}, accept=accept)
    early = run(mpcc, "ipopt", {"scheme": "scholtes", "polish_each_stage": True}, accept=accept)
    assert [s.kind for s in early.stages] == ["relax", "polish"]  # the first stage's branch is right
    assert early.polished and early.stages[-1].accepted
    assert len(full.stages) > len(early.stages)
    np.testing.assert_allclose(early.x, KNOWN_POINTS["kth3"], atol=1e-8)
    # a rejected polish does not stop the schedule
    never = run(mpcc, "ipopt", {"scheme": "scholtes", "polish_each_stage": True}, accept=lambda x: False)
    kinds = [s.kind for s in never.stages]
    assert kinds.count("relax") == len([s for s in full.stages if s.kind == "relax"]) and not never.polished


def test_the_polish_follows_the_first_stable_branch_once():
    """By default the polish is tried as soon as two successive stages identify the same
    branch; a rejected one is not tried again on that branch, and the schedule goes on."""
    from study.planning.schedules import run

    mpcc = PROBLEMS["kth3"]()

    def accept(x):
        return bool(validate(mpcc, x)["success"])

    late = run(mpcc, "ipopt", {"scheme": "scholtes", "polish_stable": False}, accept=accept)
    stable = run(mpcc, "ipopt", "scholtes", accept=accept)
    kinds = [s.kind for s in stable.stages]
    assert kinds[-1] == "polish" and set(kinds[:-1]) == {"relax"} and len(kinds) >= 3
    # the two stages before the polish identified the branch, each complementary to stable_comp
    assert all(s.complementarity <= Schedule().stable_comp for s in stable.stages[-3:-1])
    assert stable.polished and len(stable.stages) < len(late.stages)
    np.testing.assert_allclose(stable.x, KNOWN_POINTS["kth3"], atol=1e-8)
    never = run(mpcc, "ipopt", "scholtes", accept=lambda x: False)
    kinds = [s.kind for s in never.stages]
    assert kinds.count("relax") == [s.kind for s in late.stages].count("relax") and not never.polished
    assert kinds.count("polish") == 2  # once on the stable branch, once at the end


@pytest.mark.parametrize("scheme", SCHEMES)
def test_every_scheme_runs_on_the_seed_scenario_with_stage_records(scheme):
    rec = solve("seed", solver="ipopt", schedule=scheme, with_fidelity=False, time_limit=120)
    assert rec.stages, "no stage recorded"
    for s in rec.stages:
        assert STAGE_KEYS <= set(s), set(s) ^ STAGE_KEYS
        assert s["status"] in solvers.STATUSES
    assert rec.iterations == sum(s["iterations"] for s in rec.stages)
    # success is the validator's verdict, recomputed here from the returned point alone
    again = validate(rec.mpcc, rec.x, with_fidelity=False)
    assert rec.success == again["success"]
    if rec.success:
        assert again["constraint_violation"] <= 1e-6 and again["complementarity"] <= 1e-6


def test_schedule_config_errors_name_the_key():
    with pytest.raises(ValueError, match="kappa"):
        schedule_from({"scheme": "scholtes", "kappa": 2.0})
    with pytest.raises(ValueError, match="sigma_0"):
        schedule_from({"scheme": "scholtes", "sigma_0": 1.0})
    with pytest.raises(ValueError, match="schedule: 'scholtez' is not one of"):
        schedule_from("scholtez")
    assert Schedule(rule="superlinear").next_sigma(1e-2, 0.1) == pytest.approx(1e-3)
    assert Schedule(rule="superlinear").next_sigma(0.5, 0.9) == pytest.approx(0.5**1.5)


def test_totals_count_results_per_backend_and_schedule():
    df = pd.DataFrame(
        {
            "problem": ["a", "b", "c", "a", "b", "c"],
            "backend": ["ipopt"] * 3 + ["slsqp"] * 3,
            "schedule": ["scholtes"] * 6,
            "result": ["solved", "solved", "failed", "solved", "feasible", "failed"],
            "wall_time_s": [1.0, 2.0, 3.0, 1.0, 1.0, 1.0],
            "iterations": [1, 2, 3, 4, 5, 6],
        }
    )
    t = totals(df).set_index("backend")
    assert t.loc["ipopt", ["solved", "feasible", "failed"]].tolist() == [2, 0, 1]
    assert t.loc["slsqp", ["solved", "feasible", "failed"]].tolist() == [1, 1, 1]
    assert t.loc["ipopt", "time_s"] == 6.0 and t.index[0] == "ipopt"  # most solved first


def test_polish_gets_only_what_is_left_of_the_time_limit():
    """The polish's ``max_cpu_time`` is the time left when it starts, not the last stage's budget;
    with nothing left it is not run at all."""
    import time

    from study.planning.schedules import run

    ipopt = solvers.get("ipopt")
    budgets: list[tuple[str, float]] = []

    def slow(nlp, x0, p, **kw):
        budgets.append((nlp.meta.get("scheme", ""), float(kw["options"]["max_cpu_time"])))
        t0 = time.process_time()
        while time.process_time() - t0 < 0.3:  # the limits count CPU time: burn it
            pass
        return ipopt.solve(nlp, x0, p, **kw)

    solvers.REGISTRY["slow"] = BackendInfo("slow", slow, "test: 0.3 CPU s per solve", True)
    try:
        mpcc = PROBLEMS["kth3"]()
        out = run(mpcc, "slow", {"scheme": "scholtes", "max_stages": 1}, time_limit=5.0)
        (_, stage_budget), (kind, polish_budget) = budgets
        assert kind == "branch" and out.stages[-1].kind == "polish"
        assert polish_budget <= stage_budget - 0.3  # the stage's 0.3 s were taken off
        budgets.clear()
        out = run(mpcc, "slow", {"scheme": "scholtes", "max_stages": 1}, time_limit=0.2)
        assert len(budgets) == 1 and [s.kind for s in out.stages] == ["relax"]  # no time left: no polish
    finally:
        del solvers.REGISTRY["slow"]


def test_relaxed_stages_use_the_schedules_stage_tolerance_and_the_polish_the_backends_own():
    """A backend that names its tolerance option gets ``stage_tol`` in every relaxed stage; the
    polish keeps the backend's default, and a tolerance the caller gives is kept everywhere."""
    from study.planning.schedules import run

    ipopt = solvers.get("ipopt")
    seen: list[tuple[str, object]] = []

    def recording(nlp, x0, p, **kw):
        seen.append((nlp.meta.get("scheme", ""), (kw.get("options") or {}).get("tol")))
        return ipopt.solve(nlp, x0, p, **kw)

    solvers.REGISTRY["recording"] = BackendInfo("recording", recording, "test: records options", True, tolerance="tol")
    try:
        mpcc = PROBLEMS["kth3"]()
        out = run(mpcc, "recording", {"scheme": "scholtes", "stage_tol": 1e-5, "polish_stable": False})
        relaxed = [tol for scheme, tol in seen if scheme == "scholtes"]
        polish = [tol for scheme, tol in seen if scheme == "branch"]
        assert relaxed and all(t == 1e-5 for t in relaxed)
        assert polish and all(t is None for t in polish)
        assert classify(mpcc, out.x, out.objective, True) == "solved"
        seen.clear()
        run(mpcc, "recording", "scholtes", options={"tol": 1e-9})
        assert seen and all(t == 1e-9 for _, t in seen)
    finally:
        del solvers.REGISTRY["recording"]


@pytest.mark.parametrize("name", ["jr2", "scale2", "flp2"])
def test_a_loose_first_stage_does_not_decide_the_branch(name):
    """From sigma0 = 10 the first stages' pairs are far from complementary and their smaller
    sides are not yet the solution's: the stable polish waits for stages complementary to
    stable_comp, and the schedule reaches the published optimum."""
    from study.planning.schedules import run

    mpcc = PROBLEMS[name]()
    out = run(
        mpcc, "ipopt", {"scheme": "scholtes", "sigma0": 10.0}, accept=lambda x: bool(validate(mpcc, x)["success"])
    )
    assert validate(mpcc, out.x)["success"]
    f_star = mpcc.meta["f_star"]
    assert abs(out.objective - f_star) <= 1e-4 * max(1.0, abs(f_star)), (out.objective, f_star)
