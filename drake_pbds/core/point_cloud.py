"""Obstacles from a depth camera: a Drake ``PointCloud`` turned, at camera
rate, into the balls of a whole-body obstacle task
(:class:`~drake_pbds.core.whole_body.WholeBodyObstacles`: the same
approach-only barrier leaf and the same clearance rows in the QP).

A frame (one periodic update of :class:`PointCloudObstacles`, at
``settings.period``, off the control path: its result is abstract state the
1 kHz loop only reads):

1. **The robot and what the controller knows.** Each finite point's signed
   distance to the geometry of ``known_model`` (everything the controller
   knows: the robot's collision geometry with its anchored base, and a
   cell's models), from SceneGraph at the estimated state of the same
   instant (the camera renders that state): :class:`KnownGeometry` (the
   spheres' poses from SceneGraph and one compiled loop for all points;
   other shapes only for the points near enough to the robot to matter:
   a ``Box`` by SceneGraph's oriented bounding box, which is the box, any
   other shape by SceneGraph's point query where its bounding box is
   near). A point within ``robot_margin`` of it is known (the robot's visual surface lies outside
   its collision model by up to that much; 2.4 cm for the iiwa's dense
   spheres): dropped.
2. **Voxels.** ``PointCloud.VoxelizedDownSample(s)`` bins the rest into
   the cells [i s, (i + 1) s)^3 of a grid at the world origin and returns
   one centroid per occupied cell; the centroid lies in its cell, so
   ``floor(c / s)`` is the cell, and the ball is put at the cell's centre.
   A cell farther than ``reach`` from the robot cannot come within
   the activation distance before the next frame: dropped (it would cost a
   query per control step for nothing). Of the rest, the ``max_balls``
   nearest are kept.
3. **Balls.** Each kept cell is a ball at rest of radius

       r = s sqrt(3) / 2 + v_max T

   (:meth:`PointCloudSettings.radius`): the half-diagonal covers every point
   the camera returned in the cell, and v_max T (``obstacle_speed`` times
   the camera period) covers where that surface may move before the next
   frame replaces the ball.

Consistency of the two margins: the clearance rows hold a ball's surface
at d_min from the robot, so a point of the obstacle at d_min + v_max T at
least; it is not mistaken for the robot while that exceeds
``robot_margin`` (:meth:`PointCloudSettings.holds_visible`). What a single
camera cannot see (the far side of a body, what the arm occludes) is not
an obstacle; see the README's "The depth camera".
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Box
from pydrake.perception import PointCloud
from pydrake.systems.framework import LeafSystem

from drake_pbds.core.compiled import compiled, kernel
from drake_pbds.core.scene import SceneRobotModel
from drake_pbds.core.systems import declare_workspace
from drake_pbds.core.tree import TaskParameters

HALF_DIAGONAL = math.sqrt(3.0) / 2.0  # of a unit cube: its centre to a corner

CAMERA_STATUS = (
    "frames",          # camera frames processed so far
    "finite_points",   # points of this frame with a finite position
    "known_points",    # of those, dropped as the robot's (or known geometry's)
    "voxels",          # occupied voxel cells of the rest
    "far_voxels",      # cells dropped beyond reach of the robot
    "balls",           # balls passed to the obstacle task
    "update_us",       # wall time of the frame: render, cloud, downsample, balls
)


@dataclass(frozen=True)
class PointCloudSettings:
    """How :class:`PointCloudObstacles` turns a cloud into balls (module
    docstring): ``task`` the tree's whole-body obstacle task they feed,
    ``period`` (s) the camera period, ``voxel_size`` (m), ``robot_margin``
    (m) beyond the model's geometry that still counts as the robot,
    ``obstacle_speed`` (m/s) the fastest motion of what the camera sees,
    ``reach`` (m) the farthest a ball may be from the robot, ``max_balls``.
    ValueError for a bad value."""

    task: str
    period: float = 1.0 / 30.0
    voxel_size: float = 0.05
    robot_margin: float = 0.03
    obstacle_speed: float = 0.5
    reach: float = 0.4
    max_balls: int = 48

    def __post_init__(self):
        for key in ("period", "voxel_size", "reach"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"PointCloudSettings: {key} must be positive, got {value!r}")
        for key in ("robot_margin", "obstacle_speed"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"PointCloudSettings: {key} must be non-negative, got "
                                 f"{value!r}")
        if int(self.max_balls) != self.max_balls or self.max_balls < 1:
            raise ValueError(f"PointCloudSettings: max_balls must be a positive integer, got "
                             f"{self.max_balls!r}")

    @property
    def radius(self) -> float:
        """r = s sqrt(3) / 2 + v_max T, m (module docstring, step 3)."""
        return HALF_DIAGONAL * self.voxel_size + self.obstacle_speed * self.period


    def holds_visible(self, d_min: float) -> bool:
        """Whether rows holding the balls at ``d_min`` keep the obstacle's
        points beyond ``robot_margin`` (module docstring)."""
        return d_min + self.obstacle_speed * self.period > self.robot_margin


def as_cloud(points: np.ndarray) -> PointCloud:
    """A Drake PointCloud of the rows of ``points`` (K x 3)."""
    cloud = PointCloud(len(points))
    cloud.mutable_xyzs()[:] = points.T
    return cloud


def voxel_centers(cloud: PointCloud, voxel_size: float) -> np.ndarray:
    """(K, 3): the centres of the voxel cells (edge ``voxel_size``, grid at
    the origin) that hold a finite point of ``cloud``; every such point lies
    within ``voxel_size`` sqrt(3) / 2 of its cell's centre."""
    if cloud.size() == 0:
        return np.zeros((0, 3))
    down = cloud.VoxelizedDownSample(voxel_size)
    return (np.floor(down.xyzs().T / voxel_size) + 0.5) * voxel_size


