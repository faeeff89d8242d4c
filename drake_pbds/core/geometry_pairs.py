"""Pairs of geometries of the controller's scene: the robot's collision
geometry against the world's (models placed by directives: boxes,
cylinders, capsules, half-spaces, convex meshes) and against its own
non-adjacent links, from ONE SceneGraph query per state,
``ComputeSignedDistancePairwiseClosestPoints(activation)``, which applies
Drake's collision filters (adjacent links, bodies welded together, the
robot's own pairs unless self-collision is on, declared allowed pairs:
:func:`~drake_pbds.core.scene.make_scene_plant`).

A pair (A, B), A a geometry of a moving robot body, B a world geometry
(kind ``world``) or another robot geometry (kind ``self``), has distance d
(SceneGraph's signed distance), the unit normal n from B towards A
(``nhat_BA_W``) and the witness points Ca on A and Cb on B. On each side
the point followed is s = the sphere's centre for a sphere (its distance to
the other side is exactly d + r along n), else the witness point, held
fixed on its body over the step. With J_s, Jdot_s v the points' Jacobians
and biases (MultibodyPlant) and a kinematically moved world body's
velocity u and acceleration w (translation only, from the task's
parameters), e = (J_A - J_B) v - u:

    dd  = n . e
    ddd = n^T (J_A - J_B) qdd + n . (Jdot_A v - Jdot_B v - w) + ndot . e

Kept: the row J = n^T (J_A - J_B) (exact: first order) and bias =
n . (Jdot_A v - Jdot_B v - w) + c, with c = ndot . e = |e|^2 - dd^2) / rho
for two spheres (rho = d + r_A + r_B, the centres' distance: exact), c = 0
otherwise. Dropped for other shapes: ndot . e, the normal's turning, which
is 0 for a sphere against a flat face of a body that does not rotate
(a table, a shelf's board), and otherwise of the order |e_t|^2 kappa
(kappa the surface's curvature at the witness point, e_t the tangential
relative velocity: an edge, a cylinder's or capsule's side, a rotating
link's face), plus the witness point's own sliding over the surface. The
leaf and the QP's rows use d, dd, J and bias as for the balls
(:mod:`drake_pbds.core.whole_body`).
"""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform

from drake_pbds.core.compiled import compiled, kernel
from drake_pbds.core.scene import SceneRobotModel
from drake_pbds.core.pairs import SELF, WORLD, ObstaclePairs, point_jacobians


class GeometryPairs:
    """The geometry pairs of ``model``'s scene within the activation
    distance at one state (see the module docstring).

    ``movers``: names of frames of the controller plant (e.g. a directive's
    ``add_frame``, a FixedOffsetFrame on the world) that carry world models
    moved kinematically: their origins follow the parameters
    ``mover_positions`` (M x 3, world) with ``mover_velocities`` and
    ``mover_accelerations``; the models welded to them move with them (their
    rotation stays the frame's own).
    """

    def __init__(self, model: SceneRobotModel, movers=()):
        self.model, plant = model, model.plant
        table = self.table = model.scene_geometry
        self._world = plant.world_frame()
        robot = model.geometry
        self._robot_row = np.array([robot.index.get(g, -1) for g in table.ids], int)
        self.movers, self.mover_of = [], np.full(len(table), -1, int)
        default, origins = plant.CreateDefaultContext(), []
        for m, name in enumerate(movers):
            if not plant.HasFrameNamed(name):
                raise ValueError(f"GeometryPairs: no frame named {name!r} to move")
            frame = plant.GetFrameByName(name)
            if not hasattr(frame, "SetPoseInParentFrame"):
                raise ValueError(f"GeometryPairs: frame {name!r} is not a fixed offset frame "
                                 "(add it with add_frame)")
            X = frame.GetPoseInParentFrame(default)
            self.movers.append((frame, X.rotation()))
            origins.append(X.translation())
            for body in _carried_bodies(plant, frame):
                self.mover_of[table.body == body] = m
        self.origins = np.array(origins, float).reshape(-1, 3)  # at t = 0, world

        # SceneGraph's id values -> rows of the table; what the kernels read of it
        self._row_of_id = np.full(max((g.get_value() for g in table.ids), default=0) + 1, -1,
                                  int)
        self._row_of_id[[g.get_value() for g in table.ids]] = np.arange(len(table))
        # by id value: whether the geometry's witness point is followed (it moves, not a sphere)
        self._witness_of_id = np.zeros(len(self._row_of_id), bool)
        self._witness_of_id[[g.get_value() for g in table.ids]] = table.moving & ~table.sphere
        self._sides = compiled(pair_sides)
        self._rates = compiled(pair_rates)
        self._side_tables = (self._row_of_id, table.moving, table.sphere, table.R_BG, table.p_BS,
                             np.asarray(table.body, np.int64))
        self._rate_tables = (self.mover_of, table.radius, table.sphere, self._robot_row,
                             np.asarray(table.robot, bool))

    def at(self, ws, v: np.ndarray, p) -> ObstaclePairs:
        """The pairs at the workspace's state (``ws``, velocity ``v``),
        movers placed from ``p`` first."""
        context = ws.context
        for (frame, R), x in zip(self.movers, p.mover_positions):
            if not np.array_equal(frame.GetPoseInParentFrame(context).translation(), x):
                frame.SetPoseInParentFrame(context, RigidTransform(R, x))
        found = ws.query().ComputeSignedDistancePairwiseClosestPoints(p.activation)
        P = len(found)
        if P == 0:
            return ObstaclePairs.empty(self.model.nv)
        # one pass per field over pydrake's pairs (a pass costs less than its
        # assignments into arrays, pair by pair); witness points only where followed
        ids = np.array([(r.id_A.get_value(), r.id_B.get_value()) for r in found], np.int64)
        d = np.array([r.distance for r in found])
        n = np.array([r.nhat_BA_W for r in found])
        pa, pb = np.zeros((P, 3)), np.zeros((P, 3))
        need = self._witness_of_id[ids]
        for k in np.flatnonzero(need[:, 0]).tolist():
            pa[k] = found[k].p_ACa
        for k in np.flatnonzero(need[:, 1]).tolist():
            pb[k] = found[k].p_BCb
        a, b, bodies, points, row_b = self._sides(ids, n, pa, pb, *self._side_tables)
        J, acc = point_jacobians(self.model.plant, context, self.table, bodies, points,
                                 self._world)
        Jd, dd, bias, geometry, kind = self._rates(n, J, acc, a, b, row_b, v, d,
                                                   p.mover_velocities, p.mover_accelerations,
                                                   *self._rate_tables)
        return ObstaclePairs(geometry, b, d, dd, Jd, bias, kind)


