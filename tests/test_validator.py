"""The validator on hand-made valid and invalid trajectories."""

import numpy as np
import pytest

from problems import build_pushing, load_scenario
from problems.pushing.guess import initial_guess
from problems.pushing.model import SliderModel
from study.validate import validate


@pytest.fixture
def resting():
    """Nothing moves: the slider rests at its goal (= start), the pusher waits at its start."""
    sc = load_scenario("seed").with_(goal=(0.0, 0.0, 0.0))
    mpcc = build_pushing(sc, transcription="euler", friction="complementarity")
    X = np.zeros((sc.knots + 1, 10))
    X[:, 3:5] = sc.pusher_start
    # at rest the maximum-dissipation speed gamma is 0 (the start point keeps it at 1e-3 for full-rank rows)
    speed = np.zeros(mpcc.blocks["speed"].shape)
    x = initial_guess(mpcc, SliderModel(sc), overrides={"X": X, "speed": speed})
    return mpcc, x


def test_resting_plan_is_valid_and_faithful(resting):
    mpcc, x = resting
    m = validate(mpcc, x)
    assert m["success"], m["failed_checks"]
    assert m["faithful"] and m["drift_pos"] < 1e-9
    assert m["penetration"] == 0.0 and m["force_gap"] == 0.0


def set_block(mpcc, x, name, index, value):
    b = mpcc.blocks[name]
    arr = b.take(x).copy()
    arr[index] = value
    out = x.copy()
    out[b.start : b.start + b.size] = arr.ravel()
    return out


def test_pusher_inside_is_penetration(resting):
    mpcc, x = resting
    bad = set_block(mpcc, x, "X", (3, slice(3, 5)), [-0.04, 0.0])
    m = validate(mpcc, bad)
    assert m["penetration"] == pytest.approx(0.01)
    assert not m["success"] and "penetration" in m["failed_checks"]


def test_force_at_a_distance_is_caught(resting):
    mpcc, x = resting
    bad = set_block(mpcc, x, "lam", (2, 1), 2.0)  # side 1 (left), pusher 5 cm away
    m = validate(mpcc, bad)
    assert m["force_gap"] == pytest.approx(2.0 * 0.05)
    assert {"force_gap", "complementarity"} <= set(m["failed_checks"])


def test_cone_violation_is_caught(resting):
    mpcc, x = resting
    bad = set_block(mpcc, x, "ft", (2, 1), 1.0)  # tangential force with no normal force
    m = validate(mpcc, bad)
    assert m["cone"] == pytest.approx(1.0)
    assert not m["success"]


def test_unfaithful_plan_is_flagged(resting):
    """A plan that claims the slider stays put while a 10 N push acts on it."""
    mpcc, x = resting
    bad = set_block(mpcc, x, "X", (slice(None), slice(3, 5)), [-0.05, 0.0])  # pusher touches side 1
    bad = set_block(mpcc, bad, "lam", (slice(None), 1), 10.0)
    m = validate(mpcc, bad)
    assert not m["success"]  # the dynamics rows are violated
    assert not m["faithful"] and m["drift_pos"] > 0.05
