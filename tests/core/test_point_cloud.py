"""A depth camera's cloud as whole-body obstacles (drake_pbds.core.point_cloud):
the voxel balls cover every point, the robot's own points are dropped and
the others kept, the distances agree with SceneGraph's, and the cloud is
read at camera rate, not at the control rate. No rendering here (see
tests/scenario/test_camera.py)."""

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.perception import PointCloud
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource

from drake_pbds.core import (
    CAMERA_STATUS,
    ClearanceConstraints,
    Euclidean,
    JointPosture,
    PbdsTree,
    PointCloudSettings,
    SceneRobotModel,
    WholeBodyObstacles,
    add_pbds_qp_controller,
    add_robot,
    make_scene_plant,
    plant_limits,
    voxel_centers,
)
from drake_pbds.core.point_cloud import (HALF_DIAGONAL, KnownGeometry, PointCloudObstacles, as_cloud,
                                         obb_distances)

URL = "package://drake_models/iiwa_description/urdf/iiwa14_spheres_dense_collision.urdf"
Q0 = np.array([-0.8, 0.6, 0.0, -1.2, 0.0, 0.9, 0.0])
X0 = np.concatenate([Q0, np.zeros(7)])


@pytest.fixture(scope="module")
def known():
    diagram, plant = make_scene_plant(lambda p: add_robot(p, URL, "base"))
    return SceneRobotModel(diagram, plant, "iiwa_link_7")


def _sphere_surfaces(model, rng, per_sphere=30):
    """Points on the robot's collision spheres at Q0, pushed out by up to 1 cm."""
    ws = model.workspace()
    ws.set_state_vector(X0)
    query, geo = ws.query(), model.geometry
    points = []
    for gid, r in zip(geo.ids, geo.radius):
        c = query.GetPoseInWorld(gid).translation()
        u = rng.normal(size=(per_sphere, 3))
        u /= np.linalg.norm(u, axis=1)[:, None]
        points.append(c + (r + rng.uniform(0, 0.01, (per_sphere, 1))) * u)
    return np.concatenate(points), query


def test_every_point_lies_in_a_ball_of_its_voxel(rng):
    """The balls' centres are the occupied cells' centres: each finite
    point is within s sqrt(3)/2 of one, one centre per occupied cell, and
    NaN points are ignored (VoxelizedDownSample's, snapped to the grid)."""
    s = 0.04
    points = rng.uniform(-0.5, 0.5, (2000, 3))
    cloud = as_cloud(np.concatenate([points, np.full((50, 3), np.nan)]))
    centers = voxel_centers(cloud, s)
    cells = {tuple(c) for c in np.floor(points / s).astype(int)}
    assert len(centers) == len(cells)
    assert {tuple(c) for c in np.floor(centers / s).astype(int)} == cells
    own = (np.floor(points / s) + 0.5) * s  # each point's cell centre: one of the balls
    assert {tuple(c) for c in np.round(own / s * 2).astype(int)} == \
        {tuple(c) for c in np.round(centers / s * 2).astype(int)}
    assert np.all(np.linalg.norm(points - own, axis=1) <= HALF_DIAGONAL * s + 1e-12)
    assert voxel_centers(as_cloud(np.zeros((0, 3))), s).shape == (0, 3)
    settings = PointCloudSettings("camera", period=0.05, voxel_size=s, obstacle_speed=0.4)
    assert settings.radius == pytest.approx(HALF_DIAGONAL * s + 0.4 * 0.05)


def test_distances_agree_with_scene_graph(known, rng):
    """KnownGeometry's compiled sphere distances are SceneGraph's
    ComputeSignedDistanceToPoint, nearest geometry, anchored base included."""
    points = rng.uniform([-0.3, -0.5, 0.0], [0.9, 0.5, 1.2], (60, 3))
    ws = known.workspace()
    ws.set_state_vector(X0)
    query = ws.query()
    ours = KnownGeometry(known).distances(query, points)
    drake = [min(r.distance for r in query.ComputeSignedDistanceToPoint(p, np.inf))
             for p in points]
    np.testing.assert_allclose(ours, drake, atol=1e-9)


