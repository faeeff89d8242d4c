"""Turn one ScenarioConfig into a Drake Diagram and simulate it.

The diagram (paper Fig. 1): the simulated robot's ``MultibodyPlant``
(discrete, with SceneGraph), the controller subsystem added by the public
builder :func:`drake_pbds.core.builder.add_pbds_qp_controller` (its blocks
query a second plant of the robot, the MODEL block: no payload, masses
optionally scaled), vector loggers at the control period and, optionally,
Meshcat. This module is the scenario side: it turns the file's values into
the core's objects and its errors into one-line ConfigErrors.
"""

from __future__ import annotations

import contextlib
import gc
import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.multibody.tree import SpatialInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from drake_pbds.scenario.config import (
    DEFAULT_ACCELERATION_LIMIT,
    ConfigError,
    ScenarioConfig,
    tool_transform,
    validate,
)
from drake_pbds.scenario.declared_tree import build_declared_tree
from drake_pbds.core import PbdsQpController, add_pbds_qp_controller, plant_limits
from drake_pbds.core import ObstacleTrajectorySource, SceneRobotModel, make_scene_plant
from drake_pbds.core import ClearanceConstraints, QpLimits
from drake_pbds.core import BodyFrame, RobotModel, default_ik_seed, tool_pose_joints
from drake_pbds.core import PbdsController, QpInverseDynamicsController
from drake_pbds.core import add_robot
from drake_pbds.scenario.sphere_scene import Geometry, geometry, tree_config, whole_body_task

PAYLOAD_RADIUS = 0.03  # m, the unmodelled payload's extent at the tool point

LOGGED = {
    # log name: the controller's output (None: the plant's state); the PBDS
    # outputs are logged through the QP's ``reference`` port so that a
    # logger never evaluates the tree itself.
    "state": None,
    "tau": "actuation",
    "qdd_qp": "qp_acceleration",
    "reference": "reference",
    "diagnostics": "diagnostics",
}


def simulator_at_rest(diagram, plant: MultibodyPlant, robot, q) -> Simulator:
    """A new Simulator of ``diagram`` from its default Context, with the
    ``robot`` of ``plant`` at rest at ``q``."""
    sim = Simulator(diagram)
    ctx = plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
    plant.SetPositions(ctx, robot, q)
    plant.SetVelocities(ctx, robot, np.zeros_like(q))
    sim.Initialize()
    return sim


@dataclass
class Simulation:
    """A built scenario: the diagram, its parts and its initial joints."""

    config: ScenarioConfig
    diagram: object
    plant: MultibodyPlant
    robot: object  # model instance
    model: RobotModel
    controller: PbdsQpController
    geometry: Geometry
    q0: np.ndarray
    limits: QpLimits
    nominal_limits: QpLimits
    loggers: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)  # marginal but runnable: say so
    roles: dict = field(default_factory=dict)  # task name -> TaskRole (declared_tree)
    obstacle_source: ObstacleTrajectorySource | None = None  # plays the whole-body balls

    @property
    def pbds(self) -> PbdsController:
        return self.controller.pbds

    @property
    def qp(self) -> QpInverseDynamicsController:
        return self.controller.qp

    def simulator(self) -> Simulator:
        """A new Simulator from the diagram's default Context, at q0 at rest."""
        return simulator_at_rest(self.diagram, self.plant, self.robot, self.q0)

    def logs(self, simulator) -> dict:
        """Logged signals: ``t``, one (N, size) array per entry of LOGGED, the
        references split into ``qdd_desired`` and ``task_acceleration``, and
        the tool point ``ee_p``, ``ee_v`` (forward kinematics of the log)."""
        root = simulator.get_context()
        out = {}
        for name, logger in self.loggers.items():
            log = logger.FindLog(root)
            out.setdefault("t", log.sample_times().copy())
            out[name] = log.data().T.copy()
        n = self.q0.size
        out["qdd_desired"] = out["reference"][:, :n]
        out["task_acceleration"] = out.pop("reference")[:, n:]
        out["ee_p"], out["ee_v"] = self.model.tool_trajectory(out["state"][:, :n],
                                                              out["state"][:, n:])
        if self.obstacle_source is not None:  # whole-body balls: where they were
            source = self.obstacle_source
            out["body_ball_centers"] = np.array([source.motion(t)[0] for t in out["t"]])
            out["body_ball_radii"] = source.radii.copy()
        return out


