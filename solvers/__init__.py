"""Backends behind one signature, in a registry filled as each adapter imports (qpsolvers-style).

``solvers.get(name)`` returns the :class:`BackendInfo`; ``available()`` lists installed ones;
``MISSING`` says why a known backend is not available.
"""

from __future__ import annotations

import importlib.util

from solvers.base import STATUSES, BackendInfo, SolverResult

REGISTRY: dict[str, BackendInfo] = {}
MISSING: dict[str, str] = {}

try:
    from solvers import ipopt as _ipopt

    REGISTRY["ipopt"] = BackendInfo(
        "ipopt",
        _ipopt.solve,
        "Ipopt interior point via CasADi nlpsol",
        True,
        _ipopt.check_options,
        tolerance="tol",
        euler_schedule=_ipopt.EULER_SCHEDULE,
    )
except ImportError as exc:  # pragma: no cover - casadi is a hard dependency
    MISSING["ipopt"] = str(exc)

try:
    from solvers import slsqp as _slsqp

    REGISTRY["slsqp"] = BackendInfo(
        "slsqp", _slsqp.solve, "scipy SLSQP (the fmincon analogue)", False, _slsqp.check_options
    )
except ImportError as exc:  # pragma: no cover - scipy is a hard dependency
    MISSING["slsqp"] = str(exc)

try:
    from solvers import sqp as _sqp

    REGISTRY["sqp"] = BackendInfo(
        "sqp", _sqp.solve, "hand-written sparse SQP, OSQP subproblems, l1 merit", True, _sqp.check_options
    )
except ImportError as exc:  # pragma: no cover - osqp is a hard dependency
    MISSING["sqp"] = str(exc)

try:
    from solvers import casadi_sqp as _casadi_sqp

    REGISTRY["casadi-sqp"] = BackendInfo(
        "casadi-sqp", _casadi_sqp.solve_osqp, "CasADi sqpmethod + OSQP", True, _casadi_sqp.check_options
    )
    REGISTRY["casadi-sqp-qrqp"] = BackendInfo(
        "casadi-sqp-qrqp",
        _casadi_sqp.solve_qrqp,
        "CasADi sqpmethod + qrqp (active set)",
        True,
        _casadi_sqp.check_options,
    )
except ImportError as exc:  # pragma: no cover
    MISSING["casadi-sqp"] = MISSING["casadi-sqp-qrqp"] = str(exc)

try:
    import casadi as _casadi

    if not _casadi.has_nlpsol("fatrop"):
        raise ImportError("this CasADi build has no fatrop plugin")
    from solvers import fatrop as _fatrop

    REGISTRY["fatrop"] = BackendInfo(
        "fatrop",
        _fatrop.solve,
        "FATROP structure-exploiting interior point via CasADi nlpsol (stage layout)",
        False,
        _fatrop.check_options,
        layout=_fatrop.LAYOUT,
        schedule=_fatrop.SCHEDULE,
    )
except ImportError as exc:  # pragma: no cover - CasADi's wheels ship the plugin
    MISSING["fatrop"] = str(exc)

# Drake (the optional extra pushstudy[snopt]) is large: it is found here but imported on first use
if importlib.util.find_spec("pydrake") is not None:
    from solvers import snopt as _snopt

    REGISTRY["snopt"] = BackendInfo(
        "snopt", _snopt.solve, "SNOPT through Drake (pydrake.solvers)", False, _snopt.check_options
    )
else:
    MISSING["snopt"] = "Drake (pydrake) is not installed; install the extra: pip install -e '.[snopt]'"


def available() -> list[str]:
    return sorted(REGISTRY)


def get(name: str) -> BackendInfo:
    if name in REGISTRY:
        return REGISTRY[name]
    if name in MISSING:
        raise KeyError(f"solver {name!r} is not installed: {MISSING[name]}")
    raise KeyError(f"unknown solver {name!r}; available: {', '.join(available())}")


__all__ = ["REGISTRY", "MISSING", "STATUSES", "BackendInfo", "SolverResult", "available", "get"]
