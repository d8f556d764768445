"""Plans with several sliders: every shipped several-slider scenario has a valid Euler plan with
Ipopt under the default schedule, and its files carry the documented columns."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

import study
from problems import load_scenario, shipped_names
from study.cli import main

SEVERAL = [name for name in shipped_names() if load_scenario(name).sliders]


def test_three_several_slider_scenarios_are_shipped():
    assert {"convoy", "tool", "pass_by"} <= set(SEVERAL)


def test_a_plan_that_did_not_validate_still_writes_every_sliders_columns(tmp_path):
    out = tmp_path / "o"
    assert (
        main(["solve", "convoy", "--transcription", "euler", "--time-limit", "0.001", "--no-figure", "--out", str(out)])
        == 1
    )
    frame = pd.read_csv(out / "trajectory.csv")
    head = ["t", "point", "x_p", "y_p", "vx_p", "vy_p", "ux", "uy"]
    for name in ("a", "b"):
        head += [f"{k}_{name}" for k in ("x", "y", "theta", "vx", "vy", "omega")]
        head += [f"{f}_{name}_{k}" for k in range(4) for f in ("fn", "ft")]
    assert list(frame.columns) == head + ["fx_a_b", "fy_a_b", "cx_a_b", "cy_a_b"]
    assert json.loads((out / "result.json").read_text())["scenario"]["sliders"][1]["name"] == "b"


def test_execute_refuses_feedback_for_a_several_slider_plan_naming_why(tmp_path, capsys):
    out = tmp_path / "o"
    main(["solve", "convoy", "--transcription", "euler", "--time-limit", "0.001", "--no-figure", "--out", str(out)])
    capsys.readouterr()
    for controller in ("tvlqr", "mpc"):
        assert main(["execute", str(out), "--controller", controller]) == 2
        err = capsys.readouterr().err
        assert "moves 2 sliders" in err and "--controller open-loop" in err
    assert not (out / "execution.json").exists()


@pytest.mark.slow
@pytest.mark.parametrize("name", ["convoy", "tool", "pass_by"])
def test_each_several_slider_scenario_has_a_valid_euler_plan(name):
    rec = study.solve(name, "ipopt", transcription="euler", time_limit=240)
    assert rec.success, rec.summary()
    m = rec.metrics
    assert m["slider_overlap"] <= 1e-6 and m["slider_sweep"] <= 1e-6 and m["goal_excess"] <= 1e-6
    sc = load_scenario(name)
    final = rec.mpcc.unpack(rec.x)["X"][-1]
    for i, body in enumerate(sc.bodies):  # every slider ends at its own goal
        assert np.all(np.abs(final[3 * i : 3 * i + 3] - body.goal) <= np.asarray(body.goal_tolerance) + 1e-6)
