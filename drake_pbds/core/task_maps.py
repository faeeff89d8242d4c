"""Task maps: the edges of the PBDS tree.

A task map f: M -> N is any object with ``domain`` and ``codomain``
manifolds and ``evaluate(state, chart=None)`` returning
``(y, J, Jdot_v, chart)``: the value in local coordinates of N, the Jacobian
J = dy/dx (dim N x dim M), the velocity product Jdot * xd and the chart of N
the value is expressed in (``None`` for Euclidean codomains). ``chart``
requests a chart of N; ``None`` lets the map pick one valid at the value.
A map may also offer ``evaluate_state(state, chart=None)`` returning
``(state of N at the value, J, Jdot_v)``, which the tree then calls instead
(:class:`SphereRetraction`: the map and the sphere's state in one call).

Everything here is closed form. The robot's forward kinematics (computed by
Drake) implements the same protocol in :mod:`drake_pbds.core.robot`;
:class:`FunctionMap` wraps any callable that returns ``(y, J, Jdot_v)``.
"""

from __future__ import annotations

from typing import Callable, Protocol

import math

import numpy as np

from drake_pbds.core.kernels import compiled, geodesic_ratios
from drake_pbds.core.manifolds import NORTH, SOUTH, Euclidean, Sphere, SphereState

# the plain function (the numpy reference), also when a kernel compiled it first
geodesic_ratios = getattr(geodesic_ratios, "py_func", geodesic_ratios)

_TINY = 1e-9  # |sin(theta)| below which a distance's gradient is undefined


class TaskMap(Protocol):
    domain: object
    codomain: object

    def evaluate(self, state, chart=None) -> tuple: ...


class Identity:
    """M -> M, in the same chart (e.g. the S^2 damping task, Table 1 row D)."""

    def __init__(self, manifold):
        self.domain = self.codomain = manifold
        self.jacobian = np.eye(manifold.dim)
        self._zero = np.zeros(manifold.dim)

    def evaluate(self, state, chart=None):
        if chart is not None and chart != state.chart:
            raise ValueError("Identity map: cannot change chart")
        return state.x, self.jacobian, self._zero, state.chart


class FunctionMap:
    """Hook for a map computed elsewhere: ``fn(state) -> (y, J, Jdot_v)``."""

    def __init__(self, domain, codomain, fn: Callable, name: str = "function"):
        if not isinstance(codomain, Euclidean):
            raise ValueError(f"FunctionMap {name!r}: codomain must be Euclidean, got {codomain}")
        self.domain, self.codomain, self.name = domain, codomain, name
        self._fn = fn

    def evaluate(self, state, chart=None):
        y, J, jdv = self._fn(state)
        return y, J, jdv, None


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
        self._offset = np.concatenate([-lower, upper])
        self._zero = np.zeros(2 * n)

    def evaluate(self, state, chart=None):
        return self.jacobian @ state.x + self._offset, self.jacobian, self._zero, None


def stereographic_chart(u, ud, udd, chart=None):
    """Chart coordinates of a moving unit vector u on S^2 (unit sphere).

    ``u, ud, udd``: u, its rate and its second derivative (3-sequences of
    floats); ``chart``: NORTH, SOUTH or None (the chart whose pole is in the
    other hemisphere, :meth:`Sphere.choose_chart`). In the chart with sign s
    (north +1, south -1), with a = 1 - s u3: x = (u1, u2) / a, so
    Jc = dx/du = [I/a | s u12 / a^2] and
    xdd = udd12 / a - 2 ud12 adot / a^2 + u12 (2 adot^2 / a^3 - addot / a^2).
    Returns ``(x, Jc, xdd, chart)``; a map whose u depends on its input
    through du/dz has J = Jc du/dz and Jdot*v = xdd (with udd at zdd = 0).
    """
    u0, u1, u2 = u
    d0, d1, d2 = ud
    a0, a1, a2 = udd
    if chart is None:
        chart = NORTH if u2 <= 0.0 else SOUTH
    s = 1.0 if chart == NORTH else -1.0
    a = 1.0 - s * u2
    ad = -s * d2
    add = -s * a2
    ia = 1.0 / a
    c0, c1 = s * u0 * ia * ia, s * u1 * ia * ia
    k1 = -2.0 * ad * ia * ia
    k2 = -add * ia * ia + 2.0 * ad * ad * ia * ia * ia
    return (np.array([u0 * ia, u1 * ia]), np.array([[ia, 0.0, c0], [0.0, ia, c1]]),
            np.array([a0 * ia + d0 * k1 + u0 * k2, a1 * ia + d1 * k1 + u1 * k2]), chart)


