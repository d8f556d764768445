"""Study configuration: a TOML file of grids, expanded into canonical run specifications.

A study file (``study/configs/*.toml``)::

    name = "default"
    description = "..."
    repetitions = 1            # each cell run this many times (timing statistics)
    time_limit = 60.0          # CPU s per run (the worker is killed at 3 x + 60 s of wall time)

    [[grid]]                   # one or more grids; the study is their union
    label = "schedules"
    scenarios = ["seed"]       # shipped names or paths to scenario TOML files
    transcriptions = ["euler"] # euler | collocation
    frictions = ["seed"]       # seed | complementarity
    knots = [10]               # or omit: each scenario's own task.knots
    solvers = ["ipopt", {name = "slsqp", options = {max_iter = 300}, time_limit = 20}]
    schedules = ["scholtes", {scheme = "scholtes", sigma0 = 1.0, name = "scholtes-1"}]
    time_limit = 30.0          # overrides the study's
    random_goals = {count = 3, seed = 0, low = [0.05, -0.05, -0.3], high = [0.15, 0.15, 0.3]}

Every key is checked: an unknown key, a wrong type, an unknown scenario, transcription,
friction, solver or scheme is a :class:`StudyConfigError` naming the key (``grid[1].solvers[0]``).
A solver that is known but not installed is not an error: its cells become ``skipped`` rows.

Each cell of the grid is a :class:`RunSpec`; its key is a hash of its canonical
configuration (resolved scenario content, not its file name; sorted keys) and of the code
version, so the key does not depend on the order of the grid and a changed scenario file or
code revision is a new run.
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from problems.scenario import MAX_KNOTS
from study.io import jsonable

CONFIG_DIR = Path(__file__).resolve().parents[1] / "configs"
STUDY_KEYS = {"name", "description", "repetitions", "time_limit", "grid", "execution"}
GRID_KEYS = {
    "label",
    "scenarios",
    "transcriptions",
    "frictions",
    "knots",
    "solvers",
    "schedules",
    "time_limit",
    "random_goals",
}
SOLVER_KEYS = {"name", "options", "time_limit"}
RANDOM_KEYS = {"count", "seed", "low", "high"}
DEFAULT_TIME_LIMIT = 60.0
MAX_RANDOM_GOALS = 1000  # per scenario and grid


class StudyConfigError(ValueError):
    """A bad study configuration; the message names the key and the fix."""


@dataclass(frozen=True)
class RunSpec:
    """One cell of a study: everything that determines a run."""

    grid: str
    scenario: str  # display name (shipped name, file stem, or name_rK for a random goal)
    scenario_data: dict[str, Any]  # the fully resolved scenario (Scenario.to_dict())
    transcription: str
    friction: str
    knots: int
    solver: str
    solver_options: dict[str, Any]
    schedule: dict[str, Any]  # full Schedule.to_dict()
    repetition: int
    time_limit: float
    code_version: str = ""
    key: str = field(default="", compare=False)

    def canonical(self) -> dict[str, Any]:
        d = asdict(self)
        d.pop("key")
        d.pop("grid")  # the same cell reached from two grids is one run
        d.pop("scenario")  # identified by its content
        return d

    def with_key(self) -> RunSpec:
        text = json.dumps(jsonable(self.canonical()), sort_keys=True)
        key = hashlib.sha256(text.encode()).hexdigest()[:16]
        return RunSpec(**{**asdict(self), "key": key})


@dataclass
class StudyConfig:
    name: str
    description: str
    repetitions: int
    time_limit: float
    grids: list[dict[str, Any]]
    source: str = ""
    execution: Any = None  # study.campaign.execution_grid.ExecutionGrid, or None: no execution axis


def _err(where: str, msg: str) -> StudyConfigError:
    return StudyConfigError(f"{where}: {msg}")


def _option_err(where: str, exc: ValueError) -> StudyConfigError:
    """``options.KEY: ...`` from a backend's option check, placed under ``where``."""
    return StudyConfigError(f"{where}.{exc}")


