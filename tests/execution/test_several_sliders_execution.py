"""Several sliders in Drake: every slider a free body, contact between them through their own
prisms with the friction between sliders, the pusher touching each slider's other prism. Checked
against closed-form mechanics (a steady push through a row of two sliders, the row released),
and end to end from the command line."""

from __future__ import annotations

import copy
import json
import tomllib

import numpy as np
import pytest

from problems.scenario import SCENARIO_DIR, validate

pytest.importorskip("pydrake")

G = 9.81  # m/s^2


def _row(mass_b: float = 0.6):
    """Two 10 cm squares in a row along x, 0.1 mm apart, b lighter than a."""
    raw = tomllib.loads((SCENARIO_DIR / "convoy.toml").read_text())
    raw = copy.deepcopy(raw)
    raw["sliders"][1]["start"] = [0.1001, 0.0, 0.0]
    raw["sliders"][1]["mass"] = mass_b
    return validate(raw)


def _contact_forces(plant, pctx) -> dict[frozenset, np.ndarray]:
    """The contact forces (N, world) summed per pair of body names."""
    contacts = plant.get_contact_results_output_port().Eval(pctx)
    out: dict[frozenset, np.ndarray] = {}
    for k in range(contacts.num_point_pair_contacts()):
        info = contacts.point_pair_contact_info(k)
        pair = frozenset((plant.get_body(info.bodyA_index()).name(), plant.get_body(info.bodyB_index()).name()))
        out[pair] = out.get(pair, np.zeros(3)) + np.abs(np.asarray(info.contact_force()))
    return out


def test_a_steady_push_through_a_row_of_two_sliders_carries_both_frictions_and_the_row_slides_on_together():
    # Oracle: Coulomb. Pushed at constant speed, the pusher presses with mu g (m_a + m_b) and a
    # presses b with mu g m_b; released at speed v, both slide v^2 / (2 mu g) further, together.
    from pydrake.math import RigidTransform
    from pydrake.systems.analysis import Simulator
    from pydrake.trajectories import PiecewisePolynomial

    from study.execution.contact import PUSHER_RADIUS
    from study.execution.simulator import TIME_STEP, build_worlds

    sc = _row()
    a, b = sc.bodies
    x0, v = -0.05 - PUSHER_RADIUS, 0.1  # the sphere touching a's face x = -5 cm; m/s
    path = PiecewisePolynomial.CubicHermite(  # on at v until 0.6 s, then 5 mm back and held
        [0.0, 0.1, 0.6, 0.65, 1.3],
        np.array([[x0, x0 + 0.005, x0 + 0.055, x0 + 0.05, x0 + 0.05], [0.0] * 5]),
        np.array([[0.0, v, v, 0.0, 0.0], [0.0] * 5]),
    )
    diagram, plant, (trial,), z0 = build_worlds(sc, path)
    assert [body.name() for body in trial.bodies] == ["a", "b"]
    sim = Simulator(diagram)
    pctx = plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
    for body, s in zip(trial.bodies, sc.bodies, strict=True):
        plant.SetFreeBodyPose(pctx, body, RigidTransform([s.start[0], s.start[1], z0]))
    trial.joints[0].set_translation(pctx, x0)
    push, between = [], []
    for t in np.arange(0.3, 0.6, TIME_STEP):
        sim.AdvanceTo(t)
        f = _contact_forces(plant, pctx)
        push.append(f.get(frozenset(("a", "tip")), np.zeros(3))[0])
        between.append(f.get(frozenset(("a", "b")), np.zeros(3))[0])
        assert frozenset(("b", "tip")) not in f
    push, between = np.array(push), np.array(between)
    mu = sc.mu_table
    assert np.mean(push > 0) > 0.95 and np.mean(between > 0) > 0.95  # in contact throughout
    assert np.mean(push) == pytest.approx(mu * G * (a.mass + b.mass), rel=0.02)
    assert np.mean(between) == pytest.approx(mu * G * b.mass, rel=0.02)
    # released: the pusher draws back at t = 0.6 s (the row at v within 1 %: the pusher tracks its
    # command); once the contacts' compression has let go (5 ms), each slider decelerates at
    # mu g and slides s^2 / (2 mu g) on from its speed s, and the two stay together
    at_release = [plant.EvalBodySpatialVelocityInWorld(pctx, body).translational()[0] for body in trial.bodies]
    assert at_release == pytest.approx([v, v], rel=0.01)

    def speeds_and_positions(t: float):
        sim.AdvanceTo(t)
        assert frozenset(("a", "tip")) not in _contact_forces(plant, pctx)  # the pusher has let go
        return [
            (
                plant.EvalBodySpatialVelocityInWorld(pctx, body).translational()[0],
                plant.EvalBodyPoseInWorld(pctx, body).translation()[0],
            )
            for body in trial.bodies
        ]

    early, late = speeds_and_positions(0.61), speeds_and_positions(0.625)
    for (s1, _), (s2, _) in zip(early, late, strict=True):
        assert (s1 - s2) / 0.015 == pytest.approx(mu * G, rel=0.02)
    sim.AdvanceTo(1.2)
    for body, (s1, x1) in zip(trial.bodies, early, strict=True):
        assert abs(plant.EvalBodySpatialVelocityInWorld(pctx, body).translational()[0]) < 1e-3  # at rest
        moved = plant.EvalBodyPoseInWorld(pctx, body).translation()[0] - x1
        assert moved == pytest.approx(s1**2 / (2 * mu * G), rel=0.03)
    gap = (
        plant.EvalBodyPoseInWorld(pctx, trial.bodies[1]).translation()[0]
        - plant.EvalBodyPoseInWorld(pctx, trial.bodies[0]).translation()[0]
        - 0.1
    )
    assert abs(gap) < 2e-4  # together


