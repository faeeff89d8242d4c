"""Scenario configuration: dataclasses loaded from YAML with Drake's
``yaml_load_typed``.

Before Drake reads a file, :func:`load_scenario` checks the raw YAML against
the dataclasses so that a bad file gets one message naming the file, the key
path and what is wrong (:class:`ConfigError`); after loading,
:func:`validate` checks the values (positive radii, gains, periods, points on
the sphere, obstacles clear of the goal and the start).

No ``from __future__ import annotations`` here: Drake's YAML loader reads
the dataclass field types at run time.

Units: metres, seconds, radians, newton-metres; every default below is the
paper's scenario (``../shared/NOTES.md``) except where noted.
"""


import dataclasses as dc
import math
import types
import typing
from pathlib import Path

import numpy as np
from pydrake.common.schema import Transform

from drake_pbds.scenario.errors import ConfigError
from pydrake.common.yaml import yaml_load_data, yaml_load_typed
from pydrake.manipulation import IiwaDriver

from drake_pbds.core import Sphere
from drake_pbds.scenario.tree_schema import ObstacleConfig, SpherePoint, TreeConfig

__all__ = ["ObstacleConfig", "SpherePoint", "TreeConfig"]  # re-exported schema types

# The OSQP 1.x settings drake 1.58's OsqpSolver accepts (others are rejected
# at the first Solve), by the type it insists on: it rejects 10.0 for an
# integer setting, which is how YAML configs (typed dict[str, float]) give
# every value.
OSQP_INTEGER_OPTIONS = frozenset((
    "rho_is_vec", "scaling", "adaptive_rho", "adaptive_rho_interval", "max_iter",
    "polishing", "polish_refine_iter", "verbose", "scaled_termination", "check_termination",
    "check_dualgap", "warm_starting", "cg_max_iter", "cg_tol_reduction", "profiler_level",
    "allocate_solution", "device"))
OSQP_OPTIONS = OSQP_INTEGER_OPTIONS | frozenset((
    "rho", "sigma", "adaptive_rho_tolerance", "adaptive_rho_fraction", "eps_abs", "eps_rel",
    "eps_prim_inf", "eps_dual_inf", "alpha", "delta", "time_limit", "cg_tol_fraction"))


def osqp_value(key: str, value):
    """``value`` as the type OSQP wants for setting ``key`` (ValueError if
    an integer setting is given a fraction)."""
    if key not in OSQP_INTEGER_OPTIONS:
        return float(value)
    if not math.isfinite(value) or value != int(value):
        raise ValueError(f"OSQP option {key} must be an integer, got {value!r}")
    return int(value)


@dc.dataclass
class RobotConfig:
    model_url: str = "package://drake_models/iiwa_description/sdf/iiwa14_no_collision.sdf"
    base_frame: str = "iiwa_link_0"
    tool_frame: str = "iiwa_link_7"
    tool_offset: list[float] = dc.field(default_factory=lambda: [0.0, 0.0, 0.1])
    """Tool point in the tool frame, m (the end effector the tasks move)."""
    tool_pose: Transform | None = None
    """The tool frame T in ``tool_frame`` (Drake's ``Transform``:
    ``translation``, ``rotation: !Rpy {deg: [...]}``); when given it
    replaces ``tool_offset``. The tool axis is T's z-axis."""
    controller_mass_scale: float = 1.0
    """Model error: the controller plant's link masses are scaled by this."""
    payload_kg: float = 0.0
    """Model error: an unmodelled mass at the tool point of the simulated
    robot (a 3 cm solid sphere), kg."""


@dc.dataclass
class SphereConfig:
    center: list[float] = dc.field(default_factory=lambda: [0.7, 0.0, 0.5])
    radius: float = 0.3


@dc.dataclass
class GainConfig:
    stiffness: float = 0.0
    damping: float = 0.0
    weight: float = 1.0


@dc.dataclass
class AttractorConfig(GainConfig):
    potential: str = "chordal"
    """"chordal" (|p - goal|^2 / 2, smooth everywhere: recommended) or
    "geodesic" (the paper's d^2 / 2, a cone at the goal's antipode)."""


@dc.dataclass
class BarrierConfig:
    a: float = 0.04
    b: float = 3.0
    weight: float = 1.0
    length_scale: float | None = None
    """The barrier reads distances in units of this length (obstacles: m,
    default the sphere's radius; joint limits: rad, default 1)."""


