"""A simulated depth camera for :class:`~drake_pbds.core.point_cloud.PointCloudObstacles`:
Drake's ``RgbdSensor`` (added by Drake's own ``ApplyCameraConfig`` from a
``CameraConfig``, with the render engine it names, e.g. ``RenderEngineVtk``,
which renders headless without a GPU) and ``DepthImageToPointCloud``, whose
``point_cloud`` output (world frame) feeds the controller's input of that
name. The sensor renders when its image is evaluated: with only the
controller's camera update reading it, once per camera frame.

Rendering cost. VTK's software rasteriser (Mesa's llvmpipe) here takes about 30 ms for the
iiwa's visual glTF meshes and about 2 ms per tessellated sphere or capsule,
but ~3 ms for a scene of boxes: the cost is the triangle count.
:func:`use_perception_hulls` gives a model's bodies low-polygon perception
geometry instead (each visual mesh's convex hull on at most ``vertices``
of its hull's vertices, chosen farthest-first), which the camera sees
while Meshcat keeps the visual meshes.
"""

from __future__ import annotations

import numpy as np
from pydrake.geometry import (
    Convex,
    GeometryInstance,
    Mesh,
    PerceptionProperties,
    RenderLabel,
    Rgba,
    Role,
)
from pydrake.common.value import AbstractValue
from pydrake.lcm import DrakeLcm
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.perception import DepthImageToPointCloud
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ApplyCameraConfig, CameraConfig, PixelType

NO_LCM = "memq://null"  # Drake's LCM URL that opts a camera out of publishing


def perception_properties(label: int = 1, rgba=(0.6, 0.6, 0.6, 1.0)) -> PerceptionProperties:
    """The properties a geometry needs to be seen by a render engine."""
    props = PerceptionProperties()
    props.AddProperty("label", "id", RenderLabel(label))
    props.AddProperty("phong", "diffuse", Rgba(*rgba))
    return props


def farthest_points(points: np.ndarray, count: int) -> np.ndarray:
    """``count`` of the rows of ``points`` (N x 3), each the farthest from
    those chosen before (the first row first): a spread-out subset."""
    chosen = [0]
    gap = np.linalg.norm(points - points[0], axis=1)
    for _ in range(min(count, len(points)) - 1):
        i = int(np.argmax(gap))
        chosen.append(i)
        gap = np.minimum(gap, np.linalg.norm(points - points[i], axis=1))
    return points[chosen]


def low_poly_hull(shape: Mesh, vertices: int) -> Convex:
    """The convex hull of ``shape`` on at most ``vertices`` of its hull's
    vertices (inside the true hull)."""
    hull = Convex(shape.source(), shape.scale3()).GetConvexHull()
    points = np.array([hull.vertex(i) for i in range(hull.num_vertices())])
    return Convex(np.asfortranarray(farthest_points(points, vertices).T), "perception hull")


def use_perception_hulls(plant: MultibodyPlant, scene_graph, model_instance,
                         vertices: int = 32) -> int:
    """Replace the perception role of ``model_instance``'s mesh geometries
    by low-polygon convex hulls (:func:`low_poly_hull`) on the same frames:
    what a camera sees of the model, at a fraction of the rendering cost.
    Returns how many were replaced. Call before the Diagram is built."""
    inspector, source = scene_graph.model_inspector(), plant.get_source_id()
    replaced = 0
    for body_index in plant.GetBodyIndices(model_instance):
        frame = plant.GetBodyFrameIdOrThrow(body_index)
        for gid in inspector.GetGeometries(frame, Role.kPerception):
            shape = inspector.GetShape(gid)
            if not isinstance(shape, Mesh):
                continue
            hull = GeometryInstance(inspector.GetPoseInFrame(gid),
                                    low_poly_hull(shape, vertices),
                                    f"{inspector.GetName(gid)}_perception_hull")
            new = scene_graph.RegisterGeometry(source, frame, hull)
            scene_graph.AssignRole(source, new, perception_properties())
            scene_graph.RemoveRole(source, gid, Role.kPerception)
            replaced += 1
    return replaced


