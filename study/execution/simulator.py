"""Execute a plan in an independent physics engine: Drake's MultibodyPlant, open loop.

Nothing of our own model enters the simulator. It gets the scenario's geometry, mass,
inertia and friction coefficients, and the pusher's commanded motion:

* **Slider**: a free rigid body, the polygon extruded to a prism of height
  ``SLIDER_HEIGHT`` (m) as a convex collision shape, resting on spheres of radius
  ``SUPPORT_RADIUS`` at the scenario's support points, on a table (a box) with the
  table's Coulomb friction (static = dynamic = ``mu_table``). The normal loads of more than
  three supports are statically indeterminate; the simulator's point-contact compliance
  decides them, not the scenario's ``support_loads``.
* **Several sliders**: each a free body as above, touching the others only through a second copy
  of its prism with the friction between sliders ``mu_slider``, which the pusher does not touch
  (docs/execution.md, "Several sliders"); such plans run open loop.
* **Pusher**: a sphere of the plan's pusher radius (``PUSHER_RADIUS`` for the paper's point
  pusher; :func:`study.execution.contact.sphere_radius`) at the prism's mid-height on two
  prismatic joints (x, y) in the table plane, each actuated by a stiff PD controller
  (``PUSHER_GAINS``, implicit in the discrete solver) that follows the commanded position
  and velocity; pusher-slider friction ``mu_pusher``.
* **Solver**: the discrete solver with time step ``TIME_STEP`` (s), point contact, Drake's
  default ``lagged`` approximation (Hunt-Crossley contact, solved by SAP). The ``sap``
  approximation's linear contact lets the stiffly driven sphere bounce off the slider
  (docs/execution.md, "Contact").

Controller ``open-loop``: the commanded pusher motion is the plan's, a cubic Hermite
through the pusher positions and velocities of the plan's rows (knots, and midpoints
with collocation); for a point pusher the sphere's centre sits a radius out from the plan's
pusher point (the plan's point is where the sphere touches the slider), for a disk pusher on
it (:func:`study.execution.contact.plan_offset`). Controller ``tvlqr``
(:mod:`study.execution.control`): the same curve plus the time-varying LQR correction computed from
the measured state at its control period. Controller ``mpc``
(:mod:`study.execution.mpc`): the same, the correction a receding-horizon QP's first move. Success:
the slider's final pose is within ``tol_pos`` (m) and ``tol_theta`` (rad) of the plan's
final pose, and the pusher never penetrates the slider deeper than ``PENETRATION_TOL``.
"""

from __future__ import annotations

import copy
import re
import sys
import time
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from problems.fields import check_field_types
from problems.geometry import closest_boundary_point, wrap_angle
from problems.scenario import Scenario
from study.execution.contact import contact_normals, plan_offset, pose_columns, sphere_radius

TIME_STEP = 5e-4  # s: at 1 ms the contact-rich pushes differ (docs/execution.md, "Time step")
SLIDER_HEIGHT = 0.02  # m, the prism the polygon is extruded to
SUPPORT_RADIUS = 1e-3  # m
PUSHER_MASS = 0.05  # kg per prismatic stage
PUSHER_GAINS = (1e5, 6e2)  # N/m, N s/m: the pusher's PD tracking of the commanded motion
PENETRATION_TOL = 1e-3  # m
SETTLE = 0.2  # s of simulation after the plan's horizon, pusher held at its last position
LOG_STEP = 0.005  # s between logged states (contact depth and tracking are sampled there)
CONTROLLERS = ("open-loop", "tvlqr", "mpc")
BATCH = 20  # trials simulated in one plant (docs/execution.md, "Trials in one plant")


@dataclass(frozen=True)
class Execution:
    """Execution tolerances (default 5 mm and 3 degrees), the controller and, for ``mpc``,
    its horizon in knots (:class:`study.execution.mpc.MPCSettings`)."""

    controller: str = "open-loop"
    tol_pos: float = 5e-3  # m
    tol_theta: float = float(np.radians(3.0))  # rad
    horizon: int = 10

    def __post_init__(self) -> None:
        check_field_types(self, "execution")
        if self.controller not in CONTROLLERS:
            raise ValueError(f"execution.controller: {self.controller!r} is not one of {', '.join(CONTROLLERS)}")
        for name in ("tol_pos", "tol_theta"):
            if not getattr(self, name) > 0:
                raise ValueError(f"execution.{name}: must be > 0, got {getattr(self, name)!r}")
        if self.horizon < 1:
            raise ValueError(f"execution.horizon: a number of knots >= 1, got {self.horizon!r}")


