"""The study layer: schedules, runner, validation, tables, plots and the ``pushstudy`` CLI.

``from study import solve; rec = solve("seed", solver="ipopt", schedule="scholtes")``

``solve`` and ``RunRecord`` are loaded on first use, so that importing a light module such
as ``study.io`` or ``study.verdict.failures`` does not load every solver.
"""

from __future__ import annotations

from typing import Any

__all__ = ["solve", "RunRecord"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from study.planning import api

        return getattr(api, name)
    raise AttributeError(f"module 'study' has no attribute {name!r}")
