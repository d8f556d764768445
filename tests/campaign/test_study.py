"""The study runner: configs, keys, isolation (hang, crash), resume, Dask, tables and statistics."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import solvers
from solvers.base import BackendInfo
from study.campaign import runner
from study.campaign.config import StudyConfigError, expand, load_config, parse_config
from study.report import tables


def tiny(**grid) -> dict:
    g = {
        "scenarios": ["translate"],
        "transcriptions": ["euler"],
        "knots": [5],
        "solvers": ["ipopt"],
        "schedules": ["scholtes"],
    } | grid
    return {"name": "tiny", "time_limit": 30.0, "grid": [g]}


# ------------------------------------------------------------------ configuration
@pytest.mark.parametrize(
    "raw, where",
    [
        ({"name": "x", "grid": [{}], "colour": 1}, "colour"),
        (tiny(transcriptions=["rk4"]), "grid[0].transcriptions[0]"),
        (tiny(solvers=["fmincon"]), "grid[0].solvers[0]"),
        (tiny(solvers=[{"name": "ipopt", "optionz": {}}]), "grid[0].solvers[0].optionz"),
        (tiny(schedules=[{"scheme": "scholtes", "kappa": 3}]), "grid[0].schedules[0]"),
        (tiny(knots=[1]), "grid[0].knots[0]"),
        (tiny(scenarios=["no_such_scenario"]), "grid[0].scenarios[0]"),
        (tiny(random_goals={"count": 2, "low": [0, 0], "high": [1, 1, 1]}), "grid[0].random_goals.low"),
        (tiny(frictions=["viscous"]), "grid[0].frictions[0]"),
        (tiny(speed=3), "grid[0].speed"),
        ({"name": "has space", "grid": [tiny()["grid"][0]]}, "name"),
        ({**tiny(), "time_limit": -1}, "time_limit"),
        ({**tiny(), "execution": {"controllers": ["pid"]}}, "execution.controllers[0]"),
        ({**tiny(), "execution": {"scenarios": ["seed"]}}, "execution.scenarios[0]"),
        ({**tiny(), "execution": {"trials": 0}}, "execution.trials"),
        ({**tiny(), "execution": {"sizes": [0, -1]}}, "execution.sizes"),
        ({**tiny(), "execution": {"start": [0.1, 0.1]}}, "execution.start"),
        ({**tiny(), "execution": {"friction": 1.5}}, "execution.friction"),
        ({**tiny(), "execution": {"sizes": [0, 6], "friction": 0.2}}, "execution.sizes"),
        ({**tiny(), "execution": {"wind": 1}}, "execution.wind"),
        ({**tiny(), "execution": [1]}, "execution"),
        (
            {
                **tiny(scenarios=["convoy"]),
                "execution": {"scenarios": ["convoy"], "controllers": ["open-loop", "tvlqr"]},
            },
            "execution.scenarios[0]",
        ),
    ],
)
def test_bad_configs_name_the_key(raw, where):
    with pytest.raises(StudyConfigError) as err:
        parse_config(raw)
    assert str(err.value).startswith(where), str(err.value)


def test_an_execution_axis_of_several_sliders_runs_open_loop():
    raw = {**tiny(scenarios=["convoy"]), "execution": {"scenarios": ["convoy"], "controllers": ["open-loop"]}}
    assert parse_config(raw).execution.scenarios == ("convoy",) or list(parse_config(raw).execution.scenarios) == [
        "convoy"
    ]
    with pytest.raises(StudyConfigError) as err:
        parse_config({**raw, "execution": {"scenarios": ["convoy"], "controllers": ["mpc"]}})
    assert "open-loop only" in str(err.value) and "['mpc']" in str(err.value)


def test_shipped_configs_load_and_expand():
    for name in ("default", "smoke", "scaling", "full"):
        cfg = load_config(name)
        specs = expand(cfg, version="test")
        assert specs and len({s.key for s in specs}) == len(specs)


def test_keys_do_not_depend_on_grid_order_and_random_goals_are_seeded():
    a = expand(parse_config(tiny(scenarios=["seed", "translate"], solvers=["ipopt", "slsqp"])), version="v")
    b = expand(parse_config(tiny(scenarios=["translate", "seed"], solvers=["slsqp", "ipopt"])), version="v")
    assert {s.key for s in a} == {s.key for s in b}
    assert {s.key for s in a} != {
        s.key
        for s in expand(parse_config(tiny(scenarios=["seed", "translate"], solvers=["ipopt", "slsqp"])), version="w")
    }
    r = {"count": 3, "seed": 7, "low": [0.05, 0.0, -0.2], "high": [0.15, 0.1, 0.2]}
    g1 = expand(parse_config(tiny(random_goals=r)), version="v")
    g2 = expand(parse_config(tiny(random_goals=r)), version="v")
    assert len(g1) == 4 and [s.key for s in g1] == [s.key for s in g2]
    goals = [tuple(s.scenario_data["goal"]) for s in g1[1:]]
    assert len(set(goals)) == 3 and all(0.05 <= g[0] <= 0.15 for g in goals)


def test_shards_split_a_study_into_disjoint_slices_that_cover_it(tmp_path, monkeypatch):
    cfg = parse_config(tiny(scenarios=["seed", "translate"], solvers=["ipopt", "slsqp"], knots=[4, 5]))
    every = {s.key for s in expand(cfg)}
    ran: list[set[str]] = []
    monkeypatch.setattr(runner, "_run_local", lambda payload, *a: ran.append({p["key"] for p in payload}))
    for k in range(3):
        runner.run_study(cfg, tmp_path / f"s{k}", quiet=True, shard=(k, 3))
        listed = json.loads((tmp_path / f"s{k}" / "study.json").read_text())["keys"]
        assert set(listed) == ran[-1]  # the report covers the slice that ran
    assert len(every) == 8 and set().union(*ran) == every
    assert sum(len(r) for r in ran) == len(every) and all(ran)


@pytest.mark.parametrize("bad", ["3/3", "1", "a/b", "-1/2", "1/0"])
def test_cli_bad_shard_exits_2_and_writes_nothing(tmp_path, bad):
    from study.cli import main

    out = tmp_path / "out"
    assert main(["study", "smoke", "--out", str(out), "--quiet", f"--shard={bad}"]) == 2
    assert not out.exists()


def test_cli_bad_config_exits_2_and_writes_nothing(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        'name = "bad"\n[[grid]]\nscenarios = ["seed"]\nsolvers = ["ipopt"]\nschedules = ["scholtes"]\nknotz = [3]\n'
    )
    out = tmp_path / "out"
    from study.cli import main

    assert main(["study", str(bad), "--out", str(out), "--quiet"]) == 2
    assert not out.exists()


# ------------------------------------------------------------------ isolation
@pytest.fixture
def constructed_backends(monkeypatch):
    def hang(nlp, x0, p, **kw):
        while True:  # ignores every limit
            time.sleep(0.05)

    def crash(nlp, x0, p, **kw):
        os.kill(os.getpid(), signal.SIGSEGV)

    solvers.REGISTRY["hang"] = BackendInfo("hang", hang, "test: never returns", False)
    solvers.REGISTRY["crash"] = BackendInfo("crash", crash, "test: segfaults", False)
    monkeypatch.setattr(runner, "HARD_GRACE", 2.0)
    yield
    del solvers.REGISTRY["hang"], solvers.REGISTRY["crash"]


@pytest.mark.slow
def test_hanging_and_crashing_backends_become_rows(tmp_path, constructed_backends):
    # the hang never returns, so this call ends only because it is killed at 3 * 2 + 2 s;
    # the Ipopt cell gets a limit of its own, far from what it needs under load
    solvers_ = ["hang", "crash", {"name": "ipopt", "time_limit": 120.0}]
    cfg = parse_config({**tiny(solvers=solvers_), "time_limit": 2.0})
    counts = runner.run_study(cfg, tmp_path, workers=2, quiet=True)
    recs = {r["config"]["solver"]: r for r in runner.Store(tmp_path).records()}
    assert counts["cells"] == 3 and set(recs) == {"hang", "crash", "ipopt"}
    assert recs["hang"]["status"] == "timeout" and "killed at the hard limit 8 s" in recs["hang"]["raw_status"]
    assert recs["hang"]["wall_time"] >= 3.0 * 2.0 + 2.0  # not killed before HARD_FACTOR * limit + HARD_GRACE
    assert recs["crash"]["status"] == "error" and "exit -11" in recs["crash"]["raw_status"]
    assert (recs["hang"]["category"], recs["crash"]["category"], recs["ipopt"]["category"]) == ("timeout", "error", "")
    assert recs["ipopt"]["success"]


# ------------------------------------------------------------------ resume
@pytest.mark.slow
def test_interrupted_study_resumes_without_loss_or_duplicates(tmp_path):
    cfg_file = tmp_path / "resume.toml"
    cfg_file.write_text(
        'name = "resume"\ntime_limit = 30.0\n[[grid]]\nscenarios = ["translate", "seed"]\nknots = [5, 6]\n'
        'solvers = ["ipopt"]\nschedules = ["scholtes"]\n'
    )
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "study", "study", str(cfg_file), "--out", str(out), "--workers", "1", "--quiet"]
    env = os.environ | {"PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, process_group=0)
    runs = out / "runs"
    deadline = time.time() + 120
    while time.time() < deadline and len(list(runs.glob("*.json"))) < 1:
        time.sleep(0.1)
    os.killpg(proc.pid, signal.SIGKILL)  # a killed study (worker included)
    proc.wait()
    first = {p.name: p.stat().st_mtime_ns for p in runs.glob("*.json")}
    assert 1 <= len(first) < 4
    subprocess.run(cmd + ["--no-report"], env=env, check=True, capture_output=True)
    after = {p.name: p.stat().st_mtime_ns for p in runs.glob("*.json")}
    assert len(after) == 4  # exactly one record per cell
    assert all(after[k] == v for k, v in first.items())  # finished runs were not redone
    keys = json.loads((out / "study.json").read_text())["keys"]
    assert sorted(keys) == sorted(k.removesuffix(".json") for k in after)
    df = tables.runs_table(runner.Store(out).records(keys))
    assert len(df) == 4 and df.key.is_unique


def test_rerun_timeouts_redoes_only_those(tmp_path):
    cfg = parse_config(tiny(knots=[5, 6]))
    specs = expand(cfg)
    store = runner.Store(tmp_path)
    store.save({"key": specs[0].key, "config": {}, "status": "timeout", "success": False})
    store.save({"key": specs[1].key, "config": {}, "status": "error", "success": False})
    assert [s.key for s in runner.todo(specs, store, False, True)] == [specs[0].key]
    assert [s.key for s in runner.todo(specs, store, True, False)] == [specs[1].key]
    assert runner.todo(specs, store, False, False) == []


# ------------------------------------------------------------------ executors give the same records
COMPARED = ("status", "raw_status", "success", "objective", "iterations")


@pytest.mark.slow
def test_dask_local_cluster_gives_the_same_records_as_the_process_pool(tmp_path):
    cfg = parse_config(tiny(scenarios=["translate", "seed"], knots=[5]))
    runner.run_study(cfg, tmp_path / "pool", workers=2, quiet=True)
    runner.run_study(cfg, tmp_path / "dask", workers=2, dask="local", quiet=True)
    a = {r["key"]: r for r in runner.Store(tmp_path / "pool").records()}
    b = {r["key"]: r for r in runner.Store(tmp_path / "dask").records()}
    assert set(a) == set(b) and len(a) == 2
    for k in a:
        assert {f: a[k].get(f) for f in COMPARED} == {f: b[k].get(f) for f in COMPARED}
        np.testing.assert_array_equal(a[k]["x"], b[k]["x"])
        assert a[k]["config"] == b[k]["config"]


def test_record_schema(tmp_path):
    runner.run_study(parse_config(tiny()), tmp_path, workers=1, quiet=True)
    (rec,) = runner.Store(tmp_path).records()
    for k in (
        "key",
        "config",
        "status",
        "raw_status",
        "success",
        "objective",
        "iterations",
        "wall_time",
        "build_time",
        "solve_time",
        "metrics",
        "stages",
        "trace",
        "x",
        "environment",
        "evaluations",
    ):
        assert k in rec, k
    env = rec["environment"]
    assert {"packages", "cpu", "threads", "git", "date", "python"} <= set(env)
    assert env["threads"]["OPENBLAS_NUM_THREADS"] == "1"
    df = tables.runs_table([rec])
    for col in (
        "success",
        "objective",
        "iterations",
        "f_evals",
        "wall_time",
        "constraint_violation",
        "complementarity",
        "penetration",
        "goal_error",
        "drift_pos",
    ):
        assert col in df


# ------------------------------------------------------------------ statistics on hand-made tables
def test_shifted_geometric_mean_and_charged_time():
    assert tables.sgm(pd.Series([1.0, 1.0]), shift=1.0) == pytest.approx(1.0)
    assert tables.sgm(pd.Series([0.0, 3.0]), shift=1.0) == pytest.approx(1.0)  # exp(mean(log 1, log 4)) - 1
    df = pd.DataFrame(
        {"wall_time": [2.0, 5.0, np.nan], "success": [True, False, False], "time_limit": [10.0, 10.0, 4.0]}
    )
    assert tables.charged_time(df).tolist() == [2.0, 10.0, 10.0]  # the largest limit, for every failure


def test_summary_and_profile_on_a_hand_made_table():
    rows = []
    for prob, (ta, tb) in enumerate([(1.0, 2.0), (4.0, 2.0), (1.0, None)]):
        for solver, t in (("a", ta), ("b", tb)):
            rows.append(
                {
                    "scenario": f"p{prob}",
                    "transcription": "euler",
                    "friction": "seed",
                    "knots": 10,
                    "solver": solver,
                    "schedule": "s",
                    "status": "converged" if t else "error",
                    "success": t is not None,
                    "faithful": True,
                    "wall_time": t if t else 3.0,
                    "time_limit": 10.0,
                    "iterations": 5,
                    "complementarity": 0.0,
                }
            )
    df = pd.DataFrame(rows)
    s = tables.summary(df, ["solver"]).set_index("solver")
    assert s.loc["a", "succeeded"] == 3 and s.loc["b", "succeeded"] == 2
    assert s.loc["a", "success_rate"] == 1.0 and s.loc["b", "success_rate"] == pytest.approx(2 / 3)
    assert s.loc["a", "time_ratio"] == 1.0 and s.loc["b", "time_ratio"] > 1.0
    prof = tables.performance_profile(df, "solver", taus=np.array([1.0, 2.0, 4.0]))
    share = prof.set_index(["solver", "tau"])["share"]
    assert share[("a", 1.0)] == pytest.approx(2 / 3) and share[("a", 4.0)] == 1.0
    assert share[("b", 1.0)] == pytest.approx(1 / 3) and share[("b", 2.0)] == pytest.approx(2 / 3)
    assert share[("b", 4.0)] == pytest.approx(2 / 3)  # the failure never counts


@pytest.mark.slow
def test_report_is_written_from_records(tmp_path):
    runner.run_study(parse_config(tiny(scenarios=["seed"], knots=[6])), tmp_path, workers=1, quiet=True)
    from study.report import write_report

    rep = write_report(tmp_path, with_animation=True)
    text = rep.read_text()
    assert "## Findings" in text and "## Metric definitions" in text and "ipopt" in text
    for f in (
        "runs.parquet",
        "runs.csv",
        "stages.csv",
        "figures/plans_seed.png",
        "figures/sparsity.png",
        "figures/plan.gif",
    ):
        assert (tmp_path / f).exists(), f


def test_the_reports_execution_figure_draws_a_stored_trial():
    # the report draws the nominal open-loop trial from its stored record, not from a simulator Outcome
    from study.report import figures, trial_view

    t = np.linspace(0.0, 1.0, 5)
    frame = pd.DataFrame({"t": t, "x_s": 0.1 * t, "y_s": 0.0 * t, "theta_s": 0.0 * t})
    stored = {"trajectory": np.c_[t, 0.1 * t, 0.0 * t, 0.0 * t, 0.1 * t - 0.05, 0.0 * t].tolist(), "success": True}
    png = figures.execution(frame, [trial_view(stored)], "open-loop")
    assert png[:8] == b"\x89PNG\r\n\x1a\n"


# ------------------------------------------------------------------ execution axis
@pytest.mark.slow
@pytest.mark.skipif("snopt" in solvers.MISSING, reason="Drake not installed")
def test_the_execution_axis_runs_each_valid_plan_per_controller_and_size_and_resumes(tmp_path):
    from study.campaign.execution_grid import load_executions

    raw = tiny(scenarios=["rotate"], knots=[10]) | {
        "execution": {"scenarios": ["rotate"], "controllers": ["open-loop", "tvlqr"], "sizes": [0.0, 1.0], "trials": 2}
    }
    cfg = parse_config(raw)
    out = tmp_path / "s"
    counts = runner.run_study(cfg, out, workers=2, quiet=True)
    assert counts["succeeded"] == 1 and counts["executions"] == {"jobs": 4, "ran": 4, "skipped": 0}
    docs = load_executions(out)
    assert len(docs) == 4 and not any("error" in d for d in docs)
    by = {(d["job"]["controller"], d["job"]["size"]): d for d in docs}
    assert [len(by[c, z]["trials"]) for c in ("open-loop", "tvlqr") for z in (0.0, 1.0)] == [1, 2, 1, 2]
    # the same seeded worlds for both controllers
    assert [t["world"] for t in by["open-loop", 1.0]["trials"]] == [t["world"] for t in by["tvlqr", 1.0]["trials"]]
    assert by["tvlqr", 0.0]["trials"][0]["effort"] > 0 == by["open-loop", 0.0]["trials"][0]["effort"]
    from study.report import write_report

    text = write_report(out, with_animation=False).read_text()
    assert "## Execution in Drake" in text and (out / "figures" / "execution_success.png").exists()
    table = pd.read_csv(out / "execution.csv")
    assert len(table) == 6 and set(table.controller) == {"open-loop", "tvlqr"}
    # a second run finds every job done
    again = runner.run_study(cfg, out, workers=2, quiet=True)
    assert again["ran"] == 0 and again["executions"]["ran"] == 0


def test_an_execution_job_that_raises_is_an_error_row_and_a_damaged_job_file_is_skipped(tmp_path, capsys):
    from problems import load_scenario
    from study.campaign.execution_grid import load_executions, run_job

    job = {"key": "k1", "run_key": "r", "scenario": "seed", "solver": "ipopt", "transcription": "euler"}
    job |= {"friction": "seed", "schedule": "scholtes", "controller": "tvlqr", "size": 0.0, "trials": 1, "seed": 0}
    job |= {"perturbation": {"start": (0.0, 0.0, 0.0), "friction": (1.0, 1.0), "mass": (1.0, 1.0), "com": 0.0}}
    doc = run_job(job, load_scenario("seed").to_dict(), {"t": [0.0, 1.0]})  # a plan without its columns
    assert doc["job"] == job and "error" in doc and "KeyError" in doc["error"] and "trials" not in doc
    folder = tmp_path / "execution"
    folder.mkdir()
    (folder / "k1.json").write_text(json.dumps(doc))
    (folder / "k2.json").write_text("{not json")
    docs = load_executions(tmp_path)
    assert [d["job"]["key"] for d in docs] == ["k1"] and "skipped" in capsys.readouterr().err
    table = tables.execution_table(docs)
    assert len(table) == 1 and not table.success.iloc[0] and "KeyError" in table.error.iloc[0]
    summary = tables.execution_summary(table)
    assert summary.errors.iloc[0] == 1 and summary.success_rate.iloc[0] == 0.0


def test_execution_summary_and_pivot_on_hand_made_trials():
    def trial(controller, size, success, err_mm):
        return {"trial": 0, "success": success, "error_pos_m": err_mm / 1e3, "error_theta_rad": 0.01,
                "max_penetration_m": 0.0, "effort": 0.0, "fallbacks": 0, "wall_time_s": 0.1,
                "solve_times_s": [0.001, 0.003] if controller == "mpc" else []}  # fmt: skip

    docs = []
    for controller, size, outcomes in (
        ("open-loop", 0.0, [(True, 1.0)]),
        ("open-loop", 1.0, [(False, 9.0), (True, 3.0), (False, 7.0), (False, 8.0)]),
        ("mpc", 1.0, [(True, 2.0), (True, 1.0), (False, 6.0), (True, 4.0)]),
    ):
        job = {"key": f"{controller}{size}", "run_key": "r", "scenario": "seed", "solver": "ipopt"}
        job |= {"transcription": "collocation", "friction": "seed", "schedule": "scholtes"}
        job |= {"controller": controller, "size": size}
        docs.append({"job": job, "trials": [trial(controller, size, s, e) for s, e in outcomes]})
    summary = tables.execution_summary(tables.execution_table(docs))
    by = summary.set_index(["controller", "size"])
    assert by.loc[("open-loop", 1.0), "success_rate"] == 0.25 and by.loc[("mpc", 1.0), "success_rate"] == 0.75
    assert by.loc[("open-loop", 1.0), "median_error_mm"] == pytest.approx(7.5)
    assert by.loc[("mpc", 1.0), "solve_median_ms"] == pytest.approx(2.0)  # each trial's median is 2 ms
    pivot = tables.execution_pivot(summary, ["open-loop", "mpc"])
    assert list(pivot.columns[4:]) == ["open-loop s=0", "open-loop s=1", "mpc s=1"]
    assert pivot.iloc[0].tolist()[4:] == [1.0, 0.25, 0.75]


def test_run_keys_follow_the_code_not_tests_or_docs(tmp_path):
    # code_version is part of every run key: a commit to tests/ or docs/ keeps it, a commit to the code changes it
    from study.campaign.config import code_version

    def git(*args):
        subprocess.run(
            ["git", "-C", str(tmp_path), "-c", "user.name=t", "-c", "user.email=t@t", *args],
            check=True,
            capture_output=True,
        )

    for d in ("problems", "tests", "docs"):
        (tmp_path / d).mkdir()
        (tmp_path / d / "a.py").write_text("x = 1\n")
    git("init", "-q")
    git("add", ".")
    git("commit", "-q", "-m", "first")
    first = code_version(tmp_path)
    assert first and "+dirty" not in first

    for d in ("tests", "docs"):
        (tmp_path / d / "a.py").write_text("x = 2\n")
        git("commit", "-q", "-am", d)
        assert code_version(tmp_path) == first

    (tmp_path / "problems" / "a.py").write_text("x = 2\n")
    assert code_version(tmp_path) == first + "+dirty"
    git("commit", "-q", "-am", "code")
    assert code_version(tmp_path) not in (first, first + "+dirty")
