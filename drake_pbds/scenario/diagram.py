"""Turn one scenario into a Drake Diagram and simulate it.

The diagram (paper Fig. 1): the simulated robot's ``MultibodyPlant``
(discrete, with SceneGraph), the controller subsystem added by the public
builder :func:`drake_pbds.core.builder.add_pbds_qp_controller` (its blocks
query a second plant of the robot, the scene's MODEL: no payload, masses
optionally scaled), vector loggers at the control period and, optionally,
Meshcat. What the diagram is made of comes from one
:class:`~drake_pbds.scenario.scene.Scene` (:func:`~drake_pbds.scenario.scene.resolve`).
"""

from __future__ import annotations

import contextlib
import gc
import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from drake_pbds.core import (
    ClearanceConstraints,
    ObstacleTrajectorySource,
    PbdsController,
    PbdsQpController,
    QpInverseDynamicsController,
    QpLimits,
    RobotModel,
    TaskParameterSchedule,
    add_pbds_qp_controller,
)
from drake_pbds.scenario import tree_schema as ts
from drake_pbds.scenario.config import ScenarioConfig
from drake_pbds.scenario.errors import ConfigError
from drake_pbds.scenario.geometry import Geometry
from drake_pbds.scenario.robot import (  # noqa: F401 (the layers above import them from here)
    PAYLOAD_RADIUS,
    acceleration_limit,
    acceleration_notes,
    make_plant,
    scenario_limits,
)
from drake_pbds.scenario.scene import Scene, resolve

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
    scene: Scene | None = None  # what it was built from
    camera: object = None  # the depth camera (drake_pbds.scenario.camera_rig.CameraRig)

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
            if source.movers:  # moved world frames: where their origins were
                out["mover_positions"] = np.array([source.mover_motion(t)[0] for t in out["t"]])
        if self.camera is not None:  # its frames' balls, the unknown bodies' poses
            from drake_pbds.scenario.camera_rig import camera_logs
            out.update(camera_logs(self.camera, root, out["t"]))
        return out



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
    scene: Scene | None = None


def add_scenario_controller(builder: DiagramBuilder, scene: Scene) -> ScenarioController:
    """Add the controller of a resolved scene to ``builder``, its ports left
    to connect: the public builder's subsystem on the scene's own model of
    the robot and tree. :func:`build` and the LCM controller
    (:mod:`drake_pbds.hardware.controller`) both use it, so both run the
    same controller."""
    config, qp = scene.config, scene.config.qp
    clearance, point_cloud, known = clearance_constraints(scene.whole_body), None, None
    if config.camera is not None:
        from drake_pbds.scenario.camera_rig import camera_clearance, camera_settings, known_model
        point_cloud, known = camera_settings(config.camera), known_model(config, scene.file)
        clearance = clearance or camera_clearance(config.camera)
    try:
        controller = add_pbds_qp_controller(
            builder, scene.model, scene.tree.tree, scene.limits, config.control_period,
            tracked_node=qp.tracked_node, q_weight=qp.q_weight, r_weight=qp.r_weight,
            slack_weight=qp.slack_weight, osqp_options=qp.osqp_options(),
            disturbance_time_constant=qp.disturbance_time_constant, initial_q=scene.q0,
            clearance=clearance, point_cloud=point_cloud, known_model=known)
    except ValueError as err:
        key = "qp.osqp" if "OSQP" in str(err) else "qp.tracked_node"
        raise ConfigError(f"{scene.file}: {key}: {err}") from None
    return ScenarioController(controller, scene.model, scene.q0, scene.limits,
                              scene.nominal_limits, scene.warnings, scene.roles,
                              scene.whole_body, scene)


def clearance_constraints(task) -> ClearanceConstraints | None:
    """The QP's hard clearance rows of a ``!WholeBodyObstacles`` task (None
    without one, or with ``clearance.enabled: false``)."""
    if task is None or not task.clearance.enabled:
        return None
    return task.clearance.constraints(task.name)