@kernel
def sphere_distances(points, centers, radii, out):
    """out[k] = min over g of |points[k] - centers[g]| - radii[g]: each
    point's signed distance to the nearest of the spheres (inf without
    any); a NaN distance never wins."""
    if out.shape[0] != points.shape[0] or radii.shape[0] != centers.shape[0] \
            or points.shape[1] != 3 or centers.shape[1] != 3:
        raise ValueError("sphere_distances: sizes do not match")
    for k in range(points.shape[0]):
        best = math.inf
        for g in range(centers.shape[0]):
            dx = points[k, 0] - centers[g, 0]
            dy = points[k, 1] - centers[g, 1]
            dz = points[k, 2] - centers[g, 2]
            d = math.sqrt(dx * dx + dy * dy + dz * dz) - radii[g]
            if d < best:
                best = d
        out[k] = best


def obb_distances(obb, points: np.ndarray) -> np.ndarray:
    """(K,): each point's (K x 3) distance to an oriented box (SceneGraph's
    ``Obb``; 0 inside it), a lower bound of its distance to what the box
    holds; zeros without a box (a half-space has none)."""
    if obb is None:
        return np.zeros(len(points))
    X = obb.pose()
    local = (points - X.translation()) @ X.rotation().matrix()
    return np.linalg.norm(np.maximum(np.abs(local) - obb.half_width(), 0.0), axis=1)


