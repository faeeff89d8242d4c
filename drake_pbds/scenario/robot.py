"""The scenario's robot on a MultibodyPlant: the model welded in (with the
payload on the simulated one), the controller's own plant of it, the QP's
limits, and inverse kinematics of a tool pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import SpatialInertia

from drake_pbds.core import (
    BodyFrame,
    QpLimits,
    RobotModel,
    SceneRobotModel,
    add_robot,
    default_ik_seed,
    make_scene_plant,
    plant_limits,
    tool_pose_joints,
)
from drake_pbds.scenario.config import (
    DEFAULT_ACCELERATION_LIMIT,
    RobotConfig,
    ScenarioConfig,
    tool_transform,
)
from drake_pbds.scenario.errors import ConfigError

PAYLOAD_RADIUS = 0.03  # m, the unmodelled payload's extent at the tool point


def make_plant(config: ScenarioConfig, plant: MultibodyPlant, payload: bool,
               file: str = "<config>", finalize: bool = True, world: bool = True,
               need_collision: bool = False):
    """Add and weld the robot (and the payload, if asked) and, with
    ``world``, the file's ``directives`` (:func:`~drake_pbds.scenario.world.add_world`;
    ``need_collision``: each model must have collision geometry), and
    finalize (unless ``finalize`` is false: :func:`make_scene_plant` does)."""
    robot_config = config.robot
    try:
        robot = add_robot(plant, robot_config.model_url, robot_config.base_frame)
    except ValueError as err:
        raise ConfigError(f"{file}: robot.base_frame: {err}") from None
    if not plant.HasFrameNamed(robot_config.tool_frame, robot):
        raise ConfigError(f"{file}: robot.tool_frame: no frame named "
                          f"{robot_config.tool_frame!r} in {robot_config.model_url}")
    if payload and robot_config.payload_kg > 0:
        # a small solid sphere: pydrake 1.58 has no SpatialInertia.PointMass
        body = plant.AddRigidBody("payload", robot, SpatialInertia.SolidSphereWithMass(
            robot_config.payload_kg, PAYLOAD_RADIUS))
        plant.WeldFrames(plant.GetFrameByName(robot_config.tool_frame, robot),
                         body.body_frame(),
                         RigidTransform(np.asarray(robot_config.tool_offset, float)))
    if world and config.directives:
        from drake_pbds.scenario.world import add_world

        add_world(config.directives, plant, file, need_collision)
    if finalize:
        plant.Finalize()
    return robot


def controller_model(config: ScenarioConfig, collision: bool, file: str = "<config>",
                     whole_body=None, where: str = "tree.tasks"):
    """(plant, model): the controller's own plant of the robot (no payload,
    masses scaled by ``robot.controller_mass_scale``); with ``collision``,
    registered with a SceneGraph with the file's world (its directives) so
    that its collision geometry meets the whole-body balls and the world;
    ``whole_body`` (the file's ``!WholeBodyObstacles``) says whether the
    robot's own links pair (``self_collision``) and which may touch
    (``where``: its key, for the messages)."""
    offset, R_FT = tool_transform(config.robot)
    r = config.robot
    if not collision:
        plant = MultibodyPlant(0.0)
        make_plant(config, plant, payload=False, file=file, world=False)
        return plant, RobotModel(plant, r.tool_frame, offset, r.controller_mass_scale,
                                 tool_rotation=R_FT)
    world = whole_body is None or whole_body.world or bool(whole_body.moving)
    own = whole_body.self_collision if whole_body is not None else None
    try:
        scene, plant = make_scene_plant(
            lambda p: make_plant(config, p, payload=False, file=file, finalize=False,
                                 world=world, need_collision=world and whole_body is not None
                                 and whole_body.world),
            self_collision=own is not None and own.enabled,
            allowed_pairs=[] if own is None else own.allowed)
    except ConfigError:
        raise
    except ValueError as err:
        raise ConfigError(f"{file}: {where}.{_allowed_key(whole_body, err)}: {err}") from None
    return plant, SceneRobotModel(scene, plant, r.tool_frame, tool_offset=offset,
                                  mass_scale=r.controller_mass_scale, tool_rotation=R_FT)


def _allowed_key(whole_body, err) -> str:
    """The key of the allowed self pair that ``err`` names."""
    pairs = whole_body.self_collision.allowed
    for i, (a, b) in enumerate(p if len(p) == 2 else ("", "") for p in pairs):
        if f"({a}, {b})" in str(err):
            return f"self_collision.allowed[{i}]"
    return "self_collision.allowed"


# -- limits ---------------------------------------------------------------------------------
def scenario_limits(plant: MultibodyPlant, config: ScenarioConfig, scaled: bool,
                    file: str = "<config>") -> QpLimits:
    """The QP's limits from the plant and ``qp`` (scaled: with its
    torque_scale and velocity_scale, else the model's own)."""
    q = config.qp
    try:
        return plant_limits(plant, acceleration_limit(plant, config),
                            q.torque_scale if scaled else 1.0,
                            q.velocity_scale if scaled else 1.0, q.braking_fraction)
    except ValueError as err:
        raise ConfigError(f"{file}: qp.acceleration_limit: "
                          f"{str(err).removeprefix('plant_limits: ')}") from None


def acceleration_limit(plant: MultibodyPlant, config: ScenarioConfig) -> np.ndarray:
    """qp.acceleration_limit, or the model's, with DEFAULT_ACCELERATION_LIMIT
    for the joints the model gives none."""
    if config.qp.acceleration_limit is not None:
        return np.asarray(config.qp.acceleration_limit, float)
    acc = plant.GetAccelerationUpperLimits()
    return np.where(np.isfinite(acc), acc, DEFAULT_ACCELERATION_LIMIT)


def acceleration_notes(plant: MultibodyPlant, config: ScenarioConfig, file: str) -> list[str]:
    """What the run says of the acceleration limits it had to assume."""
    missing = np.flatnonzero(~np.isfinite(plant.GetAccelerationUpperLimits())) + 1
    if config.qp.acceleration_limit is not None or not missing.size:
        return []
    return [f"{file}: qp.acceleration_limit: not given, and the model has none for joints "
            f"{missing.tolist()}: they use the default {DEFAULT_ACCELERATION_LIMIT:g} rad/s^2"]


# -- the start ------------------------------------------------------------------------------
@dataclass
class Start:
    """Where a run starts: the joints ``q`` (``initial.q``), or the tool
    ``point`` (and tool ``axis``, None: free) that inverse kinematics
    reaches from ``ik_seed``; ``where`` is the key that says so."""

    q: list | None
    point: np.ndarray | None
    axis: np.ndarray | None
    where: str
    ik_seed: list | None = None


def pose_joints(plant: MultibodyPlant, robot: RobotConfig, point, axis, seed,
                axis_exact: bool = True) -> np.ndarray | None:
    """:func:`~drake_pbds.core.start_pose.tool_pose_joints` for the file's
    tool frame on ``plant``."""
    offset, R_FT = tool_transform(robot)
    tool = BodyFrame(plant, robot.tool_frame, offset, R_FT)
    return tool_pose_joints(tool, point, axis, seed, axis_exact)


def start_joints(plant: MultibodyPlant, robot: RobotConfig, start: Start) -> np.ndarray:
    """The start's joints: ``initial.q``, or inverse kinematics of its pose."""
    n = plant.num_positions()
    if start.q:
        q0 = np.asarray(start.q, float)
        if q0.size != n:
            raise ConfigError(f"initial.q: needs {n} numbers, got {q0.size}")
        return q0
    seed = default_ik_seed(plant) if start.ik_seed is None else \
        np.asarray(start.ik_seed, float)
    if seed.size != n:
        raise ConfigError(f"initial.ik_seed: needs {n} numbers, got {seed.size}")
    q0 = pose_joints(plant, robot, start.point, start.axis, seed)
    if q0 is None:
        axis = start.axis
        how = "" if axis is None else " with the tool axis along " \
            f"{np.round(np.asarray(axis, float) / np.linalg.norm(axis), 4).tolist()}"
        raise ConfigError(f"{start.where}: inverse kinematics cannot reach the tool point "
                          f"{np.round(start.point, 4).tolist()}{how} (seed initial.ik_seed = "
                          f"{np.round(seed, 4).tolist()})")
    return q0
