"""The command line: outputs, exit statuses, and bad input."""

import json
import subprocess
import sys

import pandas as pd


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