class KnownGeometry:
    """The distances of points to a model's proximity geometries (every one
    the controller knows, or the robot's own: its model instances, anchored
    base included), from SceneGraph at the model's state: the spheres'
    centres from SceneGraph's poses and :func:`sphere_distances` (compiled)
    for all points, any other shape (a cell's boxes) by SceneGraph's point
    query, one point at a time, so only for the points that need it."""

    def __init__(self, model: SceneRobotModel):
        # every geometry the controller knows: the robot's, its anchored base
        # and any world model's (their points are no unknown obstacle)
        geo = model.scene_geometry
        sphere, robot = np.asarray(geo.sphere, bool), np.asarray(geo.robot, bool)
        self.sphere_ids = [g for g, s in zip(geo.ids, sphere) if s]
        self.radii = np.ascontiguousarray(geo.radius[sphere])
        self._robot_sphere = robot[sphere]
        # the other shapes: id value -> (GeometryId, whether the robot's, whether a Box)
        self._others = {g.get_value(): (g, r, isinstance(shape, Box))
                        for g, s, r, shape in zip(geo.ids, sphere, robot, geo.shapes) if not s}
        self._spheres = compiled(sphere_distances)

    def _sphere_distances(self, query, points, robot_only: bool, centers=None) -> np.ndarray:
        """(K,) least distance to the spheres (``robot_only``: the robot's);
        ``centers``: the spheres' centres at this state (None: SceneGraph's)."""
        out = np.full(len(points), np.inf)
        keep = self._robot_sphere if robot_only else np.ones(len(self.sphere_ids), bool)
        if keep.any():
            c = self.sphere_centers(query) if centers is None else centers
            self._spheres(np.ascontiguousarray(points, float), np.ascontiguousarray(c[keep]),
                          np.ascontiguousarray(self.radii[keep]), out)
        return out

    def sphere_centers(self, query) -> np.ndarray:
        """(S, 3): the spheres' centres in the world at the query's state."""
        return np.array([query.GetPoseInWorld(g).translation() for g in self.sphere_ids]
                        ).reshape(-1, 3)

    def _other_distances(self, query, points, out, which, robot_only: bool, cap: float):
        """``out`` lowered to each point's (of ``which``) distance to the
        shapes that are no spheres, where that is below ``cap``. Each shape's
        oriented bounding box (SceneGraph's ``Obb``) bounds the distance from
        below: a point farther than ``cap`` from it is not asked; a ``Box``
        is its own bounding box, so a point outside it has its distance
        there. The rest are asked, one SceneGraph query each."""
        shapes = {v: o for v, o in self._others.items() if o[1] or not robot_only}
        if not shapes:
            return out
        asked = np.flatnonzero(which)
        ask = np.zeros(len(asked), bool)
        for g, _, box in shapes.values():
            bound = obb_distances(query.ComputeObbInWorld(g), points[asked])
            if box:
                outside = bound > 0.0
                np.minimum.at(out, asked[outside], bound[outside])
                ask |= ~outside
            else:
                ask |= bound <= cap
        for k in asked[ask]:
            for r in query.ComputeSignedDistanceToPoint(points[k], cap):
                if r.id_G.get_value() in shapes and r.distance < out[k]:
                    out[k] = r.distance
        return out

    def distances(self, query, points: np.ndarray, robot_only: bool = False,
                  cap: float = math.inf, centers=None) -> np.ndarray:
        """(K,): each point's (K x 3) least signed distance to the geometries
        (``robot_only``: the robot's), m; exact where it is below ``cap``,
        else some value above ``cap``. ``centers``: :meth:`sphere_centers`
        at this state (None: asked)."""
        out = self._sphere_distances(query, points, robot_only, centers)
        return self._other_distances(query, points, out, np.ones(len(points), bool),
                                     robot_only, cap)

    def within(self, query, points: np.ndarray, margin: float, near: float,
               centers=None) -> np.ndarray:
        """(K,) bool: whether each point is within ``margin`` of a geometry;
        the shapes that are no spheres are asked only about the points
        within ``near`` of the robot's own, the others taken as not near
        them."""
        centers = self.sphere_centers(query) if centers is None else centers
        out = self._sphere_distances(query, points, False, centers)
        if not self._others:
            return out < margin
        # the robot's own distances: the same pass when every sphere is the robot's
        robot = out.copy() if self._robot_sphere.all() else \
            self._sphere_distances(query, points, True, centers)
        robot = self._other_distances(query, points, robot, np.ones(len(points), bool), True,
                                      near)
        asked = (out >= margin) & (robot <= near)
        return self._other_distances(query, points, out, asked, False, margin) < margin


class CameraFrame(NamedTuple):
    """One processed frame: the balls' ``centers`` (K x 3, world, m) and
    ``status`` (the fields of :data:`CAMERA_STATUS`)."""

    centers: np.ndarray
    status: np.ndarray


