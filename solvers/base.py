"""The uniform backend contract: one signature, one result type, normalised statuses.

Every adapter module exposes ``solve(nlp, x0, p, *, lam_x0=None, lam_g0=None, options=None)``
and returns a :class:`SolverResult`. A solver's own success flag is kept only as
``raw_status``: whether a point is a solution is decided by the validator (``study.verdict.validate``).
"""

from __future__ import annotations

import os
import re
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from problems.mpcc import NLP

STATUSES = ("converged", "max_iter", "timeout", "infeasible", "diverged", "error", "skipped")
# what an adapter can say about an ``error``: its QP subproblem failed (with the QP's status in
# ``raw_status``), or its linear algebra did (a singular KKT system, SNOPT's LU workspace)
CAUSES = ("qp_failure", "linear_algebra")


@dataclass
class SolverResult:
    """What a backend returns for one NLP solve."""

    status: str  # one of STATUSES
    raw_status: str  # the backend's own status text or code
    x: np.ndarray
    objective: float
    iterations: int
    solve_time: float  # s, wall time inside the backend's solve
    build_time: float = 0.0  # s, wall time to set the backend up for this NLP (0 when cached)
    lam_g: np.ndarray | None = None
    lam_x: np.ndarray | None = None
    trace: list[dict[str, float]] = field(default_factory=list)  # per iteration: obj, inf_pr, inf_du
    evaluations: dict[str, int] = field(default_factory=dict)
    message: str = ""  # the backend's full final message (never cut)
    timings: dict[str, float] = field(default_factory=dict)  # s, where the backend reports a breakdown
    cause: str = ""  # for a failure the adapter can explain: one of CAUSES

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"status {self.status!r} is not one of {STATUSES}")
        if self.cause and self.cause not in CAUSES:
            raise ValueError(f"cause {self.cause!r} is not one of {CAUSES}")


def cpu_seconds() -> float:
    """CPU seconds used by this process and by its children that have ended (a backend that
    solves in a child process, :mod:`solvers.fatrop`): the clock of every time limit here."""
    t = os.times()
    return time.process_time() + t.children_user + t.children_system


def child_cpu_seconds(pid: int) -> float:
    """CPU seconds used so far by the running process ``pid`` (Linux ``/proc``; 0 elsewhere)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime + stime


class Backend(Protocol):
    def __call__(
        self,
        nlp: NLP,
        x0: np.ndarray,
        p: np.ndarray,
        *,
        lam_x0: np.ndarray | None = None,
        lam_g0: np.ndarray | None = None,
        options: Mapping[str, Any] | None = None,
    ) -> SolverResult: ...


def check_keys(options: Mapping[str, Any], allowed: set[str] | frozenset[str], backend: str) -> None:
    """Raise ``ValueError`` naming the first key of ``options`` that ``backend`` does not know."""
    for key in options:
        if key not in allowed:
            raise ValueError(f"options.{key}: not an option of {backend}; its options are {', '.join(sorted(allowed))}")


def _any_options(options: Mapping[str, Any]) -> None:
    """For backends that declare no option set."""


# options every adapter accepts: ``max_cpu_time`` (CPU seconds of the solving process, set by
# schedules; a study's limits count CPU time, so a verdict does not depend on the machine's load),
# ``max_iter`` (the backend's own iteration limit; SNOPT's major iterations) and ``warm_start_duals``
COMMON_OPTIONS = frozenset({"max_cpu_time", "max_iter", "warm_start_duals"})


@dataclass(frozen=True)
class BackendInfo:
    name: str
    solve: Callable[..., SolverResult]
    description: str
    warm_duals: bool  # accepts multipliers as a warm start
    check_options: Callable[[Mapping[str, Any]], None] = _any_options  # raises ValueError naming a bad key
    layout: str = "blocks"  # the transcription layout the backend reads (problems.pushing.transcription)
    schedule: str = "scholtes"  # the relaxation scheme used when none is given (study.planning.schedules)
    tolerance: str | None = None  # the option that sets its convergence tolerance (a schedule's stage_tol)
    euler_schedule: str | None = None  # the scheme for Euler transcriptions, where it differs from ``schedule``

    def default_schedule(self, transcription: str | None = None) -> str:
        """The scheme used when none is given, for a pushing task of this transcription (None: any
        other MPCC)."""
        return self.euler_schedule if transcription == "euler" and self.euler_schedule else self.schedule


def failed(message: str, x0: np.ndarray, status: str = "error", raw: str | None = None) -> SolverResult:
    """A result for a solve that raised or could not start; ``raw`` defaults to the message's
    last line that names an error (an exception's own words, not a bare "exception")."""
    lines = [ln.strip() for ln in message.strip().splitlines() if ln.strip()]
    named = [ln for ln in lines if re.search(r"error|unknown|invalid|failed|not ", ln, re.I)] or lines
    return SolverResult(
        status=status,
        raw_status=raw if raw is not None else (named[-1] if named else "exception without a message"),
        x=np.asarray(x0, float),
        objective=float("nan"),
        iterations=0,
        solve_time=0.0,
        message=message,
    )
