"""`make bench`: wall time of the seed scenario with Ipopt (median of repeated runs).

Timings are measured, never asserted. Build (MPCC + relaxed NLP + solver set-up) and
solve are reported separately; every repetition rebuilds from scratch. Writes
``results/bench.md`` and prints the same table.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import statistics
import sys
from pathlib import Path

import numpy as np

from study.io import atomic_write

REPEATS = 5
SCALING_KNOTS = (10, 20, 40, 80)
FULL_RUN_LIMIT = 300.0  # s, cap of the full SLSQP run


def bench_case(transcription: str, friction: str, knots: int | None, repeats: int) -> dict:
    from study.planning.api import solve

    walls, solves, builds, iters, ok = [], [], [], [], []
    for _ in range(repeats):
        rec = solve(
            "seed",
            solver="ipopt",
            schedule="scholtes",
            transcription=transcription,
            friction=friction,
            knots=knots,
            with_fidelity=False,
        )
        walls.append(rec.wall_time)
        solves.append(rec.solve_time)
        builds.append(rec.build_time)
        iters.append(rec.iterations)
        ok.append(rec.success)
    return {
        "transcription": transcription,
        "friction": friction,
        "knots": rec.config["knots"],
        "repeats": repeats,
        "median_wall_s": statistics.median(walls),
        "min_wall_s": min(walls),
        "median_build_s": statistics.median(builds),
        "median_solve_s": statistics.median(solves),
        "iterations": statistics.median(iters),
        "stages": len(rec.stages),
        "success": f"{sum(ok)}/{repeats}",
    }


FIDELITY_KNOTS = (10, 20, 30, 40, 60, 80)  # Euler meshes tried for a faithful plan
FIDELITY_REPEATS = 3  # runs per configuration; the table gives the median wall time


def fidelity_section(repeats: int = FIDELITY_REPEATS) -> list[str]:
    """Time to a faithful plan on the seed task (Ipopt, seed friction): Euler at growing N
    (one run each) until its replay is within the fidelity limits; then that Euler N and
    collocation from N = 10 (Euler start, mesh refinement) ``repeats`` times each, in turn,
    so that both see the same machine. The ratio is of the median wall times."""
    from study.planning.api import solve
    from study.verdict.validate import FIDELITY_POS, FIDELITY_THETA

    def one(transcription: str, knots: int):
        return solve("seed", solver="ipopt", transcription=transcription, friction="seed", knots=knots, time_limit=300)

    def row(recs: list, label: str) -> dict:
        rec = recs[-1]
        m = rec.metrics
        walls = [r.wall_time for r in recs]
        return {
            "transcription": label,
            "knots": m.get("knots_final", rec.config["knots"]),
            "runs": len(recs),
            "valid": sum(r.success for r in recs),
            "faithful": sum(bool(r.faithful) for r in recs),
            "drift_mm": 1e3 * m.get("drift_pos", float("nan")),
            "drift_deg": float(np.degrees(m.get("drift_theta", float("nan")))),
            "median_wall_s": statistics.median(walls),
            "min_wall_s": min(walls),
            "max_wall_s": max(walls),
            "iterations": rec.iterations,
        }

    rows, first_n = [], None
    for n in FIDELITY_KNOTS:
        rec = one("euler", n)
        rows.append(row([rec], "euler"))
        print(rows[-1], flush=True)
        if rec.success and rec.faithful:
            first_n = n
            break
    lines = [
        "\n## Time to a faithful plan on the seed task\n",
        f"Ipopt, seed friction. Faithful: the force replay ends within {1e3 * FIDELITY_POS:g} mm and "
        f"{np.degrees(FIDELITY_THETA):g} deg of the plan. Euler runs once at N = "
        f"{', '.join(map(str, FIDELITY_KNOTS))} until one is faithful. Then that Euler N and collocation "
        f"from N = 10 (Euler start, then mesh refinement; `knots` is its final mesh) run {repeats} times each, "
        "in turn; drift and iterations are those of the last run.\n",
    ]
    if first_n is None:
        return [*lines, *_table(rows), "\nNo Euler mesh tried gives a faithful plan."]
    euler, colloc = [], []
    for _ in range(repeats):
        euler.append(one("euler", first_n))
        colloc.append(one("collocation", 10))
    pair = [row(euler, f"euler, N = {first_n}"), row(colloc, "collocation (from N = 10)")]
    print(pair, flush=True)
    lines += ["Sweep:\n", *_table(rows), f"\nEuler at N = {first_n} against collocation, in turn:\n", *_table(pair)]
    if pair[0]["faithful"] == repeats and pair[1]["faithful"] == repeats:
        lines.append(
            f"\nMedian wall time to a faithful plan: Euler (N = {first_n}) {pair[0]['median_wall_s']:.1f} s, "
            f"collocation {pair[1]['median_wall_s']:.1f} s; ratio collocation / Euler = "
            f"{pair[1]['median_wall_s'] / pair[0]['median_wall_s']:.2f}."
        )
    else:
        lines.append("\nNot every run of the pair is faithful: no ratio.")
    return lines


def _table(rows: list[dict]) -> list[str]:
    cols = list(dict.fromkeys(k for r in rows for k in r))
    out = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        out.append("| " + " | ".join(_fmt(r.get(c, "")) for c in cols) + " |")
    return out


def _fmt(v) -> str:
    return f"{v:.3g}" if isinstance(v, float) else str(v)


def slsqp_section(scaling_knots=SCALING_KNOTS) -> list[str]:
    """SLSQP exact vs finite differences, SLSQP vs Ipopt, scaling in N (fresh process per case)."""
    from study.bench.slsqp import run_case
    from study.planning.api import solve

    lines = ["", "## SLSQP", ""]
    modes = [run_case("slsqp", 10, "exact", 10), run_case("slsqp", 10, "finite-difference", 10)]
    ipopt1 = run_case("ipopt", 10, "exact", 10)
    for r in modes + [ipopt1]:
        print(r, flush=True)
    ex, fd = modes
    lines += [
        "One scholtes stage (sigma = 1e-2) of the seed task, N = 10, from the same start point, 10 iterations:",
        "",
        *_table(modes + [ipopt1]),
        "",
    ]
    if "s_per_iter" in ex and "s_per_iter" in fd:
        lines.append(
            f"- finite-difference / exact derivatives, time per iteration: **{fd['s_per_iter'] / ex['s_per_iter']:.2f}x**"
            f" ({fd['f_evals']} vs {ex['f_evals']} objective and {fd['g_evals']} vs {ex['g_evals']} constraint evaluations)."
        )
    if "s_per_iter" in ex and "s_per_iter" in ipopt1:
        lines.append(f"- SLSQP / Ipopt, time per iteration: **{ex['s_per_iter'] / ipopt1['s_per_iter']:.0f}x**.")
    full = []
    for solver in ("ipopt", "slsqp"):
        rec = solve("seed", solver=solver, schedule="scholtes", with_fidelity=False, time_limit=FULL_RUN_LIMIT)
        full.append(
            {
                "solver": solver,
                "success": rec.success,
                "status": rec.status,
                "raw_status": rec.raw_status,
                "stages": len(rec.stages),
                "iterations": rec.iterations,
                "wall_s": rec.wall_time,
                "complementarity": rec.metrics.get("complementarity"),
                "violation": rec.metrics.get("constraint_violation"),
            }
        )
        print(full[-1], flush=True)
    lines += [
        "",
        f"Full scholtes schedule on the seed task (N = 10, cap {FULL_RUN_LIMIT:g} s), exact derivatives:",
        "",
        *_table(full),
        "",
        f"- SLSQP / Ipopt wall time to the validated outcome: **{full[1]['wall_s'] / full[0]['wall_s']:.0f}x** "
        f"(Ipopt success={full[0]['success']}, SLSQP success={full[1]['success']}).",
        "",
    ]
    scaling = []
    for n in scaling_knots:
        for solver in ("slsqp", "ipopt"):
            iters = {10: 5, 20: 5, 40: 3}.get(n, 2) if solver == "slsqp" else 10
            scaling.append(run_case(solver, n, "exact", iters))
            print(scaling[-1], flush=True)
    lines += [
        "Scaling in N: one scholtes stage, SLSQP 5 iterations (3 at N = 40, 2 at N = 80) and Ipopt 10, exact "
        "derivatives, size cap lifted; "
        "`peak_rss_mb` is the process's peak resident memory, `solve_rss_growth_mb` the peak growth of "
        "the resident set during the solve (sampled every 5 ms):",
        "",
        *_table(scaling),
        "",
    ]
    sl = [r for r in scaling if r["solver"] == "slsqp" and "s_per_iter" in r]
    if len(sl) >= 2:
        k = np.polyfit(np.log([r["knots"] for r in sl]), np.log([r["s_per_iter"] for r in sl]), 1)[0]
        lines.append(
            f"- SLSQP time per iteration grows as N^{k:.2f} (least-squares slope over N = {[r['knots'] for r in sl]})."
        )
    ip = [r for r in scaling if r["solver"] == "ipopt" and "s_per_iter" in r]
    if len(ip) >= 2:
        k = np.polyfit(np.log([r["knots"] for r in ip]), np.log([r["s_per_iter"] for r in ip]), 1)[0]
        lines.append(f"- Ipopt time per iteration grows as N^{k:.2f}.")
    return lines


def sqp_section() -> list[str]:
    """Our SQP against CasADi sqpmethod + OSQP, and its per-iteration breakdown and scaling."""
    import pandas as pd

    from study.bench.sqp import (
        PUSH_CAP,
        RUN_CAP,
        SCALING_VARIANTS,
        head_to_head,
        iteration_scaling,
        perturbed_starts,
    )
    from study.report.tables import sgm

    lines = ["", "## Our SQP (solvers/sqp) against CasADi sqpmethod + OSQP", ""]
    df = pd.DataFrame(head_to_head())
    df["charged"] = df.wall_time.where(df.success, df["cap"])
    summ = df.groupby(["family", "solver"]).agg(solved=("success", "sum"), runs=("success", "size")).reset_index()
    duel = df[df.solver.isin(["sqp", "casadi-sqp"])]
    g = {s: sgm(d.charged) for s, d in duel.groupby("solver")}
    lines += [
        f"MacMPEC subset (scholtes, sigma0 = 1; cap {RUN_CAP:g} s per run) and the shipped scenarios "
        f"(Euler, scholtes; cap {PUSH_CAP:g} s per run, Ipopt alongside); solved = validated "
        "(MacMPEC: at the best known value):",
        "",
        *_table(summ.to_dict("records")),
        "",
        "- shifted geometric mean of time over both families, sqp and casadi-sqp (failures charged the cap): "
        + ", ".join(f"{s} {v:.3g} s" for s, v in g.items())
        + (
            f"; ratio sqp / casadi-sqp = **{g['sqp'] / g['casadi-sqp']:.2f}**."
            if {"sqp", "casadi-sqp"} <= set(g)
            else "."
        ),
        "",
        "Per run (pushing):",
        "",
        *_table(
            df[df.family == "pushing"][["problem", "solver", "success", "wall_time", "iterations"]].to_dict("records")
        ),
        "",
    ]
    lines += perturbation_lines(perturbed_starts())
    for variant in SCALING_VARIANTS:
        lines += scaling_lines(variant, SCALING_VARIANTS[variant], iteration_scaling(variant=variant))
    return lines


def perturbation_lines(rows: list[dict]) -> list[str]:
    """The report lines of the start-point perturbation runs (``study.bench.sqp.perturbed_starts``)."""
    import pandas as pd

    from study.bench.sqp import PERTURB_CAP, PERTURB_REL

    pert = pd.DataFrame(rows)
    won = pert.groupby("solver").success.agg(["sum", "size"])
    return [
        f"Start-point perturbation (seed task, Euler, scholtes; x0 + {PERTURB_REL:g} max(1, |x0|) z, z ~ N(0, 1), "
        f"perturbation seed 0 = x0 itself; cap {PERTURB_CAP:g} s): "
        + ", ".join(f"{s} {int(r['sum'])}/{int(r['size'])} validated" for s, r in won.iterrows())
        + ". A perturbation at rounding level changes which local solution a run reaches; a method whose "
        "success depends on it is not robust on this problem.",
        "",
        *_table(
            pert[["perturbation_seed", "solver", "success", "objective", "iterations", "wall_time"]].to_dict("records")
        ),
        "",
    ]


def scaling_lines(variant: str, options: dict, rows: list[dict], plot: bool = True) -> list[str]:
    """The report lines of one scaling run: the table, the fitted slopes (least squares on the
    logs) of the time per SQP iteration and, without Clarabel re-solves, of the QP time per
    QP-solver iteration, and the Python overhead share at N >= 40."""
    ok = [r for r in rows if "s_per_iter" in r]
    lines = [
        f"One scholtes stage of the seed task from the start point, 15 SQP iterations, fresh process per N, "
        f"configuration `{variant}` ({options or 'package defaults'}); shares of the loop time per iteration:",
        "",
        *_table(rows),
        "",
    ]
    if len(ok) < 2:
        return lines
    n = np.array([r["knots"] for r in ok], float)
    k = np.polyfit(np.log(n), np.log([r["s_per_iter"] for r in ok]), 1)[0]
    lines.append(f"- `{variant}`: time per SQP iteration grows as N^{k:.2f} over N = {[int(v) for v in n]}.")
    per = np.array([r.get("qp_solve_s_per_qp_iter", np.nan) for r in ok], float)
    if np.all(np.isfinite(per)) and np.all(per > 0) and not any(r.get("fallbacks") for r in ok):
        kq = np.polyfit(np.log(n), np.log(per), 1)[0]
        lines.append(
            f"- `{variant}`: QP solve time per QP-solver iteration grows as N^{kq:.2f} "
            "(the linear-algebra cost, apart from how many ADMM iterations each QP needs)."
        )
    big = [r for r in ok if r["knots"] >= 40]
    if big:
        lines.append(
            f"- `{variant}`: Python overhead share at N >= 40: "
            + ", ".join(f"N={r['knots']}: {100 * r['overhead_share']:.1f}%" for r in big)
            + "."
        )
    if plot:
        _scaling_plot(ok, variant)
        lines += ["", f"![SQP time per iteration against N, {variant}](figures/sqp_scaling_{variant}.png)", ""]
    return lines


def _scaling_plot(rows: list[dict], variant: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = np.array([r["knots"] for r in rows], float)
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for key, label in (("s_per_iter", "total"), ("qp_solve_share", "QP solve"), ("overhead_share", "Python")):
        y = np.array([r[key] * (1 if key == "s_per_iter" else r["s_per_iter"]) for r in rows], float)
        k = np.polyfit(np.log(n), np.log(np.maximum(y, 1e-12)), 1)[0]
        ax.loglog(n, y, "o-", label=f"{label} (slope {k:.2f})")
    ax.set_xlabel("knots N")
    ax.set_ylabel("s per SQP iteration")
    ax.set_title(f"SQP, {variant}", fontsize=9)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    Path("results/figures").mkdir(parents=True, exist_ok=True)
    fig.savefig(f"results/figures/sqp_scaling_{variant}.png", dpi=110, bbox_inches="tight")
    plt.close(fig)


def ipopt_section(repeats: int = REPEATS) -> list[str]:
    """Median wall time of the seed task with Ipopt, per transcription and friction."""
    cases = [
        ("euler", "seed", None, repeats),
        ("euler", "complementarity", None, repeats),
        ("euler", "seed", 40, max(1, repeats // 2)),
        ("collocation", "complementarity", None, 1),  # validity only: with_fidelity=False skips refinement
    ]
    rows = []
    for tr, fr, n, r in cases:
        rows.append(bench_case(tr, fr, n, r))
        print(rows[-1], flush=True)
    return [
        "",
        "## Ipopt on the seed scenario (scholtes schedule)\n",
        "Wall time covers build, all stages, polish and validation without the replay.\n",
        *_table(rows),
    ]


FATROP_KNOTS = (10, 40, 160)
FATROP_LIMIT = 900.0  # CPU s per run


def fatrop_section(knots=FATROP_KNOTS) -> list[str]:
    """FATROP against Ipopt on the seed task (Euler, seed friction, penalty schedule: FATROP's
    default), N = 10, 40, 160, one run each, in turn so that both see the same machine."""
    from study.planning.api import solve

    rows = []
    for n in knots:
        for solver in ("ipopt", "fatrop"):
            rec = solve("seed", solver=solver, schedule="penalty", knots=n, time_limit=FATROP_LIMIT)
            m = rec.metrics
            rows.append(
                {
                    "knots": n,
                    "solver": solver,
                    "valid": rec.success,
                    "status": rec.status,
                    "iterations": rec.iterations,
                    "wall_s": rec.wall_time,
                    "solve_s": rec.solve_time,
                    "ms_per_iter": 1e3 * rec.solve_time / max(rec.iterations, 1),
                    "objective": rec.objective,
                    "drift_mm": 1e3 * m.get("drift_pos", float("nan")),
                }
            )
            print(rows[-1], flush=True)
    lines = [
        "\n## FATROP against Ipopt on the seed task\n",
        "Euler, seed friction, the penalty schedule (FATROP's default), one run per solver and N, in turn. "
        "`solve_s` is the time inside the backends (all stages and the polish); `ms_per_iter` divides it by "
        "the iterations of all stages (FATROP's include its restoration iterations). Both solve the same "
        "NLP: FATROP reads it in the stage layout, Ipopt in the block layout.\n",
        *_table(rows),
        "",
    ]
    for n in knots:
        ip, fa = (next(r for r in rows if r["knots"] == n and r["solver"] == s) for s in ("ipopt", "fatrop"))
        lines.append(
            f"- N = {n}: time per iteration FATROP / Ipopt = {fa['ms_per_iter'] / ip['ms_per_iter']:.2f}; "
            f"wall time FATROP / Ipopt = {fa['wall_s'] / ip['wall_s']:.2f}."
        )
    return lines


EXECUTION_PLAN = ("rotate", "collocation", "complementarity")
MPC_HORIZONS = (5, 10, 20, 40)  # knots of the control period


def _plan_rows(scenario: str, transcription: str, friction: str):
    """A plan solved by Ipopt and its ``trajectory.csv`` columns (:func:`study.campaign.outputs.trajectory_frame`)."""
    from study.campaign.outputs import trajectory_frame
    from study.planning.api import solve

    rec = solve(scenario, solver="ipopt", transcription=transcription, friction=friction, time_limit=600)
    frame = trajectory_frame(rec).drop(columns="point")
    return rec, {c: frame[c].to_numpy(float) for c in frame.columns}


def execution_section(horizons=MPC_HORIZONS) -> list[str]:
    """What a control step costs: the controllers on one plan in Drake's nominal world, with
    MPC's QP solve time and its whole step (building the QP, solving, the move) per horizon."""
    import time

    from study.execution.control import Tracking
    from study.execution.simulator import Execution, make_controller, simulate

    period = Tracking().period  # s, the control period of both feedback controllers

    rec, rows = _plan_rows(*EXECUTION_PLAN)
    if not rec.success:
        return ["\n## Execution: the cost of a control step\n", "The plan did not validate; nothing measured."]
    sc = rec.mpcc.meta["scenario"]
    cases = [("open-loop", None), ("tvlqr", None), *(("mpc", h) for h in horizons)]
    out = []
    for controller, horizon in cases:
        ex = Execution(controller=controller, horizon=horizon or 10)
        t0 = time.perf_counter()
        ctrl = make_controller(sc, rows, ex)
        build = time.perf_counter() - t0
        steps: list[float] = []
        if ctrl is not None:
            inner = ctrl.correction

            def timed(t, x, inner=inner, steps=steps):
                t1 = time.perf_counter()
                du = inner(t, x)
                steps.append(time.perf_counter() - t1)
                return du

            ctrl.correction = timed
        o = simulate(sc, rows, ex, controller=ctrl)
        solves = np.asarray(o.solve_times, float)
        out.append(
            {
                "controller": controller + (f" H={horizon}" if horizon else ""),
                "build_s": build,
                "trial_wall_s": o.wall_time,
                "step_median_ms": 1e3 * float(np.median(steps)) if steps else float("nan"),
                "step_p95_ms": 1e3 * float(np.percentile(steps, 95)) if steps else float("nan"),
                "qp_median_ms": 1e3 * float(np.median(solves)) if solves.size else float("nan"),
                "qp_p95_ms": 1e3 * float(np.percentile(solves, 95)) if solves.size else float("nan"),
                "fallbacks": o.fallbacks,
                "error_mm": 1e3 * o.error_pos,
            }
        )
        print(out[-1], flush=True)
    ol = out[0]["trial_wall_s"]
    mpc10 = next(r for r in out if r["controller"] == "mpc H=10")
    return [
        "\n## Execution: the cost of a control step\n",
        f"The {'/'.join(EXECUTION_PLAN)} plan by Ipopt in Drake's nominal world (`study.execution.simulator.simulate`), one run "
        "per controller in turn. `build_s`: the controller's linearisation and gains; `step`: one control step "
        f"({1e3 * period:g} ms of simulated time), for MPC condensing its QP, solving it and taking the move; `qp`: DAQP's solve "
        "alone. Success rates against perturbations are in the study's report (`results/default/REPORT.md`).\n",
        *_table(out),
        "",
        f"- MPC, 10 knots: the QP solve is {mpc10['qp_median_ms'] / mpc10['step_median_ms']:.2f} of a step (median), "
        f"the rest is building the QP in Python; a step takes {mpc10['step_median_ms'] / (1e3 * period):.2f} of the "
        f"control period; a trial takes {mpc10['trial_wall_s'] / ol:.1f}x open loop's wall time, TVLQR "
        f"{out[1]['trial_wall_s'] / ol:.1f}x.",
    ]


