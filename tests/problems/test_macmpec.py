"""MacMPEC subset: problems with known solutions reach their best known value with Ipopt + scholtes."""

import pytest

from problems.macmpec import PROBLEMS, classify
from study import solve


def test_all_21_problems_are_defined():
    assert len(PROBLEMS) == 21


@pytest.mark.parametrize(
    "name",
    [
        "kth1",
        "kth2",
        "kth3",
        "jr1",
        "jr2",
        "scholtes3",
        "scale1",
        "scale2",
        "gauvin",
        "bard1",
        "desilva",
        "outrata31",
        "stackelberg1",
    ],
)
def test_known_solutions(name):
    mpcc = PROBLEMS[name]()
    rec = solve(mpcc, solver="ipopt", schedule="scholtes")
    assert classify(mpcc, rec.x, rec.objective, rec.success) == "solved", (rec.objective, rec.metrics)


def test_a_worse_local_point_is_not_called_solved():
    mpcc = PROBLEMS["kth3"]()
    assert classify(mpcc, [1.0, 0.0], 1.0, True) == "feasible"
    assert classify(mpcc, [0.5, 0.5], 0.375, False) == "failed"
