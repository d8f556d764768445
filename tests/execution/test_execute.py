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
    from study.execution.simulator import build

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

    from study.execution.simulator import build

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
    from study.execution.contact import PUSHER_RADIUS
    from study.execution.simulator import build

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


def test_a_steady_push_presses_with_the_coulomb_force_without_bouncing():
    # Oracle: Coulomb. A slider pushed at constant speed needs the force mu m g, all the time.
    # With the sap approximation's contact the stiffly driven sphere bounces off the face: in
    # contact in 43 % of the steps, with peaks of 3.4 mu m g (docs/execution.md, "Contact").
    from pydrake.math import RigidTransform
    from pydrake.systems.analysis import Simulator
    from pydrake.trajectories import PiecewisePolynomial

    from problems import load_scenario
    from study.execution.contact import PUSHER_RADIUS
    from study.execution.simulator import TIME_STEP, build

    sc = load_scenario("seed")
    x0 = -0.05 - PUSHER_RADIUS  # touching the face x = -5 cm
    path = PiecewisePolynomial.CubicHermite(
        [0.0, 0.1, 0.6],
        np.array([[x0, x0 + 0.005, x0 + 0.055], [0.0, 0.0, 0.0]]),
        np.array([[0.0, 0.1, 0.1], [0.0, 0.0, 0.0]]),
    )
    diagram, plant, slider, (jx, _), z0 = build(sc, path)
    sim = Simulator(diagram)
    pctx = plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
    plant.SetFreeBodyPose(pctx, slider, RigidTransform([0.0, 0.0, z0]))
    jx.set_translation(pctx, x0)
    forces = []
    for t in np.arange(0.2, 0.6, TIME_STEP):
        sim.AdvanceTo(t)
        contacts = plant.get_contact_results_output_port().Eval(pctx)
        push = 0.0
        for k in range(contacts.num_point_pair_contacts()):
            info = contacts.point_pair_contact_info(k)
            bodies = {plant.get_body(info.bodyA_index()).name(), plant.get_body(info.bodyB_index()).name()}
            if bodies == {"slider", "tip"}:
                push = abs(info.contact_force()[0])
        forces.append(push)
    forces = np.array(forces)
    mu_m_g = sc.mu_table * sc.mass * 9.81
    assert np.mean(forces > 0) > 0.95  # in contact throughout
    assert np.mean(forces) == pytest.approx(mu_m_g, rel=0.01)
    assert forces.max() < 1.2 * mu_m_g


def _collocation_plan(tmp_path_factory, scenario: str):
    """``scenario`` solved by collocation (complementarity friction) into a plan folder."""
    out = tmp_path_factory.mktemp("exec") / scenario
    r = run("solve", scenario, "--transcription", "collocation", "--friction", "complementarity", "--out", str(out))
    assert r.returncode == 0, r.stdout + r.stderr
    return out


@pytest.fixture(scope="module")
def rotate_plan(tmp_path_factory):
    """The rotate task: an off-centre push on a side."""
    return _collocation_plan(tmp_path_factory, "rotate")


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


def _plan_rows(plan):
    import pandas as pd

    from problems import Scenario

    doc = json.loads((plan / "result.json").read_text())
    frame = pd.read_csv(plan / "trajectory.csv")
    rows = {c: pd.to_numeric(frame[c], errors="coerce").to_numpy(float) for c in frame.columns if c != "point"}
    return Scenario.from_dict(doc["scenario"]), rows