@dataclass
class Outcome:
    """What the simulator did with a plan."""

    success: bool
    final_pose: list[float]  # x (m), y (m), theta (rad) of the (first) slider
    planned_pose: list[float]
    error_pos: float  # m, final position against the plan's (several sliders: the largest)
    error_theta: float  # rad
    max_penetration: float  # m, deepest pusher-slider overlap
    max_tracking_error: float  # m, pusher against its commanded position
    wall_time: float  # s
    controller: str = "open-loop"
    effort: float = 0.0  # m^2/s^3: integral of |u - u_plan|^2 dt, what feedback added (0 open loop)
    solve_times: list[float] = field(default_factory=list)  # s per control step (mpc)
    fallbacks: int = 0  # mpc steps whose QP failed and that applied the previous solution
    error: str = ""  # why the simulation stopped early (a diverged state), else empty
    settings: dict[str, Any] = field(default_factory=dict)
    trajectory: np.ndarray | None = field(default=None, repr=False)  # rows t, x, y, theta (each slider), x_p, y_p
    sliders: dict[str, dict[str, Any]] = field(default_factory=dict)  # several: each one's poses and errors


def _prism(vertices: np.ndarray, height: float) -> np.ndarray:
    """3 x 2V corner points of the polygon extruded from z = -height/2 to +height/2."""
    v = np.asarray(vertices, float)
    lo = np.c_[v, np.full(len(v), -height / 2)]
    hi = np.c_[v, np.full(len(v), height / 2)]
    return np.vstack([lo, hi]).T


def _finite_tuple(value: Any, n: int, field_name: str, what: str) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"perturbation.{field_name}: {what}, got {value!r}") from None
    if len(out) != n or not all(np.isfinite(out)):
        raise ValueError(f"perturbation.{field_name}: {what}, got {value!r}")
    return out


@dataclass(frozen=True)
class Perturbation:
    """How the world differs from the model in one trial, drawn uniformly per trial (seeded):

    * ``start`` (m, m, rad): the slider's start pose offset within +-(dx, dy, dtheta);
    * ``friction`` (lo, hi): a scale on the table's and on the pusher's friction coefficient
      (drawn independently);
    * ``mass`` (lo, hi): a scale on mass and inertia (same shape, denser);
    * ``com`` (m): the centre of mass moved by up to this distance in the body frame, which
      shifts the support loads.

    ``pushstudy execute --perturb KEY=VALUE`` sets them: ``start=DX,DY,DTHETA``,
    ``friction=LO,HI``, ``mass=LO,HI``, ``com=M``."""

    start: tuple[float, float, float] = (0.0, 0.0, 0.0)
    friction: tuple[float, float] = (1.0, 1.0)
    mass: tuple[float, float] = (1.0, 1.0)
    com: float = 0.0

    def __post_init__(self) -> None:
        start = _finite_tuple(self.start, 3, "start", "three offsets >= 0 (m, m, rad)")
        if min(start) < 0:
            raise ValueError(f"perturbation.start: three offsets >= 0 (m, m, rad), got {self.start!r}")
        object.__setattr__(self, "start", start)
        for name in ("friction", "mass"):
            what = "two scales 0 < LO <= HI"
            lo, hi = _finite_tuple(getattr(self, name), 2, name, what)
            if not 0 < lo <= hi:
                raise ValueError(f"perturbation.{name}: {what}, got {getattr(self, name)!r}")
            object.__setattr__(self, name, (lo, hi))
        if not (isinstance(self.com, int | float) and np.isfinite(self.com) and 0 <= self.com < 1):
            raise ValueError(f"perturbation.com: a distance in [0, 1) m, got {self.com!r}")

    def draw(self, rng: np.random.Generator) -> dict[str, Any]:
        """One trial's world: pose offset, scale factors and centre-of-mass offset."""
        angle = rng.uniform(0, 2 * np.pi)
        return {
            "pose_offset": [float(rng.uniform(-a, a)) if a else 0.0 for a in self.start],
            "mu_table_scale": float(rng.uniform(*self.friction)),
            "mu_pusher_scale": float(rng.uniform(*self.friction)),
            "mass_scale": float(rng.uniform(*self.mass)),
            "com_offset": [float(v) for v in rng.uniform(0, self.com) * np.array([np.cos(angle), np.sin(angle)])],
        }

    @classmethod
    def from_pairs(cls, pairs: list[str]) -> Perturbation:
        """From ``KEY=VALUE`` strings (the command line's ``--perturb``); a key given twice keeps the last."""
        keys = {"start": 3, "friction": 2, "mass": 2, "com": 1}
        values: dict[str, Any] = {}
        for pair in pairs:
            key, sep, text = pair.partition("=")
            key = key.strip()
            if not sep or key not in keys:
                raise ValueError(
                    f"perturbation: {pair!r} is not KEY=VALUE with KEY one of {', '.join(keys)} "
                    "(start=DX,DY,DTHETA, friction=LO,HI, mass=LO,HI, com=M)"
                )
            try:
                numbers = [float(v) for v in text.split(",")]
            except ValueError:
                raise ValueError(f"perturbation.{key}: {text!r} is not {keys[key]} comma-separated numbers") from None
            if len(numbers) != keys[key]:
                raise ValueError(f"perturbation.{key}: {keys[key]} comma-separated numbers, got {text!r}")
            values[key] = numbers[0] if key == "com" else tuple(numbers)
        return cls(**values)


