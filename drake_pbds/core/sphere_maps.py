"""The maps onto and on the sphere S^2 (paper Sec. 4, Table 1): the radial
retraction R^3 -> S^2 and the distances on S^2 to points (obstacles) and to
a goal (attractors). Each map's formula is one kernel
(:mod:`~drake_pbds.core.compiled`), which the map and its task call.

On a sphere node every map reads the state's ``vectors`` (rows u, ud,
udd0, E[:, 0], E[:, 1]: :class:`~drake_pbds.core.sphere.SphereState`):
with a direction g, c = g.u, cdot = g.ud, cddot = g.udd0 and dc/dx = E^T g
are the five numbers of :func:`direction_products`.
"""

from __future__ import annotations

import math

import numpy as np

from drake_pbds.core.compiled import compiled, kernel
from drake_pbds.core.linalg import TINY, cross, dot3, norm3
from drake_pbds.core.manifolds import Euclidean
from drake_pbds.core.sphere import (
    ANY_CHART,
    Sphere,
    SphereState,
    chart_coordinates,
    chart_sign,
    sphere_embedding,
    unit_directions,
)


@kernel
def sphere_retraction(p, pd, center, chart):
    """``(x, xd, J, Jdot_v, chart, F, scale)``: the map of
    :class:`SphereRetraction` and the state of its sphere at the value
    (:func:`~drake_pbds.core.sphere.sphere_embedding`), in one call. With
    w = p - c, n = |w| (floored at TINY), u = w / n, P = (I - u u^T) / n:
    ud = P pd, udd = -(2 ud (u.pd) + u (ud.pd)) / n (pdd = 0); then the
    chart of :func:`~drake_pbds.core.sphere.chart_coordinates` (``chart``
    ANY_CHART: the one valid at u): J = Jc P = (Jc - (Jc u) u^T) / n and
    xd = J pd."""
    w = p - center
    n = max(norm3(w), TINY)
    u = w / n
    up = dot3(u, pd)
    ud = (pd - u * up) / n
    dp = dot3(ud, pd)
    udd = (-2.0 * ud * up - u * dp) / n
    x, Jc, jdv, chart = chart_coordinates(u, ud, udd, chart)
    J = np.empty((2, 3))
    xd = np.zeros(2)
    for i in range(2):
        g = Jc[i, 0] * u[0] + Jc[i, 1] * u[1] + Jc[i, 2] * u[2]  # (Jc u)_i
        for j in range(3):
            J[i, j] = (Jc[i, j] - g * u[j]) / n
            xd[i] += J[i, j] * pd[j]
    F, scale = sphere_embedding(x, xd, chart_sign(chart))
    return x, xd, J, jdv, chart, F, scale


class SphereRetraction:
    """R^3 -> S^2: radial retraction p -> c + r (p - c) / |p - c| (paper Sec. 4),
    with the sphere's state at its value in the same call
    (:func:`sphere_retraction`, :meth:`evaluate_state`)."""

    def __init__(self, sphere: Sphere):
        self.sphere = sphere
        self.domain = Euclidean(3)
        self.codomain = sphere
        self._kernel = compiled(sphere_retraction)

    def evaluate(self, state, chart=None):
        x, _, J, jdv, chart, _, _ = self._kernel(state.x, state.xd, self.sphere.center,
                                                 ANY_CHART if chart is None else chart)
        return x, J, jdv, chart

    def evaluate_state(self, state, chart=None):
        """``(the sphere's state at the value, J, Jdot_v)``: :meth:`evaluate`
        and :meth:`Sphere.state` of its value, in one compiled call."""
        x, xd, J, jdv, chart, F, scale = self._kernel(state.x, state.xd, self.sphere.center,
                                                      ANY_CHART if chart is None else chart)
        return SphereState(x, xd, chart, F, scale, self.sphere), J, jdv


@kernel
def direction_products(vectors, g):
    """The rows of ``vectors`` (u, ud, udd0, E^T) dotted with the direction
    g: c, cdot, cddot (at xdd = 0) and dc/dx (2)."""
    D = np.zeros(5)
    for row in range(5):
        for j in range(3):
            D[row] += vectors[row, j] * g[j]
    return D


