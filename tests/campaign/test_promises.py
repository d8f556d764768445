"""What the README promises of the command line and of studies, each run end to end."""

from __future__ import annotations

import json
import re
import shutil
from dataclasses import asdict
from pathlib import Path

from problems import shipped_names
from problems.scenario import SCENARIO_DIR
from study.campaign.config import expand, parse_config
from study.cli import main


def test_a_solve_that_does_not_validate_exits_1_and_still_writes_its_record(tmp_path, capsys):
    # a time limit too short for any stage: the run ends without a valid point
    out = tmp_path / "o"
    assert main(["solve", "seed", "--time-limit", "0.001", "--no-figure", "--out", str(out)]) == 1
    doc = json.loads((out / "result.json").read_text())
    assert doc["success"] is False
    assert "FAILED" in capsys.readouterr().out


def test_scenarios_lists_every_shipped_scenario(capsys):
    assert main(["scenarios"]) == 0
    listed = [line.split()[0] for line in capsys.readouterr().out.splitlines()]
    assert listed == shipped_names() and "seed" in listed


def counts(text: str) -> dict[str, int]:
    m = re.search(r"(\d+) cells, ran (\d+): (\d+) valid, (\d+) failed", text)
    assert m, text
    return dict(zip(("cells", "ran", "valid", "failed"), map(int, m.groups()), strict=True))


def test_rerun_failed_redoes_only_the_failed_cell(tmp_path, capsys):
    cfg = tmp_path / "s.toml"
    cfg.write_text(
        'name = "rerun"\ntime_limit = 60.0\n[[grid]]\nscenarios = ["translate"]\nknots = [5]\n'
        'solvers = ["ipopt", {name = "ipopt", options = {max_iter = 1}}]\nschedules = [{scheme = "scholtes", max_stages = 1, polish = false}]\n'
    )
    args = ["study", str(cfg), "--out", str(tmp_path / "res"), "--quiet", "--no-report"]
    assert main(args) == 0
    first = counts(capsys.readouterr().out)
    assert first["cells"] == 2 and first["ran"] == 2 and first["failed"] >= 1
    assert main(args) == 0
    assert counts(capsys.readouterr().out)["ran"] == 0  # resumed: nothing to do
    assert main([*args, "--rerun-failed"]) == 0
    again = counts(capsys.readouterr().out)
    assert again["ran"] == first["failed"]


def test_a_run_key_depends_on_the_scenario_content_not_its_file_name(tmp_path):
    copy = tmp_path / "elsewhere.toml"
    shutil.copy(SCENARIO_DIR / "seed.toml", copy)
    grid = {"solvers": ["ipopt"], "schedules": ["scholtes"]}

    def keys(scenario: str) -> list[str]:
        cfg = parse_config({"name": "k", "grid": [grid | {"scenarios": [scenario]}]})
        return [s.key for s in expand(cfg, version="v")]

    assert keys("seed") == keys(str(copy))
    changed = tmp_path / "changed.toml"
    changed.write_text(Path(copy).read_text().replace("mass = 1.0", "mass = 1.1"))
    assert keys(str(changed)) != keys("seed")


def test_a_known_but_missing_solver_gives_skipped_rows(monkeypatch):
    import solvers
    from study.campaign import runner

    monkeypatch.setitem(solvers.MISSING, "absent", "not built here")
    cfg = parse_config(
        {"name": "m", "grid": [{"scenarios": ["seed"], "solvers": ["absent"], "schedules": ["scholtes"]}]}
    )
    (spec,) = expand(cfg, version="v")  # accepted at load time, one cell
    rec = runner.execute(asdict(spec))  # what a worker runs
    assert rec["status"] == "skipped" and rec["success"] is False and "not built here" in rec["raw_status"]
