"""Pushing scenarios: one TOML file each, validated field by field.

The key names below are a contract (tests and users rely on them)::

    name = "seed"
    [slider]   vertices (m, CCW, CoM at origin), mass (kg), inertia (kg m^2, optional),
               support_points (m, optional), support_loads (N, optional)
    [friction] table, pusher            (Coulomb coefficients, >= 0)
    [pusher]   start (m, world, its centre), u_max (m/s^2 per axis), radius (m, optional, default 0:
               the paper's point pusher; a disk of this radius otherwise)
    [task]     start, goal (x, y, theta), goal_tolerance, rest_at_goal, horizon (s), knots
    [cost]     Q (3 weights on the slider pose error), R (2 weights on u)

Several sliders: instead of ``[slider]`` and ``[task] start / goal``, two or more ``[[sliders]]``
tables, each with ``name`` (a plain identifier, unique), the ``[slider]`` keys, ``start`` and
``goal`` (x, y, theta) and optionally ``goal_tolerance`` (default ``[task] goal_tolerance``);
``[friction] slider`` is then the Coulomb coefficient between sliders. ``Q`` weighs every
slider's pose error. The flat fields of :class:`Scenario` then describe the first slider.

Every error is a :class:`ScenarioError` naming the offending field and the fix.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from problems import geometry as geo

SCENARIO_DIR = Path(__file__).with_name("scenarios")

_SCHEMA: dict[str, dict[str, bool] | None] = {
    # section -> {key: required}; None marks a top-level scalar key
    "name": None,
    "description": None,
    "slider": {"vertices": True, "mass": True, "inertia": False, "support_points": False, "support_loads": False},
    "sliders": {  # an array of tables: [[sliders]]
        "name": True,
        "vertices": True,
        "mass": True,
        "inertia": False,
        "support_points": False,
        "support_loads": False,
        "start": True,
        "goal": True,
        "goal_tolerance": False,
    },
    "friction": {"table": True, "pusher": True, "slider": False},
    "pusher": {"start": True, "u_max": True, "radius": False},
    "task": {
        "start": True,
        "goal": True,
        "goal_tolerance": True,
        "rest_at_goal": False,
        "horizon": True,
        "knots": True,
    },
    "cost": {"Q": True, "R": True},
}


MAX_KNOTS = 400  # intervals: an MPCC of this size already takes minutes per solve on one core
MAX_POINTS = 64  # vertices or support points: each adds rows at every knot
# physically sensible ranges (a value outside is a typo or a unit error, and only makes the solver wander)
MASS_RANGE = (1e-3, 1e3)  # kg
FRICTION_RANGE = (0.0, 3.0)  # Coulomb coefficients
U_MAX_RANGE = (1e-3, 1e3)  # m/s^2
RADIUS_RANGE = (0.0, 0.05)  # m, the pusher's radius (0: a point)
HORIZON_RANGE = (1e-2, 600.0)  # s
MAX_TURN = 2 * math.pi  # rad, |goal angle - start angle|
CENTROID_TOL = 1e-4  # relative to the polygon's size: hand-typed coordinates are a few um off (centroid, support points, centre of pressure)
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")  # a file-name-safe name (it names output folders)
SLIDER_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*")  # a slider's name: it names trajectory columns
SLIDER_FIELDS = ("vertices", "mass", "inertia", "support_points", "support_loads", "start", "goal", "goal_tolerance")
OVERLAP_TOL = 1e-9  # m, two sliders whose polygons overlap deeper than this at a start or goal are refused


class ScenarioError(ValueError):
    """A scenario field is missing or invalid; the message names the field and the fix."""


@dataclass(frozen=True)
class Slider:
    """One slider of a scenario: its polygon, mass data and task (SI units; defaults filled in)."""

    name: str
    vertices: tuple[tuple[float, float], ...]  # m, CCW about the centre of mass
    mass: float  # kg
    inertia: float  # kg m^2
    support_points: tuple[tuple[float, float], ...]  # m, body frame
    support_loads: tuple[float, ...]  # N
    start: tuple[float, float, float]  # m, m, rad
    goal: tuple[float, float, float]
    goal_tolerance: tuple[float, float, float]


@dataclass(frozen=True)
class Scenario:
    """A fully resolved pushing task (SI units; defaults filled in)."""

    name: str
    vertices: tuple[tuple[float, float], ...]
    mass: float
    inertia: float
    support_points: tuple[tuple[float, float], ...]
    support_loads: tuple[float, ...]
    mu_table: float
    mu_pusher: float
    pusher_start: tuple[float, float]
    u_max: float
    start: tuple[float, float, float]
    goal: tuple[float, float, float]
    goal_tolerance: tuple[float, float, float]
    rest_at_goal: bool
    horizon: float
    knots: int
    Q: tuple[float, float, float]
    R: tuple[float, float]
    pusher_radius: float = 0.0  # m: the pusher is a disk of this radius (0: the paper's point)
    description: str = ""
    sliders: tuple[Slider, ...] = ()  # two or more with [[sliders]]; empty for one [slider]
    mu_slider: float = 0.0  # Coulomb coefficient between sliders ([friction] slider)
    source: str = field(default="", compare=False)

    @property
    def bodies(self) -> tuple[Slider, ...]:
        """Every slider: the ``[[sliders]]`` tables, or the one ``[slider]`` (named ``slider``)."""
        if self.sliders:
            return self.sliders
        return (
            Slider(
                "slider",
                self.vertices,
                self.mass,
                self.inertia,
                self.support_points,
                self.support_loads,
                self.start,
                self.goal,
                self.goal_tolerance,
            ),
        )

    @property
    def dt(self) -> float:
        """Knot spacing h = horizon / N (s)."""
        return self.horizon / self.knots

    def with_(self, **changes: Any) -> Scenario:
        """A copy with some fields changed (re-validated). With several sliders their own fields
        are changed through ``sliders`` (a tuple of :class:`Slider`), not the flat ones."""
        own = [k for k in changes if k in SLIDER_FIELDS]
        if self.sliders and own:
            raise ScenarioError(
                f"{own[0]}: with [[sliders]] each slider has its own {own[0]}; pass changed sliders=(...) instead"
            )
        data = asdict(self) | changes
        return validate(_to_raw(data), source=self.source)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Scenario:
        """The inverse of :meth:`to_dict` (re-validated)."""
        return validate(_to_raw(d), source=str(d.get("source", "")))

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form of the resolved scenario."""
        d = asdict(self)
        d.pop("source")
        if not d["pusher_radius"]:  # the point pusher's form is the one without the field
            d.pop("pusher_radius")
        if not d["sliders"]:  # one slider's form is the one without the several sliders' fields
            d.pop("sliders")
            d.pop("mu_slider")
        else:
            d["sliders"] = [_listed(b) for b in d["sliders"]]
        return _listed(d)


