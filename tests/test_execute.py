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


def _settled(sc, pusher_at):
    """Simulator, plant context, slider, diagram context and z of the slider, the pusher
    held at ``pusher_at`` by a fixed desired state."""
    from pydrake.math import RigidTransform
    from pydrake.systems.analysis import Simulator

    from study.execute import build

    diagram, plant, slider, (jx, jy), z0 = build(sc)
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    pctx = plant.GetMyMutableContextFromRoot(ctx)
    plant.SetFreeBodyPose(pctx, slider, RigidTransform([0.0, 0.0, z0]))
    jx.set_translation(pctx, pusher_at[0])
    jy.set_translation(pctx, pusher_at[1])
    diagram.get_input_port(0).FixValue(ctx, np.array([*pusher_at, 0.0, 0.0]))
    return sim, plant, pctx, slider, ctx


def test_a_spinning_tripod_decelerates_at_mu_m_g_r_over_i():
    # Oracle: three equal supports at radius r, spinning in place: the friction torque is
    # mu m g r, so omega falls linearly at mu m g r / I until the slider stops.
    from pydrake.multibody.math import SpatialVelocity

    from problems import load_scenario

    r = 0.02
    tripod = [(r * np.cos(a), r * np.sin(a)) for a in np.radians([90.0, 210.0, 330.0])]
    sc = load_scenario("triangle").with_(support_points=tripod)
    sim, plant, pctx, slider, _ = _settled(sc, (-0.3, 0.0))
    omega0 = 10.0
    plant.SetFreeBodySpatialVelocity(pctx, slider, SpatialVelocity([0.0, 0.0, omega0], np.zeros(3)))
    t = 0.1
    sim.AdvanceTo(t)
    omega = plant.EvalBodySpatialVelocityInWorld(pctx, slider).rotational()[2]
    alpha = sc.mu_table * sc.mass * 9.81 * r / sc.inertia  # 49 rad/s^2: stops after 0.2 s
    assert (omega0 - omega) / t == pytest.approx(alpha, rel=0.05)
    p = plant.EvalBodyPoseInWorld(pctx, slider).translation()
    assert np.hypot(p[0], p[1]) < 1e-4  # it spins in place


def test_a_straight_push_through_the_centre_of_mass_does_not_turn_the_slider():
    # Oracle: symmetry. A symmetric slider pushed along its axis of symmetry through the
    # centre of mass goes straight: theta stays within 0.5 degrees, y within 0.1 mm.
    from pydrake.math import RollPitchYaw
    from pydrake.trajectories import PiecewisePolynomial

    from problems import load_scenario
    from study.execute import PUSHER_RADIUS, build

    sc = load_scenario("seed")  # 10 cm square, supports symmetric about both axes
    x0 = -0.05 - PUSHER_RADIUS - 2e-3  # 2 mm behind the face x = -5 cm
    times = [0.0, 0.2, 1.2]
    path = PiecewisePolynomial.CubicHermite(
        times, np.array([[x0, x0 + 0.01, x0 + 0.11], [0.0, 0.0, 0.0]]), np.array([[0.0, 0.1, 0.1], [0.0, 0.0, 0.0]])
    )
    from pydrake.math import RigidTransform
    from pydrake.systems.analysis import Simulator

    diagram, plant, slider, (jx, _), z0 = build(sc, path)
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    pctx = plant.GetMyMutableContextFromRoot(ctx)
    plant.SetFreeBodyPose(pctx, slider, RigidTransform([0.0, 0.0, z0]))
    jx.set_translation(pctx, x0)
    sim.AdvanceTo(times[-1])
    pose = plant.EvalBodyPoseInWorld(pctx, slider)
    assert pose.translation()[0] > 0.09  # it was pushed about 10 cm
    assert abs(pose.translation()[1]) < 1e-4
    assert abs(np.degrees(RollPitchYaw(pose.rotation()).yaw_angle())) < 0.5


@pytest.fixture(scope="module")
def rotate_plan(tmp_path_factory):
    """The rotate task solved by collocation (complementarity friction) into a plan folder."""
    out = tmp_path_factory.mktemp("exec") / "rotate"
    r = run("solve", "rotate", "--transcription", "collocation", "--friction", "complementarity", "--out", str(out))
    assert r.returncode == 0, r.stdout + r.stderr
    return out


@pytest.mark.slow
def test_tvlqr_executes_the_rotate_plan_within_tolerance_and_acts(rotate_plan, tmp_path):
    # Oracle: Drake. The feedback runs on the measured state and its correction is non-zero
    r = run("execute", str(rotate_plan), "--controller", "tvlqr", "--out", str(tmp_path / "tv"))
    assert r.returncode == 0, r.stdout + r.stderr
    doc = json.loads((tmp_path / "tv" / "execution.json").read_text())
    (o,) = doc["outcomes"]
    assert doc["controller"] == o["controller"] == "tvlqr"
    assert o["success"] and o["error_pos"] < 5e-3 and o["max_penetration"] < 1e-3, o
    assert o["effort"] > 1e-4  # m^2/s^3: the correction integral; 0 would be open loop


