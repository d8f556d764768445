"""SQP benchmarks (part of ``make bench``): our SQP against CasADi's sqpmethod + OSQP, the time
breakdown per iteration, and time per iteration against N.

* Head to head: the MacMPEC subset (cap ``RUN_CAP``) and the shipped scenarios (Euler, N from
  the scenario, cap ``PUSH_CAP``; Ipopt too, for the success-rate comparison), scholtes
  schedule (sigma0 = 1 on MacMPEC, the package default on pushing); success is the
  validator's; the shifted geometric mean of time charges a failure its cap.
* Breakdown and scaling: one relaxation stage of the seed task from the start point, a fixed
  number of SQP iterations, N = 10 ... 160, each in a fresh process; the time split into
  function evaluation, convexification, QP set-up/update, QP solve and the rest (Python).
  Twice: the default configuration, and OSQP alone (``qp = {fallback = None}``), because the
  Clarabel re-solves make an iteration's cost depend on how many OSQP solves stall.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np

SCALING_KNOTS = (10, 20, 40, 80, 160)
SCALING_ITERS = 15
RUN_CAP = 30.0  # s per MacMPEC head-to-head run
PUSH_CAP = 120.0  # s per pushing head-to-head run
PUSH_PEERS = ("ipopt",)  # solved the shipped scenarios for the success-rate comparison
SCALING_VARIANTS = {"default": {}, "osqp-only": {"qp": {"fallback": None}}}
PERTURB_REL = 1e-10  # relative perturbation of the start point in the robustness runs
PERTURB_SEEDS = (0, 1, 2, 3)
PERTURB_CAP = 90.0  # s per robustness run


def perturbed_starts(
    scenario: str = "seed",
    solvers=("sqp", "ipopt"),
    seeds=PERTURB_SEEDS,
    rel: float = PERTURB_REL,
    cap: float = PERTURB_CAP,
) -> list[dict]:
    """Success from start points ``x0 + rel max(1, |x0|) z``, ``z ~ N(0, 1)`` (seed 0: x0 itself).

    A perturbation at rounding level should not decide a run: the fraction that still succeeds
    measures how much a single success depends on the exact floating-point path.
    """
    from problems import build_pushing, load_scenario
    from study.planning.api import solve

    base = build_pushing(load_scenario(scenario)).x0
    rows = []
    for k in seeds:
        z = np.random.default_rng(k).standard_normal(base.size) if k else np.zeros(base.size)
        x0 = base + rel * np.maximum(1.0, np.abs(base)) * z
        for s in solvers:
            # a fresh MPCC per run, as each user's run would have
            mpcc = build_pushing(load_scenario(scenario))
            rec = solve(mpcc, solver=s, schedule="scholtes", time_limit=cap, with_fidelity=False, x0=x0)
            rows.append(
                {
                    "problem": scenario,
                    "perturbation_seed": k,
                    "solver": s,
                    "success": rec.success,
                    "objective": rec.objective,
                    "iterations": rec.iterations,
                    "wall_time": rec.wall_time,
                }
            )
            print(rows[-1], flush=True)
    return rows


def head_to_head(solvers=("sqp", "casadi-sqp"), cap: float = RUN_CAP, push_cap: float = PUSH_CAP) -> list[dict]:
    from problems import shipped_names
    from problems.macmpec import PROBLEMS, classify
    from study.planning.api import solve

    rows = []
    for name, make in PROBLEMS.items():
        for s in solvers:
            mpcc = make()
            rec = solve(mpcc, solver=s, schedule={"scheme": "scholtes", "sigma0": 1.0}, time_limit=cap)
            rows.append(
                {
                    "family": "macmpec",
                    "problem": name,
                    "solver": s,
                    "success": classify(mpcc, rec.x, rec.objective, rec.success) == "solved",
                    "wall_time": rec.wall_time,
                    "iterations": rec.iterations,
                    "cap": cap,
                }
            )
    for name in shipped_names():
        for s in (*solvers, *PUSH_PEERS):
            rec = solve(name, solver=s, schedule="scholtes", time_limit=push_cap, with_fidelity=False)
            rows.append(
                {
                    "family": "pushing",
                    "problem": name,
                    "solver": s,
                    "success": rec.success,
                    "wall_time": rec.wall_time,
                    "iterations": rec.iterations,
                    "cap": push_cap,
                }
            )
        print(name, flush=True)
    return rows


def _iteration_case(knots: int, iters: int, variant: str = "default") -> dict:
    from problems import build_pushing, load_scenario
    from problems.relaxation import relax
    from solvers.sqp.method import sqp

    t0 = time.perf_counter()
    mpcc = build_pushing(load_scenario("seed"), knots=knots)
    nlp = relax(mpcc, "scholtes")
    nlp.functions  # noqa: B018 - compile outside the timing
    build = time.perf_counter() - t0
    opts = {"max_iter": iters, "max_cpu_time": 900} | SCALING_VARIANTS[variant]
    out = sqp(nlp, nlp.x0, np.r_[mpcc.p_value, 1e-2], options=opts)
    t = out["timings"]
    it = max(out["iterations"], 1)
    loop = t["total"] - t["build"]
    row = {"variant": variant, "knots": knots, "variables": nlp.nx, "constraints": nlp.ng}
    row["iterations"] = out["iterations"]
    row |= {"s_per_iter": loop / it, "compile_s": build, "setup_s": t["build"]}
    for k in ("eval", "convexify", "qp_setup", "qp_solve", "overhead"):
        row[f"{k}_share"] = t[k] / loop if loop > 0 else float("nan")
    row["overhead_s_per_iter"] = t["overhead"] / it
    row["qp_iters_per_iter"] = float(np.mean([r["qp_iter"] for r in out["trace"]])) if out["trace"] else 0.0
    row["fallbacks"] = out["qp_fallbacks"]
    # the QP solve time per ADMM (or interior-point) iteration: the cost of the linear algebra,
    # apart from how many iterations a QP of this conditioning needs
    qp_iters = sum(r["qp_iter"] for r in out["trace"])
    row["qp_solve_s_per_qp_iter"] = t["qp_solve"] / qp_iters if qp_iters else float("nan")
    return row


def iteration_scaling(
    knots=SCALING_KNOTS, iters: int = SCALING_ITERS, timeout: float = 1500, variant: str = "default"
) -> list[dict]:
    rows = []
    for n in knots:
        cmd = [sys.executable, "-m", "study.bench.sqp", str(n), str(iters), variant]
        try:
            p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
            rows.append(
                json.loads(p.stdout.strip().splitlines()[-1])
                if p.returncode == 0
                else {"variant": variant, "knots": n, "error": p.stderr[-200:]}
            )
        except subprocess.TimeoutExpired:
            rows.append({"variant": variant, "knots": n, "error": f"timeout > {timeout:g} s"})
        print(rows[-1], flush=True)
    return rows


if __name__ == "__main__":
    print(json.dumps(_iteration_case(int(sys.argv[1]), int(sys.argv[2]), *sys.argv[3:4])))
