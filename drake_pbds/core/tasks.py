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

``energy(state, params)`` is the task's weighted DS energy
``w (|yd|^2_H / 2 + phi)``, defined where W = w H; their sum never
increases along the pulled-back DS.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np

from drake_pbds.core.manifolds import Sphere
from drake_pbds.core.task_maps import (
    GeodesicDistances,
    HalfSquaredChordalDistance,
    HalfSquaredGeodesicDistance,
    Identity,
    JointLimitDistances,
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


class Task:
    """Base of the leaf tasks: a name, a map, and parameters resolved from
    overrides (subclasses define ``_make(**values)``, which checks values and
    returns the parameter object, and ``parameter_names``)."""

    parameter_names: tuple = ()
    name: str
    defaults: object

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
        yd = J @ state.xd
        return J, p.weights, -p.stiffness * (y - p.target) - p.damping * yd - jdv

    def energy(self, state, p: GainParameters | None = None):
        p = self.defaults if p is None else p
        y, J, _, _ = self.map.evaluate(state)
        yd = J @ state.xd
        e = y - p.target
        return p.weight * 0.5 * (yd @ yd + p.stiffness * (e @ e))


@dc.dataclass(frozen=True)
class AttractorParameters:
    goal: np.ndarray       # the goal point, world frame
    direction: np.ndarray  # its unit direction from the sphere's centre
    stiffness: float
    damping: float
    weight: float
    weights: np.ndarray  # [weight], the 1x1 diagonal W


POTENTIALS = {"geodesic": HalfSquaredGeodesicDistance, "chordal": HalfSquaredChordalDistance}


class PointAttractor(Task):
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
        y, J, jdv, _ = self.map.at(state, p.direction)
        yd = J @ state.xd
        return J, p.weights, -p.stiffness - p.damping * yd - jdv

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

    def _make(self, damping, weight) -> DampingParameters:
        _positive(self.name, damping=damping, weight=weight)
        return DampingParameters(float(damping), float(weight))

    def terms(self, state, p: DampingParameters | None = None):
        p = self.defaults if p is None else p
        x, xd = state.x, state.xd
        w = p.weight * self.sphere.metric_scale(x)
        return self.map.jacobian, np.array([w, w]), -p.damping * xd - Sphere.christoffel(x, xd)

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


class ObstacleAvoidance(Task):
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
        if velocities is None:
            vel = np.zeros((len(dirs), 3))
        else:
            vel = np.asarray(velocities, float).reshape(-1, 3) if np.size(velocities) else \
                np.zeros((0, 3))
            if vel.shape != (len(dirs), 3) or not np.all(np.isfinite(vel)):
                raise ValueError(f"{name}: velocities must be one finite 3-vector per centre, "
                                 f"got {velocities!r}")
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
        y, J, jdv, drift = self.map.at(state, p.directions_T, p.radii, p.rates_T)
        yd = J @ state.xd
        if drift is not None:
            yd = yd + drift
        w = (yd < 0.0) * p.weight  # np.where's Python wrapper costs more
        # L sdd(y/L, yd/L) with a is the metric in metres with a L^b: one formula
        return J, w, barrier_acceleration(y, yd, p.a_m, p.b) - jdv


@dc.dataclass(frozen=True)
class BarrierParameters:
    a: float
    b: float
    weight: float
    a_m: float  # a L^b: the same metric with y in the joints' own units (rad)


class JointLimitBarrier(Task):
    """Barrier at both ends of every joint: the obstacle DS on y = distances
    to the limits (:class:`JointLimitDistances`), active while approaching.

    Unlike an obstacle on S^2 (whose weight is part of the S^2 DS the robot
    tracks), a joint's weight must vanish far from its limits, or it would
    brake every moving joint (ydd ~ 0 there). The weight is the barrier
    metric's excess over the Euclidean one, W_ii = w (H_ii - 1) =
    w expm1(a / (b y^b)), with the exponent capped at 20 so that A stays
    well conditioned. y is read in units of ``length_scale`` (rad, default
    1) as for :class:`ObstacleAvoidance`. Parameters: ``a``, ``b``,
    ``weight``.
    """

    parameter_names = ("a", "b", "weight")

    def __init__(self, lower, upper, a: float, b: float, weight: float = 1.0,
                 name: str = "joint_limits", length_scale: float = 1.0):
        self.map = JointLimitDistances(lower, upper)
        self.name = name
        self.length_scale = float(length_scale)
        _positive(name, length_scale=self.length_scale)
        self.defaults = self._make(a, b, weight)

    def _make(self, a, b, weight) -> BarrierParameters:
        _positive(self.name, a=a, b=b, weight=weight)
        return BarrierParameters(float(a), float(b), float(weight),
                                 float(a) * self.length_scale ** float(b))

    def terms(self, state, p: BarrierParameters | None = None):
        p = self.defaults if p is None else p
        y, J, _, _ = self.map.evaluate(state)  # linear: Jdot = 0
        y = np.maximum(y, 1e-6 * self.length_scale)
        yd = J @ state.xd
        # a / (b (y/L)^b) = a L^b / (b y^b): the barrier in rad with a_m = a L^b
        excess = np.expm1(np.minimum(p.a_m / p.b * y ** -p.b, 20.0))
        w = (yd < 0.0) * (p.weight * excess)
        return J, w, barrier_acceleration(y, yd, p.a_m, p.b)