def _listed(d: dict[str, Any]) -> dict[str, Any]:
    return {k: (list(map(list, v)) if k in ("vertices", "support_points") else v) for k, v in d.items()}


def _to_raw(d: dict[str, Any]) -> dict[str, Any]:
    if d.get("sliders"):
        return _to_raw_several(d)
    return {
        "name": d["name"],
        "description": d.get("description", ""),
        "slider": {
            "vertices": [list(v) for v in d["vertices"]],
            "mass": d["mass"],
            "inertia": d["inertia"],
            "support_points": [list(v) for v in d["support_points"]],
            "support_loads": list(d["support_loads"]),
        },
        "friction": {"table": d["mu_table"], "pusher": d["mu_pusher"]},
        "pusher": {"start": list(d["pusher_start"]), "u_max": d["u_max"]}
        | ({"radius": d["pusher_radius"]} if d.get("pusher_radius") else {}),
        "task": {
            "start": list(d["start"]),
            "goal": list(d["goal"]),
            "goal_tolerance": list(d["goal_tolerance"]),
            "rest_at_goal": d["rest_at_goal"],
            "horizon": d["horizon"],
            "knots": d["knots"],
        },
        "cost": {"Q": list(d["Q"]), "R": list(d["R"])},
    }


def _to_raw_several(d: dict[str, Any]) -> dict[str, Any]:
    """The raw ``[[sliders]]`` form of a resolved several-slider scenario's fields."""
    raw = _to_raw(d | {"sliders": ()})
    raw.pop("slider")
    for key in ("start", "goal"):
        raw["task"].pop(key)
    raw["friction"]["slider"] = d["mu_slider"]
    keys = ("name", "vertices", "mass", "inertia", "support_points", "support_loads", "start", "goal", "goal_tolerance")
    raw["sliders"] = [
        {k: (list(map(list, b[k])) if k in ("vertices", "support_points") else b[k]) for k in keys}
        for b in (asdict(b) if isinstance(b, Slider) else b for b in d["sliders"])
    ]
    for b in raw["sliders"]:
        for k in ("start", "goal", "goal_tolerance", "support_loads"):
            b[k] = list(b[k])
    return raw