@pytest.mark.slow
def test_an_mpc_step_from_a_perturbed_state_returns_moves_the_nonlinear_model_follows(rotate_plan):
    # Oracle: the nonlinear mode dynamics integrated by scipy (not the QP's linear model).
    from scipy.integrate import solve_ivp

    from study.execution.control import ModeDynamics
    from study.execution.mpc import MPC, MPCSettings

    scenario, rows = _plan_rows(rotate_plan)
    mpc = MPC(scenario, rows, MPCSettings(horizon=10, period=0.01))  # 10 knots of 10 ms: 0.1 s ahead
    dyn = ModeDynamics(scenario)
    dt = mpc.tracking.period
    speeds = [np.hypot(*mpc.plan_at(t)[0][5:7]) for t in mpc.times[:-10]]
    n = int(np.argmax(speeds))  # mid-push, where the slider moves fastest (near rest the smoothed
    x_plan, _, mode = mpc.plan_at(mpc.times[n])  # Coulomb friction is far from its linearisation)
    assert mode == 1  # sticking: the plan pushes here
    dx0 = np.r_[2e-3, -2e-3, np.radians(2.0), np.zeros(7)]  # the slider 2 mm, 2 mm, 2 deg off
    moves, seconds = mpc.solve(n, dx0)
    assert moves is not None and moves.shape == (10, 2) and seconds > 0
    assert np.all(np.abs(np.array([mpc.plan_at(mpc.times[n + k])[1] for k in range(10)]) + moves)
                  <= scenario.u_max + 1e-6)  # fmt: skip
    zero, _ = mpc.solve(n, np.zeros(10))
    assert np.max(np.abs(zero)) < 1e-6  # on the plan the QP moves nothing
    assert np.max(np.abs(moves)) > 1e-2  # off the plan it acts

    Q, R, P = mpc.tracking.Q(), mpc.tracking.r, mpc.P[n + 10]

    def cost(du):  # the QP's objective, evaluated along the nonlinear model
        x, total = x_plan + dx0, 0.0
        for k in range(10):
            t = mpc.times[n + k]
            dx = x - mpc.plan_at(t)[0]
            total += dx @ Q @ dx + R * du[k] @ du[k]
            u = mpc.plan_at(t)[1] + du[k]
            x = solve_ivp(lambda _, y, u=u: dyn.linear(mode, y, u)[0], (0, dt), x, rtol=1e-9, atol=1e-12).y[:, -1]
        dx = x - mpc.plan_at(mpc.times[n + 10])[0]
        return total + dx @ P @ dx

    assert cost(moves) < 0.8 * cost(np.zeros((10, 2)))  # the moves bring the true model back

    # The moves as a plan over the horizon: along the nonlinear model the force that keeps the
    # contact stays inside the pushing side's friction cone; without them the pusher would slip.
    from problems.pushing.model import SliderModel

    model = SliderModel(scenario)
    fn = np.column_stack([np.nan_to_num(np.asarray(rows[f"fn_{k}"], float)) for k in range(model.M)])
    side = int(np.argmax(fn[mpc.row_at(mpc.times[n])]))

    def worst_friction_ratio(du):  # max |f_t| / lambda over the horizon, and min lambda (N)
        x, ratio, lam_min = x_plan + dx0, 0.0, np.inf
        for k in range(10):
            u = mpc.plan_at(mpc.times[n + k])[1] + du[k]
            force = dyn.stick_force(x, u)  # body frame
            lam, ft = -force @ model.n[side], force @ model.t[side]
            ratio, lam_min = max(ratio, abs(ft) / lam), min(lam_min, lam)
            x = solve_ivp(lambda _, y, u=u: dyn.linear(mode, y, u)[0], (0, dt), x, rtol=1e-9, atol=1e-12).y[:, -1]
        return ratio, lam_min

    ratio, lam_min = worst_friction_ratio(moves)
    assert lam_min > 0 and ratio <= scenario.mu_pusher, (ratio, lam_min)  # the contact holds
    assert worst_friction_ratio(np.zeros((10, 2)))[0] > scenario.mu_pusher  # doing nothing slips


