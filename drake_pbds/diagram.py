"""Turn one ScenarioConfig into a Drake Diagram and simulate it.

The diagram (paper Fig. 1): the simulated iiwa14 ``MultibodyPlant`` (discrete,
with SceneGraph) -> ``PbdsController`` -> ``QpInverseDynamicsController`` ->
plant actuation, the controllers sharing a ``RobotModel`` built on a second
plant (the MODEL block: no payload, masses optionally scaled), plus vector
loggers at the control period and, optionally, Meshcat.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.multibody.tree import SpatialInertia
from pydrake.solvers import Solve
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from drake_pbds.config import ConfigError, ScenarioConfig, validate
from drake_pbds.kinematics import RobotModel, add_robot
from drake_pbds.observer import DisturbanceObserver
from drake_pbds.qp import InverseDynamicsQp, QpLimits
from drake_pbds.scenario import EE, Geometry, build_tree, geometry
from drake_pbds.systems import PbdsController, QpInverseDynamicsController

PAYLOAD_RADIUS = 0.03  # m, the unmodelled payload's extent at the tool point

LOGGED = {
    # log name: (system, output port); the PBDS outputs are logged through the
    # QP's ``reference`` port so that a logger never evaluates the tree itself.
    "state": ("plant", None),
    "tau": ("qp", "actuation"),
    "qdd_qp": ("qp", "qp_acceleration"),
    "reference": ("qp", "reference"),
    "diagnostics": ("qp", "diagnostics"),
}


@dataclass
class Simulation:
    """A built scenario: the diagram, its parts and its initial joints."""

    config: ScenarioConfig
    diagram: object
    plant: MultibodyPlant
    robot: object  # model instance
    model: RobotModel
    pbds: PbdsController
    qp: QpInverseDynamicsController
    geometry: Geometry
    q0: np.ndarray
    limits: QpLimits
    nominal_limits: QpLimits
    loggers: dict = field(default_factory=dict)
    meshcat: object = None

    def simulator(self) -> Simulator:
        sim = Simulator(self.diagram)
        ctx = self.plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
        self.plant.SetPositions(ctx, self.robot, self.q0)
        self.plant.SetVelocities(ctx, self.robot, np.zeros_like(self.q0))
        sim.Initialize()
        return sim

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
        return out


def make_plant(config: ScenarioConfig, plant: MultibodyPlant, payload: bool,
               file: str = "<config>"):
    """Add and weld the robot (and the payload, if asked) and finalize."""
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
    plant.Finalize()
    return robot


def plant_limits(plant: MultibodyPlant, config: ScenarioConfig, scaled: bool) -> QpLimits:
    q = config.qp
    tau = plant.GetEffortUpperLimits() * (q.torque_scale if scaled else 1.0)
    vel = plant.GetVelocityUpperLimits() * (q.velocity_scale if scaled else 1.0)
    acc = np.asarray(q.acceleration_limit, float)
    if acc.size != plant.num_velocities():
        raise ConfigError(f"qp.acceleration_limit: needs {plant.num_velocities()} numbers, "
                          f"got {acc.size}")
    return QpLimits(tau, acc, vel, plant.GetPositionLowerLimits(),
                    plant.GetPositionUpperLimits(), q.braking_fraction * acc)


def initial_joints(plant: MultibodyPlant, config: ScenarioConfig, geo: Geometry) -> np.ndarray:
    """Joints from the config, or IK: tool point at the start, z-axis at the centre."""
    n = plant.num_positions()
    if config.initial.q:
        q0 = np.asarray(config.initial.q, float)
        if q0.size != n:
            raise ConfigError(f"initial.q: needs {n} numbers, got {q0.size}")
        return q0
    seed = np.asarray(config.initial.ik_seed, float)
    if seed.size != n:
        raise ConfigError(f"initial.ik_seed: needs {n} numbers, got {seed.size}")
    frame = plant.GetFrameByName(config.robot.tool_frame)
    ik = InverseKinematics(plant)
    tol = 1e-6
    ik.AddPositionConstraint(frame, np.asarray(config.robot.tool_offset, float),
                             plant.world_frame(), geo.start - tol, geo.start + tol)
    inward = geo.sphere.center - geo.start
    ik.AddAngleBetweenVectorsConstraint(plant.world_frame(), inward / np.linalg.norm(inward),
                                        frame, np.array([0.0, 0.0, 1.0]), 0.0, 1e-4)
    prog = ik.get_mutable_prog()
    prog.AddQuadraticErrorCost(np.eye(n), seed, ik.q())
    prog.SetInitialGuess(ik.q(), seed)
    result = Solve(prog)
    if not result.is_success():
        raise ConfigError(f"start: inverse kinematics cannot reach the start pose "
                          f"{np.round(geo.start, 4).tolist()} with the tool axis at the centre "
                          f"(seed initial.ik_seed = {seed.tolist()})")
    return result.GetSolution(ik.q())


def build(config: ScenarioConfig, meshcat=None, file: str = "<config>",
          state_filter=None, applied_force=None) -> Simulation:
    """Build the closed-loop diagram of one scenario (validated first).

    Optional hooks for disturbance tests (:mod:`drake_pbds.disturbances`),
    each a callable that takes the simulated plant and returns a System to
    add: ``state_filter`` (one vector input, one vector output, both of the
    state's size) is inserted between the plant's state output and the
    controllers' ``estimated_state`` inputs (the loggers still log the true
    state); ``applied_force``'s first output port (a list of
    ``ExternallyAppliedSpatialForce``) drives the plant's applied spatial
    force input.
    """
    validate(config, file)
    geo = geometry(config, file)
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=config.time_step)
    robot = make_plant(config, plant, payload=True, file=file)

    controller_plant = MultibodyPlant(0.0)
    make_plant(config, controller_plant, payload=False, file=file)
    model = RobotModel(controller_plant, config.robot.tool_frame, config.robot.tool_offset,
                       config.robot.controller_mass_scale)
    q0 = initial_joints(controller_plant, config, geo)
    limits = plant_limits(controller_plant, config, scaled=True)
    model.set_state(q0, np.zeros_like(q0))
    need = np.abs(model.gravity_torque())
    if np.any(need > limits.tau_max):
        j = int(np.argmax(need / limits.tau_max))
        nominal = controller_plant.GetEffortUpperLimits()[j]
        raise ConfigError(f"{file}: qp.torque_scale: {config.qp.torque_scale:g} leaves joint "
                          f"{j + 1} {limits.tau_max[j]:.3g} N m, but holding the arm at its "
                          f"start against gravity takes {need[j]:.3g} N m "
                          f"({need[j] / nominal:.1%} of its limit)")
    tree = build_tree(config, model, geo, limits.q_min, limits.q_max, posture=q0)
    try:
        pbds = builder.AddSystem(PbdsController(model, tree, config.qp.tracked_node))
    except ValueError as err:
        raise ConfigError(f"{file}: qp.tracked_node: {err}") from None
    pbds.set_name("pbds")
    try:
        qp = InverseDynamicsQp(model.nq, pbds.m, limits, config.control_period,
                               config.qp.q_weight, config.qp.r_weight, config.qp.slack_weight,
                               config.qp.osqp)
    except ValueError as err:
        raise ConfigError(f"{file}: qp.osqp: {err}") from None
    tc = config.qp.disturbance_time_constant
    observer = DisturbanceObserver(model.nq, config.control_period, tc) if tc > 0 else None
    qpc = builder.AddSystem(QpInverseDynamicsController(model, qp, config.control_period,
                                                        observer, initial_q=q0))
    qpc.set_name("qp")

    state = plant.get_state_output_port(robot)
    estimated = state
    if state_filter is not None:
        filt = builder.AddSystem(state_filter(plant))
        builder.Connect(state, filt.get_input_port(0))
        estimated = filt.get_output_port(0)
    builder.Connect(estimated, pbds.GetInputPort("estimated_state"))
    builder.Connect(estimated, qpc.GetInputPort("estimated_state"))
    if applied_force is not None:
        push = builder.AddSystem(applied_force(plant))
        builder.Connect(push.get_output_port(0), plant.get_applied_spatial_force_input_port())
    for name in ("desired_acceleration", "task_acceleration", "task_jacobian", "task_bias",
                 "task_metric"):
        builder.Connect(pbds.GetOutputPort(name), qpc.GetInputPort(name))
    builder.Connect(qpc.GetOutputPort("actuation"), plant.get_actuation_input_port(robot))

    systems = {"plant": plant, "qp": qpc, "pbds": pbds}
    loggers = {}
    for name, (owner, port) in LOGGED.items():
        out = state if port is None else systems[owner].GetOutputPort(port)
        loggers[name] = LogVectorOutput(out, builder, config.control_period)
        loggers[name].set_name(f"log_{name}")
    if meshcat is not None:
        from drake_pbds.visualization import add_meshcat
        add_meshcat(builder, scene_graph, meshcat, geo)
    diagram = builder.Build()
    return Simulation(config, diagram, plant, robot, model, pbds, qpc, geo, q0, limits,
                      plant_limits(controller_plant, config, scaled=False), loggers, meshcat)


def simulate(sim: Simulation, duration: float | None = None, on_progress=None):
    """Run the closed loop; returns (simulator, logs). ``on_progress(t)`` is
    called about every 0.1 s of simulated time."""
    duration = sim.config.duration if duration is None else duration
    simulator = sim.simulator()
    t, chunk = 0.0, 0.1
    while t < duration - 1e-12:
        t = min(t + chunk, duration)
        simulator.AdvanceTo(t)
        if on_progress is not None:
            on_progress(t)
    # the periodic loggers' sample at t = duration is due after the last step
    sim.diagram.ForcedPublish(simulator.get_context())
    return simulator, sim.logs(simulator)