class PointCloudObstacles(LeafSystem):
    """A camera's point cloud as ball obstacles of the tree's task
    ``settings.task``, in a periodic update of its own at
    ``settings.period`` (and at initialization).

    Inputs ``point_cloud`` (a Drake ``PointCloud``, world frame; e.g.
    ``DepthImageToPointCloud``'s output; unconnected: no ball) and
    ``estimated_state`` [q, v] (the controller's). ``known_model`` (default
    ``model``): a model of the same robot whose geometry is everything the
    controller knows, its anchored base included (``make_scene_plant``
    keeps it). Outputs
    ``task_parameters`` (the task's ``centers`` and ``radii``, the balls at
    rest), ``obstacle_cloud`` (the ball centres as a ``PointCloud``, for
    Meshcat), ``obstacle_centers`` (3 ``max_balls`` numbers, NaN past the
    last ball, for logging) and ``camera_status`` (:data:`CAMERA_STATUS`).
    The frame is abstract state of the Context; the outputs depend on it
    alone, so the 1 kHz control loop does not re-render.
    """

    def __init__(self, model: SceneRobotModel, settings: PointCloudSettings,
                 known_model: SceneRobotModel | None = None):
        super().__init__()
        known_model = model if known_model is None else known_model
        if not isinstance(known_model, SceneRobotModel) or known_model.nq != model.nq:
            raise ValueError("PointCloudObstacles: the model must be a SceneRobotModel (its "
                             "plant registered with a SceneGraph, see make_scene_plant) of "
                             "the controller's robot")
        self.model, self.settings = known_model, settings
        self._known = KnownGeometry(known_model)
        self._cloud = self.DeclareAbstractInputPort("point_cloud",
                                                    AbstractValue.Make(PointCloud()))
        self._state = self.DeclareVectorInputPort("estimated_state", 2 * model.nq)
        self._workspace = declare_workspace(self, known_model)
        empty = CameraFrame(np.zeros((0, 3)), np.zeros(len(CAMERA_STATUS)))
        self._frame = self.DeclareAbstractState(AbstractValue.Make(empty))
        self.DeclarePeriodicUnrestrictedUpdateEvent(settings.period, 0.0, self._update)
        self.DeclareInitializationUnrestrictedUpdateEvent(self._update)
        frame_ticket = {self.abstract_state_ticket(self._frame)}
        self.DeclareAbstractOutputPort(
            "task_parameters", lambda: AbstractValue.Make(TaskParameters()),
            self._task_parameters, frame_ticket)
        self.DeclareAbstractOutputPort(
            "obstacle_cloud", lambda: AbstractValue.Make(PointCloud()), self._obstacle_cloud,
            frame_ticket)
        self.DeclareVectorOutputPort("obstacle_centers", 3 * settings.max_balls,
                                     self._centers_out, frame_ticket)
        self.DeclareVectorOutputPort(
            "camera_status", len(CAMERA_STATUS),
            lambda context, out: out.SetFromVector(self.frame(context).status), frame_ticket)

    def frame(self, context) -> CameraFrame:
        """The last processed frame in this system's ``context``."""
        return context.get_abstract_state(self._frame).get_value()

    def process(self, cloud: PointCloud | None, x: np.ndarray, ws) -> tuple:
        """(centres K x 3, [finite points, known points, voxels, far]) of
        ``cloud`` with the robot at state ``x`` (``ws``: a workspace of the
        model)."""
        s = self.settings
        if cloud is None or cloud.size() == 0:
            return np.zeros((0, 3)), (0, 0, 0, 0)
        xyz = cloud.xyzs()
        points = xyz[:, np.isfinite(xyz[2])].T.astype(float)  # a NaN point is NaN in all three
        ws.set_state_vector(x)
        query = ws.query()
        spheres = self._known.sphere_centers(query)
        # a point farther from the robot than reach + the half-diagonal is in
        # no voxel within reach
        unknown = points[~self._known.within(query, points, s.robot_margin,
                                              s.reach + HALF_DIAGONAL * s.voxel_size, spheres)]
        centers = voxel_centers(as_cloud(unknown), s.voxel_size)
        # exact within reach, which is all that is kept or ranked
        distance = self._known.distances(query, centers, True, s.reach, spheres)
        far = distance > s.reach
        keep = np.flatnonzero(~far)
        if len(keep) > s.max_balls:
            keep = keep[np.argsort(distance[keep], kind="stable")[:s.max_balls]]
        return centers[keep], (len(points), len(points) - len(unknown), len(centers),
                               int(far.sum()))

    def _update(self, context, state):
        t0 = time.perf_counter()
        cloud = self._cloud.Eval(context) if self._cloud.HasValue(context) else None
        x = np.array(self._state.EvalBasicVector(context).get_value())
        previous = self.frame(context)
        if not math.isfinite(float(np.sum(x))):  # no state to tell the robot apart
            centers, counts = np.zeros((0, 3)), (0, 0, 0, 0)
        else:
            centers, counts = self.process(cloud, x, self._workspace.Eval(context))
        us = (time.perf_counter() - t0) * 1e6
        status = np.array((previous.status[0] + 1, *counts, len(centers), us), float)
        state.get_mutable_abstract_state(self._frame).set_value(CameraFrame(centers, status))

    def _task_parameters(self, context, out):
        centers = self.frame(context).centers
        out.set_value(TaskParameters({self.settings.task: {
            "centers": centers, "radii": np.full(len(centers), self.settings.radius)}}))

    def _obstacle_cloud(self, context, out):
        out.set_value(as_cloud(self.frame(context).centers))

    def _centers_out(self, context, out):
        centers = self.frame(context).centers
        v = np.full(3 * self.settings.max_balls, np.nan)
        v[:centers.size] = centers.reshape(-1)
        out.SetFromVector(v)


class TaskParameterMerge(LeafSystem):
    """``count`` abstract inputs ``task_parameters_<i>`` of
    :class:`~drake_pbds.core.tree.TaskParameters` merged into one output
    ``task_parameters`` (per task, a later input's values replace an
    earlier one's of the same name);
    an unconnected input adds nothing. The output depends on the inputs
    only (not on time), so a consumer's cache holds between changes."""

    def __init__(self, count: int):
        super().__init__()
        self._inputs = [self.DeclareAbstractInputPort(f"task_parameters_{i}",
                                                      AbstractValue.Make(TaskParameters()))
                        for i in range(count)]
        self.DeclareAbstractOutputPort(
            "task_parameters", lambda: AbstractValue.Make(TaskParameters()), self._calc,
            {port.ticket() for port in self._inputs})

    def _calc(self, context, out):
        merged = TaskParameters()
        for port in self._inputs:
            if port.HasValue(context):
                for task, values in port.Eval(context).items():
                    merged[task] = {**merged.get(task, {}), **values}
        out.set_value(merged)
