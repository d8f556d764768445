"""The command line: outputs, exit statuses, and bad input."""

import json
import subprocess
import sys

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
    # the Euler plan drifts: the user is told so, and which flag gives a faithful plan
    assert "faithful=False" in r.stdout and "note: valid, not faithful" in r.stdout, r.stdout
    assert "--transcription collocation" in r.stdout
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
    in the slider frame of the step's end, row n + 1), the push's magnitude, and row n + 1."""
    t_k = np.roll(vertices, -1, axis=0) - vertices
    t_k /= np.linalg.norm(t_k, axis=1)[:, None]
    n_k = np.c_[t_k[:, 1], -t_k[:, 0]]  # outward normal of a CCW polygon
    rows = []
    for (_, a), (_, b) in zip(df.iloc[:-1].iterrows(), df.iloc[1:].iterrows(), strict=True):
        f_body = sum(-sign_n * a[f"fn_{k}"] * n_k[k] + sign_t * a[f"ft_{k}"] * t_k[k] for k in range(len(vertices)))
        c, s = np.cos(b.theta_s), np.sin(b.theta_s)
        push = np.array([[c, -s], [s, c]]) @ f_body
        v1 = np.array([b.vx_s, b.vy_s])
        rows.append((mass * (v1 - [a.vx_s, a.vy_s]) / (b.t - a.t) - push, np.linalg.norm(push), b))
    return rows


def _coulomb(row, points: np.ndarray, loads: np.ndarray, mu: float) -> np.ndarray | None:
    """Coulomb's law at the support points of a sliding slider: -mu sum_i N_i v_i/|v_i| (N,
    world frame), with v_i = v + omega x R r_i; None unless every support slides > 3 cm/s
    (where the model's speed smoothing, delta = 1 mm/s, changes the force by < 0.1 %)."""
    c, s = np.cos(row.theta_s), np.sin(row.theta_s)
    arms = points @ np.array([[c, -s], [s, c]]).T
    v = np.array([row.vx_s, row.vy_s]) + row.omega_s * np.c_[-arms[:, 1], arms[:, 0]]
    speed = np.linalg.norm(v, axis=1)
    return None if speed.min() < 0.03 else -mu * (loads / speed) @ v


def test_csv_forces_follow_the_documented_signs(seed_out):
    # Oracle: Coulomb's law at the scenario's support points. Wherever the slider slides, the
    # friction left over by Newton's law is -mu_t sum_i N_i v_i/|v_i|; read with either sign
    # flipped it is not.
    doc = json.loads((seed_out / "result.json").read_text())
    sc = doc["scenario"]
    V, m = np.array(sc["vertices"]), sc["mass"]
    pts, loads = np.array(sc["support_points"]), np.array(sc["support_loads"])
    df = pd.read_csv(seed_out / "trajectory.csv")

    def errors(**flipped):
        out = []
        for f, push, row in _table_friction(df, V, m, **flipped):
            expected = _coulomb(row, pts, loads, sc["mu_table"])
            if expected is not None:
                out.append((np.linalg.norm(f - expected) / np.linalg.norm(expected), push))
        return out

    steps = errors()
    assert any(push > 1.0 for _, push in steps)  # a step that pushes, not only coasting
    assert max(e for e, _ in steps) < 1e-3
    for flipped in ({"sign_n": -1.0}, {"sign_t": -1.0}):
        assert max(e for e, _ in errors(**flipped)) > 0.1
