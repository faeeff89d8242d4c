"""The scenario file's schema: the dataclasses Drake's ``yaml_load_typed``
reads a scenario into (:mod:`drake_pbds.scenario.reading`), with Drake's own
config types where they fit (``Transform`` for the tool pose,
``IiwaDriver`` for the LCM driver). :mod:`drake_pbds.scenario.validation`
checks their values; :func:`drake_pbds.scenario.scene.resolve` turns them
into the scene a run is built from.

The sphere scene's keys (``sphere``, ``start``, ``goal``, ``obstacles``,
``tasks``) default to None, "not in the file": a file with its own ``tree``
must not give them, and :mod:`drake_pbds.scenario.sphere_scene` expands
them (None: the defaults below) into the tree they stand for. The
``directives:`` list (Drake's ``ModelDirective``: ``add_model``,
``add_weld``, ``add_frame``, ...) places the world's models
(:mod:`drake_pbds.scenario.world`).

No ``from __future__ import annotations`` here: Drake's YAML loader reads
the dataclass field types at run time.

Units: metres, seconds, radians, newton-metres; every default below is the
paper's scenario (``../shared/NOTES.md``) except where noted.
"""


import dataclasses as dc
import math

import numpy as np
from pydrake.common.schema import Transform
from pydrake.manipulation import IiwaDriver
from pydrake.multibody.parsing import ModelDirective

from drake_pbds.scenario.camera import CameraSection
from drake_pbds.scenario.errors import ConfigError
from drake_pbds.scenario.tree_schema import ObstacleConfig, SpherePoint, TreeConfig

__all__ = ["ConfigError", "ObstacleConfig", "SpherePoint", "TreeConfig"]  # re-exported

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
    posture: GainConfig = dc.field(default_factory=lambda: GainConfig(1.0, 5.0, 1.0))
    """Posture spring to the initial joints and joint damping (regularizer,
    !JointPosture)."""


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
# keys of earlier versions: a file that uses one is told the new one
RENAMED_KEYS = {"tasks.joint_damping": "tasks.posture"}
DEFAULT_ACCELERATION_LIMIT = 10.0  # rad/s^2, where neither the file nor the model has one


@dc.dataclass
class ScenarioConfig:
    robot: RobotConfig = dc.field(default_factory=RobotConfig)
    directives: list[ModelDirective] = dc.field(default_factory=list)
    """The world's models (Drake's model directives, processed by
    ``ProcessModelDirectives``), in the simulated plant and in the
    controller's scene; the robot is ``robot``'s, not a directive's."""
    time_step: float = 1e-3
    """Discrete plant period, s."""
    control_period: float = 1e-3
    """Period of both controllers, s."""
    duration: float = 10.0
    reference_accuracy: float = 1e-6
    """Target accuracy of the error-controlled integration of the pure S^2
    DS that the tracking figures compare against (Drake's RK3)."""
    sphere: SphereConfig | None = None
    """The sphere scene (the paper's): a shorthand that expands to its tree
    (:func:`drake_pbds.scenario.sphere_scene.expand`); ``start`` and ``goal``
    are required unless the file declares its own ``tree``. None: not in the
    file (the sphere scene then uses ``SphereConfig()``)."""
    start: SpherePoint | None = None
    goal: SpherePoint | None = None
    obstacles: list[ObstacleConfig] | None = None
    initial: InitialConfig = dc.field(default_factory=InitialConfig)
    tasks: TasksConfig | None = None
    """The sphere scene's gains (None: ``TasksConfig()``)."""
    tree: TreeConfig | None = None
    """A PBDS tree declared in full (:mod:`drake_pbds.scenario.tree_schema`); it
    replaces the sphere scene (``sphere``, ``start``, ``goal``,
    ``obstacles``, ``tasks``)."""
    qp: QpConfig = dc.field(default_factory=QpConfig)
    camera: CameraSection | None = None
    """A depth camera whose cloud the controller avoids, and bodies only it
    sees (:mod:`drake_pbds.scenario.camera`); None: no camera."""
    iiwa_driver: IiwaDriver | None = None
    """Drake's iiwa LCM driver settings for ``drake-pbds control`` and
    ``station`` (:mod:`drake_pbds.hardware.lcm_control`); unset: torque_only mode."""


# -- reading, checking (compatibility: the modules that do it) -----------------------------
def load_scenario(path) -> ScenarioConfig:
    """Read and validate a scenario file (:func:`drake_pbds.scenario.reading.read`)."""
    from drake_pbds.scenario.reading import read

    return read(path)


def validate(config: ScenarioConfig, file: str = "<config>") -> None:
    """The value checks of :func:`drake_pbds.scenario.validation.validate`."""
    from drake_pbds.scenario.validation import validate as check

    check(config, file)


# -- values ------------------------------------------------------------------
def tool_transform(robot: RobotConfig):
    """(offset, R_FT): the tool frame T in ``robot.tool_frame``
    (:func:`drake_pbds.scenario.validation.validate` checks the pose)."""
    if robot.tool_pose is None:
        return np.asarray(robot.tool_offset, float), np.eye(3)
    X = robot.tool_pose.GetDeterministicValue()
    return X.translation(), X.rotation().matrix()
