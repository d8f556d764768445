"""The ``pushstudy`` command line.

    pushstudy solve SCENARIO [--solver ipopt] [--schedule scholtes] [--transcription euler|collocation]
                             [--knots N] [--friction seed|complementarity] [--out DIR] [--no-figure]
    pushstudy scenarios                 list shipped scenarios
    pushstudy summary [--out results]   solve every shipped scenario (what `make study` runs)

Exit status: 0 the solve validated as success, 1 it ran but did not validate, 2 bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from problems.pushing.transcription import FRICTIONS, TRANSCRIPTIONS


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
        default="scholtes",
        help='a scheme name, or a JSON object such as \'{"scheme": "scholtes", "sigma0": 0.1}\'',
    )
    s.add_argument("--transcription", default="euler", choices=TRANSCRIPTIONS)
    s.add_argument("--friction", default="seed", choices=FRICTIONS)
    s.add_argument("--knots", type=int, default=None, help="override task.knots (N >= 2)")
    s.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output folder (default out/<scenario>_<transcription>_<friction>_N<knots>)",
    )
    s.add_argument("--no-figure", action="store_true", help="skip trajectory.png")
    sub.add_parser("scenarios", help="list the shipped scenarios")
    m = sub.add_parser("summary", help="solve every shipped scenario with Ipopt; write a summary table and figures")
    m.add_argument("--out", type=Path, default=Path("results"))
    m.add_argument("--solver", default="ipopt")
    return ap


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
    from solvers import get
    from study.api import solve
    from study.outputs import write_outputs
    from study.schedules import schedule_from

    try:
        scenario = load_scenario(args.scenario)
        if args.knots is not None:
            if args.knots < 2:
                raise UsageError(f"--knots: must be >= 2, got {args.knots}")
            scenario = scenario.with_(knots=args.knots)
        get(args.solver)
        schedule = schedule_from(_schedule_arg(args.schedule))
    except (ScenarioError, KeyError, ValueError) as exc:
        raise UsageError(str(exc).strip("'\"")) from None
    rec = solve(
        scenario, solver=args.solver, schedule=schedule, transcription=args.transcription, friction=args.friction
    )
    out = args.out or Path("out") / f"{scenario.name}_{args.transcription}_{args.friction}_N{scenario.knots}"
    write_outputs(rec, out, figure=not args.no_figure)
    print(rec.summary())
    print(f"wrote {out}/")
    return 0 if rec.success else 1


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
        if args.command == "summary":
            from study.summary import run_summary

            return run_summary(args.out, solver=args.solver)
    except UsageError as exc:
        print(f"pushstudy: error: {exc}", file=sys.stderr)
        return 2
    return 2


if __name__ == "__main__":
    raise SystemExit(main())
