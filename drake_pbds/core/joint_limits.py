"""The joint limits as a leaf: the distances to both ends of every joint
and the barrier DS on them (paper Table 1, row O, on the joints), each one
kernel (:mod:`~drake_pbds.core.compiled`)."""

from __future__ import annotations

import math

import numpy as np

from drake_pbds.core.barrier import (
    BarrierParameters,
    DistanceBarrier,
    DISTANCE_FLOOR,
    approach_weight,
    barrier_acceleration,
    capped,
    floored,
)
from drake_pbds.core.compiled import compiled, kernel
from drake_pbds.core.linalg import add_diagonal
from drake_pbds.core.manifolds import Euclidean

EXPONENT_CAP = 20.0
"""The joint-limit weight's exponent a / (b y^b) is capped here, so that
the root's A stays well conditioned."""


@kernel
def joint_limit_distances(x, xd, lower, upper):
    """``(y, yd)`` of :class:`JointLimitDistances`: y = [x - lower,
    upper - x] and its rate [xd, -xd] (J = [I; -I], Jdot = 0)."""
    n = x.shape[0]
    y, yd = np.empty(2 * n), np.empty(2 * n)
    for j in range(n):
        y[j], yd[j] = x[j] - lower[j], xd[j]
        y[n + j], yd[n + j] = upper[j] - x[j], -xd[j]
    return y, yd


class JointLimitDistances:
    """R^n -> R^2n: y = [q - q_min, q_max - q], distances to both joint limits."""

    def __init__(self, lower, upper):
        lower = np.asarray(lower, float)
        upper = np.asarray(upper, float)
        if lower.shape != upper.shape or lower.ndim != 1:
            raise ValueError(
                f"JointLimitDistances: lower {lower.shape} and upper {upper.shape} must be equal 1-D"
            )
        if not np.all(upper > lower):
            raise ValueError(f"JointLimitDistances: upper {upper} must exceed lower {lower}")
        n = lower.size
        self.lower, self.upper = lower, upper
        self.domain = Euclidean(n)
        self.codomain = Euclidean(2 * n)
        self.jacobian = np.vstack([np.eye(n), -np.eye(n)])
        self._zero = np.zeros(2 * n)
        self._kernel = compiled(joint_limit_distances)

    def evaluate(self, state, chart=None):
        y, _ = self._kernel(state.x, state.xd, self.lower, self.upper)
        return y, self.jacobian, self._zero, None


@kernel
def joint_limit_barrier(x, xd, lower, upper, a_m, b, weight, floor):
    """``(W, b)`` of :class:`JointLimitBarrier` on the distances of
    :func:`joint_limit_distances` (Jdot = 0), y floored at ``floor``:
    W_i = w expm1(min(a_m / (b y_i^b), EXPONENT_CAP)) while ydot_i < 0,
    b_i = :func:`~drake_pbds.core.barrier.barrier_acceleration`."""
    y, yd = joint_limit_distances(x, xd, lower, upper)
    W, rhs = np.empty(y.shape[0]), np.empty(y.shape[0])
    for i in range(y.shape[0]):
        yi = floored(y[i], floor)
        W[i] = approach_weight(yd[i], weight * math.expm1(capped(a_m / b * yi ** -b,
                                                                 EXPONENT_CAP)))
        rhs[i] = barrier_acceleration(yi, yd[i], a_m, b)
    return W, rhs


@kernel
def joint_limit_barrier_into(A, B, x, xd, lower, upper, a_m, b, weight, floor):
    """A += J^T W J and B += J^T W b with (W, b) of
    :func:`joint_limit_barrier` and J = [I; -I], in place: by the diagonal,
    A_jj += W_lo,j + W_hi,j and B_j += W_lo,j b_lo,j - W_hi,j b_hi,j."""
    W, rhs = joint_limit_barrier(x, xd, lower, upper, a_m, b, weight, floor)
    n = x.shape[0]
    add_diagonal(A, B, W[:n], rhs[:n], 1.0)
    add_diagonal(A, B, W[n:], rhs[n:], -1.0)


class JointLimitBarrier(DistanceBarrier):
    """Barrier at both ends of every joint: the obstacle DS on y = distances
    to the limits (:class:`JointLimitDistances`), active while approaching.

    Unlike an obstacle on S^2 (whose weight is part of the S^2 DS the robot
    tracks), a joint's weight must vanish far from its limits, or it would
    brake every moving joint (ydd ~ 0 there). The weight is the barrier
    metric's excess over the Euclidean one, W_ii = w (H_ii - 1) =
    w expm1(a / (b y^b)), with the exponent capped at EXPONENT_CAP so that
    A stays well conditioned. y is read in units of ``length_scale`` (rad,
    default 1) as for the obstacles on S^2, a / (b (y/L)^b) = a L^b / (b y^b).
    Parameters: ``a``, ``b``, ``weight``.
    """

    def __init__(self, lower, upper, a: float, b: float, weight: float = 1.0,
                 name: str = "joint_limits", length_scale: float = 1.0):
        super().__init__(JointLimitDistances(lower, upper), a, b, weight, length_scale, name)
        self._floor = DISTANCE_FLOOR * self.length_scale
        self._terms = compiled(joint_limit_barrier)
        self._into = compiled(joint_limit_barrier_into)

    def terms(self, state, p: BarrierParameters | None = None):
        p = self.defaults if p is None else p
        m = self.map
        W, b = self._terms(state.x, state.xd, m.lower, m.upper, p.a_m, p.b, p.weight,
                           self._floor)
        return m.jacobian, W, b

    def accumulate(self, A, B, state, p: BarrierParameters | None = None):
        """A += J^T W J, B += J^T W b of :meth:`terms`, in one compiled call."""
        p = self.defaults if p is None else p
        m = self.map
        self._into(A, B, state.x, state.xd, m.lower, m.upper, p.a_m, p.b, p.weight, self._floor)