def test_the_sliders_touch_with_the_friction_between_sliders_and_the_pusher_with_its_own():
    from study.execution.simulator import build_worlds, built_world

    raw = tomllib.loads((SCENARIO_DIR / "convoy.toml").read_text())
    raw["friction"] |= {"slider": 0.7, "pusher": 0.2}
    sc = validate(raw)
    diagram, plant, (trial,), _ = build_worlds(sc)
    ctx = diagram.CreateDefaultContext()
    pctx = plant.GetMyContextFromRoot(ctx)
    inspector = plant.get_geometry_query_input_port().Eval(pctx).inspector()
    for body in trial.bodies:
        named = {
            inspector.GetName(g): inspector.GetProximityProperties(g).GetProperty("material", "coulomb_friction")
            for g in plant.GetCollisionGeometriesForBody(body)
        }
        assert named[f"{body.name()}_between"].static_friction() == pytest.approx(0.7)
        assert named[f"{body.name()}_body"].static_friction() == pytest.approx(0.2)
    assert built_world(plant, pctx, trial.slider, trial.tip, trial.table)["mass"] == pytest.approx(1.0)


@pytest.mark.slow
def test_execute_runs_a_several_slider_plan_open_loop_and_refuses_feedback(tmp_path, capsys):
    from study.cli import main

    out = tmp_path / "convoy"
    assert main(["solve", "convoy", "--no-figure", "--out", str(out)]) == 0
    code = main(["execute", str(out)])
    assert code in (0, 1)
    doc = json.loads((out / "execution.json").read_text())
    (trial,) = doc["outcomes"]
    assert set(trial["sliders"]) == {"a", "b"}
    for name, s in trial["sliders"].items():
        assert np.isfinite(s["error_pos"]) and len(s["final_pose"]) == 3, name
    assert trial["error_pos"] == pytest.approx(max(s["error_pos"] for s in trial["sliders"].values()))
    capsys.readouterr()
    assert main(["execute", str(out), "--controller", "tvlqr"]) == 2
    err = capsys.readouterr().err
    assert "moves 2 sliders" in err and "open-loop" in err
