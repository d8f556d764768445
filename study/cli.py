"""The ``pushstudy`` command line.

    pushstudy solve SCENARIO [--solver ipopt] [--schedule scholtes] [--transcription euler|collocation]
                             [--knots N] [--friction seed|complementarity] [--time-limit S] [--no-refine]
                             [--out DIR] [--no-figure]
    pushstudy scenarios                 list shipped scenarios
    pushstudy study CONFIG.toml [--out DIR] [--workers N] [--dask ADDRESS|local] [--shard K/M]
                                [--rerun-failed] [--rerun-timeouts] [--quiet] [--no-report]
    pushstudy report RESULTS_DIR        tables, figures and REPORT.md from a study's records
    pushstudy execute PLAN_DIR [--controller open-loop|tvlqr|mpc] [--horizon K] [--perturb KEY=VALUE ...]
                               [--trials K] [--seed S] [--out DIR] [--tol-pos M] [--tol-theta RAD]
                                        run a solve's plan in Drake's simulator

Exit status: 0 the solve validated as success (execute: every trial succeeded), 1 it ran but
did not, 2 bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from problems.pushing.transcription import FRICTIONS, TRANSCRIPTIONS

SOLVE_TIME_LIMIT = 600.0  # s, default limit of one `pushstudy solve`


class UsageError(Exception):
    """Bad input from the command line: printed and turned into exit status 2."""


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="pushstudy", description="Contact-implicit trajectory optimisation of planar pushing."
    )
    sub = ap.add_subparsers(dest="command", required=True)
    s = sub.add_parser("solve", help="solve one scenario and validate the result")
    s.add_argument("scenario", help="a shipped scenario name or a path to a TOML file")
    s.add_argument("--solver", default="ipopt")
    s.add_argument(
        "--schedule",
        default=None,
        help='a scheme name, or a JSON object such as \'{"scheme": "scholtes", "sigma0": 0.1}\' '
        "(default: the backend's, scholtes; fatrop: penalty)",
    )
    s.add_argument("--transcription", default="euler", choices=TRANSCRIPTIONS)
    s.add_argument("--friction", default="seed", choices=FRICTIONS)
    s.add_argument("--knots", type=int, default=None, help="override task.knots (N >= 2)")
    s.add_argument(
        "--time-limit",
        type=float,
        default=SOLVE_TIME_LIMIT,
        help=f"CPU seconds for the whole solve (default {SOLVE_TIME_LIMIT:g})",
    )
    s.add_argument("--no-refine", action="store_true", help="collocation: keep the given mesh (no mesh refinement)")
    s.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output folder (default out/<scenario>_<transcription>_<friction>_N<knots>)",
    )
    s.add_argument("--no-figure", action="store_true", help="skip trajectory.png")
    sub.add_parser("scenarios", help="list the shipped scenarios")
    st = sub.add_parser("study", help="run a study grid (resumable), then write its tables, figures and report")
    st.add_argument("config", help="a study TOML file, or a shipped config name (default, smoke, scaling)")
    st.add_argument("--out", type=Path, default=None, help="results folder (default results/<study name>)")
    st.add_argument("--workers", type=int, default=None, help="concurrent runs (default: one per core)")
    st.add_argument("--dask", default=None, metavar="ADDRESS|local", help="run on a Dask cluster")
    st.add_argument("--rerun-failed", action="store_true", help="redo runs that ended without a valid point")
    st.add_argument("--rerun-timeouts", action="store_true", help="redo runs that timed out")
    st.add_argument("--quiet", action="store_true", help="no progress bar")
    st.add_argument(
        "--shard", default=None, metavar="K/M", help="run only slice K of M (cells in run-key order, K = 0..M-1)"
    )
    st.add_argument("--no-report", action="store_true", help="only run; do not write tables and report")
    rp = sub.add_parser("report", help="write tables, figures and REPORT.md for a results folder")
    rp.add_argument("results", type=Path)
    ex = sub.add_parser("execute", help="run a plan (a `pushstudy solve` folder) in Drake's simulator")
    ex.add_argument("plan", type=Path, help="folder written by `pushstudy solve` (result.json, trajectory.csv)")
    ex.add_argument(
        "--controller",
        default="open-loop",
        help="open-loop (replay the planned pusher motion), tvlqr (time-varying LQR about the plan) or mpc "
        "(a QP on the plan's linearisation re-solved every control period, 2 ms)",
    )
    ex.add_argument("--horizon", type=int, default=10, help="mpc: the QP's horizon in knots of 2 ms (default 10)")
    ex.add_argument(
        "--perturb",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="drawn uniformly per trial: start=DX,DY,DTHETA (m, m, rad), friction=LO,HI, mass=LO,HI (scales), "
        "com=M (centre-of-mass offset, m); repeatable",
    )
    ex.add_argument("--trials", type=int, default=1, help="executions, each in a perturbed world (default 1)")
    ex.add_argument("--seed", type=int, default=0, help="seed of the perturbations (default 0)")
    ex.add_argument("--out", type=Path, default=None, help="folder for execution.json/.csv/.png (default PLAN_DIR)")
    ex.add_argument("--tol-pos", type=float, default=5e-3, help="m, final position tolerance (default 5 mm)")
    ex.add_argument("--tol-theta", type=float, default=None, help="rad, final angle tolerance (default 3 deg)")
    return ap


def _cmd_execute(args: argparse.Namespace) -> int:
    import numpy as np

    from study.execution.simulator import trials
    from study.io import atomic_write, jsonable

    plan = args.plan
    doc, scenario, frame, rows = _read_plan(args)
    execution, perturbation = _execution_settings(args)
    out = plan if args.out is None else args.out
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out: {out} is a file; give a folder")
    from solvers import MISSING

    if "snopt" in MISSING:  # Drake carries both SNOPT and the simulator
        raise UsageError(f"execute needs Drake, which is not installed ({MISSING['snopt']}); pip install drake")
    outcomes = trials(scenario, rows, perturbation, args.trials, args.seed, execution, progress=True)
    ok = sum(o.success for o in outcomes)
    doc = _execution_doc(plan, args, execution, perturbation, outcomes)
    table = _execution_table(outcomes)
    from study.report.figures import execution as execution_figure

    figure = execution_figure(frame, outcomes, execution.controller)
    atomic_write(out / "execution.json", json.dumps(jsonable(doc), indent=1).encode())
    atomic_write(out / "execution.csv", table.to_csv(index=False).encode())
    atomic_write(out / "execution.png", figure)
    worst = max(outcomes, key=lambda o: o.error_pos)
    print(
        f"{plan}: {ok}/{len(outcomes)} executions ({execution.controller}) within {1e3 * execution.tol_pos:g} mm / "
        f"{np.degrees(execution.tol_theta):g} deg of the plan; largest final error {1e3 * worst.error_pos:.2f} mm, "
        f"{np.degrees(worst.error_theta):.2f} deg; deepest pusher penetration {1e3 * max(o.max_penetration for o in outcomes):.3f} mm"
    )
    print(f"wrote {out}/execution.json, execution.csv, execution.png")
    return 0 if ok == len(outcomes) else 1


def _read_plan(args: argparse.Namespace):
    """(result.json, scenario, trajectory.csv frame, its columns as arrays) of ``args.plan``,
    checked for what ``--controller`` needs; a ``UsageError`` naming what is wrong otherwise."""
    import numpy as np
    import pandas as pd

    from problems import Scenario, ScenarioError
    from study.execution.contact import pose_columns

    plan = args.plan
    try:
        doc = json.loads((plan / "result.json").read_text(encoding="utf-8"))
        scenario = Scenario.from_dict(doc["scenario"])
        if scenario.sliders and args.controller != "open-loop":
            raise UsageError(
                f"--controller {args.controller}: the plan in {plan} moves {len(scenario.sliders)} sliders; "
                "feedback linearises one slider's model, so such a plan runs with --controller open-loop"
            )
        frame = pd.read_csv(plan / "trajectory.csv")
        columns = ["t", *(c for cols in pose_columns(scenario) for c in cols), "x_p", "y_p", "vx_p", "vy_p"]
        rows = {c: frame[c].to_numpy(float) for c in columns}
        # the plan's other columns (the slider's velocities, u, the forces; may be empty) for feedback
        extra = {c: pd.to_numeric(frame[c], errors="coerce").to_numpy(float) for c in frame.columns if c != "point"}
    except FileNotFoundError as exc:
        name = Path(exc.filename or "result.json").name
        raise UsageError(f"PLAN_DIR: {plan} has no {name} (give a folder written by `pushstudy solve`)") from None
    except ScenarioError as exc:
        raise UsageError(f"PLAN_DIR: {plan}/result.json: {exc}") from None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise UsageError(f"PLAN_DIR: {plan} is not a readable plan ({type(exc).__name__}: {exc})") from None
    if not all(np.all(np.isfinite(v)) for v in rows.values()):
        raise UsageError(f"PLAN_DIR: {plan}/trajectory.csv has empty or non-finite pusher or slider entries")
    rows = extra | rows
    feedback = ("vx_s", "vy_s", "omega_s", "ux", "uy", "fn_0", "ft_0")
    missing = [c for c in feedback if c not in rows]
    if args.controller in ("tvlqr", "mpc") and missing:
        raise UsageError(
            f"PLAN_DIR: {plan}/trajectory.csv has no {', '.join(missing)} column(s), which --controller "
            f"{args.controller} linearises about; give a folder written by `pushstudy solve`"
        )
    if doc.get("success") is not True:
        raise UsageError(
            f"PLAN_DIR: the plan in {plan} did not validate (result.json success is not true); execute a valid plan"
        )
    return doc, scenario, frame, rows


def _execution_settings(args: argparse.Namespace):
    """The :class:`Execution` and :class:`Perturbation` the flags give (a ``UsageError`` naming a bad one)."""
    from study.execution.simulator import Execution, Perturbation

    try:
        execution = Execution(
            controller=args.controller,
            horizon=args.horizon,
            tol_pos=args.tol_pos,
            tol_theta=Execution().tol_theta if args.tol_theta is None else args.tol_theta,
        )
        perturbation = Perturbation.from_pairs(args.perturb)
    except ValueError as exc:
        text = str(exc).replace("execution.", "--").replace("tol_", "tol-")
        raise UsageError(text.replace("perturbation.", "--perturb ").replace("perturbation:", "--perturb:")) from None
    if args.trials < 1:
        raise UsageError(f"--trials: a count >= 1, got {args.trials}")
    return execution, perturbation


def _execution_doc(plan: Path, args: argparse.Namespace, execution, perturbation, outcomes) -> dict:
    """``execution.json``: the settings, the success rate, the feedback's solve times and every trial
    with the world it ran in (drawn, and read back from the plant)."""
    from dataclasses import asdict

    import numpy as np

    ok = sum(o.success for o in outcomes)
    per_trial = [
        {k: v for k, v in vars(o).items() if k not in ("trajectory", "settings")}
        | {"world": o.settings["world"], "world_built": o.settings["world_built"]}
        for o in outcomes
    ]
    steps = np.concatenate([o.solve_times for o in outcomes])
    solve_stats = (
        {
            "median_s": float(np.median(steps)),
            "p95_s": float(np.percentile(steps, 95)),
            "steps": int(steps.size),
            "fallbacks": int(sum(o.fallbacks for o in outcomes)),
        }
        if steps.size
        else None
    )
    doc = {
        "plan": str(plan),
        "controller": execution.controller,
        "solve_time": solve_stats,
        "trials": args.trials,
        "success_rate": ok / len(outcomes),
        "seed": args.seed,
        "perturbation": asdict(perturbation),
        "tolerance": {"pos_m": execution.tol_pos, "theta_rad": execution.tol_theta},
        "settings": {k: v for k, v in outcomes[0].settings.items() if k not in ("world", "world_built")},
        "outcomes": per_trial,
    }
    return doc


def _execution_table(outcomes):
    """``execution.csv``: a row per trial."""
    import numpy as np
    import pandas as pd

    table = pd.DataFrame(
        [
            {
                "trial": i,
                "controller": o.controller,
                "success": o.success,
                "error_pos_m": o.error_pos,
                "error_theta_rad": o.error_theta,
                "max_penetration_m": o.max_penetration,
                "max_tracking_error_m": o.max_tracking_error,
                "effort": o.effort,
                "solve_time_median_s": float(np.median(o.solve_times)) if o.solve_times else np.nan,
                "solve_time_p95_s": float(np.percentile(o.solve_times, 95)) if o.solve_times else np.nan,
                "fallbacks": o.fallbacks,
                "x": o.final_pose[0],
                "y": o.final_pose[1],
                "theta": o.final_pose[2],
                "wall_time_s": o.wall_time,
                "error": o.error,
            }
            for i, o in enumerate(outcomes)
        ]
    )
    return table


def _schedule_arg(text: str):
    text = text.strip()
    if text.startswith("{"):
        try:
            return json.loads(text)
        except json.JSONDecodeError as exc:
            raise UsageError(f"--schedule: not valid JSON: {exc}") from None
    return text


def _cmd_solve(args: argparse.Namespace) -> int:
    from problems import ScenarioError, load_scenario
    from problems.scenario import MAX_KNOTS
    from solvers import get
    from study.campaign.outputs import check_output_folder, write_outputs
    from study.planning.api import solve
    from study.planning.schedules import schedule_from

    try:
        scenario = load_scenario(args.scenario)
        if args.knots is not None:
            if not 2 <= args.knots <= MAX_KNOTS:
                raise UsageError(f"--knots: must be between 2 and {MAX_KNOTS}, got {args.knots}")
            scenario = scenario.with_(knots=args.knots)
        backend = get(args.solver)
        default = backend.default_schedule(args.transcription)
        schedule = schedule_from(default if args.schedule is None else _schedule_arg(args.schedule))
        if not (args.time_limit > 0 and args.time_limit < float("inf")):
            raise UsageError(f"--time-limit: must be a positive number of seconds, got {args.time_limit}")
        out = args.out or Path("out") / f"{scenario.name}_{args.transcription}_{args.friction}_N{scenario.knots}"
        check_output_folder(out)
    except KeyError as exc:  # str() of a KeyError quotes its message
        raise UsageError(str(exc.args[0]) if exc.args else "unknown key") from None
    except (ScenarioError, ValueError) as exc:
        raise UsageError(str(exc)) from None
    from study.campaign.parallel import worker_init

    worker_init()  # one native thread, as in a study's workers (docs/decisions/study.md)
    rec = solve(
        scenario,
        solver=args.solver,
        schedule=schedule,
        transcription=args.transcription,
        friction=args.friction,
        time_limit=args.time_limit,
        refinement=False if args.no_refine else None,
    )
    write_outputs(rec, out, figure=not args.no_figure)
    print(rec.summary())
    if rec.success and rec.faithful is False:
        print(_unfaithful_note(rec, args.transcription))
    print(f"wrote {out}/")
    return 0 if rec.success else 1


def _unfaithful_note(rec, transcription: str) -> str:
    """What a valid but not faithful plan means, and the flag that gives a faithful one."""
    import math

    from study.verdict.validate import FIDELITY_POS, FIDELITY_THETA

    m = rec.metrics
    fix = "" if transcription == "collocation" else "; `--transcription collocation` refines its mesh until it is"
    return (
        f"note: valid, not faithful: the slider replayed under the plan's forces ends "
        f"{1e3 * m['drift_pos']:.2f} mm / {math.degrees(m['drift_theta']):.2f} deg from the plan "
        f"(faithful: within {1e3 * FIDELITY_POS:g} mm / {math.degrees(FIDELITY_THETA):g} deg){fix}"
    )


def _cmd_study(args: argparse.Namespace) -> int:
    from study.campaign.config import StudyConfigError, load_config

    try:
        cfg = load_config(args.config)
    except StudyConfigError as exc:
        raise UsageError(str(exc)) from None
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers: must be >= 1, got {args.workers}")
    shard = None
    if args.shard is not None:
        k, _, m = args.shard.partition("/")
        if not (k.isdigit() and m.isdigit() and int(k) < int(m)):
            raise UsageError(f"--shard: give K/M with integers 0 <= K < M, such as 0/20; got {args.shard!r}")
        shard = (int(k), int(m))
    from study.campaign.outputs import check_output_folder
    from study.campaign.runner import DaskUnreachable, run_study

    out = args.out or Path("results") / cfg.name
    try:
        check_output_folder(out, replace=False)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    try:
        counts = run_study(
            cfg,
            out,
            workers=args.workers,
            dask=args.dask,
            rerun_failed=args.rerun_failed,
            rerun_timeouts=args.rerun_timeouts,
            quiet=args.quiet,
            shard=shard,
        )
    except DaskUnreachable as exc:
        raise UsageError(str(exc)) from None
    print(
        f"{cfg.name}: {counts['cells']} cells, ran {counts['ran']}: {counts['succeeded']} valid, "
        f"{counts['failed']} failed, {counts['skipped']} skipped"
    )
    if not args.no_report:
        from study.report import write_report

        print(f"wrote {write_report(out)}")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "solve":
            return _cmd_solve(args)
        if args.command == "scenarios":
            from problems import load_scenario, shipped_names

            for name in shipped_names():
                print(f"{name:14s} {load_scenario(name).description}")
            return 0
        if args.command == "study":
            return _cmd_study(args)
        if args.command == "execute":
            return _cmd_execute(args)
        if args.command == "report":
            from study.report import write_report

            if not (args.results / "runs").is_dir():
                raise UsageError(f"RESULTS_DIR: {args.results} has no runs/ folder (run `pushstudy study` first)")
            try:
                print(f"wrote {write_report(args.results)}")
            except FileNotFoundError as exc:  # no readable record
                raise UsageError(str(exc)) from None
            return 0
    except UsageError as exc:
        print(f"pushstudy: error: {exc}", file=sys.stderr)
        return 2
    return 2


if __name__ == "__main__":
    raise SystemExit(main())
