"""Leaf tasks: second-order DS on the leaf manifolds (paper Eq. 1-2, Table 1).

Each task owns the map from its node to its leaf manifold and a DS

    ydd = -H^-1 grad(phi) - D yd - Gamma(y)(yd, yd)          (Eq. 1-2)

with metric H, potential phi and dissipation D, plus a weight metric W.
``terms(state)`` returns what the pullback (Eq. 3 and 8) needs:
``(J, W, b)`` with ``b = ydd_desired - Jdot yd``; ``W`` is a vector when the
weight metric is diagonal (most tasks: it avoids dense products).

``energy(state)`` is the task's weighted DS energy ``w (|yd|^2_H / 2 + phi)``,
defined where W = w H; their sum never increases along the pulled-back DS.
"""

from __future__ import annotations

import numpy as np

from drake_pbds.manifolds import Euclidean, Sphere
from drake_pbds.task_maps import (
    GeodesicDistances,
    HalfSquaredGeodesicDistance,
    Identity,
    JointLimitDistances,
    _unit_directions,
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


class SpringDamper:
    """Euclidean leaf: H = I, phi = k |y - y*|^2 / 2, D = d I, W = w I.

    Holds the end effector on the sphere (map: surface distance), aligns the
    tool axis, and regularizes the joints (map: identity, y* = posture).
    """

    def __init__(self, task_map, stiffness: float, damping: float, weight: float = 1.0,
                 target=None, name: str = "spring_damper"):
        if not isinstance(task_map.codomain, Euclidean):
            raise ValueError(f"{name}: codomain must be Euclidean, got {task_map.codomain}")
        _non_negative(name, stiffness=stiffness, damping=damping)
        _positive(name, weight=weight)
        m = task_map.codomain.dim
        self.map, self.name = task_map, name
        self.stiffness, self.damping = float(stiffness), float(damping)
        self.target = np.zeros(m) if target is None else np.asarray(target, float).reshape(m)
        self._w = np.full(m, float(weight))

    def acceleration(self, y, yd):
        return -self.stiffness * (y - self.target) - self.damping * yd

    def terms(self, state):
        y, J, jdv, _ = self.map.evaluate(state)
        yd = J @ state.xd
        return J, self._w, self.acceleration(y, yd) - jdv

    def energy(self, state):
        y, J, _, _ = self.map.evaluate(state)
        yd = J @ state.xd
        e = y - self.target
        return self._w[0] * 0.5 * (yd @ yd + self.stiffness * (e @ e))


class PointAttractor:
    """Attractor to a goal on S^2 (Table 1, row P).

    Leaf R with metric 1 through y = d(p, goal)^2 / 2
    (:class:`HalfSquaredGeodesicDistance`), potential phi = k y (the paper's
    k d^2 / 2) and dissipation d: ydd = -k - d yd. The smooth coordinate keeps
    the output finite at the goal, where d itself is not differentiable.
    """

    def __init__(self, sphere: Sphere, goal, stiffness: float, damping: float = 0.0,
                 weight: float = 1.0, name: str = "attractor"):
        _positive(name, stiffness=stiffness, weight=weight)
        _non_negative(name, damping=damping)
        self.map = HalfSquaredGeodesicDistance(sphere, goal)
        self.name = name
        self.stiffness, self.damping = float(stiffness), float(damping)
        self._w = np.array([float(weight)])

    @property
    def goal(self) -> np.ndarray:
        """The goal point in the world frame."""
        return self.map.sphere.center + self.map.sphere.radius * self.map.goal[0]

    def set_goal(self, point) -> None:
        """Move the goal to ``point`` (on the sphere; ValueError otherwise).
        Obstacles are not checked again: keep the new goal clear of them."""
        self.map.set_goal(point)

    def terms(self, state):
        y, J, jdv, _ = self.map.evaluate(state)
        yd = J @ state.xd
        return J, self._w, -self.stiffness - self.damping * yd - jdv

    def energy(self, state):
        y, J, _, _ = self.map.evaluate(state)
        yd = J @ state.xd
        return self._w[0] * (0.5 * (yd @ yd) + self.stiffness * y[0])


class SphereDamping:
    """Damping on S^2 with the round metric (Table 1, row D).

    Identity map, H = g^{S^2}, phi = 0, D = d I (a (1,1) tensor, so chart
    independent): ydd = -d yd - Gamma(yd, yd); weight W = w g^{S^2}.
    """

    def __init__(self, sphere: Sphere, damping: float, weight: float = 1.0,
                 name: str = "sphere_damping"):
        _positive(name, damping=damping, weight=weight)
        self.sphere, self.name = sphere, name
        self.map = Identity(sphere)
        self.damping, self.weight = float(damping), float(weight)

    def terms(self, state):
        x, xd = state.x, state.xd
        w = self.weight * self.sphere.metric_scale(x)
        return self.map.jacobian, np.array([w, w]), -self.damping * xd - Sphere.christoffel(x, xd)

    def energy(self, state):
        return self.weight * 0.5 * self.sphere.metric_scale(state.x) * (state.xd @ state.xd)


class ObstacleAvoidance:
    """Obstacles on S^2 (Table 1, row O), all obstacles of a node in one task.

    Leaf R^k, y_i = geodesic distance to obstacle i's boundary (distance to
    its centre minus its radius), diagonal metric H_ii = exp(a / (b y_i^b)),
    phi = 0, D = 0, so ydd_i = a/2 y_i^-(b+1) yd_i^2
    (:func:`barrier_acceleration`). W_ii = w while approaching (yd_i < 0),
    else 0.
    """

    def __init__(self, sphere: Sphere, centers, radii, a: float = 1.0, b: float = 3.0,
                 weight: float = 1.0, name: str = "obstacles"):
        radii = np.atleast_1d(np.asarray(radii, float))
        dirs = _unit_directions(sphere, centers, name, "centers")
        if radii.shape != (len(dirs),):
            raise ValueError(f"{name}: need one radius per centre, got {radii.shape[0]} radii "
                             f"for {len(dirs)} centres")
        _positive(name, radii=radii, a=a, b=b, weight=weight)
        if np.any(radii >= np.pi * sphere.radius):
            raise ValueError(f"{name}: radii {radii.tolist()} must be below pi * r = "
                             f"{np.pi * sphere.radius:g} (an obstacle may not cover the sphere)")
        self.sphere, self.name = sphere, name
        self.centers = sphere.center + sphere.radius * dirs
        self.radii = radii
        self.a, self.b, self.weight = float(a), float(b), float(weight)
        self.map = GeodesicDistances(sphere, self.centers, offsets=radii)

    def terms(self, state):
        y, J, jdv, _ = self.map.evaluate(state)
        yd = J @ state.xd
        w = (yd < 0.0) * self.weight  # np.where's Python wrapper costs more
        return J, w, barrier_acceleration(y, yd, self.a, self.b) - jdv


class JointLimitBarrier:
    """Barrier at both ends of every joint: the obstacle DS on y = distances
    to the limits (:class:`JointLimitDistances`), active while approaching.

    Unlike an obstacle on S^2 (whose weight is part of the S^2 DS the robot
    tracks), a joint's weight must vanish far from its limits, or it would
    brake every moving joint (ydd ~ 0 there). The weight is the barrier
    metric's excess over the Euclidean one, W_ii = w (H_ii - 1) =
    w expm1(a / (b y^b)), with the exponent capped at 20 so that A stays
    well conditioned.
    """

    def __init__(self, lower, upper, a: float, b: float, weight: float = 1.0,
                 name: str = "joint_limits"):
        _positive(name, a=a, b=b, weight=weight)
        self.map = JointLimitDistances(lower, upper)
        self.name = name
        self.a, self.b, self.weight = float(a), float(b), float(weight)

    def terms(self, state):
        y, J, _, _ = self.map.evaluate(state)  # linear: Jdot = 0
        y = np.maximum(y, 1e-6)
        yd = J @ state.xd
        excess = np.expm1(np.minimum(self.a / self.b * y ** -self.b, 20.0))
        w = (yd < 0.0) * (self.weight * excess)
        return J, w, barrier_acceleration(y, yd, self.a, self.b)
