"""Execution in Drake's MultibodyPlant: the simulator against closed-form sliding, a plan
executed open loop, seeded perturbation trials, and `pushstudy execute`'s input checks."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from solvers import MISSING

pytestmark = pytest.mark.skipif("snopt" in MISSING, reason=f"Drake not installed: {MISSING.get('snopt')}")


def run(*args):
    return subprocess.run([sys.executable, "-m", "study", *args], capture_output=True, text=True)


def test_a_pushed_off_slider_slides_the_coulomb_distance():
    # Oracle: a body sliding at v0 on Coulomb friction stops after v0^2 / (2 mu g).
    from pydrake.math import RigidTransform
    from pydrake.multibody.math import SpatialVelocity
    from pydrake.systems.analysis import Simulator

    from problems import load_scenario
    from study.execute import build

    sc = load_scenario("seed")  # 10 cm square, 1 kg, four supports, mu_table 0.3
    diagram, plant, slider, (jx, _), z0 = build(sc)
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    pctx = plant.GetMyMutableContextFromRoot(ctx)
    plant.SetFreeBodyPose(pctx, slider, RigidTransform([0.0, 0.0, z0]))
    plant.SetFreeBodySpatialVelocity(pctx, slider, SpatialVelocity(np.zeros(3), [0.5, 0.0, 0.0]))
    jx.set_translation(pctx, -0.1)  # the pusher waits behind, out of the way
    diagram.get_input_port(0).FixValue(ctx, np.array([-0.1, 0.0, 0.0, 0.0]))
    sim.AdvanceTo(0.4)
    x = plant.EvalBodyPoseInWorld(pctx, slider).translation()
    assert x[0] == pytest.approx(0.5**2 / (2 * 0.3 * 9.81), rel=0.02)
    assert abs(x[1]) < 1e-6


@pytest.fixture(scope="module")
def rotate_plan(tmp_path_factory):
    """The rotate task solved by collocation (complementarity friction) into a plan folder."""
    out = tmp_path_factory.mktemp("exec") / "rotate"
    r = run("solve", "rotate", "--transcription", "collocation", "--friction", "complementarity", "--out", str(out))
    assert r.returncode == 0, r.stdout + r.stderr
    return out


@pytest.mark.slow
def test_a_faithful_plan_executes_open_loop_within_tolerance(rotate_plan):
    r = run("execute", str(rotate_plan))
    assert r.returncode == 0, r.stdout + r.stderr
    doc = json.loads((rotate_plan / "execution.json").read_text())
    (o,) = doc["outcomes"]
    assert o["success"] and o["error_pos"] < 5e-3 and o["max_penetration"] < 1e-3
    assert o["max_tracking_error"] < 2e-3  # the pusher follows its commanded motion


@pytest.mark.slow
def test_perturbed_trials_are_seeded(rotate_plan):
    import pandas as pd

    from problems import Scenario
    from study.execute import Perturbation, trials

    sc = Scenario.from_dict(json.loads((rotate_plan / "result.json").read_text())["scenario"])
    df = pd.read_csv(rotate_plan / "trajectory.csv")
    rows = {c: df[c].to_numpy(float) for c in df.columns if c != "point"}
    pert = Perturbation(pose=(0.003, 0.003, 0.03), friction_spread=0.2)
    a = [o.final_pose for o in trials(sc, rows, pert, 2, seed=1)]
    b = [o.final_pose for o in trials(sc, rows, pert, 2, seed=1)]
    c = [o.final_pose for o in trials(sc, rows, pert, 2, seed=2)]
    assert a == b and a != c
    assert a[0] != a[1]  # each trial has a world of its own


@pytest.mark.slow
def test_bad_execute_input_is_exit_2_and_writes_nothing(tmp_path, rotate_plan):
    r = run("execute", str(tmp_path / "nowhere"))
    assert r.returncode == 2 and "has no result.json" in r.stderr and "Traceback" not in r.stderr
    before = sorted(p.name for p in rotate_plan.iterdir())
    for args, msg in (
        (["--trials", "0"], "--trials"),
        (["--friction-spread", "1.5"], "--friction-spread"),
        (["--pose", "-1", "0", "0"], "--pose"),
        (["--tol-pos", "0"], "--tol-pos"),
    ):
        r = run("execute", str(rotate_plan), *args)
        assert r.returncode == 2 and msg in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert sorted(p.name for p in rotate_plan.iterdir()) == before


@pytest.mark.slow
def test_an_euler_plan_is_pushed_not_kicked(tmp_path):
    # Oracle: Drake, which moves the pusher as planned and knows nothing of the force plan. A
    # plan whose force acts where a standing pusher only touches the slider (contact written
    # at the start of each Euler step) ends 142 mm away on the seed task; with the contact at
    # the end of the step the pusher moves the slider itself.
    out = tmp_path / "seed"
    r = run("solve", "seed", "--out", str(out))
    assert r.returncode == 0, r.stdout + r.stderr
    r = run("execute", str(out))
    assert r.returncode in (0, 1), r.stdout + r.stderr
    (o,) = json.loads((out / "execution.json").read_text())["outcomes"]
    assert o["error_pos"] < 0.02 and o["max_penetration"] < 1e-3, o