class SphereRetraction:
    """R^3 -> S^2: radial retraction p -> c + r (p - c) / |p - c| (paper Sec. 4).

    With w = p - c, n = |w|, u = w / n and P = du/dp = (I - u u^T) / n:
    udot = P pd, uddot = -(2 udot (u . pd) + u (udot . pd)) / n (pdd = 0),
    and the chart maths of :func:`stereographic_chart`: J = Jc P. Compiled
    (core/kernels.py ``sphere_retraction``) when numba is there, together
    with the sphere's state at the value (:meth:`evaluate_state`).
    """

    def __init__(self, sphere: Sphere):
        self.sphere = sphere
        self.domain = Euclidean(3)
        self.codomain = sphere
        self._kernel = compiled("sphere_retraction")

    def evaluate(self, state, chart=None):
        if self._kernel is not None:
            x, _, J, jdv, chart, _, _ = self._kernel(state.x, state.xd, self.sphere.center,
                                                     -1 if chart is None else chart)
            return x, J, jdv, chart
        w = state.x - self.sphere.center
        n = max(np.linalg.norm(w), _TINY)
        u = w / n
        P = (np.eye(3) - np.outer(u, u)) / n
        pd = state.xd
        ud = P @ pd
        udd = -(2.0 * (u @ pd) * ud + (ud @ pd) * u) / n
        x, Jc, jdv, chart = stereographic_chart(u, ud, udd, chart)
        return x, Jc @ P, jdv, chart

    def evaluate_state(self, state, chart=None):
        """``(the sphere's state at the value, J, Jdot_v)``: :meth:`evaluate`
        and :meth:`Sphere.state` of its value, in one compiled call."""
        if self._kernel is None:
            x, J, jdv, chart = self.evaluate(state, chart)
            return self.sphere.state(x, J @ state.xd, chart), J, jdv
        x, xd, J, jdv, chart, F, scale = self._kernel(state.x, state.xd, self.sphere.center,
                                                      -1 if chart is None else chart)
        return SphereState(x, xd, chart, F, scale, self.sphere), J, jdv


class SphereSurfaceDistance:
    """R^3 -> R: signed distance y = |p - c| - r to the sphere's surface.

    With w = p - c, n = |w| (floored at 1e-9), u = w / n: J = u^T and
    Jdot*v = |(I - u u^T) pd|^2 / n (scalar code: a few numbers each step).
    """

    def __init__(self, sphere: Sphere):
        self.sphere = sphere
        self.domain = Euclidean(3)
        self.codomain = Euclidean(1)

    def evaluate(self, state, chart=None):
        w0, w1, w2 = (state.x - self.sphere.center).tolist()
        p0, p1, p2 = state.xd.tolist()
        n = max(math.sqrt(w0 * w0 + w1 * w1 + w2 * w2), _TINY)
        u0, u1, u2 = w0 / n, w1 / n, w2 / n
        up = u0 * p0 + u1 * p1 + u2 * p2
        return (
            np.array([n - self.sphere.radius]),
            np.array([[u0, u1, u2]]),
            np.array([(p0 * p0 + p1 * p1 + p2 * p2 - up * up) / n]),
            None,
        )


