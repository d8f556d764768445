"""The command line: outputs, exit statuses, and bad input."""

import json
import subprocess
import sys

import pandas as pd

from problems.scenario import SCENARIO_DIR


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "study", *args], capture_output=True, text=True, cwd=cwd)


def test_solve_writes_result_csv_and_figure(tmp_path):
    out = tmp_path / "o"
    r = run("solve", "seed", "--solver", "ipopt", "--out", str(out))
    assert r.returncode == 0, r.stdout + r.stderr
    doc = json.loads((out / "result.json").read_text())
    assert doc["success"] is True and doc["force_interpolation"] == "previous"
    assert doc["scenario"]["inertia"] > 0 and len(doc["scenario"]["support_loads"]) == 4
    df = pd.read_csv(out / "trajectory.csv")
    assert list(df.columns[:14]) == [
        "t",
        "point",
        "x_s",
        "y_s",
        "theta_s",
        "x_p",
        "y_p",
        "vx_s",
        "vy_s",
        "omega_s",
        "vx_p",
        "vy_p",
        "ux",
        "uy",
    ]
    assert {"fn_0", "ft_0", "fn_3", "ft_3"} <= set(df.columns)
    assert len(df) == 11 and df["ux"].isna().iloc[-1] and df["fn_0"].isna().iloc[-1]
    assert (df["point"] == "knot").all()
    assert (out / "trajectory.png").stat().st_size > 10_000


def test_bad_input_exit_2_and_nothing_written(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text((SCENARIO_DIR / "seed.toml").read_text().replace("mass = 1.0", "mass = -1.0"))
    out = tmp_path / "o"
    r = run("solve", str(bad), "--out", str(out))
    assert r.returncode == 2 and "slider.mass" in r.stderr
    assert not out.exists()
    r = run("solve", "seed", "--solver", "nosuch", "--out", str(out))
    assert r.returncode == 2 and "nosuch" in r.stderr
    r = run("solve", "seed", "--knots", "1", "--out", str(out))
    assert r.returncode == 2 and "knots" in r.stderr
    r = run("solve", "seed", "--schedule", '{"scheme": "scholtes", "kappa": 2}', "--out", str(out))
    assert r.returncode == 2 and "kappa" in r.stderr
    for bad_limit in ("0", "-5", "nan", "inf"):
        r = run("solve", "seed", "--time-limit", bad_limit, "--out", str(out))
        assert r.returncode == 2 and "--time-limit" in r.stderr, bad_limit
    assert not out.exists()


def test_a_huge_mesh_or_polygon_is_refused_at_once(tmp_path):
    import math

    out = tmp_path / "o"
    big = tmp_path / "big.toml"
    big.write_text((SCENARIO_DIR / "seed.toml").read_text().replace("knots = 10 ", "knots = 100000 "))
    r = run("solve", str(big), "--out", str(out))
    assert r.returncode == 2 and "task.knots" in r.stderr and "400" in r.stderr
    r = run("solve", "seed", "--knots", "100000", "--out", str(out))
    assert r.returncode == 2 and "--knots" in r.stderr
    angles = [2 * math.pi * k / 1000 for k in range(1000)]
    ring = ", ".join(f"[{0.05 * math.cos(a):.9f}, {0.05 * math.sin(a):.9f}]" for a in angles)
    poly = tmp_path / "poly.toml"
    text = (SCENARIO_DIR / "seed.toml").read_text()
    start = text.index("vertices = ")
    end = text.index("\n", start)
    poly.write_text(text[:start] + f"vertices = [{ring}]" + text[end:])
    r = run("solve", str(poly), "--out", str(out))
    assert r.returncode == 2 and "slider.vertices" in r.stderr and "64" in r.stderr
    assert not out.exists()
