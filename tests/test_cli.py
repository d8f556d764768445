"""The command line: outputs, exit statuses, and bad input."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "study", *args], capture_output=True, text=True, cwd=cwd)


@pytest.fixture(scope="module")
def seed_out(tmp_path_factory):
    """The seed task solved once from the command line (Ipopt, Euler, N = 10)."""
    out = tmp_path_factory.mktemp("cli") / "o"
    r = run("solve", "seed", "--solver", "ipopt", "--out", str(out))
    assert r.returncode == 0, r.stdout + r.stderr
    return out


def test_solve_writes_result_csv_and_figure(seed_out):
    out = seed_out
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


def _table_friction(df: pd.DataFrame, vertices: np.ndarray, mass: float, sign_n: float = 1.0, sign_t: float = 1.0):
    """Per Euler step n: the table friction that Newton's law leaves, m (v_{n+1} - v_n)/h_n
    minus the pusher force read from the CSV as documented (N, world frame: ``fn_k`` pushes
    along the inward normal of side k, ``ft_k`` acts along side k from vertex k to k+1, both
    in the slider frame), and the slider velocity v_{n+1} it must oppose."""
    t_k = np.roll(vertices, -1, axis=0) - vertices
    t_k /= np.linalg.norm(t_k, axis=1)[:, None]
    n_k = np.c_[t_k[:, 1], -t_k[:, 0]]  # outward normal of a CCW polygon
    rows = []
    for (_, a), (_, b) in zip(df.iloc[:-1].iterrows(), df.iloc[1:].iterrows(), strict=True):
        f_body = sum(-sign_n * a[f"fn_{k}"] * n_k[k] + sign_t * a[f"ft_{k}"] * t_k[k] for k in range(len(vertices)))
        c, s = np.cos(a.theta_s), np.sin(a.theta_s)
        push = np.array([[c, -s], [s, c]]) @ f_body
        v1 = np.array([b.vx_s, b.vy_s])
        rows.append((mass * (v1 - [a.vx_s, a.vy_s]) / (b.t - a.t) - push, v1, np.linalg.norm(push)))
    return rows


def test_csv_forces_follow_the_documented_signs(seed_out):
    # Oracle: Coulomb's law. Wherever the slider slides, the friction left over by Newton's law
    # has magnitude mu_t m g and opposes the velocity; read with either sign flipped it does not.
    import tomllib

    df = pd.read_csv(seed_out / "trajectory.csv")
    sc = tomllib.loads((Path(__file__).parents[1] / "problems/scenarios/seed.toml").read_text())
    V, m = np.array(sc["slider"]["vertices"]), sc["slider"]["mass"]
    coulomb = sc["friction"]["table"] * m * 9.81  # N, g = 9.81 m/s^2 as the model states

    def sliding(rows):
        return [(f, v, p) for f, v, p in rows if np.linalg.norm(v) > 0.01]  # > 1 cm/s

    steps = sliding(_table_friction(df, V, m))
    assert any(p > 1.0 for _, _, p in steps)  # a step that pushes, not only coasting
    for f, v, _ in steps:
        assert np.linalg.norm(f) == pytest.approx(coulomb, rel=1e-3)
        assert f @ v / (np.linalg.norm(f) * np.linalg.norm(v)) < -0.999
    for flipped in ({"sign_n": -1.0}, {"sign_t": -1.0}):
        wrong = sliding(_table_friction(df, V, m, **flipped))
        assert max(abs(np.linalg.norm(f) / coulomb - 1) for f, _, _ in wrong) > 0.1
