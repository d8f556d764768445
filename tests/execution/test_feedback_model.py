"""TVLQR and MPC on the slider's own model, without Drake.

The plan is a sticking push from behind the square, made by integrating the model's sticking
mode (:class:`study.execution.control.ModeDynamics`) under a pusher acceleration that also turns the
pair. Pushing a slider from behind is unstable in its heading: from a start turned and shifted
a little (the pusher at the same point of the slider), open loop the final pose error grows,
while the feedback, run on the same sticking model at its control period, brings it down.
A sign error, a transposed gain or a wrong reference time in the feedback fails this in seconds.
"""

from __future__ import annotations

import numpy as np
import pytest

from problems import load_scenario
from study.execution.control import STATE_COLUMNS, STICK, TVLQR, ModeDynamics
from study.execution.mpc import MPC, MPCSettings

SCENARIO = load_scenario("seed")
HORIZON = 1.0  # s
ROW_STEP = 0.02  # s between plan rows
PERIOD = 0.002  # s, the feedback's control period (Tracking's default)
OFFSET = np.array([0.0, 0.004, np.radians(3.0)])  # the start's slider pose offset (m, m, rad)


def _plan_u(t: float) -> np.ndarray:
    """The plan's pusher acceleration (m/s^2): speed up along x, then ease off, with a gentle sway."""
    return np.array([0.6 if t < 0.5 else -0.3, 0.03 * np.sin(2 * np.pi * t)])


def _rk4(dyn: ModeDynamics, x: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    def f(y):
        return dyn.linear(STICK, y, u)[0]

    k1 = f(x)
    k2 = f(x + dt / 2 * k1)
    k3 = f(x + dt / 2 * k2)
    k4 = f(x + dt * k3)
    return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def _start(offset: np.ndarray) -> np.ndarray:
    """At rest, the pusher at the middle of side 1 (x = -0.05 in the body frame), the slider offset."""
    x = np.zeros(10)
    x[0:3] = offset
    c, s = np.cos(offset[2]), np.sin(offset[2])
    x[3:5] = offset[0:2] + np.array([[c, -s], [s, c]]) @ np.array([-0.05, 0.0])
    return x


@pytest.fixture(scope="module")
def plan():
    """Rows of ``trajectory.csv`` for the sticking push (fine internal steps, rows every ROW_STEP)."""
    dyn = ModeDynamics(SCENARIO)
    model = dyn.model
    x, t, rows = _start(np.zeros(3)), 0.0, []
    sub = 20
    for _ in range(int(round(HORIZON / ROW_STEP)) + 1):
        u = _plan_u(t)
        fb = dyn.stick_force(x, u)  # the body-frame force that keeps the contact
        lam, ft = -fb @ model.n[1], fb @ model.t[1]
        rows.append([t, *x, *u, lam, ft])
        for _step in range(sub):
            x = _rk4(dyn, x, u, ROW_STEP / sub)
        t += ROW_STEP
    a = np.array(rows)
    out = {"t": a[:, 0], **{c: a[:, 1 + i] for i, c in enumerate(STATE_COLUMNS)}, "ux": a[:, 11], "uy": a[:, 12]}
    for k in range(model.M):
        out[f"fn_{k}"] = a[:, 13] if k == 1 else np.zeros(len(a))
        out[f"ft_{k}"] = a[:, 14] if k == 1 else np.zeros(len(a))
    assert np.all(out["fn_1"] > 0.05) and np.all(np.abs(out["ft_1"]) < SCENARIO.mu_pusher * out["fn_1"])
    return out, dyn


def _final_error(rows, dyn, controller=None) -> tuple[float, float]:
    """(position error (m), heading error (rad)) at the horizon on the sticking model from the offset start."""
    x = _start(OFFSET)
    ref = controller or TVLQR(SCENARIO, rows)
    for n in range(int(round(HORIZON / PERIOD))):
        t = n * PERIOD
        u_plan = ref.plan_at(t)[1]
        du = controller.step(t, x) if controller is not None else np.zeros(2)
        x = _rk4(dyn, x, u_plan + du, PERIOD)
    planned = np.array([rows["x_s"][-1], rows["y_s"][-1], rows["theta_s"][-1]])
    e = x[0:3] - planned
    return float(np.hypot(e[0], e[1])), float(abs(e[2]))


def test_open_loop_the_heading_offset_grows(plan):
    rows, dyn = plan
    _, heading = _final_error(rows, dyn)
    assert heading > 2 * OFFSET[2]


@pytest.mark.parametrize("kind", ["tvlqr", "mpc"])
def test_the_feedback_brings_the_heading_offset_down_on_the_model(plan, kind):
    rows, dyn = plan
    controller = TVLQR(SCENARIO, rows) if kind == "tvlqr" else MPC(SCENARIO, rows, MPCSettings(horizon=10))
    position, heading = _final_error(rows, dyn, controller)
    open_position, open_heading = _final_error(rows, dyn)
    assert heading < 0.5 * OFFSET[2], (heading, OFFSET[2])
    assert heading < 0.1 * open_heading and position < 0.6 * open_position, (position, open_position)