@pytest.mark.slow
def test_a_failed_mpc_solve_applies_the_previous_solutions_move_and_is_counted(rotate_plan, monkeypatch):
    from study.execution.mpc import MPC

    scenario, rows = _plan_rows(rotate_plan)
    mpc = MPC(scenario, rows)
    n = len(mpc.times) // 2
    x = mpc.plan_at(mpc.times[n])[0] + np.r_[1e-3, 1e-3, 0.02, np.zeros(7)]
    first = mpc.correction(mpc.times[n], x)
    planned = mpc._previous[1]
    assert np.allclose(first, planned[0]) and mpc.fallbacks == 0
    monkeypatch.setattr(mpc, "solve", lambda n, dx: (None, 1e-3))
    second = mpc.correction(mpc.times[n + 1], x)
    assert mpc.fallbacks == 1 and len(mpc.solve_times) == 2
    assert np.allclose(second, planned[1]) and not np.allclose(second, 0.0)
    mpc.reset()  # with no previous solution a failed solve applies no correction
    assert np.allclose(mpc.correction(mpc.times[n], x), 0.0) and mpc.fallbacks == 1


@pytest.mark.slow
def test_a_diverging_simulation_is_a_failed_trial_not_an_exception(rotate_plan):
    from study.execution.control import TVLQR
    from study.execution.simulator import Execution, simulate

    scenario, rows = _plan_rows(rotate_plan)

    class Broken(TVLQR):  # a controller whose command goes non-finite mid-plan
        def step(self, t, x):
            du = super().step(t, x)
            if t > 0.5:
                self.dp = np.full(2, np.nan)
            return du

    o = simulate(scenario, rows, Execution(controller="tvlqr"), controller=Broken(scenario, rows))
    assert not o.success and o.error.startswith("the simulation diverged at t = 0.5")
    assert np.all(np.isfinite(o.final_pose)) and len(o.trajectory) > 50  # what ran before is kept


@pytest.mark.slow
def test_mpc_executes_the_rotate_plan_and_records_each_solve(rotate_plan, tmp_path):
    from study.execution.mpc import DEFAULT_PERIOD

    r = run("execute", str(rotate_plan), "--controller", "mpc", "--horizon", "10", "--out", str(tmp_path / "m"))
    assert r.returncode == 0, r.stdout + r.stderr
    doc = json.loads((tmp_path / "m" / "execution.json").read_text())
    (o,) = doc["outcomes"]
    assert doc["controller"] == o["controller"] == "mpc"
    assert o["success"] and o["max_penetration"] < 1e-3, o
    assert o["effort"] > 1e-4
    plan_end = json.loads((rotate_plan / "result.json").read_text())["scenario"]["horizon"]  # s
    assert len(o["solve_times"]) == pytest.approx(plan_end / DEFAULT_PERIOD, abs=2)  # one QP per control period
    assert doc["solve_time"]["steps"] == len(o["solve_times"]) and doc["solve_time"]["fallbacks"] == o["fallbacks"]
    assert 0 < doc["solve_time"]["median_s"] <= doc["solve_time"]["p95_s"]


@pytest.fixture(scope="module")
def corner_plan(tmp_path_factory):
    """The seed task: a push at the square's corner."""
    return _collocation_plan(tmp_path_factory, "seed")


@pytest.mark.slow
def test_the_seed_corner_push_executes_within_tolerance_open_loop_and_with_feedback(corner_plan, tmp_path):
    # Oracle: Drake. The seed task's faithful collocation plan pushes the square at its corner
    # along the diagonal, an unstable push: with the sphere's centre at the plan's point
    # instead of a radius out it slides off the corner and ends 44 mm off, and with the sap
    # approximation's bouncing contact 13 mm and 8 degrees (docs/execution.md).
    doc = json.loads((corner_plan / "result.json").read_text())
    assert doc["success"] and doc["faithful"], doc["metrics"]
    errors, success = {}, {}
    for controller in ("open-loop", "tvlqr", "mpc"):
        r = run("execute", str(corner_plan), "--controller", controller, "--out", str(tmp_path / controller))
        assert r.returncode in (0, 1), r.stdout + r.stderr
        (o,) = json.loads((tmp_path / controller / "execution.json").read_text())["outcomes"]
        errors[controller] = (o["error_pos"], np.degrees(o["error_theta"]), o["max_penetration"])
        success[controller] = o["success"]
    assert all(success.values()), errors  # within 5 mm and 3 degrees of the plan, no penetration


