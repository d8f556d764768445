"""The study layer: schedules, runner, validation, tables, plots and the ``pushstudy`` CLI.

``from study import solve; rec = solve("seed", solver="ipopt", schedule="scholtes")``
"""

from study.api import RunRecord, solve

__all__ = ["solve", "RunRecord"]