@pytest.mark.slow
def test_a_faithful_plan_executes_open_loop_within_tolerance(rotate_plan):
    r = run("execute", str(rotate_plan))
    assert r.returncode == 0, r.stdout + r.stderr
    doc = json.loads((rotate_plan / "execution.json").read_text())
    (o,) = doc["outcomes"]
    assert o["success"] and o["error_pos"] < 5e-3 and o["max_penetration"] < 1e-3
    assert o["max_tracking_error"] < 2e-3  # the pusher follows its commanded motion
    assert doc["controller"] == "open-loop" and doc["trials"] == 1 and doc["success_rate"] == 1.0
    assert o["effort"] == 0.0  # open loop adds nothing to the plan's pusher motion


@pytest.mark.slow
def test_perturbed_trials_write_json_csv_and_figure_to_out(tmp_path, rotate_plan):
    import pandas as pd

    out = tmp_path / "exec"
    r = run("execute", str(rotate_plan), "--perturb", "start=0.003,0.003,0.03", "--perturb", "friction=0.8,1.2",
            "--trials", "3", "--seed", "4", "--out", str(out))  # fmt: skip
    assert r.returncode in (0, 1), r.stderr
    doc = json.loads((out / "execution.json").read_text())
    table = pd.read_csv(out / "execution.csv")
    assert doc["trials"] == 3 == len(doc["outcomes"]) == len(table)
    assert doc["success_rate"] == pytest.approx(table["success"].mean())
    assert doc["perturbation"]["friction"] == [0.8, 1.2] and doc["perturbation"]["start"] == [0.003, 0.003, 0.03]
    worlds = [o["world"] for o in doc["outcomes"]]
    assert all(0.8 <= w["mu_table_scale"] <= 1.2 and abs(w["pose_offset"][0]) <= 0.003 for w in worlds)
    assert len({w["mu_table_scale"] for w in worlds}) == 3  # a world per trial
    assert (out / "execution.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_perturbed_trials_are_seeded(rotate_plan):
    import pandas as pd

    from problems import Scenario
    from study.execute import Perturbation, trials

    sc = Scenario.from_dict(json.loads((rotate_plan / "result.json").read_text())["scenario"])
    df = pd.read_csv(rotate_plan / "trajectory.csv")
    rows = {c: df[c].to_numpy(float) for c in df.columns if c != "point"}
    pert = Perturbation(start=(0.003, 0.003, 0.03), friction=(0.8, 1.2))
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
    (tmp_path / "a_file").write_text("x")
    for args, msg in (
        (["--trials", "0"], "--trials"),
        (["--perturb", "wind=1"], "--perturb: 'wind=1' is not KEY=VALUE"),
        (["--perturb", "friction=0.8"], "--perturb friction: 2 comma-separated numbers"),
        (["--perturb", "friction=nan,1.2"], "--perturb friction"),
        (["--perturb", "mass=-1,1"], "--perturb mass"),
        (["--perturb", "start=-1,0,0"], "--perturb start"),
        (["--perturb", "com=inf"], "--perturb com"),
        (["--controller", "pid"], "--controller"),
        (["--tol-pos", "0"], "--tol-pos"),
        (["--out", str(tmp_path / "a_file")], "--out"),
    ):
        r = run("execute", str(rotate_plan), *args)
        assert r.returncode == 2 and msg in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert sorted(p.name for p in rotate_plan.iterdir()) == before
    # a plan that did not validate is refused
    import shutil

    bad = tmp_path / "invalid"
    shutil.copytree(rotate_plan, bad)
    doc = json.loads((bad / "result.json").read_text())
    (bad / "result.json").write_text(json.dumps(doc | {"success": False}))
    listing = sorted((p.name, p.stat().st_mtime_ns) for p in bad.iterdir())
    r = run("execute", str(bad))
    assert r.returncode == 2 and "did not validate" in r.stderr
    assert sorted((p.name, p.stat().st_mtime_ns) for p in bad.iterdir()) == listing
    # a plan without the columns the feedback linearises about is refused for tvlqr only
    import pandas as pd

    thin = tmp_path / "thin"
    shutil.copytree(rotate_plan, thin)
    frame = pd.read_csv(thin / "trajectory.csv")
    frame.drop(columns=["ux", "uy"]).to_csv(thin / "trajectory.csv", index=False)
    listing = sorted((p.name, p.stat().st_mtime_ns) for p in thin.iterdir())
    r = run("execute", str(thin), "--controller", "tvlqr")
    assert r.returncode == 2 and "no ux, uy column" in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert sorted((p.name, p.stat().st_mtime_ns) for p in thin.iterdir()) == listing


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