NOMINAL = {
    "pose_offset": [0.0, 0.0, 0.0],
    "mu_table_scale": 1.0,
    "mu_pusher_scale": 1.0,
    "mass_scale": 1.0,
    "com_offset": [0.0, 0.0],
}


@dataclass(frozen=True)
class _Trial:
    """One trial's world in a plant: the (first) slider, the pusher's tip and joints, the table's
    geometry, the name of the exported input that offsets the pusher's desired state, every
    slider body (the scenario's order) and, with several, their prisms for touching each other."""

    slider: Any
    tip: Any
    joints: tuple[Any, Any]
    table: Any
    offset_port: str
    bodies: tuple[Any, ...] = ()
    between: tuple[Any, ...] = ()  # several sliders: each one's prism for the contacts between them (geometry ids)


def _add_slider(plant, body, w: dict[str, Any], instance, names: tuple[str, str], mu_t: float, mu_p: float):
    """Add one slider (a :class:`problems.scenario.Slider`) in the world ``w`` to ``plant``: a free
    body named ``names[0]`` in model instance ``instance`` (None: the default one), on its support
    spheres (friction ``mu_t`` with the table), with its prism (``mu_p`` with the pusher);
    ``names[1]`` prefixes its geometries' names. Returns the body."""
    from pydrake.geometry import Convex, Sphere
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import CoulombFriction
    from pydrake.multibody.tree import SpatialInertia, UnitInertia

    m, izz = body.mass * w["mass_scale"], body.inertia * w["mass_scale"]  # same shape, denser
    ixx = m * SLIDER_HEIGHT**2 / 12 + izz / 2  # a thin prism: only izz enters the planar motion
    com = np.r_[w["com_offset"], 0.0]
    # unit inertia about the body origin: about the centre of mass, shifted by the offset (parallel axes)
    unit = UnitInertia(ixx / m, ixx / m, izz / m).ShiftFromCenterOfMass(-com)
    inertia = SpatialInertia(m, com, unit)
    slider = (
        plant.AddRigidBody(names[0], inertia) if instance is None else plant.AddRigidBody(names[0], instance, inertia)
    )
    table = CoulombFriction(mu_t, mu_t)
    for i, r in enumerate(np.asarray(body.support_points, float)):
        plant.RegisterCollisionGeometry(
            slider,
            RigidTransform([r[0], r[1], -SLIDER_HEIGHT / 2]),
            Sphere(SUPPORT_RADIUS),
            f"{names[1]}support_{i}",
            table,
        )
    plant.RegisterCollisionGeometry(
        slider,
        RigidTransform(),
        Convex(_prism(body.vertices, SLIDER_HEIGHT), names[0]),
        f"{names[1]}body",
        CoulombFriction(mu_p, mu_p),
    )
    return slider


