"""The scene's geometry pairs (drake_pbds.core.geometry_pairs): the robot's
collision geometry against world boxes and against its own links, from one
SceneGraph query; d against a hand computation, dd against finite
differences of d, ddd against finite differences of dd (exact for spheres
against a box face and for two spheres; for capsules and convex meshes
the qdd part, J, is exact and the dropped curvature term is bounded), a
kinematically moved box, and the collision filters."""

import numpy as np
import pytest
from pydrake.geometry import Box, Capsule
from pydrake.math import RigidTransform
from pydrake.multibody.plant import CoulombFriction
from pydrake.multibody.tree import BodyIndex, FixedOffsetFrame, SpatialInertia

from drake_pbds.core import (
    PAIR_KINDS,
    Euclidean,
    SceneRobotModel,
    WholeBodyObstacles,
    add_robot,
    make_scene_plant,
)

SPHERES = "package://drake_models/iiwa_description/urdf/iiwa14_spheres_collision.urdf"
PRIMITIVE = "package://drake_models/iiwa_description/urdf/iiwa14_primitive_collision.urdf"
BOX_CENTER = np.array([0.55, 0.0, 0.35])
BOX_SIZE = np.array([0.2, 0.6, 0.04])  # a board in front of the arm
WORLD, SELF = PAIR_KINDS.index("world"), PAIR_KINDS.index("self")


def _scene(url, self_collision=False, allowed=(), mover=False, capsule=False):
    def add(plant):
        robot = add_robot(plant, url, "base")
        if capsule:  # the forearm and the wrist as capsules
            for link, X in (("iiwa_link_4", RigidTransform([0.0, 0.05, 0.1])),
                            ("iiwa_link_6", RigidTransform([0.0, 0.0, 0.05]))):
                plant.RegisterCollisionGeometry(plant.GetBodyByName(link), X,
                                                Capsule(0.06, 0.2), "capsule",
                                                CoulombFriction(0.5, 0.5))
        parent = plant.world_frame()
        if mover:  # the board on a frame that moves (FixedOffsetFrame's pose)
            frame = plant.AddFrame(FixedOffsetFrame("board_origin", parent,
                                                    RigidTransform(BOX_CENTER)))
            body = plant.AddRigidBody("board", plant.AddModelInstance("board"),
                                      SpatialInertia.SolidBoxWithMass(1.0, *BOX_SIZE))
            plant.WeldFrames(frame, body.body_frame())
            plant.RegisterCollisionGeometry(body, RigidTransform(), Box(*BOX_SIZE), "board",
                                            CoulombFriction(0.5, 0.5))
        else:
            plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform(BOX_CENTER),
                                            Box(*BOX_SIZE), "board", CoulombFriction(0.5, 0.5))
        return robot

    diagram, plant = make_scene_plant(add, self_collision=self_collision, allowed_pairs=allowed)
    model = SceneRobotModel(diagram, plant, "iiwa_link_7")
    task = WholeBodyObstacles(model, activation=0.3, geometry_pairs=True,
                              movers=["board_origin"] if mover else ())
    return model, task


@pytest.fixture(scope="module")
def spheres():
    return _scene(SPHERES, self_collision=True)


@pytest.fixture(scope="module")
def primitive():
    return _scene(PRIMITIVE, capsule=True)


def _pairs(model, task, ws, q, v, p=None):
    ws.set_state(q, v)
    state = Euclidean(model.nq).state(q, v)
    state.robot = ws
    return task.pairs(state, p)


def _keyed(pairs):
    return {(g, o): i for i, (g, o) in enumerate(zip(pairs.geometry, pairs.obstacle))}


def _fd(model, task, q, v, qdd, h=1e-6, params=None):
    """The pairs at (q, v) and central differences of d and dd along
    q(t) = q + v t + qdd t^2 / 2 (pairs found at both ends only)."""
    ws = model.workspace()
    p0 = _pairs(model, task, ws, q, v, params and params(0.0))
    at = {s: _pairs(model, task, model.workspace(), q + s * h * v + 0.5 * h * h * qdd,
                    v + s * h * qdd, params and params(s * h)) for s in (1, -1)}
    keys = [_keyed(at[1]), _keyed(at[-1])]
    rows = []
    for i, key in enumerate(zip(p0.geometry, p0.obstacle)):
        if key in keys[0] and key in keys[1]:
            j, k = keys[0][key], keys[1][key]
            rows.append((i, (at[1].d[j] - at[-1].d[k]) / (2 * h),
                         (at[1].dd[j] - at[-1].dd[k]) / (2 * h)))
    return p0, rows


