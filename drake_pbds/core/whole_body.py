"""Whole-body avoidance of moving ball obstacles: the robot's own collision
geometry against world balls, as one PBDS leaf on the configuration space.
The geometry queries are SceneGraph's, at the controller's state
(:mod:`drake_pbds.core.scene`).


Pairs. Obstacle j is a ball (centre c, radius r_o, velocity cd, acceleration
cdd, all world frame). One SceneGraph query per obstacle,
``ComputeSignedDistanceToPoint(c, activation + lookahead |cd| + r_o)``,
gives the robot's geometries within the activation distance of its
surface, farther for a moving ball (:data:`LOOKAHEAD`); each is a pair.
For a pair, s is a point fixed on the body and rho the distance from c to
the body's core, n the unit normal from the obstacle towards the body:

- collision sphere (radius r_s): s its centre, rho = |s - c|,
  n = (s - c) / rho, d = rho - r_s - r_o, exact to second order:
- other shapes: s the witness point N on the geometry, n = -grad_W
  (SceneGraph's gradient at c), d = phi - r_o; the witness point is held
  fixed on the body over the step, so J is exact (first order) and the
  geometry's curvature term of the second derivative is dropped.

With the point's Jacobian J_s and bias Jdot_s v from MultibodyPlant and
e = sd - cd (relative velocity, sd = J_s v):

    dd  = n . e
    ddd = (n^T J_s) qdd + n . (Jdot_s v - cdd) + (|e|^2 - dd^2) / rho

so the pair's row of the distance map is J = n^T J_s and its velocity
product (the Jdot*v-like term, obstacle motion included)
bias = n . (Jdot_s v - cdd) + (|e|^2 - dd^2) / rho (the last term 0 for
other shapes). An obstacle moving towards a resting arm has dd < 0.

:class:`WholeBodyObstacles` is the leaf: the paper's obstacle metric on each
pair's distance, H = exp(a / (b (d/L)^b)), phi = 0, D = 0, i.e.
ddd_desired = :func:`~drake_pbds.core.barrier.barrier_acceleration`, weight w
while approaching (dd < 0), else 0
(:func:`~drake_pbds.core.barrier.approach_barrier`). Pairs beyond the
activation distance (and a moving ball's lookahead) are not in J at all.
The world's models and the robot's own links, moved or not, are paired
within the activation distance alone (:mod:`drake_pbds.core.geometry_pairs`).
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np

from drake_pbds.core.barrier import approach_barrier, approach_barrier_into
from drake_pbds.core.compiled import compiled
from drake_pbds.core.manifolds import Euclidean
from drake_pbds.core.pairs import ObstaclePairs, point_kinematics
from drake_pbds.core.scene import SceneRobotModel, SceneWorkspace
from drake_pbds.core.tasks import Task, non_negative, positive


class ObstacleDistances:
    """Q -> R^P: the distances of the pairs within ``activation`` (m) of the
    robot's geometry (``model.geometry``), with J and the bias as in the
    module's docstring. P changes with the state: ``at(state, params)``
    returns :class:`ObstaclePairs` (memoized in the state's workspace)."""

    def __init__(self, model: SceneRobotModel):
        if not isinstance(model, SceneRobotModel):
            raise ValueError("ObstacleDistances: the model must be a SceneRobotModel (its "
                             "plant registered with a SceneGraph, see make_scene_plant)")
        self.model, self.geometry = model, model.geometry
        self.domain = Euclidean(model.nq)
        self._world = model.plant.world_frame()
        self._world_geometry = len(model.scene_geometry) > len(model.geometry)

    def at(self, state, p) -> ObstaclePairs:
        ws: SceneWorkspace = state.robot
        memo = ws.memo.get(id(self))
        if memo is not None and memo[0] is p:
            return memo[1]
        pairs = self._pairs(ws, state.xd, p)
        ws.memo[id(self)] = (p, pairs)
        return pairs

    def _pairs(self, ws: SceneWorkspace, v: np.ndarray, p) -> ObstaclePairs:
        geo, nv = self.geometry, self.model.nv
        query = ws.query()
        index = geo.index
        found = [query.ComputeSignedDistanceToPoint(c, t)
                 for c, t in zip(p.center_list, p.thresholds)]
        if self._world_geometry:  # the robot's geometries only
            found = [[r for r in f if r.id_G in index] for f in found]
        counts = [len(f) for f in found]
        P = sum(counts)
        if P == 0:
            return ObstaclePairs.empty(nv)
        flat = [r for f in found for r in f]
        g = np.fromiter((index[r.id_G] for r in flat), int, P)
        o = np.repeat(np.arange(len(counts)), counts)
        # the points' kinematics, one Drake call per body and quantity: all
        # spheres of the bodies in a pair (shared by every obstacle near them)
        s_G, J_G, a_G = self._sphere_kinematics(ws.context, np.unique(geo.body[g]))
        s, Js, a = s_G[g], J_G[g], a_G[g]
        other = ~geo.sphere[g]
        if other.any():
            self._witness_kinematics(ws.context, flat, g, other, s, Js, a)
        delta = s - p.centers[o]
        rho = np.sqrt(np.einsum("ij,ij->i", delta, delta))
        n = delta / rho[:, None]
        e = np.einsum("pij,j->pi", Js, v) - p.velocities[o]  # sd - cd
        dd = np.einsum("pi,pi->p", n, e)
        # |P e|^2 / rho, P = I - n n^T: the normal's turning (exact for spheres)
        curvature = (np.einsum("pi,pi->p", e, e) - dd * dd) / rho
        if other.any():  # SceneGraph's normal and distance; no curvature term
            k = np.flatnonzero(other)
            n[k] = [-flat[i].grad_W for i in k]
            rho[k] = [flat[i].distance for i in k]
            dd[k] = np.einsum("pi,pi->p", n[k], e[k])
            curvature[k] = 0.0
        J = np.einsum("pi,pij->pj", n, Js)
        bias = np.einsum("pi,pi->p", n, a - p.accelerations[o]) + curvature
        return ObstaclePairs(g, o, rho - geo.radius[g] - p.radii[o], dd, J, bias)

    def _sphere_kinematics(self, context, bodies):
        """World positions s, Jacobians J_s (3 x nv) and biases Jdot_s v of
        the sphere centres of ``bodies``, by geometry (others left unset)."""
        geo, plant, W = self.geometry, self.model.plant, self._world
        G = len(geo)
        s, J, a = np.empty((G, 3)), np.empty((G, 3, self.model.nv)), np.empty((G, 3))
        for b in bodies.tolist():
            rows, frame, pts = geo.body_spheres[b]
            if rows.size:
                s[rows], J[rows], a[rows] = point_kinematics(plant, context, frame, pts, W)
        return s, J, a

    def _witness_kinematics(self, context, flat, g, other, s, J, a):
        """The same at the witness points of the pairs ``other`` (not
        spheres): the point of the geometry nearest the obstacle's centre,
        fixed on its body; per body one call for all its witness points."""
        geo, plant, W = self.geometry, self.model.plant, self._world
        k = np.flatnonzero(other)
        p_B = np.array([geo.X_BG[g[i]].multiply(flat[i].p_GN) for i in k])
        bodies = geo.body[g[k]]
        for b in np.unique(bodies).tolist():
            mine = bodies == b
            rows = k[mine]
            s[rows], J[rows], a[rows] = point_kinematics(
                plant, context, geo.frames[b], np.asfortranarray(p_B[mine].T), W)


_NO_MOVERS = np.zeros((0, 3))  # shared, never written

LOOKAHEAD = 0.3
"""s: a ball moving at speed u is paired with the robot from activation +
LOOKAHEAD u away (at 0.5 m/s, 0.15 m earlier), so that the arm starts to
give way while the ball is still far: within the activation distance
alone, a 0.35 m/s ball crosses the band to d_min in ~0.4 s, less than an
arm near its velocity bounds needs to get out of its way."""


@dc.dataclass(frozen=True)
class BallParameters:
    centers: np.ndarray        # (N, 3) world, m
    radii: np.ndarray          # (N,) m
    velocities: np.ndarray     # (N, 3) m/s
    accelerations: np.ndarray  # (N, 3) m/s^2
    activation: float          # m: pairs farther apart cost nothing
    lookahead: float           # s: a ball's pairs are found this much earlier at its speed
    a: float
    b: float
    weight: float
    a_m: float                 # a L^b: the metric with d in metres
    center_list: list          # the centres as Drake takes them
    thresholds: list           # per ball: radius + activation + lookahead x speed
    mover_positions: np.ndarray = dc.field(default_factory=lambda: np.zeros((0, 3)))
    mover_velocities: np.ndarray = dc.field(default_factory=lambda: np.zeros((0, 3)))
    mover_accelerations: np.ndarray = dc.field(default_factory=lambda: np.zeros((0, 3)))


class WholeBodyObstacles(Task):
    """Every (robot geometry, ball obstacle) pair within ``activation`` of
    each other as a leaf on the configuration space (the map
    :class:`ObstacleDistances`): H_ii = exp(a / (b (d_i/L)^b)), phi = 0,
    D = 0, so ddd_i = a L^b / 2 d_i^-(b+1) dd_i^2 (barrier_acceleration),
    W_ii = w while approaching (dd_i < 0), else 0; b_i = ddd_i - bias_i.

    Parameters (through ``task_parameters``): ``centers`` (N x 3 or 3N),
    ``radii`` (N), ``velocities`` and ``accelerations`` (N x 3, default
    zero: at rest), ``activation`` (m), ``lookahead`` (s: a ball at speed
    u is paired from activation + lookahead u, :data:`LOOKAHEAD`), ``a``,
    ``b``, ``weight``. With
    a = 1, b = 3 and L = 1 m (the paper's metric in metres) the barrier's
    acceleration at 5 cm and 0.3 m/s approach is 0.5 * 0.05^-4 * 0.09 =
    7200 m/s^2, at 15 cm 89 m/s^2: it acts within ~0.1-0.2 m.
    ``pairs(state, params)`` gives the :class:`ObstaclePairs` (for the QP's
    clearance rows).
    """

    parameter_names = ("centers", "radii", "velocities", "accelerations", "activation",
                       "lookahead", "a", "b", "weight", "mover_positions", "mover_velocities",
                       "mover_accelerations")

    def __init__(self, model: SceneRobotModel, centers=(), radii=(), velocities=None,
                 accelerations=None, activation: float = 0.2, lookahead: float = LOOKAHEAD,
                 a: float = 1.0, b: float = 3.0,
                 weight: float = 1.0, length_scale: float = 1.0,
                 name: str = "whole_body_obstacles", geometry_pairs: bool = False,
                 movers=()):
        self.name = name
        self.map = ObstacleDistances(model)
        # the scene's own geometry (world models, the robot's links):
        # drake_pbds.core.geometry_pairs, one SceneGraph query per state
        self.scene_pairs = None
        if geometry_pairs or movers:
            from drake_pbds.core.geometry_pairs import GeometryPairs
            self.scene_pairs = GeometryPairs(model, movers)
        self.length_scale = float(length_scale)
        positive(name, length_scale=self.length_scale)
        start = () if self.scene_pairs is None else self.scene_pairs.origins
        self.defaults = self._make(centers, radii, velocities, accelerations, activation,
                                   lookahead, a, b, weight, start)
        self._barrier = compiled(approach_barrier)
        self._into = compiled(approach_barrier_into)

    def _make(self, centers, radii, velocities, accelerations, activation, lookahead, a, b,
              weight, mover_positions=(), mover_velocities=None,
              mover_accelerations=None) -> BallParameters:
        name = self.name
        c = np.asarray(centers, float).reshape(-1, 3)
        r = np.asarray(radii, float).reshape(-1)
        if r.shape != (len(c),) or not np.isfinite(c).all():
            raise ValueError(f"{name}: need finite centres and one radius per centre, got "
                             f"{len(c)} centres and {r.size} radii")
        non_negative(name, radii=r)
        positive(name, activation=activation, a=a, b=b, weight=weight)
        non_negative(name, lookahead=lookahead)
        movers = 0 if self.scene_pairs is None else len(self.scene_pairs.movers)
        if movers == 0 and not any(m is not None and np.size(m) for m in (
                mover_positions, mover_velocities, mover_accelerations)):
            # the per-step path of every scene without moved models
            mover_positions = mover_velocities = mover_accelerations = _NO_MOVERS
        x = np.asarray(mover_positions, float).reshape(-1, 3)
        if x.shape != (movers, 3) or not np.isfinite(x).all():
            raise ValueError(f"{name}: mover_positions must be {movers} finite 3-vectors, "
                             f"got {mover_positions!r}")

        def motion(value, what, like):
            if value is _NO_MOVERS:
                return value
            if value is None:
                return np.zeros_like(like)
            m = np.asarray(value, float).reshape(-1, 3)
            if m.shape != like.shape or not np.isfinite(m).all():
                raise ValueError(f"{name}: {what} must be one finite 3-vector per "
                                 f"{'mover' if like is x else 'centre'}, got {value!r}")
            return m

        activation, lookahead = float(activation), float(lookahead)
        u = motion(velocities, "velocities", c)
        reach = r + activation
        if lookahead and u.any():
            reach = reach + lookahead * np.sqrt(np.einsum("ij,ij->i", u, u))
        return BallParameters(c, r, u, motion(accelerations, "accelerations", c), activation,
                              lookahead, float(a), float(b), float(weight),
                              float(a) * self.length_scale ** float(b), list(c), reach.tolist(), x,
                              motion(mover_velocities, "mover_velocities", x),
                              motion(mover_accelerations, "mover_accelerations", x))

    def resolve(self, overrides=None):
        """As :meth:`Task.resolve`; new ``centers`` (``mover_positions``)
        without velocities or accelerations are at rest (the defaults' may
        count other balls)."""
        if overrides and "centers" in overrides:
            overrides = {"velocities": None, "accelerations": None, **overrides}
        if overrides and "mover_positions" in overrides:
            overrides = {"mover_velocities": None, "mover_accelerations": None, **overrides}
        return super().resolve(overrides)

    def pairs(self, state, p: BallParameters | None = None) -> ObstaclePairs:
        """The balls' pairs and, with ``geometry_pairs``, the scene's (world
        and self): one :class:`ObstaclePairs`, memoized in the workspace."""
        p = self.defaults if p is None else p
        balls = self.map.at(state, p)
        if self.scene_pairs is None:
            return balls
        ws: SceneWorkspace = state.robot
        memo = ws.memo.get(id(self))
        if memo is not None and memo[0] is p:
            return memo[1]
        pairs = ObstaclePairs.concatenate([balls, self.scene_pairs.at(ws, state.xd, p)])
        ws.memo[id(self)] = (p, pairs)
        return pairs

    def terms(self, state, p: BallParameters | None = None):
        pairs = self.pairs(state, p)
        p = self.defaults if p is None else p
        return (pairs.J, *self._barrier(pairs.d, pairs.dd, pairs.bias, p.weight, p.a_m, p.b))

    def accumulate(self, A, B, state, p: BallParameters | None = None):
        """A += J^T W J, B += J^T W b of :meth:`terms`, in one compiled call."""
        pairs = self.pairs(state, p)
        p = self.defaults if p is None else p
        self._into(A, B, pairs.J, pairs.d, pairs.dd, pairs.bias, p.weight, p.a_m, p.b)