def build(config: ScenarioConfig, visualize=None, file: str = "<config>",
          state_filter=None, applied_force=None, task_parameters=None) -> Simulation:
    """Build the closed-loop diagram of one scenario (resolved first:
    :func:`~drake_pbds.scenario.scene.resolve` checks it).

    Optional hooks for disturbance tests (:mod:`drake_pbds.scenario.disturbances`),
    each a callable that takes the simulated plant and returns a System to
    add: ``state_filter`` (one vector input, one vector output, both of the
    state's size) is inserted between the plant's state output and the
    controllers' ``estimated_state`` inputs (the loggers still log the true
    state); ``applied_force``'s first output port (a list of
    ``ExternallyAppliedSpatialForce``) drives the plant's applied spatial
    force input; ``task_parameters(builder)`` adds a source of
    :class:`~drake_pbds.core.tree.TaskParameters` (e.g. a
    :class:`~drake_pbds.core.sources.TaskParameterMux` fed by trajectories)
    and returns its output port, which drives the controller's
    ``task_parameters`` input (task names: :mod:`drake_pbds.scenario.sphere_scene`)
    in place of the whole-body balls' and moved models' scripted paths and
    the attractors' waypoints (a hook that leaves them out leaves the balls
    at their ``center``, the models where the file puts them).
    ``visualize(builder, scene_graph, geometry)`` adds a drawing of the run
    (:func:`drake_pbds.analysis.visualization.meshcat_drawing`).
    """
    scene = resolve(config, file)
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=config.time_step)
    robot = make_plant(config, plant, payload=True, file=file)
    made = add_scenario_controller(builder, scene)
    controller = made.controller
    state = plant.get_state_output_port(robot)
    _connect_plant(builder, plant, robot, controller, state_filter, applied_force)
    source = None
    if task_parameters is not None:  # in place of the file's paths and waypoints
        builder.Connect(task_parameters(builder), controller.task_parameters_input)
    else:
        source = _obstacle_paths(builder, scene)
        _parameter_sources(builder, scene, source, controller)
    loggers = {}
    for name, port in LOGGED.items():
        out = state if port is None else controller.outputs[port]
        loggers[name] = LogVectorOutput(out, builder, config.control_period)
        loggers[name].set_name(f"log_{name}")
    rig = None
    if config.camera is not None:
        from drake_pbds.scenario.camera_rig import add_camera
        rig = add_camera(builder, plant, robot, scene_graph, config.camera, controller,
                         config.duration, file)
    if visualize is not None:  # e.g. analysis.visualization.meshcat_drawing(meshcat)
        visualize(builder, scene_graph, scene.geometry)
    diagram = builder.Build()
    sim = Simulation(config, diagram, plant, robot, made.model, controller, scene.geometry,
                     made.q0, made.limits, made.nominal_limits, loggers, made.warnings,
                     made.roles, source, scene, rig)
    if rig is not None:
        from drake_pbds.scenario.camera_rig import check_sees_something
        check_sees_something(sim, file)
    return sim


def _connect_plant(builder, plant, robot, controller, state_filter, applied_force) -> None:
    """The plant's state to the controller (through ``state_filter``), its
    actuation back, and ``applied_force``'s pushes on the plant."""
    estimated = plant.get_state_output_port(robot)
    if state_filter is not None:
        filt = builder.AddSystem(state_filter(plant))
        builder.Connect(estimated, filt.get_input_port(0))
        estimated = filt.get_output_port(0)
    builder.Connect(estimated, controller.state_input)
    if applied_force is not None:
        push = builder.AddSystem(applied_force(plant))
        builder.Connect(push.get_output_port(0), plant.get_applied_spatial_force_input_port())
    builder.Connect(controller.actuation_output, plant.get_actuation_input_port(robot))


def _moving_balls(scene: Scene) -> list:
    """The whole-body task's balls and moved world frames (as balls)."""
    task = scene.whole_body
    return [] if task is None else [*task.balls, *(scene.movers or [])]


