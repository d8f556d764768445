"""The simulated world is the drawn world: for every perturbation key, the values a trial's
Drake plant holds (read back from the plant and its context) are the scenario's scaled and
shifted as ``execution.json``'s ``world`` says. The diagrams are built, nothing is simulated,
except in the last test, which runs two short trials through :func:`study.execution.simulator.trials`."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pydrake")

from problems import load_scenario  # noqa: E402
from study.execution.simulator import Perturbation, built_world, draw_worlds, setup, trials  # noqa: E402

SCENARIO = load_scenario("seed")


def _rows(duration: float = 0.01) -> dict[str, np.ndarray]:
    """A plan that holds the pusher 5 cm behind the slider (no contact) for ``duration`` s."""
    t = np.array([0.0, duration])
    rows = {"t": t, "x_s": np.zeros(2), "y_s": np.zeros(2), "theta_s": np.zeros(2)}
    rows |= {"x_p": np.full(2, -0.1), "y_p": np.zeros(2), "vx_p": np.zeros(2), "vy_p": np.zeros(2)}
    return rows | {f"fn_{k}": np.zeros(2) for k in range(4)} | {f"ft_{k}": np.zeros(2) for k in range(4)}


def _expected(world: dict) -> dict:
    sc = SCENARIO
    mu_t, mu_p = sc.mu_table * world["mu_table_scale"], sc.mu_pusher * world["mu_pusher_scale"]
    table_geometries = [f"support_{i}" for i in range(len(sc.support_points))] + ["table"]
    return {
        "friction": {name: mu_t for name in table_geometries} | {"body": mu_p, "pusher": mu_p},
        "mass": sc.mass * world["mass_scale"],
        "izz": sc.inertia * world["mass_scale"],
        "com": world["com_offset"],
        "pose": (np.asarray(sc.start) + np.asarray(world["pose_offset"])).tolist(),
    }


def _check(built: dict, world: dict) -> None:
    want = _expected(world)
    for name, mu in want["friction"].items():
        (key,) = [k for k in built["friction"] if k.split("::")[-1] == name]
        assert built["friction"][key] == pytest.approx([mu, mu], rel=1e-12), name
    assert built["mass"] == pytest.approx(want["mass"], rel=1e-12)
    assert built["izz"] == pytest.approx(want["izz"], rel=1e-9)
    np.testing.assert_allclose(built["com"], want["com"], atol=1e-12)
    np.testing.assert_allclose(built["pose"], want["pose"], atol=1e-12)


PERTURBATIONS = {
    "start": Perturbation(start=(0.005, 0.005, 0.087)),
    "friction": Perturbation(friction=(0.7, 1.3)),
    "mass": Perturbation(mass=(0.5, 2.0)),
    "com": Perturbation(com=0.02),
}


@pytest.mark.parametrize("key", sorted(PERTURBATIONS))
def test_the_plant_of_a_trial_holds_the_drawn_world(key):
    worlds = draw_worlds(PERTURBATIONS[key], 3, seed=11)
    nominal = _expected(draw_worlds(Perturbation(), 1)[0])
    moved = False
    for world in worlds:
        *_, plant, pctx, slider, _, _, w = setup(SCENARIO, _rows(), world)
        assert w == world | {k: v for k, v in w.items() if k not in world}  # the world is the draw
        built = built_world(plant, pctx, slider)
        _check(built, world)
        moved |= built != nominal
    assert moved  # the draws differ from the nominal world, so the checks above can fail


def test_a_trials_record_holds_the_world_it_ran_in():
    perturbation = Perturbation(start=(0.005, 0.005, 0.05), friction=(0.7, 1.3), mass=(0.5, 2.0), com=0.01)
    outcomes = trials(SCENARIO, _rows(), perturbation, 2, seed=5)
    for outcome, world in zip(outcomes, draw_worlds(perturbation, 2, seed=5), strict=True):
        assert outcome.settings["world"] == world  # execution.json's world is the drawn one
        _check(outcome.settings["world_built"], world)  # and the plant the trial ran held it