@pytest.mark.slow
@pytest.mark.parametrize("theta", [0.03, -0.03])
def test_the_corner_drag_turns_a_turned_slider_back(corner_plan, theta):
    # Oracle: the planar torque of a sideways force f at the corner, tau = r x f (r from the
    # centre of mass to the corner). The sphere moving sideways relative to the corner drags
    # it that way; from a slider turned by theta alone the drag's torque opposes theta.
    from study.execution.control import TVLQR

    ctl = TVLQR(*_plan_rows(corner_plan))
    corner = np.flatnonzero(ctl.corner_row)
    t = 0.5 * (ctl.t_plan[corner[0]] + ctl.t_plan[corner[-1]])  # mid-push
    x = ctl.plan_at(t)[0]
    c, s = np.cos(theta), np.sin(theta)
    x[3:5] = x[0:2] + np.array([[c, -s], [s, c]]) @ (x[3:5] - x[0:2])  # the turned slider's corner
    x[2] += theta
    ctl._at_corner = True  # already pushing
    ctl._corner(t, x)
    n = ctl.normals[:, ctl.row_at(t)]
    pull = (ctl.slip / ctl.tracking.period) * np.array([-n[1], n[0]])  # the sphere's sideways speed
    r = x[3:5] - x[0:2]
    assert np.linalg.norm(pull) > 0
    assert np.sign(r[0] * pull[1] - r[1] * pull[0]) == -np.sign(theta)


def test_the_corner_mode_keeps_the_push_direction_and_follows_the_corner_across_it():
    from problems import load_scenario
    from study.execution.control import TVLQR, Tracking

    ctl = TVLQR.__new__(TVLQR)  # only the corner mode's data, no plan to linearise
    ctl.t_plan = np.array([0.0, 1.0])
    ctl.corner_row = np.array([True, True])
    n = np.array([-1.0, -1.0]) / np.sqrt(2)  # the sphere sits down-left of the corner
    ctl.normals = np.c_[n, n]
    ctl.plan_at = lambda t: (np.zeros(10), np.zeros(2), 1)
    ctl.tracking = Tracking()
    ctl.scenario = load_scenario("seed")
    ctl.K_corner, ctl.push_force = np.zeros((1, 1, 6)), np.ones(1)  # the slider on its plan: no drag
    ctl.A_d = [np.eye(10)]  # one control instant
    ctl.reset()
    ctl.dp, ctl.dv = np.array([3e-3, 1e-3]), np.array([0.02, 0.0])  # the feedback's offset
    x = np.zeros(10)
    x[3:5] = [2e-3, -2e-3]  # the measured corner, moved across n
    x[8:10] = [0.01, -0.01]
    ctl._corner(0.5, x)
    across = np.array([1.0, -1.0]) / np.sqrt(2)
    assert ctl.dp @ n == pytest.approx(np.array([3e-3, 1e-3]) @ n)  # along n: the feedback's
    assert ctl.dp @ across == pytest.approx(x[3:5] @ across)  # across n: the measured corner's
    assert ctl.dv @ n == pytest.approx(0.02 * n[0]) and ctl.dv @ across == pytest.approx(x[8:10] @ across)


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
    from study.execution.simulator import Perturbation, trials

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
        (["--controller", "mpc", "--horizon", "0"], "--horizon"),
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
    # a plan without the columns the feedback linearises about is refused for tvlqr and mpc only
    import pandas as pd

    thin = tmp_path / "thin"
    shutil.copytree(rotate_plan, thin)
    frame = pd.read_csv(thin / "trajectory.csv")
    frame.drop(columns=["ux", "uy"]).to_csv(thin / "trajectory.csv", index=False)
    listing = sorted((p.name, p.stat().st_mtime_ns) for p in thin.iterdir())
    for controller in ("tvlqr", "mpc"):
        r = run("execute", str(thin), "--controller", controller)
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