def _waypoints(scene: Scene) -> list:
    """(time, TaskParameters) of the attractors' waypoints, in time order."""
    out = [(w.time, {t.name: {"goal": np.asarray(w.goal, float)}})
           for t in scene.tree_spec.tasks if isinstance(t, ts.EuclideanAttractor)
           for w in t.waypoints]
    return sorted(out, key=lambda e: e[0])


def _parameter_sources(builder, scene: Scene, source, controller) -> None:
    """The paths' source and the waypoints' schedule, chained, to the
    controller's task_parameters input."""
    schedule = _waypoints(scene)
    port = None if source is None else source.get_output_port()
    if schedule:
        timed = builder.AddSystem(TaskParameterSchedule(schedule))
        timed.set_name("waypoints")
        if port is not None:
            builder.Connect(port, timed.get_input_port())
        port = timed.get_output_port()
    if port is not None:
        builder.Connect(port, controller.task_parameters_input)


def _obstacle_paths(builder, scene: Scene) -> ObstacleTrajectorySource | None:
    """The whole-body balls' and moved world models' scripted paths, for
    their task (None without either)."""
    moving = _moving_balls(scene)
    if not moving:
        return None
    from drake_pbds.scenario.obstacle_paths import balls_trajectory

    task = scene.whole_body
    source = builder.AddSystem(ObstacleTrajectorySource(
        task.name, [b.radius for b in task.balls],
        balls_trajectory(moving, scene.config.duration), movers=len(scene.movers or []),
        lead=scene.config.time_step))
    source.set_name("obstacle_paths")
    return source


def moved_frames(sim: "Simulation"):
    """The simulated plant's frames of the moved world models, with their
    rotations: (frame, R) each."""
    if sim.scene.whole_body is None or not sim.scene.whole_body.moving:
        return []
    context = sim.plant.CreateDefaultContext()
    frames = [sim.plant.GetFrameByName(m.frame) for m in sim.scene.whole_body.moving]
    return [(f, f.GetPoseInParentFrame(context).rotation()) for f in frames]


# -- what the layers above call (they may move to drake_pbds.scenario.scene) ----------------------
def initial_joints(plant: MultibodyPlant, config: ScenarioConfig, geo: Geometry = None,
                   file: str = "<config>") -> np.ndarray:
    """The scenario's start joints on ``plant`` (``geo`` is not needed)."""
    from drake_pbds.scenario.robot import start_joints
    from drake_pbds.scenario.sphere_scene import expand

    return start_joints(plant, config.robot, expand(config, file)[1])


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
    movers = moved_frames(sim)
    # a moved world model is placed before each control step (kinematically:
    # the simulated plant sees it as fixed within a step)
    t, chunk = 0.0, sim.config.control_period if movers else 0.1
    progress = 0.0
    with frozen_heap():
        while t < duration - 1e-12:
            if movers:
                place_moved_frames(sim, movers, simulator.get_mutable_context(),
                                   sim.obstacle_source.mover_motion(t)[0])
            t = min(t + chunk, duration)
            simulator.AdvanceTo(t)
            if on_progress is not None and t >= progress + 0.1 - 1e-9:
                progress = t
                on_progress(t)
    # the periodic loggers' sample at t = duration is due after the last step
    sim.diagram.ForcedPublish(simulator.get_context())
    return simulator, sim.logs(simulator)


def place_moved_frames(sim, movers, root, positions) -> None:
    """The moved world frames of the simulated plant (``movers``:
    :func:`moved_frames`) with their origins at ``positions`` (M, 3)."""
    from pydrake.math import RigidTransform

    context = sim.plant.GetMyMutableContextFromRoot(root)
    for (frame, R), x in zip(movers, positions):
        frame.SetPoseInParentFrame(context, RigidTransform(R, x))


def pace_to_real_time(t: float, wall0: float, clock=time.perf_counter, sleep=time.sleep):
    """Wait until ``t`` seconds of wall time have passed since ``wall0``."""
    ahead = t - (clock() - wall0)
    if ahead > 0:
        sleep(ahead)

