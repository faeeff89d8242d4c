"""Leaf tasks: second-order DS on the leaf manifolds (paper Eq. 1-2, Table 1).

Each task owns the map from its node to its leaf manifold and a DS

    ydd = -H^-1 grad(phi) - D yd - Gamma(y)(yd, yd)          (Eq. 1-2)

with metric H, potential phi and dissipation D, plus a weight metric W.
``terms(state, params=None)`` returns what the pullback (Eq. 3 and 8) needs:
``(J, W, b)`` with ``b = ydd_desired - Jdot yd``; ``W`` is a vector when the
weight metric is diagonal (most tasks: it avoids dense products).

Parameters. What a user may change while the controller runs (goals,
obstacles, gains) is not held by the task: it is an argument of every
evaluation (None: the task's ``defaults``, its constructor's values);
``resolve(overrides)`` checks a mapping of new values (keys as in
``parameter_names``) and returns the object ``terms`` and ``energy`` take.
The PBDS block resolves what arrives on its ``task_parameters`` input, so a
task object is never mutated between steps.

``accumulate(A, B, state, params)``, where a task has it (its compiled
kernel, core/kernels.py; None without numba or with the kernels off), adds
the task's term of its node's normal equations, A += J^T W J and
B += J^T W b of ``terms``, into (A, B) in place in one compiled call (no J,
W, b reach Python); the tree uses it, else it sums what ``terms`` returns.

``energy(state, params)`` is the task's weighted DS energy
``w (|yd|^2_H / 2 + phi)``, defined where W = w H; their sum never
increases along the pulled-back DS.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np

from drake_pbds.core.linalg import as_rotation
from drake_pbds.core.kernels import compiled
from drake_pbds.core.manifolds import Sphere
from drake_pbds.core.task_maps import (
    BallDistances,
    GeodesicDistances,
    HalfSquaredChordalDistance,
    HalfSquaredGeodesicDistance,
    Identity,
    JointLimitDistances,
    balls,
    unit_directions,
)


def _positive(who: str, **params) -> None:
    for key, value in params.items():
        if not np.all(np.isfinite(value)) or not np.all(np.asarray(value) > 0):
            raise ValueError(f"{who}: {key} must be positive, got {value!r}")


def _non_negative(who: str, **params) -> None:
    for key, value in params.items():
        if not np.all(np.isfinite(value)) or not np.all(np.asarray(value) >= 0):
            raise ValueError(f"{who}: {key} must be non-negative, got {value!r}")


def barrier_acceleration(y: np.ndarray, yd: np.ndarray, a: float, b: float) -> np.ndarray:
    """DS of the barrier metric H(y) = exp(a / (b y^b)) with phi = 0, D = 0.

    Gamma = H' / (2H) = -a / 2 * y^-(b+1), so ydd = -Gamma yd^2
    = a / 2 * y^-(b+1) * yd^2. Computed directly: H itself overflows a
    double below y ~ (a / 2130 b)^(1/b). y is floored at 1e-6 to stay finite.
    """
    yc = np.maximum(y, 1e-6)
    return 0.5 * a * yc ** (-(b + 1.0)) * yd * yd


def approach_barrier_terms(y, J, jdv, drift, xd, p):
    """``(J, W, b)`` of the barrier DS on distances y (map J, Jdot*v, and
    ``drift`` the rate of y at zero node velocity, None for none), active
    only while approaching: W_ii = w while ydot_i < 0, else 0, and
    ydd_i = :func:`barrier_acceleration` with ``p.a_m`` (a L^b, the metric
    in the units of y) and ``p.b``."""
    yd = J @ xd
    if drift is not None:
        yd = yd + drift
    w = (yd < 0.0) * p.weight  # np.where's Python wrapper costs more
    return J, w, barrier_acceleration(y, yd, p.a_m, p.b) - jdv


def _velocities(who: str, velocities, k: int) -> np.ndarray:
    """(k, 3) velocities of k centres (None: at rest)."""
    if velocities is None:
        return np.zeros((k, 3))
    vel = np.asarray(velocities, float)
    if vel.size != 3 * k or not np.all(np.isfinite(vel)):
        raise ValueError(f"{who}: velocities must be one finite 3-vector per centre, "
                         f"got {velocities!r}")
    return vel.reshape(k, 3)


class Task:
    """Base of the leaf tasks: a name, a map, and parameters resolved from
    overrides (subclasses define ``_make(**values)``, which checks values and
    returns the parameter object, and ``parameter_names``)."""

    parameter_names: tuple = ()
    name: str
    defaults: object
    # A += J^T W J and B += J^T W b of terms, in place, in one compiled call;
    # None: the task has no such kernel (or the kernels are off). The tree
    # uses it only where terms and accumulate come from the same class (a
    # subclass that overrides terms alone gets its own terms summed).
    accumulate = None

    def _fuse(self, kernel: str | None):
        """Look up the compiled kernel of :meth:`accumulate` (``kernel``,
        core/kernels.py); without it the task has no ``accumulate`` (None)."""
        self._into = None if kernel is None else compiled(kernel)
        if self._into is None:
            self.accumulate = None

    def resolve(self, overrides=None):
        """The parameter object for ``overrides`` (a mapping of some of
        ``parameter_names`` to new values) over the defaults; ValueError
        naming the task and the key for an unknown key or a bad value."""
        if not overrides:
            return self.defaults
        unknown = sorted(set(overrides) - set(self.parameter_names))
        if unknown:
            raise ValueError(f"task {self.name!r}: unknown parameter(s) {unknown} "
                             f"(it takes {', '.join(self.parameter_names)})")
        values = {key: getattr(self.defaults, key) for key in self.parameter_names}
        values.update(overrides)
        return self._make(**values)


@dc.dataclass(frozen=True)
class GainParameters:
    stiffness: float
    damping: float
    weight: float
    target: np.ndarray
    weights: np.ndarray  # the weight per coordinate (diagonal W)


class SpringDamper(Task):
    """Euclidean leaf: H = I, phi = k |y - y*|^2 / 2, D = d I, W = w I.

    Holds the end effector on the sphere (map: surface distance), aligns the
    tool axis, and regularizes the joints (map: identity, y* = posture).
    Parameters: ``stiffness``, ``damping``, ``weight``, ``target``.
    """

    parameter_names = ("stiffness", "damping", "weight", "target")

    def __init__(self, task_map, stiffness: float, damping: float, weight: float = 1.0,
                 target=None, name: str = "spring_damper"):
        if not task_map.codomain.is_euclidean:
            raise ValueError(f"{name}: codomain must be Euclidean, got {task_map.codomain}")
        self.map, self.name = task_map, name
        self._m = task_map.codomain.dim
        self._kernel = compiled("spring_damper")
        self._fuse("spring_damper_into")
        self.defaults = self._make(stiffness, damping, weight,
                                   np.zeros(self._m) if target is None else target)

    def _make(self, stiffness, damping, weight, target) -> GainParameters:
        _non_negative(self.name, stiffness=stiffness, damping=damping)
        _positive(self.name, weight=weight)
        target = np.asarray(target, float).reshape(-1)
        if target.size != self._m or not np.all(np.isfinite(target)):
            raise ValueError(f"{self.name}: target must be {self._m} finite numbers, "
                             f"got {target!r}")
        return GainParameters(float(stiffness), float(damping), float(weight), target,
                              np.full(self._m, float(weight)))

    def terms(self, state, p: GainParameters | None = None):
        p = self.defaults if p is None else p
        y, J, jdv, _ = self.map.evaluate(state)
        if self._kernel is not None:  # the same, compiled (core/kernels.py)
            return J, p.weights, self._kernel(y, J, jdv, state.xd, p.target, p.stiffness,
                                              p.damping)
        yd = J @ state.xd
        return J, p.weights, -p.stiffness * (y - p.target) - p.damping * yd - jdv

    def accumulate(self, A, B, state, p: GainParameters | None = None):
        """A += J^T W J, B += J^T W b of :meth:`terms`, in place, in one
        compiled call (W = w I, b = -k (y - y*) - d J xd - Jdot xd)."""
        p = self.defaults if p is None else p
        y, J, jdv, _ = self.map.evaluate(state)
        self._into(A, B, y, J, jdv, state.xd, p.target, p.stiffness, p.damping, p.weights)

    def energy(self, state, p: GainParameters | None = None):
        p = self.defaults if p is None else p
        y, J, _, _ = self.map.evaluate(state)
        yd = J @ state.xd
        e = y - p.target
        return p.weight * 0.5 * (yd @ yd + p.stiffness * (e @ e))


class JointPosture(SpringDamper):
    """The joints' spring-damper toward a posture: :class:`SpringDamper` on
    the identity map of the configuration space ``root`` (a Euclidean
    manifold), y* = ``target`` (rad). The regularizer that makes the root's
    A full rank; with stiffness 0 it is a joint damping alone.
    Parameters: ``stiffness``, ``damping``, ``weight``, ``target``.
    """

    def __init__(self, root, target, stiffness: float = 1.0, damping: float = 5.0,
                 weight: float = 1.0, name: str = "posture"):
        super().__init__(Identity(root), stiffness, damping, weight, target, name)


def rotation_error_angle(R, R_target) -> float:
    """The angle (rad, in [0, pi]) of the rotation R_target^T R, from its
    skew part and its trace by atan2: accurate near 0 and near pi (unlike
    arccos((tr - 1) / 2)). Either may be a 3x3 array or a RotationMatrix."""
    E = as_rotation(R_target, "rotation_error_angle", "R_target").T @ \
        as_rotation(R, "rotation_error_angle", "R")
    s = np.linalg.norm([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]])  # 2 sin
    return float(np.arctan2(0.5 * s, 0.5 * (np.trace(E) - 1.0)))


class OrientationAttractor(SpringDamper):
    """Orientation attractor: the spring-damper of :class:`SpringDamper` on
    y = vec(R) in R^9 (map: :class:`~drake_pbds.core.robot.FrameRotation`)
    toward vec(R*), R* = ``target``.

    H = I, phi = k |R - R*|_F^2 / 2 = 2k (1 - cos theta) with theta the
    angle of R*^T R (:func:`rotation_error_angle`), D = d I, W = w I, so
    ydd = -k (y - vec R*) - d yd. phi is smooth everywhere on SO(3) (no
    chart, no cone); near the target it is k theta^2, and |yd|^2 / 2 =
    |omega|^2, so the angle follows theta_dd = -k theta - d theta_d
    (natural frequency sqrt(k), damping ratio d / (2 sqrt(k))). Its other
    critical points are exactly the rotations at theta = pi from the target
    (its maxima, one per rotation axis up to sign: a projective plane of
    them): no smooth potential on SO(3) has a single critical point, so a
    start there (measure zero) stays unless disturbed.
    Parameters: ``target`` (3x3 rotation matrix or RotationMatrix; the
    resolved ``target`` is vec(R*), the columns stacked), ``stiffness``,
    ``damping``, ``weight``.
    """

    def __init__(self, task_map, target, stiffness: float, damping: float = 0.0,
                 weight: float = 1.0, name: str = "orientation_attractor"):
        if task_map.codomain.dim != 9:
            raise ValueError(f"{name}: the map must give vec(R) in R^9 (FrameRotation), "
                             f"got codomain {task_map.codomain}")
        super().__init__(task_map, stiffness, damping, weight, target, name)

    def _make(self, stiffness, damping, weight, target) -> GainParameters:
        if not hasattr(target, "matrix") and np.ndim(target) == 1 and np.size(target) == 9:
            target = np.reshape(target, (3, 3)).T  # vec(R*), as the parameters hold it
        R = as_rotation(target, self.name, "target")
        return super()._make(stiffness, damping, weight, R.T.reshape(9))


@dc.dataclass(frozen=True)
class EuclideanAttractorParameters:
    goal: np.ndarray
    stiffness: float
    damping: float
    weight: float
    weights: np.ndarray  # the weight per coordinate (diagonal W)


ATTRACTOR_POTENTIALS = ("soft_norm", "quadratic")


class EuclideanAttractor(Task):
    """Point attractor on R^n (the codomain of ``task_map``: e.g.
    Identity(Euclidean(3)) on an R^3 node, or a
    :class:`~drake_pbds.core.robot.BodyPoint`), e = y - goal.

    H = I, D = d I, W = w I, ydd = -grad phi(e) - d yd, with ``potential``:

    - ``"quadratic"``: phi = k |e|^2 / 2, grad = k e: a linear spring, whose
      pull (and so the approach speed) grows with the distance;
    - ``"soft_norm"`` (default): phi = k l^2 (sqrt(1 + |e|^2 / l^2) - 1),
      grad = k e / sqrt(1 + |e|^2 / l^2), l = ``length_scale``: smooth
      everywhere, k |e|^2 / 2 near the goal (|e| << l), and |grad| < k l
      everywhere, so from afar the point approaches at a bounded speed
      (~ k l / d with damping d) instead of one growing with the distance.

    Use ``"soft_norm"`` for goals that may be far (reaching), ``"quadratic"``
    for a spring whose force should grow with the error (holding a point).
    Parameters: ``goal``, ``stiffness``, ``damping``, ``weight``.
    """

    parameter_names = ("goal", "stiffness", "damping", "weight")

    def __init__(self, task_map, goal, stiffness: float, damping: float = 0.0,
                 weight: float = 1.0, potential: str = "soft_norm", length_scale: float = 0.1,
                 name: str = "euclidean_attractor"):
        if not task_map.codomain.is_euclidean:
            raise ValueError(f"{name}: codomain must be Euclidean, got {task_map.codomain}")
        if potential not in ATTRACTOR_POTENTIALS:
            raise ValueError(f"{name}: potential must be one of {list(ATTRACTOR_POTENTIALS)}, "
                             f"got {potential!r}")
        _positive(name, length_scale=length_scale)
        self.map, self.name, self.potential = task_map, name, potential
        self.length_scale = float(length_scale)
        self._m = task_map.codomain.dim
        self.defaults = self._make(goal, stiffness, damping, weight)

    def _make(self, goal, stiffness, damping, weight) -> EuclideanAttractorParameters:
        _positive(self.name, stiffness=stiffness, weight=weight)
        _non_negative(self.name, damping=damping)
        goal = np.asarray(goal, float).reshape(-1)
        if goal.size != self._m or not np.all(np.isfinite(goal)):
            raise ValueError(f"{self.name}: goal must be {self._m} finite numbers, got {goal!r}")
        return EuclideanAttractorParameters(goal, float(stiffness), float(damping),
                                            float(weight), np.full(self._m, float(weight)))

    def gradient(self, e: np.ndarray, stiffness: float) -> np.ndarray:
        """grad phi at the error e."""
        if self.potential == "quadratic":
            return stiffness * e
        return stiffness * e / np.sqrt(1.0 + (e @ e) / self.length_scale ** 2)

    def potential_energy(self, e: np.ndarray, stiffness: float) -> float:
        """phi at the error e."""
        if self.potential == "quadratic":
            return 0.5 * stiffness * (e @ e)
        l2 = self.length_scale ** 2
        # l^2 (sqrt(1 + s) - 1) = l^2 s / (sqrt(1 + s) + 1): no cancellation at small s
        s = (e @ e) / l2
        return stiffness * l2 * s / (np.sqrt(1.0 + s) + 1.0)

    def terms(self, state, p: EuclideanAttractorParameters | None = None):
        p = self.defaults if p is None else p
        y, J, jdv, _ = self.map.evaluate(state)
        yd = J @ state.xd
        return J, p.weights, -self.gradient(y - p.goal, p.stiffness) - p.damping * yd - jdv

    def energy(self, state, p: EuclideanAttractorParameters | None = None):
        p = self.defaults if p is None else p
        y, J, _, _ = self.map.evaluate(state)
        yd = J @ state.xd
        return p.weight * (0.5 * (yd @ yd) + self.potential_energy(y - p.goal, p.stiffness))


@dc.dataclass(frozen=True)
class AttractorParameters:
    goal: np.ndarray       # the goal point, world frame
    direction: np.ndarray  # its unit direction from the sphere's centre
    stiffness: float
    damping: float
    weight: float
    weights: np.ndarray  # [weight], the 1x1 diagonal W


POTENTIALS = {"geodesic": HalfSquaredGeodesicDistance, "chordal": HalfSquaredChordalDistance}


class SphereAttractor(Task):
    """Attractor to a goal on S^2 (Table 1, row P).

    Leaf R with metric 1 through y, potential phi = k y and dissipation d:
    ydd = -k - d yd. ``potential`` chooses y:

    - ``"geodesic"``: y = d(p, goal)^2 / 2 (:class:`HalfSquaredGeodesicDistance`),
      the paper's k d^2 / 2; a cone at the goal's antipode (its gradient
      jumps there, and the energy can rise when a trajectory crosses it);
    - ``"chordal"``: y = |p - goal|^2 / 2 (:class:`HalfSquaredChordalDistance`),
      the same to second order at the goal and smooth everywhere: the
      energy never increases, from any start.

    Both keep the output finite at the goal, where d itself is not
    differentiable. Parameters: ``goal`` (a point on the sphere),
    ``stiffness``, ``damping``, ``weight``.
    """

    parameter_names = ("goal", "stiffness", "damping", "weight")

    def __init__(self, sphere: Sphere, goal, stiffness: float, damping: float = 0.0,
                 weight: float = 1.0, name: str = "attractor", potential: str = "geodesic"):
        self.name = name
        if potential not in POTENTIALS:
            raise ValueError(f"{name}: potential must be one of {sorted(POTENTIALS)}, "
                             f"got {potential!r}")
        self.potential = potential
        self.map = POTENTIALS[potential](sphere, goal)
        self.defaults = self._make(goal, stiffness, damping, weight)
        geodesic = potential == "geodesic"
        self._kernel = compiled("geodesic_attractor") if geodesic else None
        self._fuse("geodesic_attractor_into" if geodesic else None)

    def _make(self, goal, stiffness, damping, weight) -> AttractorParameters:
        _positive(self.name, stiffness=stiffness, weight=weight)
        _non_negative(self.name, damping=damping)
        sphere = self.map.sphere
        direction = unit_directions(sphere, goal, self.name, "goal")[0]
        return AttractorParameters(sphere.center + sphere.radius * direction, direction,
                                   float(stiffness), float(damping), float(weight),
                                   np.array([float(weight)]))

    @property
    def goal(self) -> np.ndarray:
        """The default goal point in the world frame."""
        return self.defaults.goal

    def terms(self, state, p: AttractorParameters | None = None):
        p = self.defaults if p is None else p
        if self._kernel is not None:  # the same, compiled (core/kernels.py)
            J, b = self._kernel(state.vectors, p.direction, self.map.sphere.radius ** 2,
                                p.stiffness, p.damping, state.xd)
            return J, p.weights, b
        y, J, jdv, _ = self.map.at(state, p.direction)
        yd = J @ state.xd
        return J, p.weights, -p.stiffness - p.damping * yd - jdv

    def accumulate(self, A, B, state, p: AttractorParameters | None = None):
        """A += J^T W J, B += J^T W b of :meth:`terms`, in place, in one
        compiled call (the geodesic potential: W = w, b = -k - d J xd - Jdot xd)."""
        p = self.defaults if p is None else p
        self._into(A, B, state.vectors, p.direction, self.map.sphere.radius ** 2, p.stiffness,
                   p.damping, state.xd, p.weights)

    def energy(self, state, p: AttractorParameters | None = None):
        p = self.defaults if p is None else p
        y, J, _, _ = self.map.at(state, p.direction)
        yd = J @ state.xd
        return p.weight * (0.5 * (yd @ yd) + p.stiffness * y[0])


@dc.dataclass(frozen=True)
class DampingParameters:
    damping: float
    weight: float


class SphereDamping(Task):
    """Damping on S^2 with the round metric (Table 1, row D).

    Identity map, H = g^{S^2}, phi = 0, D = d I (a (1,1) tensor, so chart
    independent): ydd = -d yd - Gamma(yd, yd); weight W = w g^{S^2}.
    Parameters: ``damping``, ``weight``.
    """

    parameter_names = ("damping", "weight")

    def __init__(self, sphere: Sphere, damping: float, weight: float = 1.0,
                 name: str = "sphere_damping"):
        self.sphere, self.name = sphere, name
        self.map = Identity(sphere)
        self.defaults = self._make(damping, weight)
        self._kernel = compiled("sphere_damping")
        self._fuse("sphere_damping_into")

    def _make(self, damping, weight) -> DampingParameters:
        _positive(self.name, damping=damping, weight=weight)
        return DampingParameters(float(damping), float(weight))

    def terms(self, state, p: DampingParameters | None = None):
        p = self.defaults if p is None else p
        x, xd = state.x, state.xd
        if self._kernel is not None:  # the same, compiled (core/kernels.py)
            W, b = self._kernel(x, xd, self.sphere.radius, p.damping, p.weight)
            return self.map.jacobian, W, b
        w = p.weight * self.sphere.metric_scale(x)
        return self.map.jacobian, np.array([w, w]), -p.damping * xd - Sphere.christoffel(x, xd)

    def accumulate(self, A, B, state, p: DampingParameters | None = None):
        """A += W and B += W b of :meth:`terms` (J = I), in place, in one
        compiled call (W = w lambda^2 I, b = -d xd - Gamma(xd, xd))."""
        p = self.defaults if p is None else p
        self._into(A, B, state.x, state.xd, self.sphere.radius, p.damping, p.weight)

    def energy(self, state, p: DampingParameters | None = None):
        p = self.defaults if p is None else p
        return p.weight * 0.5 * self.sphere.metric_scale(state.x) * (state.xd @ state.xd)


@dc.dataclass(frozen=True)
class ObstacleParameters:
    centers: np.ndarray     # (k, 3) world points on the sphere
    radii: np.ndarray       # (k,) geodesic radii, m
    velocities: np.ndarray  # (k, 3) velocities of the centres, m/s (tangent)
    a: float
    b: float
    weight: float
    a_m: float                  # a L^b: the same metric with y in metres (see terms)
    directions_T: np.ndarray    # (3, k) unit directions of the centres
    rates_T: np.ndarray | None  # (3, k) their rates, 1/s (None: all at rest)


class SphereObstacles(Task):
    """Obstacles on S^2 (Table 1, row O), all obstacles of a node in one task.

    Leaf R^k, y_i = geodesic distance to obstacle i's boundary (distance to
    its centre minus its radius), diagonal metric H_ii = exp(a / (b y_i^b)),
    phi = 0, D = 0, so ydd_i = a/2 y_i^-(b+1) yd_i^2
    (:func:`barrier_acceleration`). W_ii = w while approaching (yd_i < 0),
    else 0. For moving obstacles, yd_i is the rate of the distance (the
    obstacle's motion included, :meth:`GeodesicDistances.at`), so an obstacle
    approaching a resting tool activates the barrier.
    Scale-free: the metric reads the distance in units of ``length_scale``
    L (default the sphere's radius), H(y) = exp(a / (b (y/L)^b)), so that
    ydd = L sdd(y/L, yd/L) and the same a, b act alike on any sphere (the
    pure S^2 DS is then exactly similar under scaling). The paper's a, with
    y in metres, is L = 1.
    Parameters: ``centers`` (points on the sphere), ``radii``,
    ``velocities`` (tangent velocities of the centres, m/s; default at rest),
    ``a``, ``b``, ``weight``.
    """

    parameter_names = ("centers", "radii", "velocities", "a", "b", "weight")

    def __init__(self, sphere: Sphere, centers, radii, a: float = 0.04, b: float = 3.0,
                 weight: float = 1.0, name: str = "obstacles", velocities=None,
                 length_scale: float | None = None):
        self.sphere, self.name = sphere, name
        self.length_scale = sphere.radius if length_scale is None else float(length_scale)
        _positive(name, length_scale=self.length_scale)
        self.defaults = self._make(centers, radii, velocities, a, b, weight)
        d = self.defaults
        self.map = GeodesicDistances(sphere, d.centers, offsets=d.radii)
        self._kernel = compiled("geodesic_barrier")
        self._fuse("geodesic_barrier_into")

    def _make(self, centers, radii, velocities, a, b, weight) -> ObstacleParameters:
        sphere, name = self.sphere, self.name
        radii = np.atleast_1d(np.asarray(radii, float))
        centers = np.asarray(centers, float)
        if centers.ndim == 1 and centers.size % 3 == 0:  # 3k numbers: k points
            centers = centers.reshape(-1, 3)
        dirs = unit_directions(sphere, centers, name, "centers")
        if radii.shape != (len(dirs),):
            raise ValueError(f"{name}: need one radius per centre, got {radii.shape[0]} radii "
                             f"for {len(dirs)} centres")
        _positive(name, radii=radii, a=a, b=b, weight=weight)
        if np.any(radii >= np.pi * sphere.radius):
            raise ValueError(f"{name}: radii {radii.tolist()} must be below pi * r = "
                             f"{np.pi * sphere.radius:g} (an obstacle may not cover the sphere)")
        vel = _velocities(name, velocities, len(dirs))
        # only the tangent part moves a centre along the sphere
        rates = vel / sphere.radius
        rates = rates - np.einsum("ij,ij->i", rates, dirs)[:, None] * dirs
        return ObstacleParameters(sphere.center + sphere.radius * dirs, radii,
                                  rates * sphere.radius, float(a), float(b), float(weight),
                                  float(a) * self.length_scale ** float(b),
                                  np.ascontiguousarray(dirs.T),
                                  np.ascontiguousarray(rates.T) if np.any(rates) else None)

    @property
    def centers(self) -> np.ndarray:
        return self.defaults.centers

    @property
    def radii(self) -> np.ndarray:
        return self.defaults.radii

    def terms(self, state, p: ObstacleParameters | None = None):
        p = self.defaults if p is None else p
        if self._kernel is not None:  # the same, compiled (core/kernels.py)
            moving = p.rates_T is not None
            return self._kernel(state.vectors, p.directions_T, p.radii,
                                p.rates_T if moving else p.directions_T, moving, state.scale,
                                self.sphere.radius, p.a_m, p.b, p.weight, state.xd)
        y, J, jdv, drift = self.map.at(state, p.directions_T, p.radii, p.rates_T)
        # L sdd(y/L, yd/L) with a is the metric in metres with a L^b: one formula
        return approach_barrier_terms(y, J, jdv, drift, state.xd, p)

    def accumulate(self, A, B, state, p: ObstacleParameters | None = None):
        """A += J^T W J, B += J^T W b of :meth:`terms`, in place, in one
        compiled call (W_ii = w while yd_i < 0, b_i = ydd_i - (Jdot xd)_i)."""
        p = self.defaults if p is None else p
        moving = p.rates_T is not None
        self._into(A, B, state.vectors, p.directions_T, p.radii,
                   p.rates_T if moving else p.directions_T, moving, state.scale,
                   self.sphere.radius, p.a_m, p.b, p.weight, state.xd)


@dc.dataclass(frozen=True)
class BarrierParameters:
    a: float
    b: float
    weight: float
    a_m: float  # a L^b: the same metric with y in its own units (m, rad)


class DistanceBarrier(Task):
    """The obstacle DS of :class:`SphereObstacles` on any map to distances
    y in R^k (a half-space: :class:`~drake_pbds.core.task_maps.PlaneDistance`;
    balls: :class:`~drake_pbds.core.task_maps.BallDistances`; ...).

    Diagonal metric H_ii = exp(a / (b (y_i/L)^b)) with L = ``length_scale``
    (in the units of y; L = 1 reads a in them, as the paper's a in metres),
    phi = 0, D = 0, so ydd_i = a L^b / 2 y_i^-(b+1) yd_i^2
    (:func:`barrier_acceleration`); approach-only weight W_ii = w while
    yd_i < 0, else 0 (:func:`approach_barrier_terms`).
    Parameters: ``a``, ``b``, ``weight``.
    """

    parameter_names = ("a", "b", "weight")

    def __init__(self, task_map, a: float, b: float, weight: float = 1.0,
                 length_scale: float = 1.0, name: str = "distance_barrier"):
        if not task_map.codomain.is_euclidean:
            raise ValueError(f"{name}: codomain must be Euclidean, got {task_map.codomain}")
        self.map, self.name = task_map, name
        self.length_scale = float(length_scale)
        _positive(name, length_scale=self.length_scale)
        self.defaults = self._make(a, b, weight)

    def _make(self, a, b, weight) -> BarrierParameters:
        _positive(self.name, a=a, b=b, weight=weight)
        return BarrierParameters(float(a), float(b), float(weight),
                                 float(a) * self.length_scale ** float(b))

    def terms(self, state, p: BarrierParameters | None = None):
        p = self.defaults if p is None else p
        y, J, jdv, _ = self.map.evaluate(state)
        return approach_barrier_terms(y, J, jdv, None, state.xd, p)


class JointLimitBarrier(DistanceBarrier):
    """Barrier at both ends of every joint: the obstacle DS on y = distances
    to the limits (:class:`JointLimitDistances`), active while approaching.

    Unlike an obstacle on S^2 (whose weight is part of the S^2 DS the robot
    tracks), a joint's weight must vanish far from its limits, or it would
    brake every moving joint (ydd ~ 0 there). The weight is the barrier
    metric's excess over the Euclidean one, W_ii = w (H_ii - 1) =
    w expm1(a / (b y^b)), with the exponent capped at 20 so that A stays
    well conditioned. y is read in units of ``length_scale`` (rad, default
    1) as for :class:`SphereObstacles`. Parameters: ``a``, ``b``,
    ``weight``.
    """

    def __init__(self, lower, upper, a: float, b: float, weight: float = 1.0,
                 name: str = "joint_limits", length_scale: float = 1.0):
        super().__init__(JointLimitDistances(lower, upper), a, b, weight, length_scale, name)
        self._kernel = compiled("joint_limit_barrier")
        self._fuse("joint_limit_barrier_into")

    def terms(self, state, p: BarrierParameters | None = None):
        p = self.defaults if p is None else p
        if self._kernel is not None:  # the same, compiled (core/kernels.py)
            m = self.map
            W, b = self._kernel(state.x, state.xd, m.lower, m.upper, p.a_m, p.b, p.weight,
                                1e-6 * self.length_scale)
            return m.jacobian, W, b
        y, J, _, _ = self.map.evaluate(state)  # linear: Jdot = 0
        y = np.maximum(y, 1e-6 * self.length_scale)
        yd = J @ state.xd
        # a / (b (y/L)^b) = a L^b / (b y^b): the barrier in rad with a_m = a L^b
        excess = np.expm1(np.minimum(p.a_m / p.b * y ** -p.b, 20.0))
        w = (yd < 0.0) * (p.weight * excess)
        return J, w, barrier_acceleration(y, yd, p.a_m, p.b)

    def accumulate(self, A, B, state, p: BarrierParameters | None = None):
        """A += J^T W J, B += J^T W b of :meth:`terms`, in place, in one
        compiled call; J = [I; -I], so by the diagonal:
        A_jj += W_lo,j + W_hi,j, B_j += W_lo,j b_lo,j - W_hi,j b_hi,j."""
        p = self.defaults if p is None else p
        m = self.map
        self._into(A, B, state.x, state.xd, m.lower, m.upper, p.a_m, p.b, p.weight,
                   1e-6 * self.length_scale)


@dc.dataclass(frozen=True)
class BallObstacleParameters:
    centers: np.ndarray     # (k, 3) centres, m
    radii: np.ndarray       # (k,) radii, m
    velocities: np.ndarray  # (k, 3) velocities of the centres, m/s
    a: float
    b: float
    weight: float
    a_m: float                 # a L^b: the metric with y in metres
    moving: np.ndarray | None  # the velocities, None when all are at rest


class BallObstacles(Task):
    """Balls in R^3 for a point (a node on R^3, e.g. through
    :class:`~drake_pbds.core.robot.BodyPoint`), all of a node in one task.

    Leaf R^k, y_i = |p - c_i| - r_i (:class:`BallDistances`), the barrier
    DS of :class:`DistanceBarrier` on it (metric exp(a / (b (y/L)^b)),
    approach-only weight). Moving balls (centres at constant
    ``velocities``): yd_i is the rate of the distance with the ball's motion
    included (:meth:`BallDistances.at`), so a ball approaching a resting
    point activates the barrier. ``length_scale`` L (m, default 1: the
    paper's a in metres). Parameters: ``centers``, ``radii``,
    ``velocities`` (m/s, default at rest), ``a``, ``b``, ``weight``.
    """

    parameter_names = ("centers", "radii", "velocities", "a", "b", "weight")

    def __init__(self, centers, radii, a: float, b: float, weight: float = 1.0,
                 length_scale: float = 1.0, velocities=None, name: str = "ball_obstacles"):
        self.name = name
        self.length_scale = float(length_scale)
        _positive(name, length_scale=self.length_scale)
        self.defaults = d = self._make(centers, radii, velocities, a, b, weight)
        self.map = BallDistances(d.centers, d.radii)

    def _make(self, centers, radii, velocities, a, b, weight) -> BallObstacleParameters:
        centers, radii = balls(centers, radii, self.name)
        _positive(self.name, radii=radii, a=a, b=b, weight=weight)
        vel = _velocities(self.name, velocities, len(radii))
        return BallObstacleParameters(centers, radii, vel, float(a), float(b), float(weight),
                                      float(a) * self.length_scale ** float(b),
                                      vel if np.any(vel) else None)

    def terms(self, state, p: BallObstacleParameters | None = None):
        p = self.defaults if p is None else p
        y, J, jdv, drift = self.map.at(state, p.centers, p.radii, p.moving)
        return approach_barrier_terms(y, J, jdv, drift, state.xd, p)