@dc.dataclass
class TasksConfig:
    attractor: AttractorConfig = dc.field(default_factory=lambda: AttractorConfig(10.0, 0.0, 1.0))
    """Potential k y to the goal on S^2 (y = |p - goal|^2 / 2 or d^2 / 2);
    stiffness 1/s^2."""
    sphere_damping: GainConfig = dc.field(default_factory=lambda: GainConfig(0.0, 5.0, 1.0))
    """Damping D = d I on S^2 (only ``damping`` and ``weight`` are used)."""
    obstacle: BarrierConfig = dc.field(default_factory=BarrierConfig)
    """Obstacle metric exp(a / (b (y/L)^b)), L the length scale."""
    surface: GainConfig = dc.field(default_factory=lambda: GainConfig(400.0, 40.0, 100.0))
    """Holds the tool point on the sphere (distance to the surface)."""
    tool_axis: GainConfig = dc.field(default_factory=lambda: GainConfig(100.0, 20.0, 0.1))
    """Keeps the tool z-axis pointing at the centre; weight 0 disables it."""
    joint_limits: BarrierConfig = dc.field(default_factory=lambda: BarrierConfig(0.01, 2.0, 1.0))
    """Barrier metric at both ends of every joint, y in rad (L = 1 rad)."""
    joint_damping: GainConfig = dc.field(default_factory=lambda: GainConfig(1.0, 5.0, 1.0))
    """Posture spring to the initial joints and joint damping (regularizer)."""


@dc.dataclass
class QpConfig:
    q_weight: float = 1.0
    r_weight: float = 1e-8
    slack_weight: float = 1e4
    """Weight of the task slack xi: high, so the tool point tracks the ee DS
    and qdd_d shapes the redundancy (the paper uses 1)."""
    tracked_node: str = "ee"
    """Tree node whose DS the task constraint (Eq. 7) tracks."""
    acceleration_limit: list[float] | None = None
    """rad/s^2, one per joint or one for all; default: the model's, and
    :data:`DEFAULT_ACCELERATION_LIMIT` for joints whose model has none (the
    iiwa's has none; the Panda's URDF has them)."""
    braking_fraction: float = 0.5
    """Viable position bounds assume braking at this fraction of the limit."""
    torque_scale: float = 1.0
    """Fraction of the model's effort limits the QP may use."""
    velocity_scale: float = 1.0
    """Fraction of the model's velocity limits the QP may use."""
    disturbance_time_constant: float = 0.02
    """Time constant of the unmodelled-torque estimate, s; 0 disables it."""
    osqp: dict[str, float] = dc.field(default_factory=dict)
    """Extra OSQP 1.x options (eps_abs, eps_rel, max_iter, polishing, ...)."""

    def osqp_options(self) -> dict:
        """``osqp`` with each value of the type OSQP insists on."""
        return {key: osqp_value(key, value) for key, value in self.osqp.items()}


@dc.dataclass
class InitialConfig:
    q: list[float] = dc.field(default_factory=list)
    """Initial joints, rad; empty: inverse kinematics of the start pose
    (the sphere scene's ``start``, or ``tool_position`` for a ``tree``)."""
    tool_position: list[float] | None = None
    """With a ``tree``: where inverse kinematics puts the tool point, m."""
    tool_axis: list[float] | None = None
    """With ``tool_position``: the world direction of the tool z-axis
    (unset: free)."""
    ik_seed: list[float] | None = None
    """Seed of the inverse kinematics, rad; default: the middle of the
    joint ranges with the iiwa's bent elbow and wrist where it has them
    (:func:`default_ik_seed`)."""


# keys of the sphere scene, which a file with its own ``tree`` does not take
SPHERE_KEYS = ("sphere", "start", "goal", "obstacles", "tasks")
DEFAULT_ACCELERATION_LIMIT = 10.0  # rad/s^2, where neither the file nor the model has one