def _add_world(plant, scenario: Scenario, w: dict[str, Any], suffix: str) -> _Trial:
    """Add one trial's sliders, table and pusher (in the world ``w``, :meth:`Perturbation.draw`)
    to ``plant``; ``suffix`` names the model instances of a trial among several ("": the only one,
    in the default instance). One slider is the body ``slider``; several are named as in the
    scenario, and each also carries a copy of its prism with the friction between sliders
    (``mu_slider``, unscaled), the only geometry by which sliders touch (:func:`_filter_sliders`)."""
    from pydrake.geometry import Box, Convex, Sphere
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import CoulombFriction
    from pydrake.multibody.tree import PdControllerGains, PrismaticJoint, SpatialInertia

    mu_t, mu_p = scenario.mu_table * w["mu_table_scale"], scenario.mu_pusher * w["mu_pusher_scale"]
    z0 = SLIDER_HEIGHT / 2 + SUPPORT_RADIUS
    table = CoulombFriction(mu_t, mu_t)
    instance = plant.AddModelInstance(f"trial{suffix}") if suffix else None
    between = ()
    if scenario.sliders:
        bodies = tuple(_add_slider(plant, b, w, instance, (b.name, f"{b.name}_"), mu_t, mu_p) for b in scenario.sliders)
        mu_s = CoulombFriction(scenario.mu_slider, scenario.mu_slider)
        between = tuple(
            plant.RegisterCollisionGeometry(
                body,
                RigidTransform(),
                Convex(_prism(b.vertices, SLIDER_HEIGHT), f"{b.name}_between"),
                f"{b.name}_between",
                mu_s,
            )
            for b, body in zip(scenario.sliders, bodies, strict=True)
        )
    else:
        bodies = (_add_slider(plant, scenario.bodies[0], w, instance, ("slider", ""), mu_t, mu_p),)
    slider = bodies[0]
    # the table: a thick box whose top face is z = 0
    table_id = plant.RegisterCollisionGeometry(
        plant.world_body(), RigidTransform([0.0, 0.0, -0.5]), Box(20.0, 20.0, 1.0), f"table{suffix}", table
    )
    pusher_model = plant.AddModelInstance(f"pusher{suffix}")
    radius = sphere_radius(scenario)
    small = SpatialInertia.SolidSphereWithMass(PUSHER_MASS, radius)
    carriage = plant.AddRigidBody("carriage", pusher_model, small)
    tip = plant.AddRigidBody("tip", pusher_model, small)
    jx = plant.AddJoint(PrismaticJoint("px", plant.world_frame(), carriage.body_frame(), [1.0, 0.0, 0.0], damping=0.0))
    jy = plant.AddJoint(PrismaticJoint("py", carriage.body_frame(), tip.body_frame(), [0.0, 1.0, 0.0], damping=0.0))
    plant.RegisterCollisionGeometry(
        tip, RigidTransform([0.0, 0.0, z0]), Sphere(radius), "pusher", CoulombFriction(mu_p, mu_p)
    )
    for j in (jx, jy):
        act = plant.AddJointActuator(f"{j.name()}_motor", j)
        act.set_controller_gains(PdControllerGains(p=PUSHER_GAINS[0], d=PUSHER_GAINS[1]))
    return _Trial(slider, tip, (jx, jy), table_id, f"pusher_offset{suffix}", bodies, between)


def _separate(plant, scene, trials: list[_Trial]) -> None:
    """No contact between the geometries of different trials (each trial's sliders, pusher and
    table), which share one place in the plant."""
    from pydrake.geometry import CollisionFilterDeclaration, GeometrySet

    sets = [
        GeometrySet(
            [
                *(g for b in t.bodies for g in plant.GetCollisionGeometriesForBody(b)),
                *plant.GetCollisionGeometriesForBody(t.tip),
                t.table,
            ]
        )
        for t in trials
    ]
    manager = scene.collision_filter_manager()
    for i in range(len(sets)):
        for j in range(i + 1, len(sets)):
            manager.Apply(CollisionFilterDeclaration().ExcludeBetween(sets[i], sets[j]))


def _filter_sliders(plant, scene, trial: _Trial) -> None:
    """Several sliders touch one another by their ``*_between`` prisms only (friction ``mu_slider``),
    and the pusher never touches those: its sphere meets each slider's ``*_body`` prism (friction
    ``mu_pusher``), the supports meet the table."""
    from pydrake.geometry import CollisionFilterDeclaration, GeometrySet

    others = [
        [g for g in plant.GetCollisionGeometriesForBody(b) if g != own]
        for b, own in zip(trial.bodies, trial.between, strict=True)
    ]  # each slider's supports and its prism for the pusher
    manager = scene.collision_filter_manager()
    tip = GeometrySet(plant.GetCollisionGeometriesForBody(trial.tip))
    manager.Apply(CollisionFilterDeclaration().ExcludeBetween(tip, GeometrySet(list(trial.between))))
    for a in range(len(others)):
        for b in range(a + 1, len(others)):
            manager.Apply(
                CollisionFilterDeclaration()
                .ExcludeBetween(GeometrySet(others[a]), GeometrySet([trial.between[b], *others[b]]))
                .ExcludeBetween(GeometrySet([trial.between[a]]), GeometrySet(others[b]))
            )