def _shape(model, pairs, i):
    robot = type(model.geometry.shapes[pairs.geometry[i]]).__name__
    other = type(model.scene_geometry.shapes[pairs.obstacle[i]]).__name__
    return robot, other


def _states(seed, count):
    rng = np.random.default_rng(seed)
    base = np.array([0.0, 0.9, 0.0, -1.2, 0.0, 1.0, 0.0])
    for _ in range(count):
        yield (base + rng.uniform(-0.4, 0.4, 7), rng.normal(0.0, 0.6, 7),
               rng.normal(0.0, 2.0, 7))


def test_box_sphere_pairs_are_exact(spheres):
    """A sphere against the board: d by hand (the centre's distance to the
    box, minus r), dd and ddd against finite differences (the face is flat
    and still: nothing is dropped)."""
    model, task = spheres
    checked = 0
    for q, v, qdd in _states(1, 12):
        p0, rows = _fd(model, task, q, v, qdd)
        for i, dd_fd, ddd_fd in rows:
            d = _over_face(model, q, p0, i, BOX_CENTER)
            if d is None:
                continue
            assert p0.d[i] == pytest.approx(d, abs=1e-9)
            assert p0.dd[i] == pytest.approx(dd_fd, abs=1e-6)
            assert p0.J[i] @ qdd + p0.bias[i] == pytest.approx(ddd_fd, abs=1e-4)
            assert p0.kinds()[i] == WORLD
            checked += 1
    assert checked >= 3


def _over_face(model, q, pairs, i, box_center):
    """A sphere-box pair's distance by hand (the centre's to the box, less
    the radius) when the centre is over one face of the box, else None
    (near an edge or corner the normal turns)."""
    if _shape(model, pairs, i) != ("Sphere", "Box"):
        return None
    plant, g = model.plant, pairs.geometry[i]
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, q)
    X = plant.EvalBodyPoseInWorld(ctx, plant.get_body(_body(model.geometry.body[g])))
    outside = np.maximum(np.abs(X.multiply(model.geometry.p_BS[g]) - box_center) - BOX_SIZE / 2,
                         0.0)
    if np.count_nonzero(outside) != 1:
        return None
    return np.linalg.norm(outside) - model.geometry.radius[g]


def test_self_sphere_pairs_are_exact(spheres):
    """Two spheres of non-adjacent links: dd and ddd (with the normal's
    turning) against finite differences; no adjacent link pairs."""
    model, task = spheres
    plant, checked = model.plant, 0
    for q, v, qdd in _states(2, 4):
        p0, rows = _fd(model, task, q, v, qdd)
        for i, dd_fd, ddd_fd in rows:
            if p0.kinds()[i] != SELF or _shape(model, p0, i) != ("Sphere", "Sphere"):
                continue  # (link 0's cylinder: its curvature term is dropped)
            a = plant.get_body(_body(model.geometry.body[p0.geometry[i]]))
            b = plant.get_body(_body(model.scene_geometry.body[p0.obstacle[i]]))
            assert abs(int(a.index()) - int(b.index())) != 1  # adjacent links are filtered
            assert p0.dd[i] == pytest.approx(dd_fd, abs=1e-6)
            assert p0.J[i] @ qdd + p0.bias[i] == pytest.approx(ddd_fd, abs=1e-4)
            checked += 1
    assert checked >= 4


def _body(i):
    return BodyIndex(int(i))


