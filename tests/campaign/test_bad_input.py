"""Bad input never costs a traceback, a hang or a lost result: every case below exits with
status 2, a message naming the field or path, and nothing written."""

import json
import math
import shutil
from pathlib import Path

import pytest

from problems import load_scenario
from problems.scenario import SCENARIO_DIR, ScenarioError
from study.cli import main

SEED = (SCENARIO_DIR / "seed.toml").read_text()
STUDY = """name = "bad"
[[grid]]
scenarios = ["seed"]
solvers = ["ipopt"]
schedules = ["scholtes"]
"""


def scenario(tmp_path: Path, old: str, new: str, name: str = "bad.toml") -> Path:
    assert old in SEED, old
    path = tmp_path / name
    path.write_text(SEED.replace(old, new))
    return path


def refused(capsys, tmp_path: Path, argv: list[str], *names: str) -> str:
    """Run the CLI in tmp_path; assert exit status 2, each of ``names`` in the message, no
    traceback, and no file or folder created."""
    before = set(tmp_path.rglob("*"))
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("pushstudy: error: ") and "Traceback" not in err, err
    for name in names:
        assert name in err, (name, err)
    assert set(tmp_path.rglob("*")) == before, "something was written"
    return err


@pytest.fixture(autouse=True)
def in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)


# ----------------------------------------------------------------------------- scenarios
@pytest.mark.parametrize(
    "old, new, field",
    [
        ("knots = 10 ", "knots = 100000 ", "task.knots"),
        ("knots = 10 ", "knots = 99999999999999999999 ", "task.knots"),
        ("goal = [0.1, 0.1, 0.0]", "goal = [0.0, 0.0, 1e6]", "task.goal"),
        ("goal = [0.1, 0.1, 0.0]", "goal = [1e6, 0.0, 0.0]", "task.goal"),
        ("mass = 1.0", "mass = 1e-12", "slider.mass"),
        ("table = 0.3", "table = 1e6", "friction.table"),
        ('name = "seed"', 'name = "../escaped"', "name"),
        ("mass = 1.0", "mass = -1.0", "slider.mass"),
    ],
)
def test_a_bad_scenario_field_is_named(capsys, tmp_path, old, new, field):
    path = scenario(tmp_path, old, new)
    err = refused(capsys, tmp_path, ["solve", str(path)], field)
    if field == "task.knots":
        assert "400" in err  # the cap is in the message


def test_a_list_description_is_refused(capsys, tmp_path):
    start = SEED.index('description = "')
    end = SEED.index("\n", start)
    path = tmp_path / "d.toml"
    path.write_text(SEED[:start] + 'description = ["a", "b"]' + SEED[end:])
    refused(capsys, tmp_path, ["solve", str(path)], "description")


def test_absurd_values_name_the_sensible_range(capsys, tmp_path):
    err = refused(capsys, tmp_path, ["solve", str(scenario(tmp_path, "mass = 1.0", "mass = 1e-12"))], "slider.mass")
    assert "[0.001, 1000] kg" in err
    err = refused(
        capsys, tmp_path, ["solve", str(scenario(tmp_path, "goal = [0.1, 0.1, 0.0]", "goal = [1e6, 0.0, 0.0]"))]
    )
    assert "task.horizon" in err and "at most" in err


def test_a_directory_binary_or_missing_scenario_is_named(capsys, tmp_path):
    (tmp_path / "adir").mkdir()
    refused(capsys, tmp_path, ["solve", "./adir"], "adir", "directory")
    (tmp_path / "bin.toml").write_bytes(b"\x80\x81\xff\x00binary")
    refused(capsys, tmp_path, ["solve", "bin.toml"], "bin.toml", "UTF-8")
    refused(capsys, tmp_path, ["solve", "./nothing.toml"], "nothing.toml")
    refused(capsys, tmp_path, ["solve", "nosuch"], "nosuch", "seed")  # lists the shipped ones


def test_a_bare_name_is_the_shipped_scenario_whatever_lies_in_the_folder(tmp_path):
    (tmp_path / "seed").mkdir()
    assert Path(load_scenario("seed").source).parent == SCENARIO_DIR
    shutil.rmtree(tmp_path / "seed")
    (tmp_path / "seed").write_text("not a scenario")
    assert Path(load_scenario("seed").source).parent == SCENARIO_DIR


def test_polygon_tolerances_are_relative_to_its_size():
    import tomllib

    from problems.scenario import validate

    def with_vertices(vertices, pusher_start=None):
        raw = tomllib.loads(SEED)
        raw["slider"]["vertices"] = [list(v) for v in vertices]
        if pusher_start is not None:
            raw["pusher"]["start"] = list(pusher_start)
        return validate(raw)

    tiny = with_vertices([(1e-7, 1e-7), (-1e-7, 1e-7), (-1e-7, -1e-7), (1e-7, -1e-7)], (-1e-6, 0.0))
    assert len(tiny.vertices) == 4  # a 0.2 um square is convex
    off = [(0.050003, 0.050002), (-0.049997, 0.050002), (-0.049997, -0.049998), (0.050003, -0.049998)]
    assert with_vertices(off).vertices == tuple(off)  # 3.6 um off in hand-typed numbers
    with pytest.raises(ScenarioError, match=r"slider\.vertices.*0.0001 of the polygon's size"):
        with_vertices([(x + 0.002, y) for x, y in off])