def build_worlds(
    scenario: Scenario, commanded=None, worlds: list[dict[str, Any] | None] | None = None, offset_input: bool = False
):
    """The Drake diagram of one or several trials: plant, scene graph and the pusher's commanded
    motion ``commanded`` (a Drake trajectory of the pusher position, m; its derivative is the
    commanded velocity), or, when None, an exported desired-state input [x, y, vx, vy] (one
    trial only). With ``offset_input`` each trial's desired state is ``commanded`` plus an
    exported input [dx, dy, dvx, dvy] (a feedback controller's correction), named by
    :class:`_Trial`. ``worlds`` holds each trial's scale factors and centre-of-mass offset
    (:meth:`Perturbation.draw`; default one nominal world).

    Several trials share one plant and one place, with no contact between them
    (:func:`_separate`): one discrete step then solves one convex contact problem whose
    solution is each trial's own within the contact solver's tolerance, for a fraction of the
    cost of a step per trial (docs/execution.md, "Trials in one plant"). Returns (diagram,
    plant, trials, z of the slider's centre)."""
    from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import Adder, TrajectorySource

    worlds = [None] if worlds is None else list(worlds)
    if commanded is None and len(worlds) != 1:
        raise ValueError("build_worlds: an exported desired-state input needs one world")
    builder = DiagramBuilder()
    plant, scene = AddMultibodyPlant(
        MultibodyPlantConfig(time_step=TIME_STEP, discrete_contact_approximation="lagged", contact_model="point"),
        builder,
    )
    several = len(worlds) > 1
    trials_ = [
        _add_world(plant, scenario, NOMINAL | (w or {}), f"_{k}" if several else "") for k, w in enumerate(worlds)
    ]
    plant.Finalize()
    if several:
        _separate(plant, scene, trials_)
    if scenario.sliders:
        for t in trials_:
            _filter_sliders(plant, scene, t)
    if commanded is None:
        builder.ExportInput(
            plant.get_desired_state_input_port(plant.GetModelInstanceByName("pusher")), "pusher_desired_state"
        )
    else:
        source = builder.AddSystem(TrajectorySource(commanded, output_derivative_order=1))
        for t in trials_:
            desired = plant.get_desired_state_input_port(t.tip.model_instance())
            if offset_input:
                adder = builder.AddSystem(Adder(2, 4))
                builder.Connect(source.get_output_port(), adder.get_input_port(0))
                builder.ExportInput(adder.get_input_port(1), t.offset_port)
                builder.Connect(adder.get_output_port(), desired)
            else:
                builder.Connect(source.get_output_port(), desired)
    diagram = builder.Build()
    return diagram, plant, trials_, SLIDER_HEIGHT / 2 + SUPPORT_RADIUS


def build(scenario: Scenario, commanded=None, world: dict[str, Any] | None = None, offset_input: bool = False):
    """The diagram of one trial (:func:`build_worlds`) in ``world``. Returns (diagram, plant,
    slider body, pusher joints, z of the slider's centre)."""
    diagram, plant, (trial,), z0 = build_worlds(scenario, commanded, [world], offset_input)
    return diagram, plant, trial.slider, trial.joints, z0


def _commanded(rows: dict[str, np.ndarray], scenario: Scenario):
    """Cubic Hermite through the plan's pusher positions and velocities, then held at the last
    position for ``SETTLE`` s. The plan's pusher point becomes the sphere's surface point: the
    centre sits a radius out along :func:`contact_normals`."""
    from pydrake.trajectories import PiecewisePolynomial

    t = np.asarray(rows["t"], float)
    p = np.vstack([rows["x_p"], rows["y_p"]])
    v = np.vstack([rows["vx_p"], rows["vy_p"]])
    p = p + plan_offset(scenario) * contact_normals(scenario, rows)
    t = np.r_[t, t[-1] + SETTLE]
    p = np.c_[p, p[:, -1]]
    v = np.c_[v, np.zeros(2)]
    return PiecewisePolynomial.CubicHermite(t, p, v)


def _measure(plant, pctx, slider, joints) -> np.ndarray:
    """The state a controller sees: [x, y, theta, x_p, y_p, vx, vy, omega, vx_p, vy_p], the
    pusher's entries those of the sphere's centre."""
    from pydrake.math import RollPitchYaw

    pose = plant.EvalBodyPoseInWorld(pctx, slider)
    vel = plant.EvalBodySpatialVelocityInWorld(pctx, slider)
    jx, jy = joints
    (x, y), (vx, vy), omega = pose.translation()[:2], vel.translational()[:2], vel.rotational()[2]
    return np.array(
        [
            x,
            y,
            RollPitchYaw(pose.rotation()).yaw_angle(),
            jx.get_translation(pctx),
            jy.get_translation(pctx),
            vx,
            vy,
            omega,
            jx.get_translation_rate(pctx),
            jy.get_translation_rate(pctx),
        ]
    )


def make_controller(scenario: Scenario, rows: dict[str, np.ndarray], execution: Execution):
    """The feedback controller of ``execution`` about the plan ``rows`` (None for open loop).
    It knows the scenario's nominal model only, never a trial's perturbed world. Feedback is for
    plans of one slider."""
    if execution.controller != "open-loop" and scenario.sliders:
        raise ValueError(
            f"execution.controller: {execution.controller!r} linearises one slider's model; a plan of "
            f"{len(scenario.sliders)} sliders runs open-loop"
        )
    if execution.controller == "tvlqr":
        from study.execution.control import TVLQR

        return TVLQR(scenario, rows)
    if execution.controller == "mpc":
        from study.execution.mpc import MPC, MPCSettings

        return MPC(scenario, rows, MPCSettings(horizon=execution.horizon))
    return None


