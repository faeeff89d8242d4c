"""The station diagram of ``drake-pbds station`` (:func:`build_station`):
the simulated iiwa as Drake's ``BuildIiwaControl`` wires it, a
MultibodyPlant, ``SimIiwaDriver`` and the iiwa's two LCM messages, from the
scenario's ``IiwaDriver`` config. Conventions:
:mod:`drake_pbds.hardware.lcm_control`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.manipulation import BuildIiwaControl, IiwaDriver
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.lcm import LcmSubscriberSystem
from pydrake.systems.primitives import LogVectorOutput

from drake_pbds.scenario.config import ScenarioConfig
from drake_pbds.scenario.diagram import make_plant, simulator_at_rest
from drake_pbds.scenario.errors import ConfigError
from drake_pbds.scenario.geometry import Geometry
from drake_pbds.scenario.scene import resolve


@dataclass
class LcmStation:
    """A built station diagram and its parts (:func:`build_station`)."""

    config: ScenarioConfig
    driver: IiwaDriver
    diagram: object
    lcm: object
    plant: MultibodyPlant
    robot: object
    driver_plant: MultibodyPlant
    command_subscriber: LcmSubscriberSystem
    q0: np.ndarray
    geometry: Geometry
    loggers: dict = field(default_factory=dict)
    meshcat: object = None

    @property
    def period(self) -> float:
        return self.config.time_step

    def simulator(self) -> Simulator:
        """A new Simulator with the arm at rest at the scenario's start."""
        return simulator_at_rest(self.diagram, self.plant, self.robot, self.q0)


def build_station(config: ScenarioConfig, driver: IiwaDriver, lcm, meshcat=None,
                  file: str = "<config>", log_period: float | None = None) -> LcmStation:
    """The simulated iiwa (with the scenario's payload) behind Drake's
    ``BuildIiwaControl``, on ``lcm`` (pumped by
    :func:`~drake_pbds.hardware.loop.advance`). The
    driver's own model of the arm knows no payload, as a real robot's knows
    none it was not told of. With ``log_period``: loggers of the plant's
    ``state`` and the ``torque`` the driver applies."""
    scene = resolve(config, file)  # the start, and every check the controller makes
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=config.time_step)
    robot = make_plant(config, plant, payload=True, file=file)
    driver_plant = MultibodyPlant(0.0)
    make_plant(config, driver_plant, payload=False, file=file)
    if driver_plant.num_positions() != 7:
        raise ConfigError(f"{file}: robot.model_url: Drake's iiwa driver needs 7 joints, "
                          f"{config.robot.model_url} has {driver_plant.num_positions()}")
    BuildIiwaControl(builder, lcm, plant, robot, driver, driver_plant)
    name = plant.GetModelInstanceName(robot)  # BuildIiwaControl names its systems by it
    subscriber = builder.GetSubsystemByName(f"{name}_iiwa_command_subscriber")
    loggers = {}
    if log_period is not None:
        sim_driver = builder.GetSubsystemByName(name)
        for name, port in (("state", plant.get_state_output_port(robot)),
                           ("torque", sim_driver.GetOutputPort("torque_commanded"))):
            loggers[name] = LogVectorOutput(port, builder, log_period)
    if meshcat is not None:
        from drake_pbds.analysis.visualization import add_meshcat

        add_meshcat(builder, scene_graph, meshcat, scene.geometry)
    return LcmStation(config, driver, builder.Build(), lcm, plant, robot, driver_plant,
                      subscriber, scene.q0, scene.geometry, loggers, meshcat)
