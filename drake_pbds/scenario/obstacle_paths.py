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
  With ``turnaround`` T > 0 the speed along the segment is a trapezoid
  instead: from rest to s in T/2 at the start, and at each end from s to
  rest in T/2 and back in T/2, at acceleration 2 s / T (a leg, rest to
  rest, lasts L / s + T / 2, L = |c1 - c0|; T < 2 L / s). Each phase is a
  quadratic in t, so the cubic Hermite interpolant of the exact positions
  and velocities at the phase boundaries is exact.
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
        length = float(np.linalg.norm(np.asarray(path.to, float) - c0))
        if not 0 < length < math.inf:
            return "to: must differ from the ball's center (by a finite distance)"
        if not (math.isfinite(path.turnaround) and path.turnaround >= 0):
            return f"turnaround: must be non-negative (s), got {path.turnaround!r}"
        if path.turnaround * path.speed >= 2 * length:
            return (f"turnaround: {path.turnaround:g} s brakes over more than the segment: it "
                    f"must be less than 2 |to - center| / speed = {2 * length / path.speed:.4g} s")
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
    if isinstance(path, ts.Linear) and path.turnaround > 0:
        return _at_rest_then(c0, t0, _trapezoid_line(c0, np.asarray(path.to, float), s,
                                                     path.turnaround, t0, duration))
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
    # the speed jumps from 0 to s at t0
    return _at_rest_then(c0, t0, PiecewisePolynomial.CubicHermite(t0 + tau, pos, vel))


def _at_rest_then(c0, t0: float, motion):
    """``motion`` (from t0) after the ball rests at c0 on [0, t0]."""
    if t0 == 0.0:
        return motion
    rest = PiecewisePolynomial.FirstOrderHold([0.0, t0], np.column_stack([c0, c0]))
    rest.ConcatenateInTime(motion)
    return rest


def _trapezoid_line(c0, c1, s: float, T: float, t0: float, duration: float):
    """The segment c0-c1 back and forth from t0 to duration with the
    trapezoidal speed of ``turnaround`` T (module docstring)."""
    L = float(np.linalg.norm(c1 - c0))
    leg = L / s + T / 2
    span = duration - t0
    knots = [k * leg + dt for k in range(math.ceil(span / leg) + 1)
             for dt in (0.0, T / 2, leg - T / 2)]
    tau = np.array([t for t in knots if t < span - 1e-9] + [span])  # no sliver at the end
    u, v = np.array([_trapezoid(t, L, s, T, leg) for t in tau]).T
    e = (c1 - c0) / L
    return PiecewisePolynomial.CubicHermite(t0 + tau, c0[:, None] + np.outer(e, u),
                                            np.outer(e, v))


def _trapezoid(tau: float, L: float, s: float, T: float, leg: float) -> tuple[float, float]:
    """(position along the segment, its rate) at tau after the start: legs
    of ``leg`` s from rest to rest, out along even legs and back along odd
    ones, at acceleration 2 s / T for T / 2 at either end of a leg."""
    k = math.floor(tau / leg)
    r = tau - k * leg
    if r < T / 2:
        x, rate = s * r * r / T, 2 * s * r / T
    elif r <= leg - T / 2:
        x, rate = s * T / 4 + s * (r - T / 2), s
    else:
        x, rate = L - s * (leg - r) ** 2 / T, 2 * s * (leg - r) / T
    return (x, rate) if k % 2 == 0 else (L - x, -rate)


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