def setup_worlds(
    scenario: Scenario, rows: dict[str, np.ndarray], worlds: list[dict[str, Any] | None], feedback: bool = False
):
    """The simulator of one or several trials at t = 0, nothing simulated: the diagram of
    :func:`build_worlds` in ``worlds`` (:meth:`Perturbation.draw`; None: nominal) with the
    pusher's commanded motion (``feedback``: plus each trial's exported offset input), each
    slider at the scenario's start plus its world's pose offset and each pusher at the command's
    start. Returns (simulator, diagram, plant, plant context, trials, commanded path, worlds)."""
    from pydrake.math import RigidTransform, RollPitchYaw
    from pydrake.systems.analysis import Simulator

    path = _commanded(rows, scenario)
    ws = [NOMINAL | (w or {}) for w in worlds]
    diagram, plant, trials_, z0 = build_worlds(scenario, path, ws, offset_input=feedback)
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    pctx = plant.GetMyMutableContextFromRoot(ctx)
    p0 = path.value(0.0).ravel()
    for trial, w in zip(trials_, ws, strict=True):
        for b, body in zip(scenario.bodies, trial.bodies, strict=True):  # the world's offset moves every slider
            start = np.asarray(b.start, float) + np.asarray(w["pose_offset"], float)
            pose = RigidTransform(RollPitchYaw(0, 0, start[2]), [start[0], start[1], z0])
            plant.SetFreeBodyPose(pctx, body, pose)
        trial.joints[0].set_translation(pctx, p0[0])
        trial.joints[1].set_translation(pctx, p0[1])
    return sim, diagram, plant, pctx, trials_, path, ws


def setup(scenario: Scenario, rows: dict[str, np.ndarray], world: dict[str, Any] | None = None, feedback: bool = False):
    """One trial's simulator at t = 0 (:func:`setup_worlds`). Returns (simulator, diagram,
    plant, plant context, slider, joints, commanded path, world)."""
    sim, diagram, plant, pctx, (trial,), path, (w,) = setup_worlds(scenario, rows, [world], feedback)
    return sim, diagram, plant, pctx, trial.slider, trial.joints, path, w


def _scope(match: re.Match) -> str:
    """A trial's scope among several ("trial_3::", "pusher_3::") as it is alone ("", "pusher::")."""
    return "" if match.group(1) == "trial" else "pusher::"


def built_world(plant, pctx, slider, tip=None, table=None) -> dict[str, Any]:
    """What a trial's plant holds, read back from it: each collision geometry's Coulomb friction
    (static, dynamic) by name, the slider's mass (kg), centre of mass in its frame (m), moment of
    inertia about the vertical axis through that centre (kg m^2) and pose [x, y, theta]. ``tip``
    and ``table`` (a geometry id) pick the trial's pusher and table among several (default: the
    only ones)."""
    from pydrake.math import RollPitchYaw

    inspector = plant.get_geometry_query_input_port().Eval(pctx).inspector()
    tip = plant.GetBodyByName("tip") if tip is None else tip
    tables = plant.GetCollisionGeometriesForBody(plant.world_body()) if table is None else [table]
    friction = {}
    for gid in [*plant.GetCollisionGeometriesForBody(slider), *plant.GetCollisionGeometriesForBody(tip), *tables]:
        mu = inspector.GetProximityProperties(gid).GetProperty("material", "coulomb_friction")
        # the names of a trial among several carry its number in their scope: the same names as alone
        name = "table" if gid in tables else re.sub(r"^(trial|pusher)_\d+::", _scope, inspector.GetName(gid))
        friction[name] = [mu.static_friction(), mu.dynamic_friction()]
    inertia = slider.CalcSpatialInertiaInBodyFrame(pctx)
    com = np.asarray(inertia.get_com())
    about_com = inertia.Shift(com)  # about the centre of mass, in the body frame
    pose = plant.EvalBodyPoseInWorld(pctx, slider)
    return {
        "friction": friction,
        "mass": float(inertia.get_mass()),
        "com": com[:2].tolist(),
        "izz": float(about_com.CalcRotationalInertia().get_moments()[2]),
        "pose": [*pose.translation()[:2].tolist(), float(RollPitchYaw(pose.rotation()).yaw_angle())],
    }