@pytest.mark.parametrize("shape", ["Capsule", "Mesh"])
def test_capsule_and_mesh_pairs_rates(primitive, shape):
    """Capsules (added to links 4 and 6) and meshes (links 6 and 7: Drake
    takes a Mesh's convex hull for distances) against the board: dd
    against finite differences of d; the qdd part of ddd (the row J)
    against finite differences of dd along paths that differ in qdd only;
    the dropped curvature term stays small."""
    model, task = primitive
    checked = 0
    for q, v, qdd in _states(3, 16):
        p1, rows1 = _fd(model, task, q, v, qdd)
        _, rows2 = _fd(model, task, q, v, np.zeros(7))
        second = {i: ddd for i, _, ddd in rows2}
        for i, dd_fd, ddd_fd in rows1:
            robot, other = _shape(model, p1, i)
            if robot != shape or other != "Box" or i not in second:
                continue
            # FCL's GJK witness points (capsule-box) are good to ~1 mm along
            # the surface: dd to ~1e-3 m/s per rad/s (the distance is exact)
            tol = 2e-3 if shape == "Capsule" else 1e-5
            assert p1.dd[i] == pytest.approx(dd_fd, abs=tol * np.abs(v).sum())
            assert ddd_fd - second[i] == pytest.approx(p1.J[i] @ qdd, rel=1e-3, abs=1e-4)
            # the dropped term ndot . e ~ |e_t|^2 kappa: |e| <= ~1 m x |v|,
            # kappa <= 1 / 0.06 m (the capsules' radius; the hulls' faces
            # and edges are flatter or sharper, the latter only on a jump)
            assert abs(p1.bias[i] - second[i]) < np.dot(v, v) / 0.06 + 1e-3
            checked += 1
    assert checked >= 2


def test_moving_box_rates(spheres):
    """The board moved by its frame (mover_positions, velocities,
    accelerations): dd and ddd include its motion (finite differences of
    the robot at rest while the board moves)."""
    model, task = _scene(SPHERES, mover=True)
    u, w = np.array([-0.3, 0.1, 0.2]), np.array([0.5, -1.0, 0.4])
    q = np.array([0.0, 0.9, 0.0, -1.2, 0.0, 1.0, 0.0])

    def params(t):
        return task.resolve({"mover_positions": [BOX_CENTER + u * t + 0.5 * w * t * t],
                             "mover_velocities": [u + w * t], "mover_accelerations": [w]})

    p0, rows = _fd(model, task, q, np.zeros(7), np.zeros(7), params=params)
    world = [(i, a, b) for i, a, b in rows if p0.kinds()[i] == WORLD]
    assert world
    checked = 0
    for i, dd_fd, ddd_fd in world:
        assert p0.dd[i] == pytest.approx(dd_fd, abs=1e-6)
        if _over_face(model, q, p0, i, BOX_CENTER) is not None:
            assert p0.bias[i] == pytest.approx(ddd_fd, abs=1e-4)
            checked += 1
    assert checked


def test_filters_without_self_collision_and_allowed_pairs():
    """Without self_collision no pair of two robot geometries; with it, an
    allowed pair never appears; an unknown body in an allowed pair is
    refused by name."""
    q, v = np.array([0.0, 1.6, 0.0, -2.0, 0.0, 2.0, 0.0]), np.zeros(7)
    model, task = _scene(SPHERES)
    p = _pairs(model, task, model.workspace(), q, v)
    assert not np.any(p.kinds() == SELF)
    model, task = _scene(SPHERES, self_collision=True)
    p = _pairs(model, task, model.workspace(), q, v)
    names = {(model.geometry.names[g].split(":")[0], model.scene_geometry.names[o].split(":")[0])
             for g, o, k in zip(p.geometry, p.obstacle, p.kinds()) if k == SELF}
    assert names
    a, b = sorted(names)[0]
    model, task = _scene(SPHERES, self_collision=True, allowed=[(a, b)])
    p = _pairs(model, task, model.workspace(), q, v)
    assert (a, b) not in {(model.geometry.names[g].split(":")[0],
                           model.scene_geometry.names[o].split(":")[0])
                          for g, o in zip(p.geometry, p.obstacle)}
    with pytest.raises(ValueError, match="no body named 'nope'"):
        _scene(SPHERES, self_collision=True, allowed=[("iiwa_link_1", "nope")])


def test_sphere_obstacle_balls_skip_world_geometry(spheres):
    """The ball path pairs only the robot's geometries with the balls,
    even with world geometry in the scene."""
    model, _ = spheres
    task = WholeBodyObstacles(model, [BOX_CENTER + [0.0, 0.0, 0.05]], [0.05], activation=0.3)
    p = _pairs(model, task, model.workspace(), np.array([0.0, 0.9, 0, -1.2, 0, 1.0, 0]),
               np.zeros(7))
    assert len(p) and np.all(p.geometry < len(model.geometry))
    assert np.all(p.kinds() == PAIR_KINDS.index("ball"))