@kernel
def geodesic_distances(vectors, points_T, offsets, rates_T, moving, scale, r):
    """``(y, J, Jdot_v, drift)`` of :class:`GeodesicDistances`: per point
    g (a column of ``points_T``, moving at the column of ``rates_T`` when
    ``moving``), c = g.u, sin = |E^T g| / scale, theta = atan2(sin, c),
    y = r theta - offset, dy/dc = -r / sin (0 where sin < TINY),
    J = (dy/dc) g^T E, Jdot_v = (dy/dc) (cdd + c (dy/dc cd)^2 / r^2),
    where a moving point adds gdot.u to cd and 2 gdot.udot - |gdot|^2 c to
    cdd, and drift = (dy/dc) gdot.u."""
    k = points_T.shape[1]
    y, jdv, drift = np.empty(k), np.empty(k), np.zeros(k)
    J = np.empty((k, 2))
    for i in range(k):
        D = direction_products(vectors, points_T[:, i])
        c, cd, cdd = D[0], D[1], D[2]
        # sin(theta) = |g - (g.u) u| = |E^T g| / scale (E's columns are
        # orthogonal, of norm scale): exact to the last digit near g and -g.
        # np.hypot is the C library's, compiled and in Python (CPython's
        # math.hypot is its own and differs in the last bit)
        sn = np.hypot(D[3], D[4]) / scale
        theta = math.atan2(sn, c)
        dydc = -r / sn if sn > TINY else 0.0
        if moving:
            ug = udg = gg = 0.0
            for j in range(3):
                ug += vectors[0, j] * rates_T[j, i]
                udg += vectors[1, j] * rates_T[j, i]
                gg += rates_T[j, i] * rates_T[j, i]
            cd += ug
            cdd += 2.0 * udg - gg * c
            drift[i] = dydc * ug
        rate = cd * dydc
        jdv[i] = dydc * (cdd + c * rate * rate / (r * r))
        J[i, 0] = dydc * D[3]
        J[i, 1] = dydc * D[4]
        y[i] = r * theta - offsets[i]
    return y, J, jdv, drift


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
    One compiled call (:func:`geodesic_distances`).
    """

    def __init__(self, sphere: Sphere, points, offsets=None):
        self.sphere = sphere
        self.points = unit_directions(sphere, points, "GeodesicDistances")
        k = len(self.points)
        self.offsets = np.zeros(k) if offsets is None else np.asarray(offsets, float).reshape(k)
        self.domain = sphere
        self.codomain = Euclidean(k)
        self._points_T = np.ascontiguousarray(self.points.T)
        self._kernel = compiled(geodesic_distances)

    def evaluate(self, state, chart=None):
        y, J, jdv, _ = self.at(state, self._points_T, self.offsets)
        return y, J, jdv, None

    def at(self, state, points_T: np.ndarray, offsets: np.ndarray, rates_T=None):
        """(y, J, Jdot_v, drift) for unit directions ``points_T`` (3 x k)
        moving at ``rates_T`` (3 x k direction rates, 1/s; None: at rest);
        ``drift`` is dy/dt at zero node velocity (None at rest)."""
        moving = rates_T is not None
        y, J, jdv, drift = self._kernel(state.vectors, points_T, offsets,
                                        rates_T if moving else points_T, moving, state.scale,
                                        self.sphere.radius)
        return y, J, jdv, drift if moving else None


@kernel
def geodesic_ratios(theta, c, sn):
    """``(theta / sin theta, kappa)`` with kappa = (1 - theta cot theta) /
    sin^2 theta, for c = cos theta, sn = sin theta > 0: the factors of
    :func:`half_squared_geodesic`, by their series (1 and
    1/3 + 2 theta^2 / 15) near theta = 0."""
    ratio = 1.0 if theta < 1e-8 else theta / sn
    if theta < 1e-3:
        return ratio, 1.0 / 3.0 + 2.0 * theta * theta / 15.0
    return ratio, (1.0 - theta * c / sn) / (sn * sn)


@kernel
def half_squared_geodesic(vectors, goal, r2):
    """``(y, J, Jdot_v)`` of :class:`HalfSquaredGeodesicDistance`
    (r2 = r^2): with (c, cd, cdd, dc) of :func:`direction_products` and
    theta = atan2(|g x u|, c): y = r^2 theta^2 / 2,
    J = -r^2 (theta / sin) dc^T, Jdot_v = r^2 (-(theta / sin) cdd +
    kappa cd^2) (:func:`geodesic_ratios`); J = 0 and Jdot_v = 0 at the
    antipode."""
    D = direction_products(vectors, goal)
    c, cd, cdd = D[0], D[1], D[2]
    sn = norm3(cross(goal, vectors[0]))
    theta = math.atan2(sn, c)
    y = np.array([0.5 * r2 * theta * theta])
    J = np.zeros((1, 2))
    jdv = np.zeros(1)
    if sn < TINY and theta > 1.0:  # antipode
        return y, J, jdv
    ratio, kappa = geodesic_ratios(theta, c, sn)
    k = -r2 * ratio
    J[0, 0], J[0, 1] = k * D[3], k * D[4]
    jdv[0] = r2 * (-ratio * cdd + kappa * cd * cd)
    return y, J, jdv


class _GoalDistance:
    """S^2 -> R maps of a distance to a goal: the default goal is set here,
    ``at(state, goal)`` (a unit direction from the centre) evaluates for
    any."""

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
    One compiled call (:func:`half_squared_geodesic`).
    """

    def __init__(self, sphere: Sphere, goal):
        super().__init__(sphere, goal)
        self._kernel = compiled(half_squared_geodesic)

    def at(self, state, goal: np.ndarray):
        """The map for the goal in unit direction ``goal`` (from the centre)."""
        return (*self._kernel(state.vectors, goal, self.sphere.radius ** 2), None)


class HalfSquaredChordalDistance(_GoalDistance):
    """S^2 -> R: y = |p - goal|^2 / 2 = r^2 (1 - cos theta), smooth everywhere.

    The chordal twin of :class:`HalfSquaredGeodesicDistance`: equal to
    d^2 / 2 to second order at the goal (same Hessian, the metric), but with
    no cone at the antipode, where it is maximal and smooth (its gradient
    vanishes there smoothly instead of jumping). With c = g.u:
    dy/du = -r^2 g, so J = -r^2 g^T E and y_dd = -r^2 cdd.

    In numpy (one product for the five dot products with g): the scenario
    layer's default potential, whose closed loops this keeps to the bit
    (a compiled loop sums the products in another order than BLAS).
    """

    def at(self, state, goal: np.ndarray):
        """The map for the goal in unit direction ``goal`` (from the centre)."""
        r2 = self.sphere.radius ** 2
        c, _, cdd, dc0, dc1 = (state.vectors @ goal).tolist()
        return (np.array([r2 * (1.0 - c)]), np.array([[-r2 * dc0, -r2 * dc1]]),
                np.array([-r2 * cdd]), None)
