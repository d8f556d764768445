"""The benchmark's scaling summary: slopes fitted on the logs, and the per-QP-iteration slope
reported only where every QP was solved by OSQP (a Clarabel iteration costs far more)."""

from __future__ import annotations

import re

import numpy as np
import pytest

from study.bench import scaling_lines


def rows(fallbacks: int = 0) -> list[dict]:
    out = []
    for n in (10, 20, 40, 80, 160):
        qp_iters = 4000 if n < 80 else 1000  # ADMM iterations per QP: no trend in N
        out.append(
            {
                "knots": n,
                "s_per_iter": 2e-5 * n**1.0 * qp_iters / 100,
                "overhead_share": 0.004,
                "qp_solve_s_per_qp_iter": 3e-6 * n**0.8,
                "fallbacks": fallbacks,
            }
        )
    return out


def slope(lines: list[str], what: str) -> float:
    hit = next(line for line in lines if what in line)
    return float(re.search(r"N\^(-?[0-9.]+)", hit).group(1))


def test_slopes_are_least_squares_on_the_logs():
    lines = scaling_lines("osqp-only", {"qp": {"fallback": None}}, rows(), plot=False)
    assert slope(lines, "QP solve time per QP-solver iteration") == pytest.approx(0.80, abs=0.005)
    # the SQP iteration's time mixes the per-QP-iteration cost with the ADMM count
    r = rows()
    expected = np.polyfit(np.log([x["knots"] for x in r]), np.log([x["s_per_iter"] for x in r]), 1)[0]
    assert slope(lines, "time per SQP iteration") == pytest.approx(expected, abs=0.005)
    assert expected < 0.6  # the ADMM count falling from 4000 to 1000 hides the linear cost
    assert any("N=160: 0.4%" in line for line in lines)


def test_no_per_qp_iteration_slope_when_clarabel_re_solved_some_qps():
    lines = scaling_lines("default", {}, rows(fallbacks=3), plot=False)
    assert not any("per QP-solver iteration" in line for line in lines)
    assert any("time per SQP iteration" in line for line in lines)


def test_perturbation_lines_count_validated_runs_per_solver():
    from study.bench import perturbation_lines

    runs = [
        {"perturbation_seed": k, "solver": s, "success": ok, "objective": 0.2, "iterations": 10, "wall_time": 1.0}
        for k, (a, b) in enumerate([(True, True), (False, True), (False, True), (True, True)])
        for s, ok in (("sqp", a), ("ipopt", b))
    ]
    head = perturbation_lines(runs)[0]
    assert "ipopt 4/4 validated" in head and "sqp 2/4 validated" in head


def test_one_section_rerun_replaces_only_that_section(tmp_path, monkeypatch):
    from study import bench

    path = tmp_path / "bench.md"
    path.write_text("# Benchmarks\n\nheader\n\n## A\n\nold a\n\n## Time to a faithful plan\n\nold f\n\n## B\n\nold b\n")
    monkeypatch.setattr(bench, "BENCH_FILE", path)
    monkeypatch.setitem(bench.SECTIONS, "fidelity", lambda: ["\n## Time to a faithful plan\n", "| new |"])
    assert bench.main(["--only", "fidelity"]) == 0
    text = path.read_text()
    assert "old f" not in text and "| new |" in text and "--only fidelity" in text
    assert text.index("old a") < text.index("| new |") < text.index("old b")  # in place, others kept
    assert text.startswith("# Benchmarks\n\nheader\n")
