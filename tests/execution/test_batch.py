"""Trials simulated together in one plant are the trials simulated alone.

Oracle: Drake itself, one plant per trial. The trials of one call share a plant and one
place; nothing of one trial may touch another (their sliders overlap in space), and the one
contact problem per step has each trial's own solution within the contact solver's tolerance.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pydrake")

from problems import load_scenario  # noqa: E402
from study.execution.simulator import (  # noqa: E402
    Execution,
    Perturbation,
    draw_worlds,
    simulate,
    simulate_worlds,
    trials,
)

SCENARIO = load_scenario("seed")


def _push(duration: float = 0.4) -> dict[str, np.ndarray]:
    """The pusher from 1 cm left of the square's left side, moving right at 5 cm/s 1 cm above
    the centre: it reaches the side after 0.2 s and turns the slider while pushing it."""
    t = np.linspace(0.0, duration, 5)
    rows = {"t": t, "x_s": np.zeros(5), "y_s": np.zeros(5), "theta_s": np.zeros(5)}
    return rows | {"x_p": -0.06 + 0.05 * t, "y_p": np.full(5, 0.01), "vx_p": np.full(5, 0.05), "vy_p": np.zeros(5)}


def test_trials_in_one_plant_end_where_each_alone_ends():
    rows = _push()
    perturbation = Perturbation(start=(0.004, 0.004, 0.05), friction=(0.7, 1.3), mass=(0.8, 1.2), com=0.005)
    together = trials(SCENARIO, rows, perturbation, 3, seed=3)
    alone = [simulate(SCENARIO, rows, Execution(), w) for w in draw_worlds(perturbation, 3, seed=3)]
    finals = np.array([o.final_pose for o in alone])
    moved = finals - np.asarray(SCENARIO.start)
    assert np.all(np.abs(moved[:, 0]) > 5e-3)  # every slider was pushed, so contact is compared
    assert np.ptp(finals[:, 2]) > 1e-3  # and the worlds differ in what the push did
    for a, b in zip(together, alone, strict=True):
        np.testing.assert_allclose(a.final_pose, b.final_pose, atol=1e-5)
        assert a.max_penetration == pytest.approx(b.max_penetration, abs=1e-7)
        assert a.max_tracking_error == pytest.approx(b.max_tracking_error, abs=1e-6)
        assert a.settings["world_built"] == b.settings["world_built"]


def test_a_trial_that_diverges_among_others_fails_alone():
    from study.execution.control import TVLQR

    rows = _push() | {c: np.zeros(5) for c in ("vx_s", "vy_s", "omega_s", "ux", "uy")}
    rows |= {f"{c}_{k}": np.zeros(5) for c in ("fn", "ft") for k in range(4)}

    class Broken(TVLQR):  # a command that goes non-finite mid-plan
        def step(self, t, x):
            du = super().step(t, x)
            if t > 0.1:
                self.dp = np.full(2, np.nan)
            return du

    ex = Execution(controller="tvlqr")
    worlds = draw_worlds(Perturbation(start=(0.002, 0.002, 0.02)), 2, seed=1)
    broken, fine = simulate_worlds(SCENARIO, rows, ex, worlds, [Broken(SCENARIO, rows), TVLQR(SCENARIO, rows)])
    assert not broken.success and broken.error.startswith("the simulation diverged at t = 0.1")
    alone = simulate(SCENARIO, rows, ex, worlds[1], TVLQR(SCENARIO, rows))
    assert not fine.error and fine.final_pose == alone.final_pose  # simulated alone after the batch diverged
