"""Plans for a pusher of radius r: the planner keeps its centre r from the slider and touches at
exactly r, the validator agrees, and Drake simulates a sphere of that radius."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from problems import geometry as geo
from problems import load_scenario
from solvers import MISSING
from study.verdict.validate import contact_metrics, pushing_trajectory

RADIUS = 0.003  # m


def _centre_distances(sc, X: np.ndarray) -> np.ndarray:
    pb = np.array([geo.rot(x[2]).T @ (x[3:5] - x[0:2]) for x in X])
    return geo.point_polygon_signed_distance(pb, np.asarray(sc.vertices, float))


def test_an_euler_plan_keeps_the_centre_a_radius_out_and_pushes_at_the_radius():
    import study

    sc = load_scenario("translate").with_(pusher_radius=RADIUS)
    res = study.solve(sc, "ipopt", transcription="euler", time_limit=60.0)
    assert res.success, res.summary()
    traj = pushing_trajectory(res.mpcc, res.x)
    assert _centre_distances(sc, traj["X"]).min() >= RADIUS - 1e-6
    force = traj["lam"].max(axis=1) > 1e-3
    assert force.sum() >= 2  # the plan pushes
    at = _centre_distances(sc, traj["XF"])[: len(force)][force]
    assert np.allclose(at, RADIUS, atol=1e-5), at
    # the point pusher's validator would see the centre's distance as a force at a distance
    point = sc.with_(pusher_radius=0.0)
    m = contact_metrics(point, traj["X"], traj["lam"], traj["ft"], sc.dt, traj["XF"])
    assert m["force_gap"] > 1e-4


def run(*args):
    return subprocess.run([sys.executable, "-m", "study", *args], capture_output=True, text=True)


@pytest.mark.slow
@pytest.mark.skipif("snopt" in MISSING, reason=f"Drake not installed: {MISSING.get('snopt')}")
def test_drake_executes_a_disk_plan_with_a_sphere_of_its_radius(tmp_path):
    # Oracle: Drake, with the sphere of the plan's radius centred on the plan's pusher path.
    text = Path(load_scenario("rotate").source).read_text(encoding="utf-8")
    assert "[pusher]" in text
    task = tmp_path / "disk.toml"
    task.write_text(text.replace("[pusher]", f"[pusher]\nradius = {RADIUS}"), encoding="utf-8")
    out = tmp_path / "plan"
    r = run("solve", str(task), "--transcription", "collocation", "--friction", "complementarity", "--out", str(out))
    assert r.returncode == 0, r.stdout + r.stderr
    doc = json.loads((out / "result.json").read_text())
    assert doc["success"] and doc["faithful"], doc["metrics"]
    r = run("execute", str(out))
    assert r.returncode in (0, 1), r.stderr
    executed = json.loads((out / "execution.json").read_text())
    (o,) = executed["outcomes"]
    assert executed["settings"]["pusher_radius_m"] == pytest.approx(RADIUS)
    assert o["max_penetration"] < 1e-3, o
