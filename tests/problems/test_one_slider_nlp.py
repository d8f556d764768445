"""One slider is the K = 1 case of the several-slider model: the pushing NLPs are those recorded
before the model was generalised (f, g, G, H at a seeded random point, every bound, the start)."""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from problems import build_pushing, load_scenario

RECORD = Path(__file__).with_name("data") / "single_slider_nlp.npz"
CASES = [
    ("seed", "euler", "seed", {}),
    ("seed", "euler", "complementarity", {}),
    ("seed", "collocation", "seed", {}),
    ("triangle", "collocation", "complementarity", {}),
    ("rotate", "euler", "seed", {"euler_contact": "start"}),
    ("hexagon", "euler", "seed", {"substitute_next_state": True, "layout": "stages"}),
]


@pytest.mark.parametrize("case", range(len(CASES)), ids=[f"{c[0]}-{c[1]}-{c[2]}" for c in CASES])
def test_the_one_slider_nlp_is_the_recorded_one(case):
    rec = np.load(RECORD)
    name, transcription, friction, kw = CASES[case]
    mpcc = build_pushing(load_scenario(name), transcription=transcription, friction=friction, **kw)
    x = rec[f"{case}_x"]
    f, g, G, H = (np.asarray(v).ravel() for v in ca.Function("f", [mpcc.x], [mpcc.f, mpcc.g, mpcc.G, mpcc.H])(x))
    got = {
        "f": f,
        "g": g,
        "G": G,
        "H": H,
        "lbg": mpcc.lbg,
        "ubg": mpcc.ubg,
        "lbx": mpcc.lbx,
        "ubx": mpcc.ubx,
        "x0": mpcc.x0,
    }
    for key, value in got.items():
        np.testing.assert_allclose(value, rec[f"{case}_{key}"], rtol=1e-12, atol=1e-12, err_msg=key)


def test_a_build_with_the_same_arguments_shares_the_first_ones_symbols_and_caches():
    sc = load_scenario("seed")
    first = build_pushing(sc, transcription="euler", friction="seed")
    first.x0 = np.zeros(first.nx)  # a caller's change to its copy stays there
    second = build_pushing(sc, transcription="euler", friction="seed")
    assert second is not first and second.x is first.x and second.cache is first.cache
    assert np.any(second.x0 != 0.0)
    assert build_pushing(sc.with_(knots=12), transcription="euler").x is not first.x  # other arguments: built
    guessed = build_pushing(sc, transcription="euler", friction="seed", guess={"U": np.zeros((10, 2))})
    assert guessed.x is not first.x and guessed.cache is not first.cache  # a guess is never cached
