"""Trials in one plant against a plant per trial: the cost of a study's execution job.

``python -m study.bench --only trials``: the seed task's collocation plan by Ipopt, 20 trials
at the default study's size 1 (start within ±5 mm, ±5 mm, ±5°; friction × 0.8-1.2), per
controller: :func:`study.execution.simulator.trials` (``BATCH`` trials in one plant) against
the same worlds simulated one plant at a time (:func:`study.execution.simulator.simulate`),
both with the controller built once, in one process one after the other.
"""

from __future__ import annotations

import time

import numpy as np

PLAN = ("seed", "collocation", "seed")
TRIALS = 20
SIZE_1 = {"start": (0.005, 0.005, 0.0873), "friction": (0.8, 1.2)}


def section() -> list[str]:
    from study.bench import _plan_rows, _table
    from study.execution.simulator import BATCH, Execution, Perturbation, draw_worlds, make_controller, simulate, trials

    rec, rows = _plan_rows(*PLAN)
    title = "\n## Execution: trials in one plant\n"
    if not rec.success:
        return [title, "The plan did not validate; nothing measured."]
    sc = rec.mpcc.meta["scenario"]
    perturbation = Perturbation(**SIZE_1)
    out = []
    for controller in ("open-loop", "tvlqr", "mpc"):
        ex = Execution(controller=controller)
        t0 = time.perf_counter()
        together = trials(sc, rows, perturbation, TRIALS, 0, ex)
        t_together = time.perf_counter() - t0
        t0 = time.perf_counter()
        ctrl = make_controller(sc, rows, ex)
        alone = [simulate(sc, rows, ex, w, ctrl) for w in draw_worlds(perturbation, TRIALS, 0)]
        t_alone = time.perf_counter() - t0
        out.append(
            {
                "controller": controller,
                "one_plant_s": t_together,
                "plant_per_trial_s": t_alone,
                "speed-up": t_alone / t_together,
                "succeeded": f"{sum(o.success for o in together)} / {sum(o.success for o in alone)}",
                "same_verdict": sum(a.success == b.success for a, b in zip(together, alone, strict=True)),
                "max_pose_diff_mm": 1e3
                * max(
                    float(np.abs(np.subtract(a.final_pose[:2], b.final_pose[:2])).max())
                    for a, b in zip(together, alone, strict=True)
                ),
            }
        )
        print(out[-1], flush=True)
    return [
        title,
        f"The {'/'.join(PLAN)} plan by Ipopt, {TRIALS} trials at size 1, {BATCH} to a plant "
        "(`study.execution.simulator.trials`) against a plant per trial, the controller built once in both. "
        "`succeeded`: one plant / a plant per trial; `same_verdict`: trials with the same success in both; "
        "`max_pose_diff_mm`: the largest difference of a final slider position.\n",
        *_table(out),
    ]
