"""The leaf tasks on S^2 (paper Table 1): the attractor (row P), the
damping (row D) and the obstacles (row O). Each task's terms are one
kernel (:mod:`~drake_pbds.core.compiled`) and its ``accumulate`` that
kernel followed by its sum into the node's normal equations (Eq. 8), in
one compiled call."""

from __future__ import annotations

import dataclasses as dc

import numpy as np

from drake_pbds.core.barrier import approach_barrier
from drake_pbds.core.compiled import compiled, kernel
from drake_pbds.core.linalg import add_diagonal, add_terms, matvec, normal_equations
from drake_pbds.core.sphere import Sphere, christoffel, metric_scale, unit_directions
from drake_pbds.core.sphere_maps import (
    GeodesicDistances,
    HalfSquaredChordalDistance,
    HalfSquaredGeodesicDistance,
    geodesic_distances,
    half_squared_geodesic,
)
from drake_pbds.core.task_maps import Identity
from drake_pbds.core.tasks import Task, center_velocities, non_negative, positive


@kernel
def attractor_rhs(J, jdv, xd, stiffness, damping):
    """b of the attractor's leaf DS ydd = -k - d yd (metric 1, phi = k y,
    Eq. 1-2) pulled back (Eq. 3): b = -k - d J xd - Jdot_v, J xd summed in
    index order (:func:`~drake_pbds.core.linalg.matvec`)."""
    return attractor_b(jdv, matvec(J, xd), stiffness, damping)


@kernel
def attractor_b(jdv, yd, stiffness, damping):
    """b = -k - d yd - Jdot_v of :func:`attractor_rhs` for given rates yd
    (the chordal attractor's, J xd by numpy's BLAS)."""
    return -stiffness - damping * yd - jdv


@kernel
def geodesic_attractor_into(A, B, vectors, goal, r2, stiffness, damping, xd, weights):
    """A += J^T W J, B += J^T W b of the attractor on
    :func:`~drake_pbds.core.sphere_maps.half_squared_geodesic`, in place."""
    _, J, jdv = half_squared_geodesic(vectors, goal, r2)
    normal_equations(A, B, J, weights, attractor_rhs(J, jdv, xd, stiffness, damping))


@dc.dataclass(frozen=True)
class AttractorParameters:
    goal: np.ndarray       # the goal point, world frame
    direction: np.ndarray  # its unit direction from the sphere's centre
    stiffness: float
    damping: float
    weight: float
    weights: np.ndarray  # [weight], the 1x1 diagonal W


# potential -> (its map, its accumulate kernel; None: its terms summed)
POTENTIALS = {"geodesic": (HalfSquaredGeodesicDistance, geodesic_attractor_into),
              "chordal": (HalfSquaredChordalDistance, None)}


class SphereAttractor(Task):
    """Attractor to a goal on S^2 (Table 1, row P).

    Leaf R with metric 1 through y, potential phi = k y and dissipation d:
    ydd = -k - d yd. ``potential`` chooses y:

    - ``"chordal"`` (default): y = |p - goal|^2 / 2
      (:class:`~drake_pbds.core.sphere_maps.HalfSquaredChordalDistance`),
      the same as the geodesic one to second order at the goal and smooth
      everywhere: the energy never increases, from any start;
    - ``"geodesic"``: y = d(p, goal)^2 / 2
      (:class:`~drake_pbds.core.sphere_maps.HalfSquaredGeodesicDistance`),
      the paper's k d^2 / 2; a cone at the goal's antipode (its gradient
      jumps there, and the energy can rise when a trajectory crosses it).

    Both keep the output finite at the goal, where d itself is not
    differentiable. Parameters: ``goal`` (a point on the sphere),
    ``stiffness``, ``damping``, ``weight``.
    """

    parameter_names = ("goal", "stiffness", "damping", "weight")

    def __init__(self, sphere: Sphere, goal, stiffness: float, damping: float = 0.0,
                 weight: float = 1.0, name: str = "attractor", potential: str = "chordal"):
        self.name = name
        if potential not in POTENTIALS:
            raise ValueError(f"{name}: potential must be one of {sorted(POTENTIALS)}, "
                             f"got {potential!r}")
        self.potential = potential
        distance, into = POTENTIALS[potential]
        self.map = distance(sphere, goal)
        self.defaults = self._make(goal, stiffness, damping, weight)
        self._rhs = compiled(attractor_rhs)
        self._into = None if into is None else compiled(into)

    def _make(self, goal, stiffness, damping, weight) -> AttractorParameters:
        positive(self.name, stiffness=stiffness, weight=weight)
        non_negative(self.name, damping=damping)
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
        _, J, jdv, _ = self.map.at(state, p.direction)
        if self._into is None:  # the chordal map is numpy: its rates by numpy's BLAS too
            return J, p.weights, attractor_b(jdv, J @ state.xd, p.stiffness,
                                                    p.damping)
        return J, p.weights, self._rhs(J, jdv, state.xd, p.stiffness, p.damping)

    def accumulate(self, A, B, state, p: AttractorParameters | None = None):
        """A += J^T W J, B += J^T W b of :meth:`terms`: in one compiled call
        for the geodesic potential, the terms summed for the chordal one."""
        p = self.defaults if p is None else p
        if self._into is None:
            add_terms(A, B, *self.terms(state, p))
            return
        self._into(A, B, state.vectors, p.direction, self.map.sphere.radius ** 2, p.stiffness,
                   p.damping, state.xd, p.weights)

    def energy(self, state, p: AttractorParameters | None = None):
        p = self.defaults if p is None else p
        y, J, _, _ = self.map.at(state, p.direction)
        yd = J @ state.xd
        return p.weight * (0.5 * (yd @ yd) + p.stiffness * y[0])


