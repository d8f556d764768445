"""SNOPT through Drake: small NLPs, MacMPEC under scholtes, the seed task, and the collocation cross-check.

Skipped with the reason when Drake (the optional extra ``pushstudy[snopt]``) is not installed.
"""

from __future__ import annotations

import numpy as np
import pytest

from solvers import MISSING, get

pytestmark = pytest.mark.skipif("snopt" in MISSING, reason=f"snopt backend not installed: {MISSING.get('snopt')}")


def test_hs71_with_signed_multipliers(hs71, independent_kkt):
    nlp = hs71
    res = get("snopt").solve(nlp, nlp.x0, nlp.p_value)
    assert res.status == "converged" and res.raw_status == "SNOPT info 1"
    assert res.objective == pytest.approx(17.0140173, rel=1e-7)
    np.testing.assert_allclose(res.x, [1.0, 4.7429994, 3.8211503, 1.3794082], atol=1e-5)
    assert independent_kkt(nlp, res.x, res.lam_g, res.lam_x) <= 1e-5


def test_rosenbrock(rosenbrock):
    nlp = rosenbrock
    res = get("snopt").solve(nlp, nlp.x0, nlp.p_value)
    assert res.status == "converged"
    np.testing.assert_allclose(res.x, [1.0, 1.0], atol=1e-5)


@pytest.mark.parametrize(
    "name", ["kth1", "kth2", "kth3", "jr1", "jr2", "scale1", "scholtes3", "bard1", "gauvin", "nash1"]
)
def test_macmpec_subset_under_scholtes(name):
    from problems.macmpec import PROBLEMS, classify
    from study import solve

    mpcc = PROBLEMS[name]()
    rec = solve(mpcc, solver="snopt", schedule={"scheme": "scholtes", "sigma0": 1.0})
    assert classify(mpcc, rec.x, rec.objective, rec.success) == "solved", (rec.objective, rec.metrics)


@pytest.mark.slow
def test_seed_scenario_succeeds_per_the_validator():
    from study import solve
    from study.verdict.validate import validate

    rec = solve("seed", solver="snopt", schedule="scholtes", time_limit=300)
    again = validate(rec.mpcc, rec.x, with_fidelity=False)
    assert rec.success and again["success"], rec.metrics


def test_our_hermite_simpson_matches_drake_direct_collocation():
    from study.bench.drake_crosscheck import drake, ours

    a, b = ours(), drake()
    assert a["status"] == b["status"] == "converged"
    assert a["cost"] == pytest.approx(b["cost"], rel=1e-8)
    np.testing.assert_allclose(a["X"], b["X"], atol=1e-8)
    np.testing.assert_allclose(a["U"], b["U"], atol=1e-7)


def test_a_run_leaves_no_files_behind(tmp_path, monkeypatch):
    # SNOPT writes fort.* files into the working directory unless its print file is placed
    import tempfile
    from pathlib import Path

    from problems.macmpec import PROBLEMS
    from problems.relaxation import relax

    monkeypatch.chdir(tmp_path)
    before = set(Path(tempfile.gettempdir()).glob("pushstudy-snopt-*"))
    nlp = relax(PROBLEMS["bard1"](), "scholtes")
    res = get("snopt").solve(nlp, nlp.x0, np.r_[1e-2])
    assert res.status == "converged"
    assert list(tmp_path.iterdir()) == []
    assert set(Path(tempfile.gettempdir()).glob("pushstudy-snopt-*")) == before
