"""Scenario files: shipped ones load; every bad field gets an error that names it."""

import copy
import math
import tomllib

import pytest

from problems import ScenarioError, load_scenario, shipped_names
from problems.scenario import SCENARIO_DIR, validate


def raw_seed():
    return tomllib.loads((SCENARIO_DIR / "seed.toml").read_text())


def test_shipped_scenarios_load():
    names = shipped_names()
    assert {"seed", "translate", "rotate", "go_around", "rectangle", "triangle", "hexagon"} <= set(names)
    for name in names:
        sc = load_scenario(name)
        assert sc.inertia > 0 and len(sc.support_loads) == len(sc.support_points)


def test_seed_resolves_defaults():
    sc = load_scenario("seed")
    assert sc.inertia == pytest.approx(1.0 * 0.02 / 12)
    assert sc.support_points == sc.vertices
    assert sc.support_loads == pytest.approx([9.81 / 4] * 4)
    assert sc.knots == 10 and sc.dt == pytest.approx(0.15)


def mutate(path, value):
    raw = raw_seed()
    node = raw
    for key in path[:-1]:
        node = node[key]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return raw


BAD = [
    (("slider", "vertices"), [[0.05, 0.05], [0.05, -0.05], [-0.05, -0.05], [-0.05, 0.05]], "clockwise"),
    (("slider", "vertices"), [[0.05, 0.05], [-0.05, 0.05], [0.0, 0.0], [-0.05, -0.05], [0.05, -0.05]], "convex"),
    (("slider", "vertices"), [[0.05, 0.05], [-0.05, -0.05], [-0.05, 0.05], [0.05, -0.05]], "slider.vertices"),
    (("slider", "vertices"), [[0.15, 0.05], [0.05, 0.05], [0.05, -0.05], [0.15, -0.05]], "centre of mass"),
    (("slider", "mass"), 0.0, "slider.mass"),
    (("slider", "mass"), -1.0, "slider.mass"),
    (("friction", "table"), -0.1, "friction.table"),
    (("friction", "pusher"), math.nan, "friction.pusher"),
    (("task", "knots"), 1, "task.knots"),
    (("task", "knots"), 2.5, "task.knots"),
    (("task", "goal"), [0.1, math.nan, 0.0], r"task.goal\[1\]"),
    (("task", "horizon"), math.inf, "task.horizon"),
    (("pusher", "start"), [0.0, 0.0], "pusher.start"),
    (("slider", "colour"), "red", "slider.colour"),
    (("task", "goal_tolerance"), KeyError, "task.goal_tolerance"),
    (("cost", "Q"), [1.0, 2.0], "cost.Q"),
    (("slider", "support_loads"), [1.0, 1.0, 1.0, 1.0], "slider.support_loads"),
    (("slider", "support_points"), [[0.5, 0.5]], "slider.support_points"),
]


@pytest.mark.parametrize("path,value,match", BAD, ids=[f"{'.'.join(p)}-{i}" for i, (p, _, _) in enumerate(BAD)])
def test_bad_field_is_named(path, value, match):
    with pytest.raises(ScenarioError, match=match):
        validate(mutate(path, value))


def test_unknown_top_level_key_and_bad_toml(tmp_path):
    raw = raw_seed()
    raw["extra"] = 1
    with pytest.raises(ScenarioError, match="extra"):
        validate(raw)
    bad = tmp_path / "bad.toml"
    bad.write_text("name = [unclosed")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match="no such shipped scenario"):
        load_scenario("nope")


def test_user_scenario_file_loads(tmp_path):
    raw = copy.deepcopy(raw_seed())
    text = (SCENARIO_DIR / "seed.toml").read_text().replace('name = "seed"', 'name = "mine"')
    path = tmp_path / "mine.toml"
    path.write_text(text)
    assert load_scenario(path).name == "mine"
    assert validate(raw).name == "seed"