@kernel
def sphere_damping(x, xd, radius, damping, weight):
    """``(W, b)`` of :class:`SphereDamping` (J = I): W = w lambda^2 [1, 1]
    (:func:`~drake_pbds.core.sphere.metric_scale`) and
    b = -d xd - Gamma(xd, xd) (:func:`~drake_pbds.core.sphere.christoffel`)."""
    W = np.full(2, weight * metric_scale(x, radius))
    gamma = christoffel(x, xd)
    b = np.empty(2)
    for i in range(2):
        b[i] = -damping * xd[i] - gamma[i]
    return W, b


@kernel
def sphere_damping_into(A, B, x, xd, radius, damping, weight):
    """A += W and B += W b with (W, b) of :func:`sphere_damping`, in place."""
    W, rhs = sphere_damping(x, xd, radius, damping, weight)
    add_diagonal(A, B, W, rhs, 1.0)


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
        self._terms, self._into = compiled(sphere_damping), compiled(sphere_damping_into)

    def _make(self, damping, weight) -> DampingParameters:
        positive(self.name, damping=damping, weight=weight)
        return DampingParameters(float(damping), float(weight))

    def terms(self, state, p: DampingParameters | None = None):
        p = self.defaults if p is None else p
        W, b = self._terms(state.x, state.xd, self.sphere.radius, p.damping, p.weight)
        return self.map.jacobian, W, b

    def accumulate(self, A, B, state, p: DampingParameters | None = None):
        """A += W and B += W b of :meth:`terms` (J = I), in one compiled call."""
        p = self.defaults if p is None else p
        self._into(A, B, state.x, state.xd, self.sphere.radius, p.damping, p.weight)

    def energy(self, state, p: DampingParameters | None = None):
        p = self.defaults if p is None else p
        return p.weight * 0.5 * self.sphere.metric_scale(state.x) * (state.xd @ state.xd)


@kernel
def sphere_obstacles(vectors, points_T, offsets, rates_T, moving, scale, r, a_m, b, weight,
                     xd):
    """``(J, W, b)`` of :class:`SphereObstacles`: the distances of
    :func:`~drake_pbds.core.sphere_maps.geodesic_distances` and the
    approach-only barrier on them
    (:func:`~drake_pbds.core.barrier.approach_barrier`, rates
    yd = J xd + drift)."""
    y, J, jdv, drift = geodesic_distances(vectors, points_T, offsets, rates_T, moving, scale, r)
    W, rhs = approach_barrier(y, matvec(J, xd) + drift, jdv, weight, a_m, b)
    return J, W, rhs


@kernel
def sphere_obstacles_into(A, B, vectors, points_T, offsets, rates_T, moving, scale, r, a_m, b,
                          weight, xd):
    """A += J^T W J and B += J^T W b of :func:`sphere_obstacles`, in place."""
    J, W, rhs = sphere_obstacles(vectors, points_T, offsets, rates_T, moving, scale, r, a_m, b,
                                 weight, xd)
    normal_equations(A, B, J, W, rhs)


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
    (:func:`~drake_pbds.core.barrier.barrier_acceleration`). W_ii = w while
    approaching (yd_i < 0), else 0. For moving obstacles, yd_i is the rate
    of the distance (the obstacle's motion included,
    :meth:`~drake_pbds.core.sphere_maps.GeodesicDistances.at`), so an
    obstacle approaching a resting tool activates the barrier.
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
        positive(name, length_scale=self.length_scale)
        self.defaults = self._make(centers, radii, velocities, a, b, weight)
        d = self.defaults
        self.map = GeodesicDistances(sphere, d.centers, offsets=d.radii)
        self._terms, self._into = compiled(sphere_obstacles), compiled(sphere_obstacles_into)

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
        positive(name, radii=radii, a=a, b=b, weight=weight)
        if np.any(radii >= np.pi * sphere.radius):
            raise ValueError(f"{name}: radii {radii.tolist()} must be below pi * r = "
                             f"{np.pi * sphere.radius:g} (an obstacle may not cover the sphere)")
        vel = center_velocities(name, velocities, len(dirs))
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

    def _arguments(self, state, p: ObstacleParameters):
        moving = p.rates_T is not None
        # L sdd(y/L, yd/L) with a is the metric in metres with a L^b: one formula
        return (state.vectors, p.directions_T, p.radii, p.rates_T if moving else p.directions_T,
                moving, state.scale, self.sphere.radius, p.a_m, p.b, p.weight, state.xd)

    def terms(self, state, p: ObstacleParameters | None = None):
        return self._terms(*self._arguments(state, self.defaults if p is None else p))

    def accumulate(self, A, B, state, p: ObstacleParameters | None = None):
        """A += J^T W J, B += J^T W b of :meth:`terms`, in one compiled call
        (W_ii = w while yd_i < 0, b_i = ydd_i - (Jdot xd)_i)."""
        p = self.defaults if p is None else p
        moving = p.rates_T is not None
        self._into(A, B, state.vectors, p.directions_T, p.radii,
                   p.rates_T if moving else p.directions_T, moving, state.scale,
                   self.sphere.radius, p.a_m, p.b, p.weight, state.xd)