def shipped_names() -> list[str]:
    """Names of the scenarios shipped in ``problems/scenarios``."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def load(spec: str | Path | Scenario) -> Scenario:
    """Load a scenario by shipped name or TOML path (a Scenario is returned unchanged).

    A bare name (no ``/``, no ``.toml``) is always a shipped scenario, so a file or folder of
    that name in the working directory cannot replace it; give ``./NAME`` for such a file."""
    if isinstance(spec, Scenario):
        return spec
    text = str(spec)
    if isinstance(spec, str) and "/" not in text and "\\" not in text and not text.endswith(".toml"):
        path = SCENARIO_DIR / f"{text}.toml"
        if not path.is_file():
            raise ScenarioError(
                f"scenario {text!r}: no such shipped scenario; shipped: {', '.join(shipped_names())} "
                "(a file is given by its path, e.g. ./my_task.toml)"
            )
    else:
        path = Path(spec)
    if path.is_dir():
        raise ScenarioError(f"scenario {str(path)!r} is a directory; give a TOML file or a shipped name")
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ScenarioError(f"scenario file {str(path)!r} does not exist") from None
    except UnicodeDecodeError:
        raise ScenarioError(f"scenario file {str(path)!r} is not a UTF-8 text (TOML) file") from None
    except OSError as exc:
        raise ScenarioError(f"scenario file {str(path)!r} cannot be read: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    return validate(raw, source=str(path))


# ----------------------------------------------------------------------------- validation
def _num(
    raw: Any,
    where: str,
    *,
    positive: bool = False,
    nonneg: bool = False,
    within: tuple[float, float] | None = None,
    unit: str = "",
) -> float:
    if isinstance(raw, bool) or not isinstance(raw, int | float):
        raise ScenarioError(f"{where}: expected a number, got {raw!r}")
    x = float(raw)
    if not math.isfinite(x):
        raise ScenarioError(f"{where}: must be finite, got {raw!r}")
    if positive and x <= 0:
        raise ScenarioError(f"{where}: must be > 0, got {raw!r}")
    if nonneg and x < 0:
        raise ScenarioError(f"{where}: must be >= 0, got {raw!r}")
    if within is not None and not within[0] <= x <= within[1]:
        raise ScenarioError(
            f"{where}: {raw!r} {unit} is outside the physically sensible range [{within[0]:g}, {within[1]:g}] {unit}".replace(
                "  ", " "
            )
        )
    return x


def _vec(raw: Any, where: str, n: int | None = None, **kw: bool) -> tuple[float, ...]:
    if not isinstance(raw, list | tuple):
        raise ScenarioError(f"{where}: expected a list of numbers, got {raw!r}")
    if n is not None and len(raw) != n:
        raise ScenarioError(f"{where}: expected {n} numbers, got {len(raw)}")
    return tuple(_num(x, f"{where}[{i}]", **kw) for i, x in enumerate(raw))


def _points(raw: Any, where: str, min_count: int) -> tuple[tuple[float, float], ...]:
    if not isinstance(raw, list | tuple) or len(raw) < min_count:
        raise ScenarioError(f"{where}: expected a list of at least {min_count} [x, y] points")
    return tuple(tuple(_vec(p, f"{where}[{i}]", 2)) for i, p in enumerate(raw))  # type: ignore[misc]


def validate(raw: dict[str, Any], source: str = "") -> Scenario:
    """Check a raw scenario mapping against the schema and resolve its defaults."""
    _check_tables(raw)
    name = _name(raw, source)
    fr = raw["friction"]
    mu_t = _num(fr["table"], "friction.table", within=FRICTION_RANGE)
    mu_p = _num(fr["pusher"], "friction.pusher", within=FRICTION_RANGE)
    p = raw["pusher"]
    pusher_start = _vec(p["start"], "pusher.start", 2)
    u_max = _num(p["u_max"], "pusher.u_max", within=U_MAX_RANGE, unit="m/s^2")
    radius = _num(p.get("radius", 0.0), "pusher.radius", within=RADIUS_RANGE, unit="m")
    t = raw["task"]
    tol = _vec(t["goal_tolerance"], "task.goal_tolerance", 3, nonneg=True)
    rest = t.get("rest_at_goal", True)
    if not isinstance(rest, bool):
        raise ScenarioError(f"task.rest_at_goal: expected true or false, got {rest!r}")
    horizon = _num(t["horizon"], "task.horizon", within=HORIZON_RANGE, unit="s")
    knots = t["knots"]
    if isinstance(knots, bool) or not isinstance(knots, int):
        raise ScenarioError(f"task.knots: expected an integer, got {knots!r}")
    if not 2 <= knots <= MAX_KNOTS:
        raise ScenarioError(f"task.knots: must be between 2 and {MAX_KNOTS}, got {knots}")
    c = raw["cost"]
    q = _vec(c["Q"], "cost.Q", 3, nonneg=True)
    rr = _vec(c["R"], "cost.R", 2, nonneg=True)
    several = "sliders" in raw
    if several:
        sliders = _several(raw["sliders"], tol)
        mu_s = _num(fr["slider"], "friction.slider", within=FRICTION_RANGE)
    else:
        vertices, mass, inertia, support, loads = _slider(raw["slider"])
        start = _vec(t["start"], "task.start", 3)
        goal = _vec(t["goal"], "task.goal", 3)
        sliders = (Slider("slider", vertices, mass, inertia, support, loads, start, goal, tol),)  # type: ignore[arg-type]
        mu_s = 0.0
    for b in sliders:
        _pusher_outside(b, pusher_start, radius, f"sliders[{b.name}]" if several else "slider")
        _reachable(
            b.vertices,
            pusher_start,
            b.start,
            b.goal,
            u_max,
            horizon,
            mu_t,
            f"sliders[{b.name}]." if several else "task.",
        )
    desc = raw.get("description", "")
    if not isinstance(desc, str):
        raise ScenarioError("description: expected a string")
    first = sliders[0]
    return Scenario(
        name=name,
        description=desc,
        vertices=first.vertices,
        mass=first.mass,
        inertia=first.inertia,
        support_points=first.support_points,
        support_loads=first.support_loads,
        mu_table=mu_t,
        mu_pusher=mu_p,
        pusher_start=pusher_start,  # type: ignore[arg-type]
        u_max=u_max,
        start=first.start,
        goal=first.goal,
        goal_tolerance=first.goal_tolerance,
        rest_at_goal=rest,
        horizon=horizon,
        knots=knots,
        Q=q,  # type: ignore[arg-type]
        R=rr,  # type: ignore[arg-type]
        pusher_radius=radius,
        sliders=sliders if several else (),
        mu_slider=mu_s,
        source=source,
    )


def _pusher_outside(b: Slider, pusher_start, radius: float, where: str) -> None:
    """The pusher starts outside slider ``b`` by at least its radius."""
    rel = geo.rot(b.start[2]).T @ (np.array(pusher_start) - np.array(b.start[:2]))
    clearance = geo.point_polygon_signed_distance(rel, np.array(b.vertices))
    if clearance < 0:
        raise ScenarioError(f"pusher.start: the pusher starts inside {where}; move it outside the polygon")
    if clearance < radius:
        raise ScenarioError(
            f"pusher.start: the pusher's centre is {clearance:g} m from {where}, less than its radius "
            f"{radius:g} m; move it at least pusher.radius outside the polygon"
        )


def _several(tables: Any, tol: tuple[float, ...]) -> tuple[Slider, ...]:
    """The ``[[sliders]]`` tables, checked one by one (as ``[slider]``, with their names in the
    messages), then together: unique names, no two polygons overlapping at the start or at the goal."""
    if not isinstance(tables, list) or len(tables) < 2 or not all(isinstance(b, dict) for b in tables):
        raise ScenarioError("sliders: expected two or more [[sliders]] tables (one slider is written as [slider])")
    out: list[Slider] = []
    for i, b in enumerate(tables):
        name = b.get("name")
        if not isinstance(name, str) or not SLIDER_NAME.fullmatch(name):
            raise ScenarioError(
                f"sliders[{i}].name: {name!r} is not a plain identifier; use letters, digits and '_', "
                "starting with a letter (it names trajectory columns)"
            )
        if name in {o.name for o in out}:
            raise ScenarioError(
                f"sliders[{name}].name: {name!r} is used by another slider; give each slider its own name"
            )
        where = f"sliders[{name}]"
        for key, required in _SCHEMA["sliders"].items():  # type: ignore[union-attr]
            if required and key not in b:
                raise ScenarioError(f"missing {where}.{key}")
        vertices, mass, inertia, support, loads = _slider(b, where)
        start = _vec(b["start"], f"{where}.start", 3)
        goal = _vec(b["goal"], f"{where}.goal", 3)
        gtol = _vec(b["goal_tolerance"], f"{where}.goal_tolerance", 3, nonneg=True) if "goal_tolerance" in b else tol
        out.append(Slider(name, vertices, mass, inertia, support, loads, start, goal, gtol))  # type: ignore[arg-type]
    for i, a in enumerate(out):
        for b in out[i + 1 :]:
            for when in ("start", "goal"):
                depth = geo.polygon_overlap(_world(a, getattr(a, when)), _world(b, getattr(b, when)))
                if depth > OVERLAP_TOL:
                    raise ScenarioError(
                        f"sliders[{b.name}].{when}: overlaps sliders[{a.name}] by {depth:.3g} m at the {when}; "
                        f"move one of them so the polygons are apart"
                    )
    return tuple(out)


def _world(b: Slider, pose: tuple[float, ...]) -> np.ndarray:
    """The polygon of slider ``b`` at ``pose`` (m, world frame)."""
    return np.asarray(pose[:2]) + np.asarray(b.vertices) @ geo.rot(pose[2]).T


def _check_tables(raw: dict[str, Any]) -> None:
    """Every table and key known, every required one present: ``[slider]`` and ``[task] start /
    goal`` for one slider, ``[[sliders]]`` (each table checked by :func:`_several`) for several."""
    several = "sliders" in raw
    for key, value in raw.items():
        if key not in _SCHEMA:
            raise ScenarioError(f"unknown key {key!r}; allowed top-level keys: {', '.join(_SCHEMA)}")
        sub = _SCHEMA[key]
        if sub is None:
            continue
        for table in value if key == "sliders" and isinstance(value, list) else [value]:
            if not isinstance(table, dict):
                raise ScenarioError(f"[{key}] must be a table" if key != "sliders" else "[[sliders]] must be tables")
            for k in table:
                if k not in sub:
                    raise ScenarioError(f"unknown key {key}.{k}; allowed: {', '.join(sub)}")
    if several and "slider" in raw:
        raise ScenarioError("[slider]: give either one [slider] or two or more [[sliders]] tables, not both")
    for key, sub in _SCHEMA.items():
        if sub is None or key == "sliders" or (key == "slider" and several):
            continue
        if key not in raw:
            raise ScenarioError(f"missing table [{key}]")
        for k, required in sub.items():
            if several and key == "task" and k in ("start", "goal"):
                if k in raw[key]:
                    raise ScenarioError(
                        f"task.{k}: with [[sliders]] each slider has its own {k}; move it into its [[sliders]] table"
                    )
                continue
            if required and k not in raw[key]:
                raise ScenarioError(f"missing {key}.{k}")
    if "slider" in raw["friction"] and not several:
        raise ScenarioError("friction.slider: the friction between sliders needs two or more [[sliders]]; remove it")
    if several and "slider" not in raw["friction"]:
        raise ScenarioError("missing friction.slider (the Coulomb coefficient between sliders)")


def _name(raw: dict[str, Any], source: str) -> str:
    """The scenario's name (default: the file's stem), a plain name that can name a folder."""
    name = raw.get("name", Path(source).stem if source else "")
    if not isinstance(name, str) or not NAME_PATTERN.fullmatch(name):
        raise ScenarioError(
            f"name: {name!r} is not a plain name; use letters, digits, '_', '-' and '.' (it names output folders)"
        )

    return name


def _slider(s: dict[str, Any], where: str = "slider"):
    """(vertices, mass, inertia, support points, support loads) of a ``[slider]`` table (or of
    the ``[[sliders]]`` table named in ``where``), checked:
    a strictly convex counter-clockwise polygon about its centre of mass, supports inside it,
    loads that balance the weight with the centre of pressure at the centre of mass."""
    vertices = _points(s["vertices"], f"{where}.vertices", 3)
    if len(vertices) > MAX_POINTS:
        raise ScenarioError(f"{where}.vertices: at most {MAX_POINTS} vertices, got {len(vertices)}")
    v = np.array(vertices)
    area = geo.signed_area(v)
    if area < 0:
        raise ScenarioError(f"{where}.vertices: order is clockwise; list the vertices counter-clockwise")
    if not geo.is_strictly_convex_ccw(v):
        raise ScenarioError(
            f"{where}.vertices: polygon is not strictly convex (or self-intersecting / repeated / collinear vertices)"
        )
    if geo.point_polygon_signed_distance([0.0, 0.0], v) >= 0:
        raise ScenarioError(f"{where}.vertices: the centre of mass (body origin) must lie strictly inside the polygon")
    com = geo.centroid(v)
    mass = _num(s["mass"], f"{where}.mass", within=MASS_RANGE, unit="kg")
    if "inertia" in s:
        inertia = _num(s["inertia"], f"{where}.inertia", positive=True)
    else:
        size = float(np.abs(v).max())
        if np.linalg.norm(com) > CENTROID_TOL * size:
            raise ScenarioError(
                f"{where}.vertices: the uniform polygon's centroid is {com.tolist()} m, more than "
                f"{CENTROID_TOL:g} of the polygon's size ({CENTROID_TOL * size:.2g} m) from the origin; "
                "shift the vertices so the centre of mass is at (0, 0), or give slider.inertia"
            )
        inertia = geo.polar_inertia(v, mass)
    if "support_points" in s:
        support = _points(s["support_points"], f"{where}.support_points", 1)
        if len(support) > MAX_POINTS:
            raise ScenarioError(f"{where}.support_points: at most {MAX_POINTS} points, got {len(support)}")
        r = np.array(support)
        if np.any(geo.point_polygon_signed_distance(r, v) > CENTROID_TOL * float(np.abs(v).max())):
            raise ScenarioError(f"{where}.support_points: every support point must lie inside the polygon")
    else:
        support = vertices
        r = v
    if "support_loads" in s:
        loads = _vec(s["support_loads"], f"{where}.support_loads", len(support), nonneg=True)
        f = np.array(loads)
        if abs(f.sum() - mass * geo.GRAVITY) > 1e-6 * mass * geo.GRAVITY:
            raise ScenarioError(
                f"{where}.support_loads: must sum to m*g = {mass * geo.GRAVITY:.6g} N, got {f.sum():.6g} N"
            )
        cop = (f[:, None] * r).sum(0) / f.sum()
        if np.linalg.norm(cop) > CENTROID_TOL * float(np.abs(v).max()):
            raise ScenarioError(
                f"{where}.support_loads: centre of pressure {cop.tolist()} is not at the centre of mass; "
                "the slider would not be in static equilibrium"
            )
    else:
        try:
            loads = tuple(float(x) for x in geo.default_support_loads(r, mass))
        except ValueError as exc:
            raise ScenarioError(f"{where}.support_points: {exc}") from None

    return vertices, mass, inertia, support, loads


def _reachable(
    vertices, pusher_start, start, goal, u_max: float, horizon: float, mu_t: float, where: str = "task."
) -> None:
    """Refuse a goal that no push within the horizon can reach.

    Turn: at most ``MAX_TURN``. Travel: the pusher, starting at rest with at most ``u_max``
    per axis, covers at most ``sqrt(2) u_max T^2 / 2`` and reaches at most the speed
    ``sqrt(2) u_max T``; the slider's centre moves at most that far plus the pusher's start
    offset and the slider's diameter, plus the distance it coasts from that speed against the
    table's friction, ``v^2 / (2 mu_t g)``.
    """
    turn = abs(goal[2] - start[2])
    if turn > MAX_TURN:
        raise ScenarioError(
            f"{where}goal: a turn of {turn:g} rad; at most {MAX_TURN:.4g} rad (one full turn) is supported"
        )
    radius = float(np.max(np.linalg.norm(np.asarray(vertices), axis=1)))
    offset = float(np.hypot(pusher_start[0] - start[0], pusher_start[1] - start[1]))
    v_max = math.sqrt(2) * u_max * horizon
    coast = v_max**2 / (2 * mu_t * geo.GRAVITY) if mu_t > 0 else math.inf
    reach = v_max * horizon / 2 + offset + 2 * radius + coast
    travel = float(np.hypot(goal[0] - start[0], goal[1] - start[1]))
    if travel > reach:
        raise ScenarioError(
            f"{where}goal: {travel:g} m from the start, but within the horizon of {horizon:g} s at u_max = "
            f"{u_max:g} m/s^2 the slider can move at most {reach:.3g} m; bring the goal closer or "
            "lengthen task.horizon"
        )


__all__ = ["Scenario", "ScenarioError", "Slider", "load", "validate", "shipped_names"]