class PlaneDistance:
    """R^3 -> R: signed distance y = n.(p - p0) to the plane through
    ``point`` p0 with normal n (``normal`` normalised): positive on the
    normal's side. J = n^T, Jdot*v = 0."""

    def __init__(self, normal, point):
        n = _vector3(normal, "PlaneDistance", "normal")
        norm = np.linalg.norm(n)
        if not norm > 0.0:
            raise ValueError(f"PlaneDistance: normal must be non-zero, got {normal!r}")
        self.normal = n / norm
        self.point = _vector3(point, "PlaneDistance", "point")
        self.domain = Euclidean(3)
        self.codomain = Euclidean(1)
        self.jacobian = self.normal[None, :]
        self._offset = self.normal @ self.point
        self._zero = np.zeros(1)

    def evaluate(self, state, chart=None):
        return self.jacobian @ state.x - self._offset, self.jacobian, self._zero, None


class BallDistances:
    """R^3 -> R^k: y_i = |p - c_i| - r_i, the signed distances to the
    surfaces of k balls (centres ``centers`` (k, 3), radii ``radii`` (k,),
    r_i >= 0; r_i = 0: the distance to a point).

    With w_i = p - c_i and n_i = w_i / |w_i|: J_i = n_i^T. Moving centres
    (:meth:`at` with velocities v_i, constant): ydot_i = n_i.(pdot - v_i),
    ``drift`` = -n_i.v_i is the part that does not multiply pdot, and
    Jdot*v_i = |P_i (pdot - v_i)|^2 / |w_i| (ydd at pdd = 0) with
    P_i = I - n_i n_i^T. Where |w_i| < 1e-9 (at a centre, where the
    distance is not differentiable) J_i = 0, Jdot*v_i = 0 and drift_i = 0.
    """

    def __init__(self, centers, radii):
        self.centers, self.radii = balls(centers, radii, "BallDistances")
        if np.any(self.radii < 0.0):
            raise ValueError(f"BallDistances: radii must be non-negative, got "
                             f"{self.radii.tolist()}")
        self.domain = Euclidean(3)
        self.codomain = Euclidean(len(self.radii))

    def evaluate(self, state, chart=None):
        y, J, jdv, _ = self.at(state, self.centers, self.radii)
        return y, J, jdv, None

    @staticmethod
    def at(state, centers: np.ndarray, radii: np.ndarray, velocities=None):
        """(y, J, Jdot_v, drift) for balls ``centers`` (k, 3), ``radii`` (k,)
        whose centres move at ``velocities`` (k, 3; None: at rest, and
        ``drift`` is None), all k in one pass."""
        w = state.x - centers
        dist = np.sqrt(np.einsum("ij,ij->i", w, w))
        inv = np.divide(1.0, dist, out=np.zeros_like(dist), where=dist >= _TINY)
        N = w * inv[:, None]  # rows n_i (0 at a centre)
        if velocities is None:
            nr, rr, drift = N @ state.xd, state.xd @ state.xd, None
        else:
            rel = state.xd - velocities  # pdot relative to each centre
            nr, rr = np.einsum("ij,ij->i", N, rel), np.einsum("ij,ij->i", rel, rel)
            drift = -np.einsum("ij,ij->i", N, velocities)
        # |P (pd - v)|^2 = |pd - v|^2 - (n.(pd - v))^2
        jdv = (rr - nr * nr) * inv
        return dist - radii, N, jdv, drift


def balls(centers, radii, who: str):
    """``(centers (k, 3), radii (k,))`` as float arrays (3k numbers are k
    centres); ValueError naming ``who`` for non-finite values or a count
    that does not match."""
    c = np.asarray(centers, dtype=float)
    if c.ndim == 1 and c.size % 3 == 0:
        c = c.reshape(-1, 3)
    r = np.atleast_1d(np.asarray(radii, dtype=float))
    if c.ndim != 2 or c.shape[1] != 3 or not np.all(np.isfinite(c)):
        raise ValueError(f"{who}: centers must be finite 3-vectors, got {centers!r}")
    if r.shape != (len(c),) or not np.all(np.isfinite(r)):
        raise ValueError(f"{who}: need one finite radius per centre, got {radii!r} for "
                         f"{len(c)} centres")
    return c, r


