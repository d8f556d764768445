"""Why a run failed: one category per run record, from its verdict and its last solve.

The last stage a run tried (relaxation stage, recovery or polish, of its last start and
refinement round) is the one that ended it, so its outcome names the cause:

================  ==========================================================================
``""``            the run succeeded
``skipped``       the backend is not installed
``timeout``       the time limit ended the run, inside a stage or between two (or the runner's
                  hard limit killed it)
``max_iter``      the backend's iteration limit
``qp_failure``    an SQP's QP subproblem failed (its status in the message)
``linear_algebra`` the KKT system or LU factors could not be computed (singular, workspace)
``local_infeasibility`` the backend stopped at a point it judged locally infeasible
``diverged``      the iterates or the objective diverged
``invalid_point`` the backend said converged and the validator refuses the point
``error``         an exception or crash that no adapter explained
================  ==========================================================================
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

CATEGORIES = (
    "",
    "skipped",
    "timeout",
    "max_iter",
    "qp_failure",
    "linear_algebra",
    "local_infeasibility",
    "diverged",
    "invalid_point",
    "error",
)
_BY_STATUS = {
    "skipped": "skipped",
    "timeout": "timeout",
    "max_iter": "max_iter",
    "infeasible": "local_infeasibility",
    "diverged": "diverged",
    "converged": "invalid_point",
    "error": "error",
}


def category(record: Mapping[str, Any]) -> str:
    """The failure category of a run record (``""`` when it succeeded)."""
    if record.get("success"):
        return ""
    stages = record.get("stages") or []
    last = stages[-1] if stages and record.get("status") != "skipped" else record
    if last.get("status") == "error" and last.get("cause"):
        return str(last["cause"])
    limit = (record.get("config") or {}).get("time_limit")
    if last.get("status") == "converged" and limit and float(record.get("wall_time") or 0) >= float(limit):
        return "timeout"  # the budget ran out between stages: no later stage could start
    return _BY_STATUS.get(str(last.get("status")), "error")


def message(record: Mapping[str, Any]) -> str:
    """The full final message of the solve that ended the run (its status when it gave none)."""
    stages = record.get("stages") or []
    if stages:
        last = stages[-1]
        return str(last.get("message") or last.get("raw_status") or "")
    return str(record.get("traceback") or record.get("raw_status") or "")


__all__ = ["CATEGORIES", "category", "message"]
