"""The scenario's depth camera in the diagram (:mod:`drake_pbds.scenario.camera`
is its schema): the tree's ``camera`` task, the controller's
:class:`~drake_pbds.core.point_cloud.PointCloudSettings`, and in the
simulated world the bodies only the camera sees, low-polygon perception
hulls of the robot, the sensor and its cloud, wired to the controller's
``point_cloud`` input unless ``camera.enabled`` is false (the "off" run).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.systems.primitives import LogVectorOutput

from drake_pbds.core import (
    ClearanceConstraints,
    MovingGeometry,
    PointCloudSettings,
    SceneRobotModel,
    WholeBodyObstacles,
    add_depth_camera,
    make_scene_plant,
    capsule_hull,
    use_perception_hulls,
)
from drake_pbds.scenario.camera import (
    CAMERA_TASK,
    CameraSection,
    capsule_ball,
    capsule_rotation,
    capsule_shape,
)
from drake_pbds.scenario.errors import ConfigError


def camera_settings(section: CameraSection) -> PointCloudSettings:
    """The controller's cloud-to-balls settings of a ``camera:`` section."""
    return PointCloudSettings(CAMERA_TASK, 1.0 / section.sensor.fps, section.voxel_size,
                              section.robot_margin, section.obstacle_speed, section.reach,
                              int(section.max_balls))


def camera_clearance(section: CameraSection) -> ClearanceConstraints | None:
    """The QP's clearance rows of the camera's balls (None when disabled)."""
    return section.clearance.constraints(CAMERA_TASK) if section.clearance.enabled else None


def known_model(config, file: str = "<config>"):
    """The controller's robot with every collision geometry, its anchored
    base included: what the camera's points are told apart from."""
    from drake_pbds.scenario.robot import make_plant

    # make_scene_plant keeps the anchored geometry (the base): all the camera may see of the robot
    diagram, plant = make_scene_plant(
        lambda p: make_plant(config, p, payload=False, file=file, finalize=False))
    return SceneRobotModel(diagram, plant, config.robot.tool_frame)


def add_camera_task(tree, model, section: CameraSection, file: str = "<config>") -> None:
    """The camera's whole-body obstacle task (no ball until a frame comes)
    at the tree's root; ConfigError for a model without collision geometry
    (its own points could not be told apart, nor kept away from)."""
    if not len(model.geometry):
        raise ConfigError(f"{file}: robot.model_url: the camera needs a robot model with "
                          f"collision geometry (e.g. package://drake_models/iiwa_description/"
                          f"urdf/iiwa14_spheres_dense_collision.urdf)")
    tree.add_task(tree.root.name, WholeBodyObstacles(
        model, activation=section.activation, a=section.a, b=section.b,
        weight=section.weight, length_scale=section.length_scale, name=CAMERA_TASK))


@dataclass
class CameraRig:
    """What :func:`add_camera` added: the sensor, its cloud, the unknown
    bodies (``bodies.poses(t)``) and the camera's loggers."""

    section: CameraSection
    sensor: object
    to_cloud: object
    bodies: MovingGeometry | None
    loggers: dict


def add_camera(builder, plant, robot, scene_graph, section: CameraSection, controller,
               duration: float, file: str = "<config>") -> CameraRig:
    """Add the camera, the unknown bodies and the robot's perception hulls
    to the simulated world, its cloud to the controller (when enabled), and
    loggers of the camera's balls and status at the camera period."""
    from drake_pbds.scenario.obstacle_paths import balls_trajectory

    if section.perception_vertices:  # 0: the camera sees the model's own visual meshes
        use_perception_hulls(plant, scene_graph, robot, int(section.perception_vertices))
    bodies = None
    if section.unknown_bodies:
        bodies = MovingGeometry(builder, scene_graph, [
            (b.name, capsule_shape(b), capsule_hull(b.radius, b.length),
             balls_trajectory([capsule_ball(b)], duration), capsule_rotation(b.axis))
            for b in section.unknown_bodies])
    try:
        sensor, to_cloud = add_depth_camera(builder, plant, scene_graph, section.sensor)
    except (RuntimeError, ValueError) as err:
        raise ConfigError(f"{file}: camera.sensor: {str(err).splitlines()[0]}") from None
    loggers = {}
    if section.enabled:
        builder.Connect(to_cloud.point_cloud_output_port(), controller.point_cloud_input)
        period = 1.0 / section.sensor.fps
        for name in ("obstacle_centers", "camera_status"):
            loggers[name] = LogVectorOutput(controller.outputs[name], builder, period)
            loggers[name].set_name(f"log_{name}")
    return CameraRig(section, sensor, to_cloud, bodies, loggers)


def camera_logs(rig: CameraRig, root_context, t: np.ndarray) -> dict:
    """The camera's logs: ``camera_t``, ``camera_centers`` (frames, balls,
    3; NaN rows past each frame's balls), ``camera_status``; and the
    unknown bodies' poses at the control samples ``t``
    (``unknown_body_poses``: (T, bodies, 4, 4))."""
    out = {}
    for name, logger in rig.loggers.items():
        log = logger.FindLog(root_context)
        out["camera_t"] = log.sample_times().copy()
        data = log.data().T.copy()
        out["camera_centers" if name == "obstacle_centers" else name] = (
            data.reshape(len(data), -1, 3) if name == "obstacle_centers" else data)
    if rig.bodies is not None:
        out["unknown_body_poses"] = np.array([[X.GetAsMatrix4() for X in rig.bodies.poses(ti)]
                                              for ti in t])
    return out


def check_sees_something(sim, file: str) -> None:
    """ConfigError when the camera's first frame at the start holds no
    point (pointed away, or everything outside its depth range)."""
    rig = sim.camera
    context = sim.diagram.CreateDefaultContext()
    plant_context = sim.plant.GetMyMutableContextFromRoot(context)
    sim.plant.SetPositions(plant_context, sim.robot, sim.q0)
    cloud = rig.to_cloud.point_cloud_output_port().Eval(
        sim.diagram.GetSubsystemContext(rig.to_cloud, context))
    if not np.isfinite(cloud.xyzs()).all(axis=0).any():
        s = rig.section.sensor
        raise ConfigError(
            f"{file}: camera.sensor: the camera sees nothing at the start (no surface within "
            f"its depth range z_near..z_far = [{s.z_near:g}, {s.z_far:g}] m in its {s.width} x "
            f"{s.height} image): point it (X_PB) at the robot's workspace")
