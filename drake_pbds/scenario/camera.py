"""A scenario's depth camera (its ``camera:`` section): the sensor (Drake's
own ``CameraConfig``), how its cloud becomes obstacles
(:class:`~drake_pbds.core.point_cloud.PointCloudSettings`), the barrier and
clearance rows of those obstacles (a whole-body obstacle task named
``camera`` added to the tree at its root), and bodies moving through the
cell that only the camera sees (``unknown_bodies``: capsules, e.g. a
person's forearm, never declared to the controller).

``enabled: false`` is the "off" run: the same scene, sensor and bodies,
but the cloud is not connected to the controller (it sees no ball).

No ``from __future__ import annotations``: Drake's YAML loader reads the
field types at run time.
"""

import dataclasses as dc

import numpy as np
from pydrake.geometry import Capsule
from pydrake.math import RotationMatrix
from pydrake.systems.sensors import CameraConfig

from drake_pbds.core import PointCloudSettings
from drake_pbds.scenario import tree_schema as ts

CAMERA_TASK = "camera"  # the tree task the camera's balls feed
_CLOUD = PointCloudSettings(CAMERA_TASK)  # the library's defaults


def default_sensor() -> CameraConfig:
    """320 x 240 depth only, 30 frames per second, VTK (renders headless)."""
    return CameraConfig(name="cell_camera", width=320, height=240, fps=30.0, rgb=False,
                        depth=True, renderer_name="camera_vtk",
                        renderer_class="RenderEngineVtk", z_near=0.1, z_far=4.0)


@dc.dataclass
class UnknownCapsule:
    """A capsule moving through the cell, seen by the camera only:
    ``radius`` and ``length`` (between its hemispheres' centres, m), its
    centre at t = 0 (``center``, m) and ``path`` (as a whole-body ball's:
    ``!Static``, ``!Linear``, ``!Circle``), its ``axis`` (world direction)
    fixed."""

    name: str = "forearm"
    radius: float = 0.04
    length: float = 0.25
    center: list[float] = dc.field(default_factory=list, metadata=ts.REQUIRED)
    axis: list[float] = dc.field(default_factory=lambda: [1.0, 0.0, 0.0])
    path: ts.PathConfig = dc.field(default_factory=ts.Static)


@dc.dataclass
class CameraSection:
    """The ``camera:`` section (README "The depth camera")."""

    enabled: bool = True
    """False: the "off" run, the same scene without the cloud in the controller."""
    sensor: CameraConfig = dc.field(default_factory=default_sensor)
    """Drake's camera config (pose ``X_PB``, image size, fps, depth range)."""
    voxel_size: float = _CLOUD.voxel_size
    """m: the voxels' edge; one ball per occupied voxel."""
    robot_margin: float = _CLOUD.robot_margin
    """m: a point this close to the robot's collision model is the robot's."""
    obstacle_speed: float = _CLOUD.obstacle_speed
    """m/s: the fastest the seen bodies move (the balls cover one frame of it)."""
    reach: float = _CLOUD.reach
    """m: voxels farther from the robot are dropped."""
    max_balls: int = _CLOUD.max_balls
    """The nearest this many voxels are the balls."""
    perception_vertices: int = 32
    """The camera sees each robot mesh as its hull on this many vertices (0: the mesh)."""
    activation: float = 0.12
    """m: ball-body pairs within this are barrier leaves (and clearance rows)."""
    a: float = ts.WholeBodyObstacles.a
    b: float = ts.WholeBodyObstacles.b
    weight: float = ts.WholeBodyObstacles.weight
    length_scale: float = ts.WholeBodyObstacles.length_scale
    """m: the barrier exp(a / (b (d/L)^b)) on each pair, as !WholeBodyObstacles."""
    clearance: ts.ClearanceConfig = dc.field(default_factory=ts.ClearanceConfig)
    """The QP's hard clearance rows of the balls."""
    unknown_bodies: list[UnknownCapsule] = dc.field(default_factory=list)


def capsule_ball(body: UnknownCapsule) -> ts.MovingBall:
    """The capsule's centre as a whole-body ball (for its path's checks
    and trajectory)."""
    return ts.MovingBall(center=list(body.center), radius=body.radius, path=body.path)


def capsule_rotation(axis) -> RotationMatrix:
    """A rotation taking the capsule's z-axis (Drake's) to ``axis``."""
    z = np.asarray(axis, float) / np.linalg.norm(axis)
    return RotationMatrix.MakeFromOneVector(z, 2)


def capsule_shape(body: UnknownCapsule) -> Capsule:
    return Capsule(body.radius, body.length)