def _vector3(value, who: str, what: str) -> np.ndarray:
    v = np.asarray(value, dtype=float).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{who}: {what} must be 3 finite numbers, got {value!r}")
    return v


class GeodesicDistances:
    """S^2 -> R^k: y_i = r * angle(u, g_i) - offset_i (Table 1, rows P and O).

    With c = g.u and theta = arccos(c): dtheta/dt = -cdot / sin(theta) and
    theta_dd = -cdd / sin(theta) - c cdot^2 / sin(theta)^3. Rows where
    sin(theta) < 1e-9 (at g_i or its antipode, where the distance is not
    differentiable) get J = 0 and Jdot_v = 0.

    Moving points (:meth:`at` with ``rates``): g_i moves along a great
    circle at constant speed, gdot_i = rates_i (tangent at g_i), so
    gddot_i = -|gdot_i|^2 g_i. Then cdot = g.udot + gdot.u, and the terms
    that do not multiply the node's velocity, ``drift`` = (dy/dc) gdot.u,
    and in Jdot_v 2 gdot.udot + gddot.u, belong to the points' motion.
    """

    def __init__(self, sphere: Sphere, points, offsets=None):
        self.sphere = sphere
        self.points = unit_directions(sphere, points, "GeodesicDistances")
        k = len(self.points)
        self.offsets = np.zeros(k) if offsets is None else np.asarray(offsets, float).reshape(k)
        self.domain = sphere
        self.codomain = Euclidean(k)
        self._points_T = np.ascontiguousarray(self.points.T)

    def evaluate(self, state, chart=None):
        y, J, jdv, _ = self.at(state, self._points_T, self.offsets)
        return y, J, jdv, None

    def at(self, state, points_T: np.ndarray, offsets: np.ndarray, rates_T=None):
        """(y, J, Jdot_v, drift) for unit directions ``points_T`` (3 x k)
        moving at ``rates_T`` (3 x k direction rates, 1/s; None: at rest);
        ``drift`` is dy/dt at zero node velocity (None at rest)."""
        r = self.sphere.radius
        # rows of D, one column per point: c, cdot, cdd and the two of dc/dx
        D = state.vectors @ points_T
        c, cd, cdd = D[0], D[1], D[2]
        dc = D[3:]
        # sin(theta) = |g - (g.u) u| = |E^T g| / scale (E's columns are
        # orthogonal, of norm scale): exact to the last digit near g and -g,
        # where sqrt(1 - c^2) would not vanish
        sn = np.hypot(D[3], D[4]) * (1.0 / state.scale)
        theta = np.arctan2(sn, c)
        k = np.divide(-r, sn, out=np.zeros(len(sn)), where=sn > _TINY)  # dy/dc = -r / sin
        drift = None
        if rates_T is not None:
            Dg = state.vectors[:2] @ rates_T  # rows u.gdot, udot.gdot
            cd = cd + Dg[0]
            cdd = cdd + 2.0 * Dg[1] - np.einsum("ij,ij->j", rates_T, rates_T) * c
            drift = k * Dg[0]
        rate = cd * k  # = r thetadot
        jdv = k * (cdd + c * (rate * rate) * (1.0 / (r * r)))
        return r * theta - offsets, (dc * k).T, jdv, drift


class _GoalDistance:
    """S^2 -> R maps of a distance to a goal: the default goal is set here,
    ``at(state, goal)`` (a unit direction from the centre) evaluates for any."""

    def __init__(self, sphere: Sphere, goal):
        self.sphere = sphere
        self.domain = sphere
        self.codomain = Euclidean(1)
        self.goal = unit_directions(sphere, goal, type(self).__name__, "goal")[0]

    def evaluate(self, state, chart=None):
        return self.at(state, self.goal)