def _list(value: Any, where: str, kind: type | tuple[type, ...]) -> list:
    if not isinstance(value, list) or not value:
        raise _err(where, "must be a non-empty list")
    for i, v in enumerate(value):
        if not isinstance(v, kind):
            raise _err(f"{where}[{i}]", f"must be {getattr(kind, '__name__', kind)}, got {type(v).__name__}")
    return value


def _positive(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
        raise _err(where, f"must be a positive number of seconds, got {value!r}")
    return float(value)


def load_config(path: str | Path) -> StudyConfig:
    """Parse and check a study file (a path, or the name of a shipped config such as ``smoke``)."""
    p = Path(path)
    if not p.exists() and (CONFIG_DIR / f"{path}.toml").exists():
        p = CONFIG_DIR / f"{path}.toml"
    if not p.exists():
        shipped = ", ".join(sorted(q.stem for q in CONFIG_DIR.glob("*.toml")))
        raise StudyConfigError(f"study config {str(path)!r} not found (shipped: {shipped})")
    if p.is_dir():
        raise StudyConfigError(f"study config {str(p)!r} is a directory; give a study TOML file")
    try:
        raw = tomllib.loads(p.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise StudyConfigError(f"study config {str(p)!r} is not a UTF-8 text (TOML) file") from None
    except OSError as exc:
        raise StudyConfigError(f"study config {str(p)!r} cannot be read: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise StudyConfigError(f"{p}: not valid TOML: {exc}") from None
    return parse_config(raw, source=str(p))


def parse_config(raw: dict[str, Any], source: str = "") -> StudyConfig:
    unknown = set(raw) - STUDY_KEYS
    if unknown:
        raise _err(sorted(unknown)[0], f"unknown key; a study has {sorted(STUDY_KEYS)}")
    name = raw.get("name")
    if not isinstance(name, str) or not name or any(c in name for c in "/\\ "):
        raise _err("name", "must be a non-empty string without spaces or slashes")
    reps = raw.get("repetitions", 1)
    if isinstance(reps, bool) or not isinstance(reps, int) or reps < 1:
        raise _err("repetitions", f"must be an integer >= 1, got {reps!r}")
    limit = _positive(raw.get("time_limit", DEFAULT_TIME_LIMIT), "time_limit")
    grids = raw.get("grid")
    if not isinstance(grids, list) or not grids or not all(isinstance(g, dict) for g in grids):
        raise _err("grid", "needs at least one [[grid]] table")
    for i, g in enumerate(grids):
        _check_grid(g, f"grid[{i}]")
    description = raw.get("description", "")
    if not isinstance(description, str):
        raise _err("description", f"must be a string, got {type(description).__name__}")
    execution = None
    if "execution" in raw:
        from study.campaign.execution_grid import EXECUTION_KEYS, ExecutionGrid

        table = raw["execution"]
        if not isinstance(table, dict):
            raise _err("execution", "must be a table ([execution])")
        bad = set(table) - EXECUTION_KEYS
        if bad:
            raise _err(f"execution.{sorted(bad)[0]}", f"unknown key; [execution] has {sorted(EXECUTION_KEYS)}")
        try:
            execution = ExecutionGrid(**table)
        except ValueError as exc:
            raise StudyConfigError(str(exc)) from None
        from problems import load_scenario

        loaded = {sc.name: sc for sc in (load_scenario(s) for g in grids for s in g["scenarios"])}
        feedback = [c for c in execution.controllers if c != "open-loop"]
        for i, sc in enumerate(execution.scenarios):
            if sc not in loaded:
                raise _err(f"execution.scenarios[{i}]", f"{sc!r} is not a scenario of any grid ({sorted(loaded)})")
            if loaded[sc].sliders and feedback:
                raise _err(
                    f"execution.scenarios[{i}]",
                    f"{sc!r} moves {len(loaded[sc].sliders)} sliders, which run open-loop only; remove it, or "
                    f"remove the controllers {feedback} from execution.controllers",
                )
    return StudyConfig(name, description, reps, limit, grids, source, execution)


def _check_grid(g: dict[str, Any], where: str) -> None:
    from problems.pushing.transcription import FRICTIONS, TRANSCRIPTIONS
    from solvers import MISSING, REGISTRY
    from study.planning.schedules import schedule_from

    unknown = set(g) - GRID_KEYS
    if unknown:
        raise _err(f"{where}.{sorted(unknown)[0]}", f"unknown key; a grid has {sorted(GRID_KEYS)}")
    for key in ("scenarios", "solvers", "schedules"):
        if key not in g:
            raise _err(f"{where}.{key}", "is required")
    _list(g["scenarios"], f"{where}.scenarios", str)
    for i, t in enumerate(_list(g.get("transcriptions", ["euler"]), f"{where}.transcriptions", str)):
        if t not in TRANSCRIPTIONS:
            raise _err(f"{where}.transcriptions[{i}]", f"{t!r} is not one of {TRANSCRIPTIONS}")
    for i, f in enumerate(_list(g.get("frictions", ["seed"]), f"{where}.frictions", str)):
        if f not in FRICTIONS:
            raise _err(f"{where}.frictions[{i}]", f"{f!r} is not one of {FRICTIONS}")
    if "knots" in g:
        for i, k in enumerate(_list(g["knots"], f"{where}.knots", int)):
            if isinstance(k, bool) or not 2 <= k <= MAX_KNOTS:
                raise _err(f"{where}.knots[{i}]", f"must be an integer between 2 and {MAX_KNOTS}, got {k!r}")
    for i, s in enumerate(_list(g["solvers"], f"{where}.solvers", (str, dict))):
        w = f"{where}.solvers[{i}]"
        if isinstance(s, dict):
            bad = set(s) - SOLVER_KEYS
            if bad:
                raise _err(f"{w}.{sorted(bad)[0]}", f"unknown key; a solver entry has {sorted(SOLVER_KEYS)}")
            if not isinstance(s.get("name"), str):
                raise _err(f"{w}.name", "is required (a backend name)")
            if "options" in s and not isinstance(s["options"], dict):
                raise _err(f"{w}.options", "must be a table")
            if s["name"] in REGISTRY:
                try:
                    REGISTRY[s["name"]].check_options(s.get("options", {}))
                except ValueError as exc:
                    raise _option_err(w, exc) from None
            if "time_limit" in s:
                _positive(s["time_limit"], f"{w}.time_limit")
            s = s["name"]
        if s not in REGISTRY and s not in MISSING:
            raise _err(w, f"unknown solver {s!r}; known: {sorted(set(REGISTRY) | set(MISSING))}")
    for i, s in enumerate(_list(g["schedules"], f"{where}.schedules", (str, dict))):
        try:
            schedule_from(s)
        except ValueError as exc:
            raise _err(f"{where}.schedules[{i}]", str(exc)) from None
    if "time_limit" in g:
        _positive(g["time_limit"], f"{where}.time_limit")
    if "random_goals" in g:
        r = g["random_goals"]
        w = f"{where}.random_goals"
        if not isinstance(r, dict):
            raise _err(w, "must be a table {count, seed, low, high}")
        bad = set(r) - RANDOM_KEYS
        if bad:
            raise _err(f"{w}.{sorted(bad)[0]}", f"unknown key; random_goals has {sorted(RANDOM_KEYS)}")
        count = r.get("count")
        if isinstance(count, bool) or not isinstance(count, int) or not 1 <= count <= MAX_RANDOM_GOALS:
            raise _err(f"{w}.count", f"must be an integer between 1 and {MAX_RANDOM_GOALS}, got {count!r}")
        seed = r.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise _err(f"{w}.seed", f"must be an integer >= 0, got {seed!r}")
        for k in ("low", "high"):
            v = r.get(k)
            if not (
                isinstance(v, list)
                and len(v) == 3
                and all(isinstance(a, int | float) and not isinstance(a, bool) and math.isfinite(a) for a in v)
            ):
                raise _err(f"{w}.{k}", f"must be a list of 3 finite numbers [x, y, theta], got {v!r}")
        if any(lo > hi for lo, hi in zip(r["low"], r["high"])):
            raise _err(f"{w}.low", "must not exceed high")
    _check_scenarios(g, where)


def _check_scenarios(g: dict[str, Any], where: str) -> None:
    """Every scenario loads, and every corner of a random-goal box is a goal it accepts."""
    import itertools

    from problems import ScenarioError, load_scenario

    for i, s in enumerate(g["scenarios"]):
        try:
            sc = load_scenario(s)
        except (ScenarioError, FileNotFoundError, ValueError, KeyError) as exc:
            raise _err(f"{where}.scenarios[{i}]", str(exc.args[0]) if isinstance(exc, KeyError) else str(exc)) from None
        if "random_goals" in g:
            r = g["random_goals"]
            for corner in itertools.product(*zip(r["low"], r["high"], strict=True)):
                try:
                    sc.with_(goal=tuple(float(v) for v in corner))
                except ScenarioError as exc:
                    raise _err(f"{where}.random_goals", f"the goal {list(corner)} for {sc.name}: {exc}") from None


def code_version(root: Path | None = None) -> str:
    """Revision of the last commit that changed the package's code (``+dirty`` when that code has local changes).

    Only ``problems/``, ``solvers/``, ``study/`` and ``pyproject.toml`` count, so a commit that touches
    tests, docs or results keeps every run key. Outside a git checkout: the package version.
    ``root`` is the checkout (default: the one this package is imported from).
    """
    import subprocess

    root = Path(__file__).resolve().parents[2] if root is None else root
    code = ["problems", "solvers", "study", "pyproject.toml"]
    try:
        rev = subprocess.run(
            ["git", "-C", str(root), "log", "-1", "--format=%h", "--abbrev=12", "--", *code],
            capture_output=True,
            text=True,
            timeout=10,
        )
        if rev.returncode == 0 and rev.stdout.strip():
            dirty = subprocess.run(
                ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no", "--", *code],
                capture_output=True,
                text=True,
                timeout=10,
            )
            return rev.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        pass
    from importlib.metadata import PackageNotFoundError, version

    try:
        return "pushstudy-" + version("pushstudy")
    except PackageNotFoundError:
        return "unknown"


def expand(cfg: StudyConfig, version: str | None = None) -> list[RunSpec]:
    """All cells of all grids (duplicates across grids merged), each with its key."""
    from problems import load_scenario
    from study.planning.schedules import schedule_from

    version = code_version() if version is None else version
    specs: dict[str, RunSpec] = {}
    for gi, g in enumerate(cfg.grids):
        label = g.get("label", f"grid{gi}")
        scenarios = []
        for s in g["scenarios"]:
            base = load_scenario(s)
            scenarios.append((base.name, base))
            if "random_goals" in g:
                r = g["random_goals"]
                rng = np.random.default_rng(int(r.get("seed", 0)))
                for k in range(int(r["count"])):
                    goal = rng.uniform(r["low"], r["high"])
                    name = f"{base.name}_r{k}"
                    scenarios.append((name, base.with_(name=name, goal=tuple(float(v) for v in goal))))
        for sname, sc in scenarios:
            for tr in g.get("transcriptions", ["euler"]):
                for fr in g.get("frictions", ["seed"]):
                    for n in g.get("knots", [sc.knots]):
                        for s in g["solvers"]:
                            sd = s if isinstance(s, dict) else {"name": s}
                            limit = float(sd.get("time_limit", g.get("time_limit", cfg.time_limit)))
                            for sch in g["schedules"]:
                                schedule = schedule_from(sch).to_dict()
                                for rep in range(cfg.repetitions):
                                    spec = RunSpec(
                                        grid=label,
                                        scenario=sname,
                                        scenario_data=sc.with_(knots=int(n)).to_dict(),
                                        transcription=tr,
                                        friction=fr,
                                        knots=int(n),
                                        solver=sd["name"],
                                        solver_options=dict(sd.get("options", {})),
                                        schedule=schedule,
                                        repetition=rep,
                                        time_limit=limit,
                                        code_version=version,
                                    ).with_key()
                                    specs.setdefault(spec.key, spec)
    return list(specs.values())
