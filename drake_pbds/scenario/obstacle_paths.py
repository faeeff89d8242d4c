"""Scripted motions of ball obstacles (the ``path`` of a ball of a
``!WholeBodyObstacles`` task, :mod:`drake_pbds.scenario.tree_schema`) as Drake
trajectories, played in the diagram by
:class:`~drake_pbds.core.sources.ObstacleTrajectorySource` (centres,
velocities and accelerations on the controller's ``task_parameters``).

With c0 the ball's centre at t = 0, s the speed (m/s) and t0 the start time
(at rest at c0 before it), tau = max(t - t0, 0):

- ``!Static``: c(t) = c0.
- ``!Linear {to: c1}``: back and forth along the segment, c(t) = c0 +
  u(tau) (c1 - c0) with u the triangle wave of period 2 |c1 - c0| / s
  (a piecewise-linear :class:`PiecewisePolynomial` with a knot at every
  reversal: velocity +-s along the segment, acceleration 0 between knots).
- ``!Circle {center: o, axis: n}``: c(t) = o + R (cos(w tau) e1 + sin(w tau)
  e2), e1 = (c0 - o) / R, e2 = n x e1, R = |c0 - o|, w = s / R: a cubic
  Hermite interpolant of the exact positions and velocities at knots
  :data:`CIRCLE_STEP_RAD` = h apart (position error <= R h^4 / 384, about
  1e-9 m for R = 0.2 m; the acceleration's relative error ~ h^2 / 12,
  about 1e-4). The speed jumps from 0 to s at t0.

The trajectories of all balls are stacked (3N rows) in a
:class:`StackedTrajectory`.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.trajectories import PiecewisePolynomial, StackedTrajectory

from drake_pbds.scenario import tree_schema as ts

CIRCLE_STEP_RAD = math.radians(2.0)


def check_path(ball: ts.MovingBall) -> str | None:
    """What is wrong with ``ball``'s path (the key under ``path`` and the
    problem), or None."""
    path = ball.path
    if isinstance(path, ts.Static):
        return None
    if not (math.isfinite(path.speed) and path.speed > 0):
        return f"speed: must be positive (m/s), got {path.speed!r}"
    if not (math.isfinite(path.start_time) and path.start_time >= 0):
        return f"start_time: must be non-negative (s), got {path.start_time!r}"
    c0 = np.asarray(ball.center, float)
    if isinstance(path, ts.Linear):
        if len(path.to) != 3 or not np.all(np.isfinite(path.to)):
            return f"to: must be 3 finite numbers, got {path.to}"
        if not 0 < np.linalg.norm(np.asarray(path.to, float) - c0) < math.inf:
            return "to: must differ from the ball's center (by a finite distance)"
        return None
    if len(path.center) != 3 or len(path.axis) != 3 or not np.all(np.isfinite(path.center)) \
            or not np.all(np.isfinite(path.axis)) or not 0 < np.linalg.norm(path.axis) < math.inf:
        return "center, axis: must be 3 finite numbers each, the axis non-zero"
    n = np.asarray(path.axis, float) / np.linalg.norm(path.axis)
    r = c0 - np.asarray(path.center, float)
    if abs(r @ n) > 1e-6 * max(1.0, np.linalg.norm(r)):
        return (f"center: the ball's center is {r @ n:.4g} m off the circle's plane (through "
                f"center, normal to axis)")
    if not 0 < np.linalg.norm(r) < math.inf:
        return "center: the ball's center is the circle's centre (radius 0), or infinitely far"
    return None


def path_trajectory(ball: ts.MovingBall, duration: float):
    """The 3-row trajectory of one ball's centre on [0, duration] (s, > 0)."""
    c0 = np.asarray(ball.center, float)
    path = ball.path
    if isinstance(path, ts.Static) or path.start_time >= duration:
        return PiecewisePolynomial.FirstOrderHold([0.0, duration], np.column_stack([c0, c0]))
    t0, s = path.start_time, path.speed
    if isinstance(path, ts.Linear):
        c1 = np.asarray(path.to, float)
        leg = np.linalg.norm(c1 - c0) / s
        times = [0.0, t0] + [t for t in t0 + leg * np.arange(1, math.ceil((duration - t0) / leg))
                             if t < duration] + [duration]
        u = np.array([_triangle((t - t0) / leg) for t in times])
        points = c0[:, None] + np.outer(c1 - c0, u)
        if t0 == 0.0:
            times, points = times[1:], points[:, 1:]
        return PiecewisePolynomial.FirstOrderHold(times, points)
    o = np.asarray(path.center, float)
    n = np.asarray(path.axis, float) / np.linalg.norm(path.axis)
    R = float(np.linalg.norm(c0 - o))
    e1 = (c0 - o) / R
    e2 = np.cross(n, e1)
    w = s / R
    span = duration - t0
    k = max(2, math.ceil(w * span / CIRCLE_STEP_RAD) + 1)
    tau = np.linspace(0.0, span, k)
    angle = w * tau
    pos = o[:, None] + R * (np.outer(e1, np.cos(angle)) + np.outer(e2, np.sin(angle)))
    vel = R * w * (-np.outer(e1, np.sin(angle)) + np.outer(e2, np.cos(angle)))
    circle = PiecewisePolynomial.CubicHermite(t0 + tau, pos, vel)
    if t0 == 0.0:
        return circle
    rest = PiecewisePolynomial.FirstOrderHold([0.0, t0], np.column_stack([c0, c0]))
    rest.ConcatenateInTime(circle)  # the speed jumps from 0 to s at t0
    return rest


def _triangle(x: float) -> float:
    """The triangle wave: 0 at even x, 1 at odd x, linear in between."""
    x = max(x, 0.0) % 2.0
    return x if x <= 1.0 else 2.0 - x


def balls_trajectory(balls, duration: float) -> StackedTrajectory:
    """The centres of ``balls`` (:class:`~drake_pbds.scenario.tree_schema.MovingBall`)
    stacked, 3N rows, on [0, duration] (held at the end after it)."""
    stacked = StackedTrajectory(rowwise=True)
    for ball in balls:
        stacked.Append(path_trajectory(ball, duration))
    return stacked