def make_plant(config: ScenarioConfig, plant: MultibodyPlant, payload: bool,
               file: str = "<config>", finalize: bool = True):
    """Add and weld the robot (and the payload, if asked) and finalize
    (unless ``finalize`` is false: :func:`make_scene_plant` does)."""
    try:
        robot = add_robot(plant, config.robot.model_url, config.robot.base_frame)
    except ValueError as err:
        raise ConfigError(f"{file}: robot.base_frame: {err}") from None
    if not plant.HasFrameNamed(config.robot.tool_frame, robot):
        raise ConfigError(f"{file}: robot.tool_frame: no frame named "
                          f"{config.robot.tool_frame!r} in {config.robot.model_url}")
    if payload and config.robot.payload_kg > 0:
        # a small solid sphere: pydrake 1.58 has no SpatialInertia.PointMass
        body = plant.AddRigidBody("payload", robot, SpatialInertia.SolidSphereWithMass(
            config.robot.payload_kg, PAYLOAD_RADIUS))
        plant.WeldFrames(plant.GetFrameByName(config.robot.tool_frame, robot), body.body_frame(),
                         RigidTransform(np.asarray(config.robot.tool_offset, float)))
    if finalize:
        plant.Finalize()
    return robot


def scenario_limits(plant: MultibodyPlant, config: ScenarioConfig, scaled: bool,
                    file: str = "<config>") -> QpLimits:
    """The QP's limits from the plant and ``qp`` (scaled: with its
    torque_scale and velocity_scale, else the model's own)."""
    q = config.qp
    try:
        return plant_limits(plant, acceleration_limit(plant, config), q.torque_scale if scaled else 1.0,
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


# a start or goal pose whose joints are closer than this to a limit is refused
# (the joint-limit barrier would start saturated); closer than MARGIN_WARN warned of
MARGIN_MIN, MARGIN_WARN = 1e-3, 0.05  # rad


def pose_joints(plant: MultibodyPlant, config: ScenarioConfig, point, axis, seed,
                axis_exact: bool = True) -> np.ndarray | None:
    """:func:`~drake_pbds.core.start_pose.tool_pose_joints` for the file's
    tool frame on ``plant``."""
    offset, R_FT = tool_transform(config.robot)
    tool = BodyFrame(plant, config.robot.tool_frame, offset, R_FT)
    return tool_pose_joints(tool, point, axis, seed, axis_exact)


def start_pose(config: ScenarioConfig, geo: Geometry):
    """(tool point, tool axis or None, where in the file) of the start."""
    if config.tree is None:
        return geo.start, geo.sphere.center - geo.start, "start"
    return (np.asarray(config.initial.tool_position, float), config.initial.tool_axis,
            "initial.tool_position")


def initial_joints(plant: MultibodyPlant, config: ScenarioConfig, geo: Geometry) -> np.ndarray:
    """Joints from the config, or IK of the start pose: the sphere scene's
    start with the z-axis at the centre, or initial.tool_position (and
    tool_axis)."""
    n = plant.num_positions()
    if config.initial.q:
        q0 = np.asarray(config.initial.q, float)
        if q0.size != n:
            raise ConfigError(f"initial.q: needs {n} numbers, got {q0.size}")
        return q0
    seed = default_ik_seed(plant) if config.initial.ik_seed is None else \
        np.asarray(config.initial.ik_seed, float)
    if seed.size != n:
        raise ConfigError(f"initial.ik_seed: needs {n} numbers, got {seed.size}")
    point, axis, where = start_pose(config, geo)
    q0 = pose_joints(plant, config, point, axis, seed)
    if q0 is None:
        how = "" if axis is None else " with the tool axis along " \
            f"{np.round(np.asarray(axis, float) / np.linalg.norm(axis), 4).tolist()}"
        raise ConfigError(f"{where}: inverse kinematics cannot reach the tool point "
                          f"{np.round(point, 4).tolist()}{how} (seed initial.ik_seed = "
                          f"{np.round(seed, 4).tolist()})")
    return q0


def check_poses(plant: MultibodyPlant, model: RobotModel, config: ScenarioConfig,
                geo: Geometry, q0: np.ndarray, limits: QpLimits,
                file: str = "<config>") -> list[str]:
    """Before a run: the start on its constraint and clear of the joint
    limits, the goal reachable by the tool point (IK seeded at the start, the
    tool axis as near the centre as it gets). ConfigError for what cannot
    work; the returned warnings name what is marginal."""
    warnings = []

    def margin_of(q):
        m = np.minimum(q - limits.q_min, limits.q_max - q)
        return int(np.argmin(m)), float(np.min(m))

    where = "initial.q" if config.initial.q else start_pose(config, geo)[2]
    if geo.sphere is not None and config.tree is None:
        ws = model.workspace()
        ws.set_state(q0, np.zeros_like(q0))
        off = abs(float(np.linalg.norm(ws.tool().p - geo.sphere.center)) - geo.sphere.radius)
        if off > 1e-3:
            raise ConfigError(f"{file}: {where}: puts the tool point {off:.4g} m off the "
                              f"sphere (centre {geo.sphere.center.tolist()}, radius "
                              f"{geo.sphere.radius:g})")
    j, m = margin_of(q0)
    if m < MARGIN_MIN:
        raise ConfigError(f"{file}: {where}: joint {j + 1} is {m:.3g} rad from its limit at the "
                          f"start (at least {MARGIN_MIN:g} rad needed)")
    if m < MARGIN_WARN:
        warnings.append(f"{file}: {where}: joint {j + 1} starts {m:.3g} rad from its limit")
    if geo.goal is None:  # no tool-point goal to check (e.g. an orientation alone)
        return warnings
    axis = None if geo.sphere is None else geo.sphere.center - geo.goal
    qg = pose_joints(plant, config, geo.goal, axis, q0, axis_exact=False)
    if qg is None:
        raise ConfigError(f"{file}: goal: inverse kinematics cannot put the tool point at the "
                          f"goal {np.round(geo.goal, 4).tolist()} (seeded at the start's "
                          "joints): the arm cannot get there")
    j, m = margin_of(qg)
    if m < MARGIN_WARN:
        warnings.append(f"{file}: goal: reachable, but only with joint {j + 1} {m:.3g} rad from "
                        "its limit: expect the limits to bind near the goal")
    return warnings


@dataclass
class ScenarioController:
    """A scenario's controller, added to a builder, and what it was made of."""

    controller: PbdsQpController
    model: RobotModel
    q0: np.ndarray
    limits: QpLimits
    nominal_limits: QpLimits
    warnings: list
    roles: dict  # task name -> TaskRole (drake_pbds.scenario.declared_tree)
    whole_body: object = None  # the file's !WholeBodyObstacles task (tree_schema), if any


def add_scenario_controller(builder: DiagramBuilder, config: ScenarioConfig, geo: Geometry,
                            file: str = "<config>") -> ScenarioController:
    """Add the controller of a validated scenario to ``builder``, its ports
    left to connect: the controllers' own plant of the robot (no payload,
    masses scaled), the start pose, the limits, the tree and the public
    builder's subsystem. :func:`build` and the LCM controller
    (:mod:`drake_pbds.hardware.lcm_control`) both use it, so both run the same
    controller."""
    offset, R_FT = tool_transform(config.robot, file)
    whole_body = whole_body_task(config, file)
    if whole_body is None:
        controller_plant = MultibodyPlant(0.0)
        make_plant(config, controller_plant, payload=False, file=file)
        model = RobotModel(controller_plant, config.robot.tool_frame, offset,
                           config.robot.controller_mass_scale, tool_rotation=R_FT)
    else:  # registered with a SceneGraph: its collision geometry meets the balls
        scene, controller_plant = make_scene_plant(
            lambda p: make_plant(config, p, payload=False, file=file, finalize=False))
        model = SceneRobotModel(scene, controller_plant, config.robot.tool_frame,
                                tool_offset=offset,
                                mass_scale=config.robot.controller_mass_scale,
                                tool_rotation=R_FT)
    q0 = initial_joints(controller_plant, config, geo)
    if geo.start is None:  # a tree started from initial.q: the tool point is where it is
        ws = model.workspace()
        ws.set_state(q0, np.zeros_like(q0))
        geo.start = ws.tool().p.copy()
    limits = scenario_limits(controller_plant, config, scaled=True, file=file)
    notes = acceleration_notes(controller_plant, config, file)
    warnings = check_poses(controller_plant, model, config, geo, q0, limits, file)
    ws = model.workspace()
    ws.set_state(q0, np.zeros_like(q0))
    need = np.abs(ws.gravity_torque())
    if np.any(need > limits.tau_max):
        j = int(np.argmax(need / limits.tau_max))
        nominal = controller_plant.GetEffortUpperLimits()[j]
        raise ConfigError(f"{file}: qp.torque_scale: {config.qp.torque_scale:g} leaves joint "
                          f"{j + 1} {limits.tau_max[j]:.3g} N m, but holding the arm at its "
                          f"start against gravity takes {need[j]:.3g} N m "
                          f"({need[j] / nominal:.1%} of its limit)")
    declared = build_declared_tree(tree_config(config), model, limits.q_min, limits.q_max, q0,
                                   file)
    tree = declared.tree
    if config.qp.tracked_node not in tree.nodes:
        raise ConfigError(f"{file}: qp.tracked_node: no node named {config.qp.tracked_node!r} "
                          f"(the tree has {', '.join(tree.nodes)})")
    tracked = tree.node(config.qp.tracked_node).manifold
    if not tracked.is_euclidean:
        raise ConfigError(f"{file}: qp.tracked_node: node {config.qp.tracked_node!r} is "
                          f"{tracked}, not Euclidean: the QP tracks a Euclidean node's "
                          "acceleration (e.g. the tool point's R^3)")
    try:
        controller = add_pbds_qp_controller(
            builder, model, tree, limits, config.control_period,
            tracked_node=config.qp.tracked_node, q_weight=config.qp.q_weight,
            r_weight=config.qp.r_weight, slack_weight=config.qp.slack_weight,
            osqp_options=config.qp.osqp_options(),
            disturbance_time_constant=config.qp.disturbance_time_constant, initial_q=q0,
            clearance=clearance_constraints(whole_body))
    except ValueError as err:
        key = "qp.osqp" if "OSQP" in str(err) else "qp.tracked_node"
        raise ConfigError(f"{file}: {key}: {err}") from None
    return ScenarioController(controller, model, q0, limits,
                              scenario_limits(controller_plant, config, scaled=False, file=file),
                              warnings + notes, declared.roles, whole_body)


def clearance_constraints(task) -> ClearanceConstraints | None:
    """The QP's hard clearance rows of a ``!WholeBodyObstacles`` task (None
    without one, or with ``clearance.enabled: false``)."""
    if task is None or not task.clearance.enabled:
        return None
    c = task.clearance
    return ClearanceConstraints(task.name, c.k1, c.k2, c.d_min, int(c.max_pairs))


def build(config: ScenarioConfig, visualize=None, file: str = "<config>",
          state_filter=None, applied_force=None, task_parameters=None) -> Simulation:
    """Build the closed-loop diagram of one scenario (validated first).

    Optional hooks for disturbance tests (:mod:`drake_pbds.scenario.disturbances`),
    each a callable that takes the simulated plant and returns a System to
    add: ``state_filter`` (one vector input, one vector output, both of the
    state's size) is inserted between the plant's state output and the
    controllers' ``estimated_state`` inputs (the loggers still log the true
    state); ``applied_force``'s first output port (a list of
    ``ExternallyAppliedSpatialForce``) drives the plant's applied spatial
    force input; ``task_parameters(builder)`` adds a source of
    :class:`~drake_pbds.core.tree.TaskParameters` (e.g. a
    :class:`~drake_pbds.core.systems.TaskParameterMux` fed by trajectories)
    and returns its output port, which drives the controller's
    ``task_parameters`` input (task names: :mod:`drake_pbds.scenario.sphere_scene`).
    ``visualize(builder, scene_graph, geometry)`` adds a drawing of the run
    (:func:`drake_pbds.analysis.visualization.meshcat_drawing`).
    """
    validate(config, file)
    geo = geometry(config, file)
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=config.time_step)
    robot = make_plant(config, plant, payload=True, file=file)

    made = add_scenario_controller(builder, config, geo, file)
    controller = made.controller

    state = plant.get_state_output_port(robot)
    estimated = state
    if state_filter is not None:
        filt = builder.AddSystem(state_filter(plant))
        builder.Connect(state, filt.get_input_port(0))
        estimated = filt.get_output_port(0)
    builder.Connect(estimated, controller.state_input)
    if applied_force is not None:
        push = builder.AddSystem(applied_force(plant))
        builder.Connect(push.get_output_port(0), plant.get_applied_spatial_force_input_port())
    builder.Connect(controller.actuation_output, plant.get_actuation_input_port(robot))
    if task_parameters is not None:
        builder.Connect(task_parameters(builder), controller.task_parameters_input)
    source = None
    if made.whole_body is not None:  # the balls' scripted paths drive their task
        if task_parameters is not None:
            raise ValueError("build: task_parameters and a !WholeBodyObstacles task both "
                             "drive the controller's task_parameters input")
        from drake_pbds.scenario.obstacle_paths import balls_trajectory
        balls = made.whole_body.balls
        source = builder.AddSystem(ObstacleTrajectorySource(
            made.whole_body.name, [b.radius for b in balls],
            balls_trajectory(balls, config.duration)))
        source.set_name("obstacle_paths")
        builder.Connect(source.get_output_port(), controller.task_parameters_input)

    loggers = {}
    for name, port in LOGGED.items():
        out = state if port is None else controller.outputs[port]
        loggers[name] = LogVectorOutput(out, builder, config.control_period)
        loggers[name].set_name(f"log_{name}")
    if visualize is not None:  # e.g. analysis.visualization.meshcat_drawing(meshcat)
        visualize(builder, scene_graph, geo)
    diagram = builder.Build()
    return Simulation(config, diagram, plant, robot, made.model, controller, geo, made.q0,
                      made.limits, made.nominal_limits, loggers, made.warnings,
                      made.roles, source)