@dc.dataclass
class ScenarioConfig:
    robot: RobotConfig = dc.field(default_factory=RobotConfig)
    time_step: float = 1e-3
    """Discrete plant period, s."""
    control_period: float = 1e-3
    """Period of both controllers, s."""
    duration: float = 10.0
    reference_accuracy: float = 1e-6
    """Target accuracy of the error-controlled integration of the pure S^2
    DS that the tracking figures compare against (Drake's RK3)."""
    sphere: SphereConfig = dc.field(default_factory=SphereConfig)
    """The sphere scene (the paper's): a shorthand that expands to its tree
    (:func:`drake_pbds.scenario.sphere_scene.sphere_tree_config`); ``start`` and ``goal``
    are required unless the file declares its own ``tree``."""
    start: SpherePoint = dc.field(default_factory=SpherePoint)
    goal: SpherePoint = dc.field(default_factory=SpherePoint)
    obstacles: list[ObstacleConfig] = dc.field(default_factory=list)
    initial: InitialConfig = dc.field(default_factory=InitialConfig)
    tasks: TasksConfig = dc.field(default_factory=TasksConfig)
    tree: TreeConfig | None = None
    """A PBDS tree declared in full (:mod:`drake_pbds.scenario.tree_schema`); it
    replaces the sphere scene (``sphere``, ``start``, ``goal``,
    ``obstacles``, ``tasks``)."""
    qp: QpConfig = dc.field(default_factory=QpConfig)
    iiwa_driver: IiwaDriver | None = None
    """Drake's iiwa LCM driver settings for ``drake-pbds control`` and
    ``station`` (:mod:`drake_pbds.hardware.lcm_control`); unset: torque_only mode."""


