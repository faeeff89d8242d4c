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

from drake_pbds.scenario import tree_schema as ts

CAMERA_TASK = "camera"  # the tree task the camera's balls feed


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
    sensor: CameraConfig = dc.field(default_factory=default_sensor)
    voxel_size: float = 0.04
    robot_margin: float = 0.03
    obstacle_speed: float = 0.5
    reach: float = 0.4
    max_balls: int = 48
    perception_vertices: int = 32
    activation: float = 0.15
    a: float = 1.0
    b: float = 3.0
    weight: float = 1.0
    length_scale: float = 1.0
    clearance: ts.ClearanceConfig = dc.field(default_factory=ts.ClearanceConfig)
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