FASTPATH = {"before": "HEAD^", "backends": ("ipopt", "fatrop", "sqp", "snopt")}  # set by --before, --backends


def fastpath_section() -> list[str]:
    from study.bench.fastpath import section

    return section(FASTPATH["before"], tuple(FASTPATH["backends"]))


def curvature_section() -> list[str]:
    from study.bench.curvature import section

    return section()


def trials_section() -> list[str]:
    from study.bench.trials import section

    return section()


SECTIONS = {
    "fastpath": fastpath_section,
    "trials": trials_section,
    "curvature": curvature_section,
    "ipopt": ipopt_section,
    "fatrop": fatrop_section,
    "execution": execution_section,
    "fidelity": fidelity_section,
    "slsqp": slsqp_section,
    "sqp": sqp_section,
}
BENCH_FILE = Path("results/bench.md")


def _machine() -> str:
    return (
        f"{dt.datetime.now(dt.UTC):%Y-%m-%d %H:%M UTC}; {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores; Python {platform.python_version()}"
    )


def _sections(text: str) -> tuple[list[str], dict[str, list[str]]]:
    """``results/bench.md`` split into its header and its ``## `` sections (by title)."""
    head: list[str] = []
    body: dict[str, list[str]] = {}
    current = head
    for line in text.splitlines():
        if line.startswith("## "):
            current = body.setdefault(line, [])
        current.append(line)
    return head, body


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m study.bench", description=__doc__.splitlines()[0])
    parser.add_argument("repeats", nargs="?", type=int, default=REPEATS, help="repetitions of the Ipopt cases")
    parser.add_argument(
        "--only",
        choices=sorted(SECTIONS),
        help="run one section and replace it in results/bench.md (dated in its first line)",
    )
    parser.add_argument("--before", default="HEAD^", help="fastpath: the revision to compare with (default HEAD^)")
    parser.add_argument(
        "--backends", default="ipopt,fatrop,sqp,snopt", help="fastpath: comma-separated backends of the Euler cases"
    )
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    FASTPATH.update(before=args.before, backends=tuple(args.backends.split(",")))
    from study.campaign.parallel import worker_init

    worker_init()  # one native thread, as in a study's workers
    note = (
        "Timings are measured on a shared machine: read ratios within one section, not absolute values "
        "across sections or runs.\n"
    )
    if args.only:
        section = SECTIONS[args.only](args.repeats) if args.only == "ipopt" else SECTIONS[args.only]()
        fresh = "\n".join(section).splitlines()
        title = next(line for line in fresh if line.startswith("## "))
        fresh.insert(
            fresh.index(title) + 1,
            f"\nMeasured alone: {_machine()} (`python -m study.bench --only {args.only}"
            + (f" --before {args.before} --backends {args.backends}" if args.only == "fastpath" else "")
            + "`).",
        )
        head, body = _sections(BENCH_FILE.read_text() if BENCH_FILE.exists() else "# Benchmarks\n")
        body[title] = fresh[fresh.index(title) :]
        lines = head + [line for sec in body.values() for line in sec]
    else:
        lines = ["# Benchmarks\n", f"{_machine()}. {note}"]
        lines += fastpath_section()
        lines += curvature_section()
        lines += ipopt_section(args.repeats)
        lines += fidelity_section()
        lines += slsqp_section()
        lines += sqp_section()
        lines += fatrop_section()
        lines += execution_section()
        lines += trials_section()
    BENCH_FILE.parent.mkdir(exist_ok=True)
    atomic_write(BENCH_FILE, ("\n".join(lines).rstrip("\n") + "\n").encode())
    print("\n".join(lines))
    return 0
