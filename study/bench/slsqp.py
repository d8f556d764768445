"""SLSQP benchmarks (part of ``make bench``): exact vs finite-difference derivatives, SLSQP vs
Ipopt, and scaling in N with time per iteration and peak memory.

Every case runs in a fresh subprocess (``python -m study.bench.slsqp CASE``) so that its peak
resident memory (``ru_maxrss``) is its own; ratios are taken between cases of the same run.
One relaxation stage (scholtes, sigma = 1e-2) from the same start point is timed, with an
iteration cap, so per-iteration cost is compared at equal work.
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import time

import numpy as np

SIGMA = 1e-2


class _RssSampler:
    """Peak growth of the resident set during a block, sampled from /proc/self/statm every 5 ms."""

    def __init__(self) -> None:
        import os

        self.page = os.sysconf("SC_PAGE_SIZE")
        self.growth_mb = float("nan")

    def _rss(self) -> int:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * self.page

    def __enter__(self):
        import threading

        self.base = self.peak = self._rss()
        self._stop = threading.Event()

        def poll():
            while not self._stop.wait(0.005):
                self.peak = max(self.peak, self._rss())

        self._thread = threading.Thread(target=poll, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, self._rss())
        self.growth_mb = (self.peak - self.base) / 2**20
        return False


def _case(solver: str, knots: int, derivatives: str, max_iter: int) -> dict:
    from problems import build_pushing, load_scenario
    from problems.relaxation import relax
    from solvers import get

    t0 = time.perf_counter()
    mpcc = build_pushing(load_scenario("seed"), knots=knots)
    nlp = relax(mpcc, "scholtes")
    nlp.functions  # noqa: B018 - compile before timing the solve
    build = time.perf_counter() - t0
    sampler = _RssSampler()
    if solver == "slsqp":
        opts = {"derivatives": derivatives, "max_iter": max_iter, "max_variables": 10**6, "max_cpu_time": 900}
    else:
        opts = {"max_iter": max_iter}
    with sampler:
        res = get(solver).solve(nlp, nlp.x0, np.r_[mpcc.p_value, SIGMA], options=opts)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return {
        "solver": solver,
        "derivatives": derivatives if solver == "slsqp" else "exact",
        "knots": knots,
        "variables": nlp.nx,
        "constraints": nlp.ng,
        "iterations": res.iterations,
        "status": res.status,
        "solve_s": res.solve_time,
        "s_per_iter": res.solve_time / max(res.iterations, 1),
        "build_s": build,
        "peak_rss_mb": rss / 1024,
        "solve_rss_growth_mb": sampler.growth_mb,
        "f_evals": res.evaluations.get("f", 0),
        "g_evals": res.evaluations.get("g", 0),
    }


def run_case(solver: str, knots: int, derivatives: str = "exact", max_iter: int = 20, timeout: float = 1200) -> dict:
    """One case in a fresh interpreter; a crash or a timeout is a row too."""
    cmd = [sys.executable, "-m", "study.bench.slsqp", solver, str(knots), derivatives, str(max_iter)]
    try:
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
        if out.returncode == 0:
            return json.loads(out.stdout.strip().splitlines()[-1])
        err = (out.stderr.strip().splitlines() or ["?"])[-1]
        return {"solver": solver, "derivatives": derivatives, "knots": knots, "status": f"crash: {err}"}
    except subprocess.TimeoutExpired:
        return {"solver": solver, "derivatives": derivatives, "knots": knots, "status": f"timeout > {timeout:g} s"}


if __name__ == "__main__":
    solver, knots, derivatives, max_iter = sys.argv[1], int(sys.argv[2]), sys.argv[3], int(sys.argv[4])
    print(json.dumps(_case(solver, knots, derivatives, max_iter)))
