"""The controller diagram of ``drake-pbds control`` (:func:`build_controller`)::

    IIWA_STATUS -> LcmSubscriberSystem -> IiwaStatusReceiver -> StatusWatchdog
        -> estimated_state -> pbds_qp_controller (diagram.add_scenario_controller)
        -> actuation -> TorqueCommand -> IiwaCommandSender (torque_only)
        -> LcmPublisherSystem -> IIWA_COMMAND

Why it is wired so: :mod:`drake_pbds.hardware.lcm_control`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from drake import lcmt_iiwa_command, lcmt_iiwa_status
from pydrake.geometry import SceneGraph
from pydrake.manipulation import IiwaCommandSender, IiwaControlMode, IiwaDriver, IiwaStatusReceiver
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, TriggerType
from pydrake.systems.lcm import LcmPublisherSystem, LcmSubscriberSystem
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput
from pydrake.systems.rendering import MultibodyPositionToGeometryPose

from drake_pbds.hardware.driver import COMMAND_CHANNEL, STATUS_CHANNEL, watchdog_timeout
from drake_pbds.hardware.systems import StatusWatchdog, TorqueCommand, _stderr
from drake_pbds.scenario.config import ScenarioConfig
from drake_pbds.scenario.diagram import ScenarioController, add_scenario_controller, make_plant
from drake_pbds.scenario.geometry import Geometry
from drake_pbds.scenario.scene import Scene, resolve


@dataclass
class LcmController:
    """A built controller diagram and its parts (:func:`build_controller`)."""

    config: ScenarioConfig
    driver: IiwaDriver
    diagram: object
    lcm: object
    scenario: ScenarioController
    geometry: Geometry
    status_subscriber: LcmSubscriberSystem
    watchdog: StatusWatchdog
    command: TorqueCommand
    publisher: LcmPublisherSystem       # the command
    hold_publisher: LcmPublisherSystem  # zero torque
    loggers: dict = field(default_factory=dict)
    meshcat: object = None
    visual_plant: MultibodyPlant | None = None  # kept alive for the Meshcat scene

    @property
    def period(self) -> float:
        return self.config.control_period

    def simulator(self) -> Simulator:
        sim = Simulator(self.diagram)
        sim.Initialize()
        return sim


def build_controller(config: ScenarioConfig, driver: IiwaDriver, lcm, meshcat=None,
                     file: str = "<config>", log_period: float | None = None,
                     log=_stderr, task_parameters=None) -> LcmController:
    """The scenario's controller, talking LCM on ``lcm`` (not pumped by the
    diagram: :func:`~drake_pbds.hardware.loop.advance` does it). With
    ``meshcat``, the robot at its last accepted status and the scenario's
    scene; with ``log_period``, loggers of the QP's ``diagnostics`` and
    acceleration (``qdd_qp``), the watchdog's ``mode`` and the ``torque``
    command at that period; ``task_parameters(builder)`` (e.g.
    :func:`drake_pbds.analysis.interactive.live_controls`) drives the
    controller's task parameters."""
    scene = resolve(config, file)
    builder = DiagramBuilder()
    made = add_scenario_controller(builder, scene)
    if task_parameters is not None:
        builder.Connect(task_parameters(builder), made.controller.task_parameters_input)
    status = builder.AddSystem(LcmSubscriberSystem.Make(STATUS_CHANNEL, lcmt_iiwa_status, lcm,
                                                        use_cpp_serializer=True))
    watchdog = _add_watchdog(builder, status, made, driver, config.control_period, log)
    command = builder.AddSystem(TorqueCommand(made.model, made.nominal_limits.tau_max,
                                              config.control_period))
    builder.Connect(made.controller.actuation_output, command.GetInputPort("actuation"))
    for port in ("measured_state", "mode"):
        builder.Connect(watchdog.GetOutputPort(port), command.GetInputPort(port))
    n = made.q0.size
    command_pub = _add_publisher(builder, lcm, "command", command.GetOutputPort("torque"), n)
    zero = builder.AddNamedSystem("zero_torque", ConstantVectorSource(np.zeros(n)))
    hold_pub = _add_publisher(builder, lcm, "hold", zero.get_output_port(), n)
    loggers = {} if log_period is None else {
        name: LogVectorOutput(port, builder, log_period)
        for name, port in (("diagnostics", made.controller.diagnostics_output),
                           ("qdd_qp", made.controller.outputs["qp_acceleration"]),
                           ("mode", watchdog.GetOutputPort("mode")),
                           ("torque", command.GetOutputPort("torque")))}
    visual = None if meshcat is None else _add_view(builder, scene, watchdog, meshcat)
    return LcmController(config, driver, builder.Build(), lcm, made, scene.geometry, status,
                         watchdog, command, command_pub, hold_pub, loggers, meshcat, visual)


def _add_watchdog(builder, status, made: ScenarioController, driver: IiwaDriver,
                  period: float, log) -> StatusWatchdog:
    """The status decoded, through the watchdog, to the controller's state."""
    receiver = builder.AddSystem(IiwaStatusReceiver(made.q0.size))
    builder.Connect(status.get_output_port(), receiver.get_input_port())
    watchdog = builder.AddSystem(StatusWatchdog(made.nominal_limits, made.q0, period,
                                                watchdog_timeout(driver),
                                                driver.lcm_status_period, log))
    for port in ("time_measured", "position_measured", "velocity_estimated"):
        builder.Connect(receiver.GetOutputPort(port), watchdog.GetInputPort(port))
    builder.Connect(watchdog.GetOutputPort("estimated_state"), made.controller.state_input)
    return watchdog


def _add_publisher(builder, lcm, name: str, torque_port, n: int) -> LcmPublisherSystem:
    """A torque_only command sender and its publisher, published when forced
    (the loop decides when: :func:`~drake_pbds.hardware.loop.control_step`)."""
    sender = builder.AddNamedSystem(f"{name}_sender",
                                    IiwaCommandSender(n, IiwaControlMode.kTorqueOnly))
    builder.Connect(torque_port, sender.get_torque_input_port())
    pub = builder.AddNamedSystem(f"{name}_publisher", LcmPublisherSystem.Make(
        COMMAND_CHANNEL, lcmt_iiwa_command, lcm, use_cpp_serializer=True,
        publish_triggers={TriggerType.kForced}))
    builder.Connect(sender.get_output_port(), pub.get_input_port())
    return pub


def _add_view(builder, scene: Scene, watchdog: StatusWatchdog, meshcat) -> MultibodyPlant:
    """Meshcat's robot, posed by the last accepted status, in the scene: a
    plant only for its geometry (returned, to be kept alive)."""
    from drake_pbds.analysis.visualization import add_meshcat

    scene_graph = builder.AddSystem(SceneGraph())
    visual = MultibodyPlant(0.0)
    visual.RegisterAsSourceForSceneGraph(scene_graph)
    make_plant(scene.config, visual, payload=False, file=scene.file)
    to_pose = builder.AddSystem(MultibodyPositionToGeometryPose(visual,
                                                                input_multibody_state=True))
    builder.Connect(watchdog.GetOutputPort("measured_state"), to_pose.get_input_port())
    builder.Connect(to_pose.get_output_port(),
                    scene_graph.get_source_pose_port(visual.get_source_id()))
    add_meshcat(builder, scene_graph, meshcat, scene.geometry)
    return visual