# ----------------------------------------------------------------------------- solve options
@pytest.mark.parametrize(
    "spec, field",
    [
        ('{"kappa": "0.5"}', "schedule.kappa"),
        ('{"max_stages": null}', "schedule.max_stages"),
        ('{"max_stages": 2.7}', "schedule.max_stages"),
        ('{"polish": "no"}', "schedule.polish"),
        ('{"scheme": "scholtes", "kappa": 2}', "schedule.kappa"),
        ('{"sigma0": 1', "--schedule"),
    ],
)
def test_a_bad_schedule_is_named(capsys, tmp_path, spec, field):
    refused(capsys, tmp_path, ["solve", "seed", "--schedule", spec], field)


def test_bad_numbers_on_the_command_line(capsys, tmp_path):
    for limit in ("0", "-5", "nan", "inf"):
        refused(capsys, tmp_path, ["solve", "seed", "--time-limit", limit], "--time-limit")
    refused(capsys, tmp_path, ["solve", "seed", "--knots", "100000"], "--knots", "400")
    refused(capsys, tmp_path, ["solve", "seed", "--knots", "1"], "--knots")


def test_an_unknown_solver_is_named_without_stray_quotes(capsys, tmp_path):
    err = refused(capsys, tmp_path, ["solve", "seed", "--solver", "nosuch"], "'nosuch'", "ipopt")
    assert not err.strip().endswith("'")


def test_out_that_is_a_file_or_under_one_is_refused_before_solving(capsys, tmp_path):
    (tmp_path / "f").write_text("x")
    refused(capsys, tmp_path, ["solve", "seed", "--out", "f"], "--out", "not a folder")
    refused(capsys, tmp_path, ["solve", "seed", "--out", "f/sub/deeper"], "--out", "is a file")
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep me")
    refused(capsys, tmp_path, ["solve", "seed", "--out", "mine"], "--out", "notes.txt")
    assert (tmp_path / "mine" / "notes.txt").read_text() == "keep me"


def test_a_reused_out_folder_keeps_no_stale_file(capsys, tmp_path):
    assert main(["solve", "seed", "--out", "o", "--knots", "4"]) in (0, 1)
    assert (tmp_path / "o" / "trajectory.png").exists()
    assert main(["solve", "seed", "--out", "o", "--knots", "4", "--no-figure"]) in (0, 1)
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == ["result.json", "trajectory.csv"]
    assert json.loads((tmp_path / "o" / "result.json").read_text())["config"]["knots"] == 4
    assert [p.name for p in tmp_path.iterdir()] == ["o"]  # no temporary folder left beside it
    capsys.readouterr()


# ----------------------------------------------------------------------------- studies
def study_file(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "s.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    "old, new, field",
    [
        (
            'solvers = ["ipopt"]',
            'solvers = [{name = "ipopt", options = {max_itr = 10}}]',
            "grid[0].solvers[0].options.max_itr",
        ),
        (
            'solvers = ["ipopt"]',
            'solvers = [{name = "sqp", options = {max_itr = 10}}]',
            "grid[0].solvers[0].options.max_itr",
        ),
        ('solvers = ["ipopt"]', 'solvers = [{name = "slsqp", options = {tol = 1}}]', "grid[0].solvers[0].options.tol"),
        (
            'solvers = ["ipopt"]',
            'solvers = [{name = "fatrop", options = {mu_start = 0.1}}]',
            "grid[0].solvers[0].options.mu_start",
        ),
        (
            'solvers = ["ipopt"]',
            'solvers = [{name = "sqp", options = {qp = "cvxpy"}}]',
            "grid[0].solvers[0].options.qp",
        ),
        (
            'solvers = ["ipopt"]',
            'solvers = [{name = "sqp", options = {max_iter = "many"}}]',
            "grid[0].solvers[0].options.max_iter",
        ),
        ('schedules = ["scholtes"]', 'schedules = [{kappa = "0.5"}]', "grid[0].schedules[0]: schedule.kappa"),
        ('schedules = ["scholtes"]', 'schedules = [{polish = "no"}]', "schedule.polish"),
        ('schedules = ["scholtes"]', "schedules = [{max_stages = 2.7}]", "schedule.max_stages"),
        (
            'scenarios = ["seed"]',
            'scenarios = ["seed"]\nrandom_goals = {count = 2, seed = "abc", low = [0, 0, 0], high = [1, 1, 1]}',
            "random_goals.seed",
        ),
        (
            'scenarios = ["seed"]',
            'scenarios = ["seed"]\nrandom_goals = {count = 2, seed = 0, low = [nan, 0, 0], high = [1, 1, 1]}',
            "random_goals.low",
        ),
        (
            'scenarios = ["seed"]',
            'scenarios = ["seed"]\nrandom_goals = {count = true, seed = 0, low = [0, 0, 0], high = [1, 1, 1]}',
            "random_goals.count",
        ),
        ('name = "bad"', 'name = "bad"\ndescription = ["a"]', "description"),
        (
            'scenarios = ["seed"]',
            'scenarios = ["seed"]\nrandom_goals = {count = 2, seed = 0, low = [0, 0, 0], high = [1e6, 0, 0]}',
            "grid[0].random_goals: the goal [1000000.0, 0, 0] for seed: task.goal",
        ),
        ('scenarios = ["seed"]', 'scenarios = ["./nothing.toml"]', "grid[0].scenarios[0]"),
    ],
)
def test_a_bad_study_field_is_named_before_anything_runs(capsys, tmp_path, old, new, field):
    assert old in STUDY
    path = study_file(tmp_path, STUDY.replace(old, new))
    err = refused(capsys, tmp_path, ["study", str(path), "--out", "res"], field)
    if "options.max_itr" in field and "sqp" in new:
        assert "max_iter" in err  # the backend's own option names are listed


