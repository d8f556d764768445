"""`make bench`: wall time of the seed scenario with Ipopt (median of repeated runs).

Timings are measured, never asserted. Build (MPCC + relaxed NLP + solver set-up) and
solve are reported separately; every repetition rebuilds from scratch. Writes
``results/bench.md`` and prints the same table.
"""

from __future__ import annotations

import datetime as dt
import os
import platform
import statistics
import sys
from pathlib import Path

REPEATS = 5


def bench_case(transcription: str, friction: str, knots: int | None, repeats: int) -> dict:
    from study.api import solve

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


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    repeats = int(argv[0]) if argv else REPEATS
    cases = [
        ("euler", "seed", None, repeats),
        ("euler", "complementarity", None, repeats),
        ("euler", "seed", 40, max(1, repeats // 2)),
        ("collocation", "complementarity", None, 1),
    ]
    rows = []
    for tr, fr, n, r in cases:
        rows.append(bench_case(tr, fr, n, r))
        print(rows[-1], flush=True)
    cols = list(rows[0])
    lines = [
        "# Benchmark: seed scenario, Ipopt, scholtes schedule\n",
        f"{dt.datetime.now(dt.UTC):%Y-%m-%d %H:%M UTC}; {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores; Python {platform.python_version()}. Wall time covers build, all stages, "
        "polish and validation without the replay.\n",
        "| " + " | ".join(cols) + " |",
        "|" + "---|" * len(cols),
    ]
    for r in rows:
        lines.append("| " + " | ".join(f"{v:.3g}" if isinstance(v, float) else str(v) for v in r.values()) + " |")
    Path("results").mkdir(exist_ok=True)
    Path("results/bench.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