@contextlib.contextmanager
def frozen_heap():
    """Freeze the objects alive now (the diagram, its Contexts, the compiled
    kernels) for the duration of a loop: the garbage collector's full passes
    then walk only what the loop allocates (~0.1 ms, instead of ~40 ms with
    numba's objects loaded and ~14 ms without: a stall in a 1 kHz loop every
    ~2000 steps). Unfrozen after it, so that they are collected once dropped,
    unless the heap was frozen already (e.g. by ``--realtime``): then as it was."""
    if gc.get_freeze_count():  # frozen by someone else: their freeze stays
        yield
        return
    gc.collect()
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


def simulate(sim: Simulation, duration: float | None = None, on_progress=None):
    """Run the closed loop (the controller warmed up first, then, after its
    initialization, the heap frozen: :func:`frozen_heap`); returns
    (simulator, logs). ``on_progress(t)`` is
    called about every 0.1 s of simulated time."""
    duration = sim.config.duration if duration is None else duration
    # numba loads its cached kernels on their first call (~0.4 s): before the
    # loop, so that the first logged step times the controller, not the load
    sim.controller.warm_up(sim.q0)
    simulator = sim.simulator()
    t, chunk = 0.0, 0.1
    with frozen_heap():
        while t < duration - 1e-12:
            t = min(t + chunk, duration)
            simulator.AdvanceTo(t)
            if on_progress is not None:
                on_progress(t)
    # the periodic loggers' sample at t = duration is due after the last step
    sim.diagram.ForcedPublish(simulator.get_context())
    return simulator, sim.logs(simulator)


def pace_to_real_time(t: float, wall0: float, clock=time.perf_counter, sleep=time.sleep):
    """Wait until ``t`` seconds of wall time have passed since ``wall0``."""
    ahead = t - (clock() - wall0)
    if ahead > 0:
        sleep(ahead)