def test_a_binary_or_directory_study_config_is_named(capsys, tmp_path):
    (tmp_path / "bin.toml").write_bytes(b"\xff\xfe\x00\x81")
    refused(capsys, tmp_path, ["study", "bin.toml", "--out", "res"], "bin.toml", "UTF-8")
    (tmp_path / "cfgdir").mkdir()
    refused(capsys, tmp_path, ["study", "cfgdir", "--out", "res"], "cfgdir", "directory")


def test_study_out_that_is_a_file_is_refused(capsys, tmp_path):
    (tmp_path / "res").write_text("x")
    refused(capsys, tmp_path, ["study", str(study_file(tmp_path, STUDY)), "--out", "res"], "--out")


def test_an_unreachable_dask_scheduler_fails_fast_and_writes_nothing(capsys, tmp_path):
    path = study_file(tmp_path, STUDY)
    refused(capsys, tmp_path, ["study", str(path), "--out", "res", "--dask", "tcp://127.0.0.1:1"], "tcp://127.0.0.1:1")


# ----------------------------------------------------------------------------- report
def test_report_skips_a_corrupt_record_and_names_it(capsys, tmp_path):
    from study.campaign import runner
    from study.campaign.config import parse_config

    cfg = parse_config(
        {
            "name": "three",
            "time_limit": 60.0,
            "grid": [
                {
                    "scenarios": ["translate"],
                    "knots": [5],
                    "solvers": ["ipopt"],
                    "schedules": ["scholtes", "lin-fukushima", "elastic-inf"],
                }
            ],
        }
    )
    res = tmp_path / "res"
    runner.run_study(cfg, res, workers=2, quiet=True)
    runs = sorted((res / "runs").glob("*.json"))
    assert len(runs) == 3
    runs[0].write_text(runs[0].read_text()[:100])  # a half-written record
    assert main(["report", str(res)]) == 0
    err = capsys.readouterr().err
    assert runs[0].name in err and "Traceback" not in err
    import pandas as pd

    assert len(pd.read_csv(res / "runs.csv")) == 2


def test_report_of_a_folder_without_records(capsys, tmp_path):
    refused(capsys, tmp_path, ["report", "nothing"], "nothing")
    (tmp_path / "res" / "runs").mkdir(parents=True)
    assert main(["report", "res"]) == 2
    assert "no run records" in capsys.readouterr().err


def test_a_1000_vertex_polygon_is_refused_with_the_cap(capsys, tmp_path):
    angles = [2 * math.pi * k / 1000 for k in range(1000)]
    ring = ", ".join(f"[{0.05 * math.cos(a):.9f}, {0.05 * math.sin(a):.9f}]" for a in angles)
    start = SEED.index("vertices = ")
    end = SEED.index("\n", start)
    (tmp_path / "poly.toml").write_text(SEED[:start] + f"vertices = [{ring}]" + SEED[end:])
    refused(capsys, tmp_path, ["solve", "poly.toml"], "slider.vertices", "64")


def test_execute_without_drake_is_exit_2_and_writes_nothing(tmp_path, monkeypatch, capsys):
    """A valid plan folder, but Drake missing: a message naming Drake, exit status 2, no files."""
    import json

    import solvers
    from problems import load_scenario
    from study.cli import main

    plan = tmp_path / "plan"
    plan.mkdir()
    (plan / "result.json").write_text(json.dumps({"success": True, "scenario": load_scenario("seed").to_dict()}))
    cols = ("t", "x_s", "y_s", "theta_s", "x_p", "y_p", "vx_p", "vy_p")
    (plan / "trajectory.csv").write_text(",".join(cols) + "\n" + "\n".join(",".join(["0.0"] * 8) for _ in range(2)))
    before = sorted(p.name for p in plan.iterdir())
    monkeypatch.setitem(solvers.MISSING, "snopt", "No module named 'pydrake'")
    assert main(["execute", str(plan)]) == 2
    assert "needs Drake" in capsys.readouterr().err
    assert sorted(p.name for p in plan.iterdir()) == before
