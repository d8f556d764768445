"""The validator on hand-made valid and invalid trajectories."""

import numpy as np
import pytest

from problems import build_pushing, load_scenario
from problems.pushing.guess import initial_guess
from problems.pushing.model import SliderModel
from study.verdict.validate import validate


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


# ---------------------------------------------------------------- thresholds, pinned
# Each case plants a defect of a chosen size in the exact resting plan: at half its threshold
# the check passes, at twice its threshold the validator names it. The thresholds are the
# documented ones (docs/validation.md: 1e-6 in each residual's units), written here, not read
# from the validator, so a validator made lenient (or strict) by any factor of 2 fails here.
DOCUMENTED = {
    "constraint_violation": 1e-6,
    "complementarity": 1e-6,
    "penetration": 1e-6,  # m
    "force_gap": 1e-6,  # N m
    "cone": 1e-6,  # N
    "slip": 1e-6,  # N m
    "goal_excess": 1e-6,  # m or rad beyond the goal tolerance
}


def _plant(mpcc, x, check: str, size: float):
    h = mpcc.meta["dt"]
    if check == "constraint_violation":  # the fixed start pose moved: a bound and the dynamics rows
        return set_block(mpcc, x, "X", (0, 0), size)
    if check == "complementarity":  # a normal force on the left side, with the pusher 5 cm away
        return set_block(mpcc, x, "lam", (2, 1), size)
    if check == "penetration":  # the pusher inside the left side by `size`
        return set_block(mpcc, x, "X", (3, slice(3, 5)), [-0.05 + size, 0.0])
    if check == "force_gap":  # force x distance: 5 cm away
        return set_block(mpcc, x, "lam", (2, 1), size / 0.05)
    if check == "cone":  # tangential force with no normal force
        return set_block(mpcc, x, "ft", (2, 1), size)
    if check == "slip":  # 1 N on the left side in step 4, while the pusher slides along it at x_5
        bad = set_block(mpcc, x, "X", (5, slice(3, 5)), [-0.05, 0.0])
        bad = set_block(mpcc, bad, "X", (5, 9), size / h)
        return set_block(mpcc, bad, "lam", (4, 1), 1.0)
    if check == "goal_excess":  # the final pose outside its tolerance box
        tol = mpcc.meta["scenario"].goal_tolerance[0]
        return set_block(mpcc, x, "X", (mpcc.meta["knots"], 0), tol + size)
    raise AssertionError(check)


@pytest.mark.parametrize(
    "check", ["constraint_violation", "complementarity", "penetration", "force_gap", "cone", "slip", "goal_excess"]
)
def test_each_residual_check_is_pinned_at_its_threshold(resting, check):
    mpcc, x = resting
    tol = DOCUMENTED[check]
    inside = validate(mpcc, _plant(mpcc, x, check, 0.5 * tol), with_fidelity=False)
    outside = validate(mpcc, _plant(mpcc, x, check, 2.0 * tol), with_fidelity=False)
    assert inside[check] == pytest.approx(0.5 * tol, rel=0.05)
    assert outside[check] == pytest.approx(2.0 * tol, rel=0.05)
    assert check not in inside["failed_checks"]
    assert check in outside["failed_checks"] and not outside["success"]


@pytest.mark.parametrize("coordinate, limit", [(0, "drift_pos"), (2, "drift_theta")])
def test_fidelity_is_pinned_at_its_limits(resting, coordinate, limit):
    # the plan claims a final pose the replay (a slider at rest, nothing pushing) does not reach
    from study.verdict.validate import THRESHOLDS

    mpcc, x = resting
    tol = THRESHOLDS[limit]
    N = mpcc.meta["knots"]
    for factor, faithful in ((0.5, True), (2.0, False)):
        m = validate(mpcc, set_block(mpcc, x, "X", (N, coordinate), factor * tol))
        assert m[limit] == pytest.approx(factor * tol, rel=1e-6)
        assert m["faithful"] is faithful
    assert THRESHOLDS["drift_pos"] == pytest.approx(1e-3) and THRESHOLDS["drift_theta"] == pytest.approx(
        np.radians(0.5)
    )
