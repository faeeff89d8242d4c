"""The obstacle DS on distances (paper Table 1, row O), shared by every
barrier: :class:`DistanceBarrier` on any map to distances,
:class:`BallObstacles` for a point among balls, and the barriers of
:mod:`~drake_pbds.core.sphere_tasks`, :mod:`~drake_pbds.core.joint_limits`
and :mod:`~drake_pbds.core.whole_body`.

The barrier metric on a distance y is H(y) = exp(a / (b y^b)), phi = 0,
D = 0: Gamma = H' / (2H) = -a / 2 * y^-(b+1), so the leaf DS (Eq. 1-2) is

    ydd = -Gamma yd^2 = a / 2 * y^-(b+1) * yd^2     (:func:`barrier_acceleration`)

computed directly (H itself overflows a double below
y ~ (a / 2130 b)^(1/b)), with y floored at :data:`DISTANCE_FLOOR`. Its
weight is approach-only (:func:`approach_weight`): w while yd < 0, else 0.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np

from drake_pbds.core.compiled import compiled, kernel
from drake_pbds.core.linalg import matvec, normal_equations
from drake_pbds.core.task_maps import BallDistances, balls
from drake_pbds.core.tasks import Task, center_velocities, positive

DISTANCE_FLOOR = 1e-6
"""Distances (in their own units) are floored here in the barrier's
acceleration, so that it stays finite at and inside an obstacle."""


@kernel
def floored(y, floor):
    """max(y, floor), NaN staying NaN (Python's max would depend on the order)."""
    return floor if y < floor else y


@kernel
def capped(y, cap):
    """min(y, cap), NaN staying NaN."""
    return cap if y > cap else y


@kernel
def barrier_acceleration(y, yd, a, b):
    """ydd = a / 2 * y^-(b+1) * yd^2 of the barrier metric exp(a / (b y^b))
    (module docstring), y floored at :data:`DISTANCE_FLOOR`."""
    return 0.5 * a * floored(y, DISTANCE_FLOOR) ** (-(b + 1.0)) * yd * yd


@kernel
def approach_weight(yd, weight):
    """``weight`` while approaching (yd < 0), else 0; a NaN weight stays NaN."""
    return (1.0 if yd < 0.0 else 0.0) * weight


@kernel
def approach_barrier(y, yd, jdv, weight, a, b):
    """``(W, b)`` of the barrier DS on distances y with rates yd and
    Jdot*v ``jdv`` (Eq. 1-2 pulled back, Eq. 3): W_i = w while yd_i < 0,
    b_i = :func:`barrier_acceleration` - jdv_i; ``a`` is the metric in the
    units of y (a L^b)."""
    k = y.shape[0]
    W = np.empty(k)
    rhs = np.empty(k)
    for i in range(k):
        W[i] = approach_weight(yd[i], weight)
        rhs[i] = barrier_acceleration(y[i], yd[i], a, b) - jdv[i]
    return W, rhs


@kernel
def approach_barrier_into(A, B, J, y, yd, jdv, weight, a, b):
    """A += J^T W J and B += J^T W b of :func:`approach_barrier`, in place (Eq. 8)."""
    W, rhs = approach_barrier(y, yd, jdv, weight, a, b)
    normal_equations(A, B, J, W, rhs)


@kernel
def barrier_terms(y, J, jdv, drift, xd, weight, a, b):
    """``(W, b)`` of :func:`approach_barrier` with the rates
    yd = J xd + drift (``drift``: the rate at zero node velocity)."""
    return approach_barrier(y, matvec(J, xd) + drift, jdv, weight, a, b)


@kernel
def barrier_into(A, B, y, J, jdv, drift, xd, weight, a, b):
    """A += J^T W J and B += J^T W b of :func:`barrier_terms`, in place (Eq. 8)."""
    approach_barrier_into(A, B, J, y, matvec(J, xd) + drift, jdv, weight, a, b)


@dc.dataclass(frozen=True)
class BarrierParameters:
    a: float
    b: float
    weight: float
    a_m: float  # a L^b: the same metric with y in its own units (m, rad)


class DistanceBarrier(Task):
    """The obstacle DS on any map to distances y in R^k (a half-space:
    :class:`~drake_pbds.core.task_maps.PlaneDistance`; balls:
    :class:`~drake_pbds.core.task_maps.BallDistances`; ...).

    Diagonal metric H_ii = exp(a / (b (y_i/L)^b)) with L = ``length_scale``
    (in the units of y; L = 1 reads a in them, as the paper's a in metres),
    phi = 0, D = 0, so ydd_i = a L^b / 2 y_i^-(b+1) yd_i^2
    (:func:`barrier_acceleration`); approach-only weight W_ii = w while
    yd_i < 0, else 0. Parameters: ``a``, ``b``, ``weight``.
    """

    parameter_names = ("a", "b", "weight")

    def __init__(self, task_map, a: float, b: float, weight: float = 1.0,
                 length_scale: float = 1.0, name: str = "distance_barrier"):
        if not task_map.codomain.is_euclidean:
            raise ValueError(f"{name}: codomain must be Euclidean, got {task_map.codomain}")
        self.map, self.name = task_map, name
        self.length_scale = float(length_scale)
        positive(name, length_scale=self.length_scale)
        self.defaults = self._make(a, b, weight)
        self._zero = np.zeros(task_map.codomain.dim)
        self._terms, self._into = compiled(barrier_terms), compiled(barrier_into)

    def _make(self, a, b, weight) -> BarrierParameters:
        positive(self.name, a=a, b=b, weight=weight)
        return BarrierParameters(float(a), float(b), float(weight),
                                 float(a) * self.length_scale ** float(b))

    def terms(self, state, p: BarrierParameters | None = None):
        p = self.defaults if p is None else p
        y, J, jdv, _ = self.map.evaluate(state)
        return (J, *self._terms(y, J, jdv, self._zero, state.xd, p.weight, p.a_m, p.b))

    def accumulate(self, A, B, state, p: BarrierParameters | None = None):
        """A += J^T W J, B += J^T W b of :meth:`terms`, in one compiled call."""
        p = self.defaults if p is None else p
        y, J, jdv, _ = self.map.evaluate(state)
        self._into(A, B, y, J, jdv, self._zero, state.xd, p.weight, p.a_m, p.b)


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
        positive(name, length_scale=self.length_scale)
        self.defaults = d = self._make(centers, radii, velocities, a, b, weight)
        self.map = BallDistances(d.centers, d.radii)
        self._terms, self._into = compiled(barrier_terms), compiled(barrier_into)

    def _make(self, centers, radii, velocities, a, b, weight) -> BallObstacleParameters:
        centers, radii = balls(centers, radii, self.name)
        positive(self.name, radii=radii, a=a, b=b, weight=weight)
        vel = center_velocities(self.name, velocities, len(radii))
        return BallObstacleParameters(centers, radii, vel, float(a), float(b), float(weight),
                                      float(a) * self.length_scale ** float(b),
                                      vel if np.any(vel) else None)

    def _distances(self, state, p):
        """(y, J, Jdot_v, drift) of the balls of ``p``, drift 0 at rest."""
        y, J, jdv, drift = self.map.at(state, p.centers, p.radii, p.moving)
        return y, J, jdv, np.zeros(len(y)) if drift is None else drift

    def terms(self, state, p: BallObstacleParameters | None = None):
        p = self.defaults if p is None else p
        y, J, jdv, drift = self._distances(state, p)
        return (J, *self._terms(y, J, jdv, drift, state.xd, p.weight, p.a_m, p.b))

    def accumulate(self, A, B, state, p: BallObstacleParameters | None = None):
        """A += J^T W J, B += J^T W b of :meth:`terms`, in one compiled call."""
        p = self.defaults if p is None else p
        self._into(A, B, *self._distances(state, p), state.xd, p.weight, p.a_m, p.b)