@kernel
def pair_sides(ids, n, pa, pb, row_of_id, moving, sphere, R_BG, p_BS, body):
    """The pairs' table rows (a, b) from SceneGraph's ids, each pair's
    moving robot side first (a, b, pa, pb swapped and n negated in place
    where A is fixed), and the points whose kinematics the pairs need:
    ``bodies`` (K) and ``points`` (K x 3, in the bodies' frames) — side A's
    of every pair, then side B's where it moves (pair k's at row_b[k], else
    -1); a followed point is a sphere's centre, else the witness point."""
    P = ids.shape[0]
    a, b, row_b = np.empty(P, np.int64), np.empty(P, np.int64), np.full(P, -1, np.int64)
    K = P
    for k in range(P):
        a[k], b[k] = row_of_id[ids[k, 0]], row_of_id[ids[k, 1]]
        if not moving[a[k]]:
            a[k], b[k] = b[k], a[k]
            for i in range(3):
                pa[k, i], pb[k, i] = pb[k, i], pa[k, i]
                n[k, i] = -n[k, i]
        if moving[b[k]]:
            row_b[k] = K
            K += 1
    bodies, points = np.empty(K, np.int64), np.empty((K, 3))
    for k in range(P):
        bodies[k] = body[a[k]]
        _followed(a[k], pa[k], points[k], sphere, R_BG, p_BS)
        if row_b[k] >= 0:
            bodies[row_b[k]] = body[b[k]]
            _followed(b[k], pb[k], points[row_b[k]], sphere, R_BG, p_BS)
    return a, b, bodies, points, row_b


@kernel
def _followed(g, p_GC, out, sphere, R_BG, p_BS):
    """out = geometry g's followed point in its body: p_BS[g] (a sphere's
    centre) or X_BG p_GC (the witness point)."""
    for i in range(3):
        out[i] = p_BS[g, i]
        if not sphere[g]:
            out[i] += R_BG[g, i, 0] * p_GC[0] + R_BG[g, i, 1] * p_GC[1] + R_BG[g, i, 2] * p_GC[2]


@kernel
def pair_rates(n, J, acc, a, b, row_b, v, d, mover_v, mover_a, mover_of, radius, sphere,
               robot_row, robot):
    """(J_d (P x nv), dd, bias, geometry, kind) of the pairs (a, b)
    (module docstring) from the points' rows J, acc (:func:`pair_sides`),
    the moved world bodies' velocities and accelerations (``mover_of`` a
    table row, -1: none), with the normal's turning for two spheres;
    ``geometry`` the robot side's row in the robot's geometry, ``kind``
    SELF or WORLD."""
    P, nv = n.shape[0], v.shape[0]
    Jd, dd, bias = np.zeros((P, nv)), np.zeros(P), np.zeros(P)
    geometry, kind = np.empty(P, np.int64), np.empty(P, np.int64)
    e = np.empty(3)
    for k in range(P):
        jb, m = row_b[k], mover_of[b[k]]
        geometry[k] = robot_row[a[k]]
        kind[k] = SELF if robot[b[k]] else WORLD
        for i in range(3):
            rel = acc[k, i] - (acc[jb, i] if jb >= 0 else 0.0)
            ei = 0.0
            for j in range(nv):
                Jij = J[k, i, j] - (J[jb, i, j] if jb >= 0 else 0.0)
                Jd[k, j] += n[k, i] * Jij
                ei += Jij * v[j]
            if m >= 0:
                ei -= mover_v[m, i]
                rel -= mover_a[m, i]
            e[i] = ei
            dd[k] += n[k, i] * ei
            bias[k] += n[k, i] * rel
        if sphere[a[k]] and sphere[b[k]]:  # |P e|^2 / rho, rho the centres' distance: exact
            bias[k] += (e[0] * e[0] + e[1] * e[1] + e[2] * e[2] - dd[k] * dd[k]) / (
                d[k] + radius[a[k]] + radius[b[k]])
    return Jd, dd, bias, geometry, kind


def _carried_bodies(plant, frame) -> list[int]:
    """Indices of the bodies welded (directly or through other welds) to
    ``frame``."""
    from pydrake.multibody.tree import JointIndex

    joints = [plant.get_joint(JointIndex(i)) for i in range(plant.num_joints())]
    bodies, frontier = [], [frame.index()]
    while frontier:
        f = frontier.pop()
        for j in joints:
            if j.frame_on_parent().index() == f and j.num_velocities() == 0:
                child = j.child_body()
                bodies.append(int(child.index()))
                frontier += [plant.get_frame(i).index() for i in plant.GetFrameIndices(
                    child.model_instance()) if plant.get_frame(i).body().index() == child.index()]
    return bodies