def add_depth_camera(builder, plant: MultibodyPlant, scene_graph, config: CameraConfig):
    """Add the camera ``config`` describes (Drake's ``ApplyCameraConfig``,
    LCM off; it adds the render engine if the SceneGraph has none of that
    name) and a ``DepthImageToPointCloud`` of its depth image, posed by the
    sensor's body pose: ``(sensor, to_cloud)``; ``to_cloud``'s
    ``point_cloud_output_port()`` is the cloud in the world frame (NaN where
    nothing is within the depth range)."""
    if not config.depth:
        raise ValueError(f"add_depth_camera: camera {config.name!r} has depth: false")
    ApplyCameraConfig(config=config, builder=builder, plant=plant, scene_graph=scene_graph,
                      lcm=DrakeLcm(NO_LCM))
    sensor = builder.GetMutableSubsystemByName(f"rgbd_sensor_{config.name}")
    _, depth = config.MakeCameras()
    to_cloud = builder.AddSystem(DepthImageToPointCloud(depth.core().intrinsics(),
                                                        PixelType.kDepth32F))
    to_cloud.set_name(f"point_cloud_{config.name}")
    builder.Connect(sensor.GetOutputPort("depth_image_32f"), to_cloud.depth_image_input_port())
    builder.Connect(sensor.GetOutputPort("body_pose_in_world"),
                    to_cloud.camera_pose_input_port())
    return sensor, to_cloud


def capsule_hull(radius: float, length: float, around: int = 12, rings: int = 3) -> Convex:
    """A low-polygon Convex inscribed in the capsule (axis z, ``length``
    between the hemispheres' centres): ``around`` points on each of
    ``rings`` latitude circles per hemisphere, and the poles. Its surface
    is within radius (1 - cos(pi / around) cos(pi / (4 rings))) of the
    capsule's (2.4 mm for 4 cm, 12, 3)."""
    phi = np.linspace(0.0, 2.0 * np.pi, around, endpoint=False)
    points = []
    for sign in (1.0, -1.0):
        for lat in np.linspace(0.0, np.pi / 2, rings, endpoint=False):
            z = sign * (length / 2 + radius * np.sin(lat))
            rho = radius * np.cos(lat)
            points += [(rho * np.cos(a), rho * np.sin(a), z) for a in phi]
        points.append((0.0, 0.0, sign * (length / 2 + radius)))
    return Convex(np.asfortranarray(np.array(points).T), "capsule hull")


class MovingGeometry(LeafSystem):
    """Shapes that follow scripted paths, registered with ``scene_graph``
    under a source of their own (not bodies of any plant, so no controller
    model holds them): each ``(name, shape, perception_shape, path, R_WG)``
    is posed at ``path.value(t)`` (a 3-row Drake Trajectory) with the fixed
    rotation ``R_WG``; ``shape`` gets the illustration role (Meshcat),
    ``perception_shape`` the perception role (cameras). The output
    ``geometry_pose`` is connected to the SceneGraph here. ``poses(t)``
    gives the world poses, e.g. to measure against the true shapes."""

    def __init__(self, builder, scene_graph, bodies, rgba=(0.9, 0.6, 0.4, 1.0)):
        super().__init__()
        from pydrake.geometry import FramePoseVector, GeometryFrame, IllustrationProperties

        self._source = scene_graph.RegisterSource("moving_geometry")
        self.bodies, self._frames = list(bodies), []
        for name, shape, seen, path, R in self.bodies:
            frame = scene_graph.RegisterFrame(self._source, GeometryFrame(name))
            ill = IllustrationProperties()
            ill.AddProperty("phong", "diffuse", Rgba(*rgba))
            g = scene_graph.RegisterGeometry(self._source, frame,
                                             GeometryInstance(RigidTransform(), shape, name))
            scene_graph.AssignRole(self._source, g, ill)
            g = scene_graph.RegisterGeometry(self._source, frame,
                                             GeometryInstance(RigidTransform(), seen,
                                                              f"{name}_perception"))
            scene_graph.AssignRole(self._source, g, perception_properties(2, rgba))
            self._frames.append(frame)
        self.DeclareAbstractOutputPort("geometry_pose",
                                       lambda: AbstractValue.Make(FramePoseVector()),
                                       self._calc)
        builder.AddSystem(self)
        self.set_name("moving_geometry")
        builder.Connect(self.get_output_port(), scene_graph.get_source_pose_port(self._source))

    def poses(self, t: float) -> list:
        return [RigidTransform(R, path.value(t).reshape(3)) for _, _, _, path, R in self.bodies]

    def _calc(self, context, out):
        poses = out.get_mutable_value()
        poses.clear()
        for frame, X in zip(self._frames, self.poses(context.get_time())):
            poses.set_value(frame, X)