# -- loading -----------------------------------------------------------------
def load_scenario(path) -> ScenarioConfig:
    """Read and validate a scenario YAML file; raises ConfigError."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such file")
    try:
        path.read_text()
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path}: cannot read: {err}") from None
    try:
        raw = yaml_load_data(path.read_text())
    except Exception as err:  # the YAML parser's own message
        raise ConfigError(f"{path}: not valid YAML: {err}") from None
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: the top level must be a mapping of keys")
    _check(raw, ScenarioConfig, str(path), "")
    if raw.get("tree") is not None:
        for key in SPHERE_KEYS:
            if key in raw:
                raise ConfigError(f"{path}: {key}: belongs to the sphere scene, which the "
                                  "file's own 'tree' replaces: remove one of them")
    else:
        for key in ("start", "goal"):
            if key not in raw:
                raise ConfigError(f"{path}: {key}: missing required value (the sphere scene "
                                  "needs it; or declare a 'tree')")
    robot = raw.get("robot") or {}
    if "tool_pose" in robot and "tool_offset" in robot:
        raise ConfigError(f"{path}: robot.tool_pose: give either tool_pose or tool_offset "
                          "(tool_pose's translation is the offset)")
    try:
        config = yaml_load_typed(schema=ScenarioConfig, filename=str(path))
    except (RuntimeError, ValueError, AssertionError) as err:
        # what _check leaves to Drake (its own config types: Transform, IiwaDriver)
        raise ConfigError(f"{path}: {err}") from None
    validate(config, str(path))
    return config


def _check(raw, schema, file: str, where: str) -> None:
    """Raise ConfigError where ``raw`` does not fit ``schema``."""
    here = where or "(top level)"
    if dc.is_dataclass(schema):
        if not isinstance(raw, dict):
            raise ConfigError(f"{file}: {here}: expected a mapping, got {raw!r}")
        fields = {f.name: f for f in dc.fields(schema)}
        hints = typing.get_type_hints(schema)
        for key in raw:
            if key not in fields:
                raise ConfigError(f"{file}: {_join(where, key)}: unknown key "
                                  f"(expected one of {', '.join(fields)})")
        for name, f in fields.items():
            if name in raw:
                _check(raw[name], hints[name], file, _join(where, name))
            elif f.metadata.get("required"):
                raise ConfigError(f"{file}: {_join(where, name)}: missing required value")
        return
    origin = typing.get_origin(schema)
    args = typing.get_args(schema)
    if origin in (typing.Union, types.UnionType):
        if raw is None and type(None) in args:
            return
        options = [a for a in args if a is not type(None)]
        if len(options) == 1:
            _check(raw, options[0], file, where)
            return
        # a choice of types, made by the YAML tag: `key: !Name {...}`
        names = {a.__name__: a for a in options}
        tag = raw.get("_tag", "").removeprefix("!") if isinstance(raw, dict) else ""
        if tag not in names:
            got = f"!{tag}" if tag else "no tag"
            last = here.rsplit(".", 1)[-1]
            what = "task" if last.startswith("tasks[") else last  # map, manifold, ...
            raise ConfigError(f"{file}: {here}: unknown {what} ({got}); expected one of "
                              f"{', '.join('!' + n for n in names)}")
        _check({k: v for k, v in raw.items() if k != "_tag"}, names[tag], file, where)
    elif origin is list:
        if not isinstance(raw, list):
            raise ConfigError(f"{file}: {here}: expected a list, got {raw!r}")
        for i, item in enumerate(raw):
            _check(item, args[0], file, f"{where}[{i}]")
    elif origin is dict:
        if not isinstance(raw, dict):
            raise ConfigError(f"{file}: {here}: expected a mapping, got {raw!r}")
        for key, item in raw.items():
            _check(item, args[1], file, _join(where, key))
    elif schema is float:
        if isinstance(raw, bool) or not isinstance(raw, (int, float, str)):
            raise ConfigError(f"{file}: {here}: expected a number, got {raw!r}")
        if isinstance(raw, str):
            # YAML 1.1 reads 1e-8 (no dot) as a string; Drake's loader reads
            # it as the number it is
            try:
                float(raw)
            except ValueError:
                raise ConfigError(f"{file}: {here}: expected a number, got {raw!r}") from None
    elif schema is bool:
        if not isinstance(raw, bool):
            raise ConfigError(f"{file}: {here}: expected true or false, got {raw!r}")
    elif schema is int:
        if isinstance(raw, bool) or not isinstance(raw, int):
            raise ConfigError(f"{file}: {here}: expected a whole number, got {raw!r}")
    elif schema is Transform:
        if not isinstance(raw, dict):
            raise ConfigError(f"{file}: {here}: expected a mapping (translation, rotation), "
                              f"got {raw!r}")
    elif schema is str:
        if not isinstance(raw, str):
            raise ConfigError(f"{file}: {here}: expected a string, got {raw!r}")


def _join(where: str, key) -> str:
    return f"{where}.{key}" if where else str(key)


# -- values ------------------------------------------------------------------
def tool_transform(robot: RobotConfig, file: str = "<config>"):
    """(offset, R_FT): the tool frame T in ``robot.tool_frame``."""
    if robot.tool_pose is None:
        return np.asarray(robot.tool_offset, float), np.eye(3)
    if robot.tool_pose.base_frame not in (None, "", robot.tool_frame):
        raise ConfigError(f"{file}: robot.tool_pose.base_frame: the tool pose is given in "
                          f"robot.tool_frame ({robot.tool_frame!r}), not "
                          f"{robot.tool_pose.base_frame!r}")
    try:
        X = robot.tool_pose.GetDeterministicValue()
    except RuntimeError as err:
        raise ConfigError(f"{file}: robot.tool_pose: must be a fixed pose: {err}") from None
    return X.translation(), X.rotation().matrix()


def sphere_point(p: SpherePoint, center: np.ndarray, radius: float, file: str, where: str):
    """World point of a SpherePoint, checked to lie on the sphere."""
    if (p.direction is None) == (p.point is None):
        raise ConfigError(f"{file}: {where}: give exactly one of 'direction' or 'point'")
    if p.direction is not None:
        d = np.asarray(p.direction, float)
        if d.shape != (3,) or not np.linalg.norm(d) > 0:
            raise ConfigError(f"{file}: {where}.direction: must be a non-zero 3-vector, "
                              f"got {p.direction}")
        return center + radius * d / np.linalg.norm(d)
    x = np.asarray(p.point, float)
    if x.shape != (3,):
        raise ConfigError(f"{file}: {where}.point: must be 3 numbers, got {p.point}")
    off = abs(np.linalg.norm(x - center) - radius)
    if off > 1e-6:
        raise ConfigError(f"{file}: {where}.point: {p.point} is {off:.4g} m off the sphere "
                          f"(centre {center.tolist()}, radius {radius:g})")
    return x


def _checks(file: str):
    """(positive, non_negative, vector) value checks raising ConfigError."""
    def positive(where, value):
        if not (np.isfinite(value) and value > 0):
            raise ConfigError(f"{file}: {where}: must be positive, got {value!r}")

    def non_negative(where, value):
        if not (np.isfinite(value) and value >= 0):
            raise ConfigError(f"{file}: {where}: must be non-negative, got {value!r}")

    def vector(where, value, n):
        if len(value) != n:
            raise ConfigError(f"{file}: {where}: must have {n} numbers, got {len(value)}")
        if not np.all(np.isfinite(value)):
            raise ConfigError(f"{file}: {where}: must be finite numbers, got {list(value)}")

    return positive, non_negative, vector


def validate(c: ScenarioConfig, file: str = "<config>") -> None:
    """Check the values of a loaded scenario; raises ConfigError. (A
    declared ``tree`` is checked when it is built, against the model:
    :mod:`drake_pbds.scenario.declared_tree`.)"""
    positive, non_negative, vector = _checks(file)
    positive("time_step", c.time_step)
    positive("control_period", c.control_period)
    positive("duration", c.duration)
    positive("reference_accuracy", c.reference_accuracy)
    if c.control_period < c.time_step * (1 - 1e-9):
        raise ConfigError(f"{file}: control_period: {c.control_period} must not be shorter "
                          f"than time_step {c.time_step}")
    vector("robot.tool_offset", c.robot.tool_offset, 3)
    offset, _ = tool_transform(c.robot, file)
    vector("robot.tool_pose.translation", offset, 3)
    positive("robot.controller_mass_scale", c.robot.controller_mass_scale)
    non_negative("robot.payload_kg", c.robot.payload_kg)
    for key in ("tool_position", "tool_axis"):
        value = getattr(c.initial, key)
        if value is not None:
            vector(f"initial.{key}", value, 3)
    if c.initial.tool_axis is not None and not np.linalg.norm(c.initial.tool_axis) > 0:
        raise ConfigError(f"{file}: initial.tool_axis: must be a non-zero direction")
    if c.tree is None:
        _validate_sphere_scene(c, file)
    elif not c.initial.q and c.initial.tool_position is None:
        raise ConfigError(f"{file}: initial: a file with its own tree needs initial.q or "
                          "initial.tool_position (where the run starts)")
    _validate_qp(c, file)


def _validate_sphere_scene(c: ScenarioConfig, file: str) -> None:
    positive, non_negative, vector = _checks(file)
    vector("sphere.center", c.sphere.center, 3)
    positive("sphere.radius", c.sphere.radius)
    center, r = np.asarray(c.sphere.center, float), c.sphere.radius
    start = sphere_point(c.start, center, r, file, "start")
    goal = sphere_point(c.goal, center, r, file, "goal")
    for i, ob in enumerate(c.obstacles):
        where = f"obstacles[{i}]"
        positive(f"{where}.radius", ob.radius)
        oc = sphere_point(ob.center, center, r, file, f"{where}.center")
        for name, p in (("goal", goal), ("start", start)):
            d = Sphere(center, r).geodesic_distance(p, oc)
            if d <= ob.radius:
                raise ConfigError(f"{file}: {where}: covers the {name} (geodesic distance "
                                  f"{d:.4g} m <= radius {ob.radius:g} m)")
    t = c.tasks
    positive("tasks.attractor.stiffness", t.attractor.stiffness)
    if t.attractor.potential not in ("chordal", "geodesic"):
        raise ConfigError(f"{file}: tasks.attractor.potential: must be 'chordal' or "
                          f"'geodesic', got {t.attractor.potential!r}")
    for name in ("attractor", "sphere_damping", "surface", "tool_axis", "joint_damping"):
        g = getattr(t, name)
        non_negative(f"tasks.{name}.stiffness", g.stiffness)
        non_negative(f"tasks.{name}.damping", g.damping)
        (non_negative if name == "tool_axis" else positive)(f"tasks.{name}.weight", g.weight)
    positive("tasks.sphere_damping.damping", t.sphere_damping.damping)
    for name in ("obstacle", "joint_limits"):
        b = getattr(t, name)
        for key in ("a", "b", "weight"):
            positive(f"tasks.{name}.{key}", getattr(b, key))
        if b.length_scale is not None:
            positive(f"tasks.{name}.length_scale", b.length_scale)


def _validate_qp(c: ScenarioConfig, file: str) -> None:
    positive, non_negative, _ = _checks(file)
    q = c.qp
    positive("qp.q_weight", q.q_weight)
    non_negative("qp.r_weight", q.r_weight)
    positive("qp.slack_weight", q.slack_weight)
    for i, a in enumerate(q.acceleration_limit or ()):
        positive(f"qp.acceleration_limit[{i}]", a)
    for key in ("braking_fraction", "torque_scale", "velocity_scale"):
        positive(f"qp.{key}", getattr(q, key))
        if getattr(q, key) > 1:  # a fraction of the model's own limit
            raise ConfigError(f"{file}: qp.{key}: must be at most 1 (a fraction of the "
                              f"model's limit), got {getattr(q, key)}")
    non_negative("qp.disturbance_time_constant", q.disturbance_time_constant)
    for key, value in q.osqp.items():
        if key not in OSQP_OPTIONS:
            raise ConfigError(f"{file}: qp.osqp.{key}: not an OSQP option (known: "
                              f"{', '.join(sorted(OSQP_OPTIONS))})")
        try:
            osqp_value(key, value)
        except ValueError as err:
            raise ConfigError(f"{file}: qp.osqp.{key}: {err}") from None