@pytest.fixture(scope="module")
def boxed():
    """The robot and a box welded to the world (a cell's board)."""
    from pydrake.geometry import Box
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import CoulombFriction

    def add(plant):
        robot = add_robot(plant, URL, "base")
        plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform([0.6, 0.0, 0.3]),
                                        Box(0.3, 0.6, 0.02), "board", CoulombFriction(0.5, 0.5))
        return robot

    diagram, plant = make_scene_plant(add)
    return SceneRobotModel(diagram, plant, "iiwa_link_7")


def test_distances_to_a_box_in_the_cell_agree_with_scene_graph(boxed, rng):
    """With a box among the known geometries: the least distance to all is
    SceneGraph's over every geometry; to the robot's, over its own only;
    a point by the box is known when asked about, not when left out."""
    points = rng.uniform([-0.3, -0.5, 0.0], [0.9, 0.5, 1.2], (40, 3))
    ws = boxed.workspace()
    ws.set_state_vector(X0)
    query = ws.query()
    board = next(g for g, robot in zip(boxed.scene_geometry.ids, boxed.scene_geometry.robot)
                 if not robot)
    every = [query.ComputeSignedDistanceToPoint(p, np.inf) for p in points]
    geometry = KnownGeometry(boxed)
    np.testing.assert_allclose(geometry.distances(query, points),
                               [min(r.distance for r in rs) for rs in every], atol=1e-9)
    np.testing.assert_allclose(geometry.distances(query, points, robot_only=True),
                               [min(r.distance for r in rs if r.id_G != board) for rs in every],
                               atol=1e-9)
    on_board = np.array([[0.6, 0.1, 0.32], [0.55, -0.2, 0.28]])  # 1 cm off its faces
    assert geometry.within(query, on_board, 0.03, near=2.0).all()
    assert not geometry.within(query, on_board, 0.03, near=0.01).any()  # far from the arm
    # capped: exact below the cap, above it elsewhere (the board's bounding
    # box keeps the far points from being asked at all)
    exact, capped = geometry.distances(query, points), geometry.distances(query, points, cap=0.2)
    below = exact < 0.2
    assert 0 < below.sum() < len(points)
    np.testing.assert_allclose(capped[below], exact[below], atol=1e-9)
    assert np.all(capped[~below] >= 0.2)


def test_the_box_bound_is_scene_graph_s_distance_outside_a_box(boxed, rng):
    """obb_distances of a Box's own oriented box is SceneGraph's distance
    to the box wherever the point is outside it, and 0 inside."""
    ws = boxed.workspace()
    ws.set_state_vector(X0)
    query = ws.query()
    board = next(g for g, robot in zip(boxed.scene_geometry.ids, boxed.scene_geometry.robot)
                 if not robot)
    points = np.vstack([rng.uniform([0.2, -0.6, 0.0], [1.0, 0.6, 0.6], (40, 3)),
                        [[0.6, 0.0, 0.3], [0.7, 0.25, 0.305]]])  # the last two inside
    bound = obb_distances(query.ComputeObbInWorld(board), points)
    drake = np.array([next(r.distance for r in query.ComputeSignedDistanceToPoint(p, np.inf)
                           if r.id_G == board) for p in points])
    np.testing.assert_allclose(bound, np.maximum(drake, 0.0), atol=1e-9)
    assert np.all(bound[-2:] == 0.0) and np.all(drake[-2:] < 0)