class HalfSquaredGeodesicDistance(_GoalDistance):
    """S^2 -> R: y = d(p, goal)^2 / 2, the attractor's coordinate.

    The geodesic distance d itself is not differentiable at the goal, and its
    Jdot * v grows like |v|^2 / d there; y = d^2 / 2 is smooth at the goal
    (its Hessian is the metric) and a linear potential k y on it is the
    paper's potential k d^2 / 2 on S^2. With r the radius:
    dy/du = -r^2 (theta / sin theta) g and
    y_dd = r^2 (-(theta / sin theta) cdd + kappa(theta) cdot^2),
    kappa = (1 - theta cot theta) / sin^2 theta (-> 1/3 at the goal).
    At the goal's antipode (the potential's maximum) J = 0 and Jdot_v = 0.
    """

    def at(self, state, goal: np.ndarray):
        """The map for the goal in unit direction ``goal`` (from the centre)."""
        r2 = self.sphere.radius ** 2
        g0, g1, g2 = goal.tolist()
        # one product for all the dot products with g (u, ud, udd0, E's columns)
        c, cd, cdd, dc0, dc1 = (state.vectors @ goal).tolist()
        u0, u1, u2 = state.u.tolist()
        x0, x1, x2 = g1 * u2 - g2 * u1, g2 * u0 - g0 * u2, g0 * u1 - g1 * u0  # g x u
        sn = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
        theta = math.atan2(sn, c)
        y = np.array([0.5 * r2 * theta * theta])
        if sn < _TINY and theta > 1.0:  # antipode
            return y, np.zeros((1, 2)), np.zeros(1), None
        ratio, kappa = geodesic_ratios(theta, c, sn)
        k = -r2 * ratio
        J = np.array([[k * dc0, k * dc1]])
        jdv = np.array([r2 * (-ratio * cdd + kappa * cd * cd)])
        return y, J, jdv, None


class HalfSquaredChordalDistance(_GoalDistance):
    """S^2 -> R: y = |p - goal|^2 / 2 = r^2 (1 - cos theta), smooth everywhere.

    The chordal twin of :class:`HalfSquaredGeodesicDistance`: equal to
    d^2 / 2 to second order at the goal (same Hessian, the metric), but with
    no cone at the antipode, where it is maximal and smooth (its gradient
    vanishes there smoothly instead of jumping). With c = g.u:
    dy/du = -r^2 g, so J = -r^2 g^T E and y_dd = -r^2 cdd.
    """

    def at(self, state, goal: np.ndarray):
        """The map for the goal in unit direction ``goal`` (from the centre)."""
        r2 = self.sphere.radius ** 2
        c, _, cdd, dc0, dc1 = (state.vectors @ goal).tolist()
        return (np.array([r2 * (1.0 - c)]), np.array([[-r2 * dc0, -r2 * dc1]]),
                np.array([-r2 * cdd]), None)


def unit_directions(sphere: Sphere, points, who: str, what: str = "points") -> np.ndarray:
    """Unit directions from the centre of points that must lie on the sphere.

    ``what`` names the caller's parameter in the error messages.
    """
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    if pts.ndim != 2 or pts.shape[1] != 3 or not np.all(np.isfinite(pts)):
        raise ValueError(f"{who}: {what} must be finite 3-vectors, got {points!r}")
    w = pts - sphere.center
    n = np.linalg.norm(w, axis=1)
    bad = np.abs(n - sphere.radius) > 1e-6 * max(1.0, sphere.radius)
    if np.any(bad):
        raise ValueError(
            f"{who}: {what} {pts[np.argmax(bad)].tolist()} is not on {sphere} "
            f"(distance to centre {n[np.argmax(bad)]:.6g})"
        )
    return w / n[:, None]