def simulate(
    scenario: Scenario,
    rows: dict[str, np.ndarray],
    execution: Execution | None = None,
    world: dict[str, Any] | None = None,
    controller=None,
) -> Outcome:
    """Run the plan (``rows``: the columns of ``trajectory.csv``) in the nominal world or in one
    trial's ``world`` (:meth:`Perturbation.draw`): ``open-loop`` replays the plan's pusher
    motion; ``tvlqr`` (:class:`study.execution.control.TVLQR`) and ``mpc`` (:class:`study.execution.mpc.MPC`)
    correct the command from the measured state at their control period. ``controller`` (from
    :func:`make_controller`, reset here) saves building the same one for every trial. The
    outcome's ``settings`` hold the drawn ``world`` and, read back from the plant at the start,
    ``world_built`` (:func:`built_world`)."""
    ex = execution or Execution()
    if controller is None:
        controller = make_controller(scenario, rows, ex)
    return simulate_worlds(scenario, rows, ex, [world], [controller])[0]


def simulate_worlds(
    scenario: Scenario,
    rows: dict[str, np.ndarray],
    execution: Execution,
    worlds: list[dict[str, Any] | None],
    controllers: list,
) -> list[Outcome]:
    """:func:`simulate` for several trials in one plant (:func:`build_worlds`), one controller
    per world (each reset here; all None for open loop). Each outcome's ``wall_time`` is the
    run's divided by the number of trials. If the simulation of several diverges, each trial is
    simulated alone, so that only the trial that diverged fails."""
    from pydrake.math import RollPitchYaw

    t0 = time.perf_counter()
    for c in controllers:
        if c is not None:
            c.reset()
    feedback = controllers[0] is not None
    sim, diagram, plant, pctx, trials_, path, ws = setup_worlds(scenario, rows, worlds, feedback)
    ctx = sim.get_mutable_context()
    readback = [built_world(plant, pctx, t.slider, t.tip, t.table) for t in trials_]
    K = len(trials_)
    logs: list[list] = [[] for _ in range(K)]
    tracking, penetration = np.zeros(K), np.zeros(K)
    pairs = {frozenset((b.index(), t.tip.index())): k for k, t in enumerate(trials_) for b in t.bodies}
    end = path.end_time()
    if feedback:
        offsets = [diagram.GetInputPort(t.offset_port) for t in trials_]
        for port in offsets:
            port.FixValue(ctx, np.zeros(4))
        period, n_control = controllers[0].tracking.period, 0
        offset = plan_offset(scenario)  # from the sphere's centre to the plan's pusher point
    diverged = ""
    for t in np.arange(1, int(round(end / LOG_STEP)) + 1) * LOG_STEP:
        try:
            if feedback:
                while n_control * period < t - 1e-9:  # the control instants before this log time
                    t_control = max(n_control * period, ctx.get_time())
                    sim.AdvanceTo(t_control)
                    for trial, c, port in zip(trials_, controllers, offsets, strict=True):
                        c.step(t_control, c.contact_point(_measure(plant, pctx, trial.slider, trial.joints), offset))
                        port.FixValue(ctx, c.offset())
                    n_control += 1
            sim.AdvanceTo(max(float(t), ctx.get_time()))
            command = path.value(float(t)).ravel()
            for k, (trial, c) in enumerate(zip(trials_, controllers, strict=True)):
                poses = []
                for body in trial.bodies:
                    pose = plant.EvalBodyPoseInWorld(pctx, body)
                    poses += [*pose.translation()[:2], RollPitchYaw(pose.rotation()).yaw_angle()]
                jx, jy = trial.joints
                q = np.array([jx.get_translation(pctx), jy.get_translation(pctx)])
                tracking[k] = max(
                    tracking[k], float(np.linalg.norm(q - (command + (c.offset()[:2] if feedback else 0.0))))
                )
                logs[k].append([t, *poses, *q])
            contacts = plant.get_contact_results_output_port().Eval(pctx)
            for i in range(contacts.num_point_pair_contacts()):
                info = contacts.point_pair_contact_info(i)
                k = pairs.get(frozenset((info.bodyA_index(), info.bodyB_index())))
                if k is not None:
                    penetration[k] = max(penetration[k], float(info.point_pair().depth))
        except RuntimeError as exc:  # a state gone non-finite: the trial fails, the rest goes on
            if K > 1:
                return [
                    simulate_worlds(scenario, rows, execution, [w], [c])[0]
                    for w, c in zip(worlds, controllers, strict=True)
                ]
            diverged = f"the simulation diverged at t = {t:.3f} s: {str(exc).splitlines()[0][:160]}"
            break
    wall = (time.perf_counter() - t0) / K
    return [
        _outcome(
            scenario,
            rows,
            execution,
            w,
            readback[k],
            logs[k],
            tracking[k],
            penetration[k],
            controllers[k],
            diverged,
            wall,
        )
        for k, w in enumerate(ws)
    ]