def test_the_robot_points_go_and_the_others_stay(known, rng):
    """Points on the robot's geometry (within the margin) are dropped; a
    cluster 10 cm off the forearm gives balls that cover each of its points;
    a cluster beyond reach gives none."""
    on_robot, query = _sphere_surfaces(known, rng)
    elbow = query.GetPoseInWorld(known.geometry.ids[len(known.geometry.ids) // 2]).translation()
    direction = np.array([0.0, 0.0, 1.0])
    base = elbow + 0.25 * direction  # well off the arm, inside reach
    near = base + rng.uniform(-0.03, 0.03, (200, 3))
    far = elbow + np.array([0.0, 0.0, 1.5]) + rng.uniform(-0.03, 0.03, (100, 3))
    settings = PointCloudSettings("camera", voxel_size=0.04, robot_margin=0.03, reach=0.6,
                                  max_balls=100)
    system = PointCloudObstacles(known, settings)
    centers, (finite, known_points, voxels, far_voxels) = system.process(
        as_cloud(np.concatenate([on_robot, near, far])), X0, known.workspace())
    assert finite == len(on_robot) + len(near) + len(far)
    assert known_points == len(on_robot)  # every robot point, and only those
    assert far_voxels >= 1
    cover = np.min(np.linalg.norm(near[:, None] - centers[None], axis=2), axis=1)
    assert np.all(cover <= settings.radius)
    assert np.all(np.linalg.norm(centers - base, axis=1) < 0.1)  # nothing of the others


class CountingCloud(LeafSystem):
    """A fixed cloud whose every evaluation is counted (a render each)."""

    def __init__(self, points):
        super().__init__()
        self.calls = 0
        self._cloud = as_cloud(points)
        self.DeclareAbstractOutputPort("cloud", lambda: AbstractValue.Make(PointCloud()),
                                       self._calc, {self.time_ticket()})

    def _calc(self, context, out):
        self.calls += 1
        out.set_value(self._cloud)


def test_the_cloud_is_read_at_camera_rate_in_the_closed_controller(known):
    """In the controller at 1 kHz, the camera's update reads the cloud at
    its own 30 Hz (and at initialization) and its balls reach the QP's
    clearance rows; the control steps do not re-read it."""
    diagram, plant = make_scene_plant(lambda p: add_robot(p, URL, "base"))
    model = SceneRobotModel(diagram, plant, "iiwa_link_7")
    tree = PbdsTree(Euclidean(7, "Q"))
    tree.add_task("q", WholeBodyObstacles(model, activation=0.15, name="camera"))
    tree.add_task("q", JointPosture(tree.root.manifold, Q0))
    limits = plant_limits(plant, acceleration_limit=10.0)
    builder = DiagramBuilder()
    # a ball 8 cm off the forearm: within activation
    ws = model.workspace()
    ws.set_state_vector(X0)
    gid = model.geometry.ids[len(model.geometry.ids) // 2]
    c = ws.query().GetPoseInWorld(gid).translation() + [0.0, 0.0, 0.15]
    controller = add_pbds_qp_controller(
        builder, model, tree, limits, 1e-3, tracked_node="q",
        clearance=ClearanceConstraints("camera"),
        point_cloud=PointCloudSettings("camera", period=1 / 30, reach=0.5), known_model=known)
    cloud = builder.AddSystem(CountingCloud(c + 0.01 * np.eye(3)))
    state = builder.AddSystem(ConstantVectorSource(X0))
    builder.Connect(cloud.get_output_port(), controller.point_cloud_input)
    builder.Connect(state.get_output_port(), controller.state_input)
    loop = builder.Build()
    sim = Simulator(loop)
    sim.Initialize()
    cloud.calls = 0
    sim.AdvanceTo(0.21)
    root = controller.system.GetMyContextFromRoot(sim.get_context())
    status = controller.outputs["camera_status"].Eval(root)
    # periodic frames at 0, 1/30, ..., 6/30 (by 0.21 s): 7, plus initialization's
    assert status[CAMERA_STATUS.index("frames")] == 8
    assert cloud.calls == 7
    assert status[CAMERA_STATUS.index("balls")] >= 1
    diag = controller.diagnostics_output.Eval(root)
    from drake_pbds.core import DIAGNOSTICS
    assert diag[DIAGNOSTICS.index("clearance_rows")] >= 1