def _outcome(
    scenario, rows, ex: Execution, w, readback, log, tracking, penetration, controller, diverged, wall
) -> Outcome:
    """One trial's :class:`Outcome` from its log (rows t, then x, y, theta of each slider, then
    x_p, y_p). With several sliders the errors are the largest over them, and ``sliders`` gives
    each one's final and planned pose and errors."""
    per = []
    for i, (b, cols) in enumerate(zip(scenario.bodies, pose_columns(scenario), strict=True)):
        start = np.asarray(b.start, float) + np.asarray(w["pose_offset"], float)
        final = np.array(log[-1][1 + 3 * i : 4 + 3 * i]) if log else start
        planned = np.array([rows[c][-1] for c in cols])
        per.append(
            (
                b.name,
                final,
                planned,
                float(np.linalg.norm(final[:2] - planned[:2])),
                float(abs(wrap_angle(final[2] - planned[2]))),
            )
        )
    err_pos, err_th = max(p[3] for p in per), max(p[4] for p in per)
    ok = not diverged and err_pos <= ex.tol_pos and err_th <= ex.tol_theta and penetration <= PENETRATION_TOL
    sliders = (
        {
            name: {"final_pose": f.tolist(), "planned_pose": p.tolist(), "error_pos": e, "error_theta": et}
            for name, f, p, e, et in per
        }
        if scenario.sliders
        else {}
    )
    return Outcome(
        success=bool(ok),
        final_pose=per[0][1].tolist(),
        planned_pose=per[0][2].tolist(),
        error_pos=err_pos,
        error_theta=err_th,
        max_penetration=float(penetration),
        max_tracking_error=float(tracking),
        wall_time=wall,
        controller=ex.controller,
        effort=float(controller.effort) if controller is not None else 0.0,
        solve_times=list(getattr(controller, "solve_times", [])),
        fallbacks=int(getattr(controller, "fallbacks", 0)),
        error=diverged,
        settings=asdict(ex)
        | {"world": w, "world_built": readback}
        | {
            "time_step_s": TIME_STEP,
            "slider_height_m": SLIDER_HEIGHT,
            "support_radius_m": SUPPORT_RADIUS,
            "pusher_radius_m": sphere_radius(scenario),
            "pusher_gains": list(PUSHER_GAINS),
            "penetration_tol_m": PENETRATION_TOL,
            "settle_s": SETTLE,
        },
        trajectory=np.array(log) if log else np.zeros((0, 3 + 3 * len(per))),
        sliders=sliders,
    )


def draw_worlds(perturbation: Perturbation, count: int, seed: int = 0) -> list[dict[str, Any]]:
    """The worlds of ``count`` trials, drawn in turn by a generator seeded with ``seed``."""
    rng = np.random.default_rng(seed)
    return [perturbation.draw(rng) for _ in range(count)]


def trials(
    scenario: Scenario,
    rows: dict[str, np.ndarray],
    perturbation: Perturbation,
    count: int,
    seed: int = 0,
    execution: Execution | None = None,
    progress: bool = False,
) -> list[Outcome]:
    """``count`` executions of the plan, each in a world drawn from ``perturbation`` with the
    generator seeded by ``seed`` (the same seed gives the same worlds), simulated ``BATCH`` at a
    time in one plant (:func:`simulate_worlds`); ``progress`` shows a bar on stderr."""
    if not (isinstance(count, int) and count >= 1):
        raise ValueError(f"trials: a count >= 1, got {count!r}")
    ex = execution or Execution()
    worlds = draw_worlds(perturbation, count, seed)
    controller = make_controller(scenario, rows, ex)  # built once; each trial a copy with its own state
    chunks = [worlds[i : i + BATCH] for i in range(0, count, BATCH)]
    if progress and len(chunks) > 1:
        from tqdm import tqdm

        chunks = tqdm(chunks, desc="trials", unit="batch", file=sys.stderr, disable=None)
    out: list[Outcome] = []
    for chunk in chunks:
        controllers = [None if controller is None else copy.copy(controller) for _ in chunk]
        out += simulate_worlds(scenario, rows, ex, chunk, controllers)
    return out


__all__ = [
    "Execution",
    "Outcome",
    "Perturbation",
    "build",
    "build_worlds",
    "built_world",
    "closest_boundary_point",
    "draw_worlds",
    "contact_normals",
    "make_controller",
    "setup",
    "setup_worlds",
    "simulate",
    "simulate_worlds",
    "trials",
]
