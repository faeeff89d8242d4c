"""Tests of the geometric core: manifolds, task maps, tasks, the PBDS tree and
the S^2 DS rollout (paper Eq. 1-5).

Every derivative is checked against finite differences, every chart-dependent
quantity against the other chart, and the recursive tree against a flat
Eq. 5 written here independently. Nothing is compared to hard-coded results.
"""

from __future__ import annotations

import numpy as np
import pytest

from drake_pbds.analysis.ds_rollout import rollout_sphere_ds, tangent_to_chart
from drake_pbds.core import (
    NORTH,
    SOUTH,
    Euclidean,
    FunctionMap,
    GeodesicDistances,
    HalfSquaredChordalDistance,
    HalfSquaredGeodesicDistance,
    Identity,
    JointLimitBarrier,
    JointLimitDistances,
    Sphere,
    SphereAttractor,
    SphereDamping,
    SphereObstacles,
    SphereRetraction,
    SphereSurfaceDistance,
    SpringDamper,
    angle_between,
)
from drake_pbds.core.barrier import barrier_acceleration as _barrier_acceleration
from drake_pbds.core.manifolds import EuclideanState
from drake_pbds.core.sphere import ANY_CHART, chart_coordinates
from drake_pbds.core.tree import PbdsTree, solve_psd

FD_RTOL = 1e-6      # derivatives against finite differences
CHART_RTOL = 1e-9   # the same geometric quantity computed in both charts
TREE_RTOL = 1e-10   # recursive tree against flat Eq. 5

CHARTS = (NORTH, SOUTH)
barrier_acceleration = np.vectorize(_barrier_acceleration)  # the scalar formula on arrays


# -- helpers ------------------------------------------------------------------
def rel_err(a, b, floor: float = 1e-6) -> float:
    """max |a - b| relative to the larger of max |a|, max |b| and ``floor``.

    The floor only matters when both sides are (near) zero, where a finite
    difference leaves ~1e-13 of round-off: Jdot v of a linear map, Gamma at
    x = 0 (callers pass a floor on the quantity's natural scale there), or J
    of y = d^2 / 2 within 1e-6 rad of its goal (then J ~ 1e-7, compared to
    1e-6 * FD_RTOL absolutely).
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    assert a.shape == b.shape, (a.shape, b.shape)
    scale = max(np.max(np.abs(a), initial=0.0), np.max(np.abs(b), initial=0.0), floor)
    return float(np.max(np.abs(a - b), initial=0.0) / scale)


def fd_derivative(f, x, v, h):
    """d/dt f(x + t v) at t = 0, 5-point central differences (error O(h^4))."""
    x = np.asarray(x, float)
    v = np.asarray(v, float)
    return (-f(x + 2 * h * v) + 8 * f(x + h * v) - 8 * f(x - h * v) + f(x - 2 * h * v)) / (12 * h)


def fd_jacobian(f, x, h):
    """Jacobian of f at x, one 5-point central difference per column."""
    x = np.asarray(x, float)
    cols = [np.atleast_1d(fd_derivative(f, x, e, h)) for e in np.eye(x.size)]
    return np.stack(cols, axis=-1)


def unit(v) -> np.ndarray:
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def direction_with_chart_norm(rng, chart: int, s: float) -> np.ndarray:
    """A random unit direction whose coordinates in ``chart`` have |x| = s.

    Written from the chart definition, not with the library: in the north
    chart |x|^2 = (1 + u3) / (1 - u3), in the south chart u3 flips sign.
    """
    u3 = (s * s - 1.0) / (s * s + 1.0)
    if chart == SOUTH:
        u3 = -u3
    phi = rng.uniform(0.0, 2.0 * np.pi)
    rho = np.sqrt(max(0.0, 1.0 - u3 * u3))
    return np.array([rho * np.cos(phi), rho * np.sin(phi), u3])


def random_tangent(rng, u, speed=1.0) -> np.ndarray:
    w = rng.normal(size=3)
    w -= (w @ u) * u
    return speed * w / np.linalg.norm(w)


def chart_state(sphere: Sphere, u, v, chart: int):
    """Chart coordinates and velocity of the embedded point c + r u moving at v."""
    x = Sphere.coordinates(u, chart)
    return x, tangent_to_chart(sphere, x, chart, v)


def check_map_derivatives(task_map, x, v, chart_in=None, chart_out=None, h=1e-4):
    """J and Jdot*v of ``task_map`` at (x, v) against finite differences.

    Returns the value, J and Jdot v of the map and the two relative errors.
    The output chart is pinned to the one chosen at x so that the finite
    differences never straddle a chart change.
    """
    dom = task_map.domain

    def ev(xx, vv):
        return task_map.evaluate(dom.state(xx, vv, chart_in), chart_out)

    y, J, jdv, chart = ev(x, v)
    if chart_out is None:
        chart_out = chart
    else:
        assert chart == chart_out

    def value(xx):
        return np.atleast_1d(task_map.evaluate(dom.state(xx, v, chart_in), chart_out)[0])

    def jac_times_v(xx):
        return task_map.evaluate(dom.state(xx, v, chart_in), chart_out)[1] @ v

    J_fd = fd_jacobian(value, x, h)
    jdv_fd = fd_derivative(jac_times_v, x, v, h)
    # Jdot v is compared on the scale of |J| |v|^2 (it is 0 for linear maps)
    jdv_scale = 1e-3 * np.max(np.abs(J)) * np.max(np.abs(v)) ** 2
    return y, J, jdv, rel_err(J, J_fd), rel_err(jdv, jdv_fd, max(jdv_scale, 1e-6))


# == 1. derivatives against finite differences ================================
CHART_NORMS = (0.0, 0.3, 0.9, 0.99, 1.0, 1.01, 1.2, 2.0, 3.0)


@pytest.mark.parametrize("chart", CHARTS)
def test_sphere_embedding_derivatives(paper_sphere, rng, chart):
    """u, E = du/dx, ud and udd0 = Edot xd of Sphere.state, both charts,
    inside and beyond the chart's edge |x| = 1; and the metric is the
    pullback of the Euclidean metric of R^3 through p = c + r u."""
    sp = paper_sphere
    for s in CHART_NORMS:
        for _ in range(3):
            x = s * unit(rng.normal(size=2)) if s > 0 else np.zeros(2)
            xd = rng.normal(size=2)
            st = sp.state(x, xd, chart)
            assert np.allclose(st.u, Sphere.direction(x, chart), rtol=0, atol=1e-14)
            assert abs(np.linalg.norm(st.u) - 1.0) < 1e-14
            assert np.allclose(st.p, sp.center + sp.radius * st.u, rtol=0, atol=1e-14)
            assert np.allclose(Sphere.coordinates(st.u, chart), x, rtol=0, atol=1e-12 * (1 + s))
            E_fd = fd_jacobian(lambda xx: sp.state(xx, xd, chart).u, x, 1e-4)
            assert rel_err(st.E, E_fd) < FD_RTOL, (s, x)
            assert rel_err(st.ud, st.E @ xd) < 1e-14
            udd_fd = fd_derivative(lambda xx: sp.state(xx, xd, chart).E @ xd, x, xd, 1e-4)
            assert rel_err(st.udd0, udd_fd) < FD_RTOL, (s, x)
            G_pull = sp.radius**2 * st.E.T @ st.E
            assert rel_err(sp.metric(x), G_pull) < 1e-13
            assert abs(sp.metric_scale(x) - sp.metric(x)[0, 0]) < 1e-15


def test_chart_transition(paper_sphere, rng):
    """x' = x/|x|^2 maps a point's coordinates to the other chart's; its
    Jacobian and velocity form agree with finite differences; it is an
    involution."""
    for chart in CHARTS:
        for s in (0.2, 0.9, 1.0, 1.1, 3.0):
            x = s * unit(rng.normal(size=2))
            xd = rng.normal(size=2)
            xn, T = Sphere.transition(x)
            xn2, xdn = Sphere.transition(x, xd)
            assert np.array_equal(xn, xn2)
            u = Sphere.direction(x, chart)
            assert np.allclose(Sphere.direction(xn, 1 - chart), u, rtol=0, atol=1e-14)
            assert rel_err(xn, Sphere.coordinates(u, 1 - chart)) < 1e-12
            T_fd = fd_jacobian(lambda xx: Sphere.transition(xx)[0], x, 1e-4 * s)
            assert rel_err(T, T_fd) < FD_RTOL, s
            assert rel_err(xdn, T @ xd) < 1e-15
            # the same velocity in the embedding, seen from both charts
            ud = paper_sphere.state(x, xd, chart).ud
            udn = paper_sphere.state(xn, xdn, 1 - chart).ud
            assert rel_err(udn, ud) < 1e-12
            back, xdb = Sphere.transition(xn, xdn)
            assert rel_err(back, x) < 1e-14 and rel_err(xdb, xd) < 1e-12


def test_sphere_christoffel_vs_metric(paper_sphere, rng):
    """Gamma(x)(v, v) of Sphere against the Christoffel symbols of the second
    kind computed from finite differences of Sphere.metric:
    Gamma^k_ij = 1/2 g^kl (d_i g_lj + d_j g_li - d_l g_ij)."""
    sp = paper_sphere
    for s in CHART_NORMS:
        for _ in range(3):
            x = s * unit(rng.normal(size=2)) if s > 0 else np.zeros(2)
            v = rng.normal(size=2)
            dG = [fd_derivative(sp.metric, x, e, 1e-4) for e in np.eye(2)]  # dG[l] = d_l G
            Ginv = np.linalg.inv(sp.metric(x))
            gam = np.zeros((2, 2, 2))  # gam[k, i, j]
            for k in range(2):
                for i in range(2):
                    for j in range(2):
                        gam[k, i, j] = 0.5 * sum(
                            Ginv[k, l] * (dG[i][l, j] + dG[j][l, i] - dG[l][i, j]) for l in range(2)
                        )
            ref = np.einsum("kij,i,j->k", gam, v, v)
            # on the scale of |v|^2 (Gamma vanishes at x = 0)
            assert rel_err(sp.christoffel(x, v), ref, 1e-3 * (v @ v)) < FD_RTOL, (s, x)


def _points_off_sphere(rng, sphere, chart, n_per_norm=2):
    """R^3 points at 0.5..2 radii from the centre whose radial projection has
    |x| from 0 to 3 in ``chart`` (inside, at and beyond the chart's edge)."""
    for s in CHART_NORMS:
        for _ in range(n_per_norm):
            u = direction_with_chart_norm(rng, chart, s) if s > 0 else np.array(
                [0.0, 0.0, -1.0 if chart == NORTH else 1.0])
            rho = rng.uniform(0.5, 2.0) * sphere.radius
            yield s, sphere.center + rho * u, rng.normal(size=3)


@pytest.mark.parametrize("chart", CHARTS)
def test_sphere_retraction_derivatives(paper_sphere, rng, chart):
    sp = paper_sphere
    m = SphereRetraction(sp)
    for s, p, v in _points_off_sphere(rng, sp, chart):
        y, J, jdv, eJ, ejdv = check_map_derivatives(m, p, v, chart_out=chart, h=1e-4)
        assert eJ < FD_RTOL and ejdv < FD_RTOL, (s, p, eJ, ejdv)
        # the value: the chart coordinates of the radial projection
        assert rel_err(sp.point(y, chart), sp.center + sp.radius * unit(p - sp.center)) < 1e-13
        assert abs(np.linalg.norm(y) - s) < 1e-9 * (1 + s)
    # chart=None picks the chart valid at the point: |x| <= 1
    for s, p, v in _points_off_sphere(rng, sp, chart, 1):
        y, _, _, c = m.evaluate(EuclideanState(p, v))
        assert np.linalg.norm(y) <= 1.0 + 1e-12
        if s != 1.0:  # on the edge both charts are valid
            assert c == (chart if s < 1.0 else 1 - chart)


def test_sphere_surface_distance_derivatives(paper_sphere, rng):
    sp = paper_sphere
    m = SphereSurfaceDistance(sp)
    for chart in CHARTS:
        for _, p, v in _points_off_sphere(rng, sp, chart):
            y, J, jdv, eJ, ejdv = check_map_derivatives(m, p, v, h=1e-4)
            assert eJ < FD_RTOL and ejdv < FD_RTOL, (p, eJ, ejdv)
            assert abs(y[0] - (np.linalg.norm(p - sp.center) - sp.radius)) < 1e-15


def _chart_points(rng, chart, far_from=(), min_angle=0.05):
    """Chart coordinates with |x| from 0 to 3, away from ``far_from`` (unit
    directions) and their antipodes by at least ``min_angle``."""
    out = []
    while len(out) < 2 * len(CHART_NORMS):
        s = CHART_NORMS[len(out) // 2]
        x = s * unit(rng.normal(size=2)) if s > 0 else np.zeros(2)
        u = Sphere.direction(x, chart)
        if all(abs(np.cross(g, u)).max() > min_angle for g in far_from):
            out.append(x)
    return out


@pytest.mark.parametrize("chart", CHARTS)
def test_geodesic_distances_derivatives(paper_sphere, rng, chart):
    sp = paper_sphere
    dirs = np.array([unit(rng.normal(size=3)) for _ in range(5)])
    offsets = rng.uniform(0.0, 0.05, size=5)
    m = GeodesicDistances(sp, sp.center + sp.radius * dirs, offsets=offsets)
    for x in _chart_points(rng, chart, far_from=dirs, min_angle=0.1):
        xd = rng.normal(size=2)
        y, J, jdv, eJ, ejdv = check_map_derivatives(m, x, xd, chart_in=chart, h=1e-4)
        assert eJ < FD_RTOL and ejdv < FD_RTOL, (x, eJ, ejdv)
        u = Sphere.direction(x, chart)
        ref = sp.radius * np.arccos(np.clip(dirs @ u, -1.0, 1.0)) - offsets
        assert rel_err(y, ref) < 1e-7  # arccos loses digits near 0 and pi


def fd_second_derivative(f, t, h):
    """d^2/dt^2 f at t, 5-point central differences (error O(h^4))."""
    return (-f(t + 2 * h) + 16 * f(t + h) - 30 * f(t) + 16 * f(t - h) - f(t - 2 * h)) / (12 * h * h)


def great_circles(g0, t0, w, t):
    """Unit directions (3, k) g(t) = cos(w t) g0 + sin(w t) t0 (t0 unit,
    tangent at g0: a great circle at constant speed |w|) and their rates
    gdot(t); the columns of ``g0``, ``t0`` are the points, ``w`` is (k,)."""
    cw, sw = np.cos(w * t), np.sin(w * t)
    return cw * g0 + sw * t0, w * (cw * t0 - sw * g0)


@pytest.mark.parametrize("chart", CHARTS)
def test_geodesic_distances_of_moving_points(paper_sphere, rng, chart):
    """GeodesicDistances.at with points moving along great circles at constant
    speed, the node moving along x(t) = x0 + xd0 t + xdd t^2 / 2 in a chart:
    J xd + drift is the rate dy/dt of the distances and J xdd + Jdot_v their
    second derivative, against finite differences in t (one point is at
    rest among the moving ones; the node at rest too)."""
    sp = paper_sphere
    k = 5
    dirs = np.array([unit(rng.normal(size=3)) for _ in range(k)])
    g0 = np.ascontiguousarray(dirs.T)
    t0 = np.column_stack([random_tangent(rng, g) for g in dirs])
    assert np.allclose(np.einsum("ij,ij->j", g0, t0), 0.0, atol=1e-15)
    w = rng.uniform(0.5, 2.0, size=k) * rng.choice([-1.0, 1.0], size=k)
    w[0] = 0.0
    offsets = rng.uniform(0.0, 0.05, size=k)
    m = GeodesicDistances(sp, sp.center + sp.radius * dirs, offsets=offsets)
    P0, R0 = great_circles(g0, t0, w, 0.0)
    assert np.array_equal(P0, g0) and np.allclose(R0, w * t0, rtol=0, atol=1e-15)
    n_checked = 0
    for x0 in _chart_points(rng, chart, far_from=dirs, min_angle=0.1):
        for xd0 in (np.zeros(2), rng.normal(size=2)):
            xdd = rng.normal(size=2)

            def node(t, x0=x0, xd0=xd0, xdd=xdd):
                return x0 + t * xd0 + 0.5 * t * t * xdd, xd0 + t * xdd

            def distance(t):
                x, xd = node(t)
                return m.at(sp.state(x, xd, chart), great_circles(g0, t0, w, t)[0], offsets)[0]

            def rate(t):
                x, xd = node(t)
                P, R = great_circles(g0, t0, w, t)
                _, J, _, drift = m.at(sp.state(x, xd, chart), P, offsets, R)
                return J @ xd + drift

            st = sp.state(x0, xd0, chart)
            y, J, jdv, drift = m.at(st, P0, offsets, R0)
            # the value and J do not depend on the rates; at rest: no drift
            y_r, J_r, jdv_r, drift_r = m.at(st, P0, offsets)
            assert drift_r is None
            assert np.array_equal(y, y_r) and np.array_equal(J, J_r)
            y_z, J_z, jdv_z, drift_z = m.at(st, P0, offsets, np.zeros_like(R0))
            assert np.array_equal(drift_z, np.zeros(k)) and rel_err(jdv_z, jdv_r) < 1e-15
            u = Sphere.direction(x0, chart)
            assert rel_err(y, sp.radius * np.arccos(np.clip(dirs @ u, -1, 1)) - offsets) < 1e-7
            assert drift[0] == 0.0  # the point at rest
            yd_fd = fd_derivative(distance, 0.0, 1.0, 1e-4)
            assert rel_err(J @ xd0 + drift, yd_fd) < FD_RTOL, (x0, xd0)
            ydd = J @ xdd + jdv
            assert rel_err(ydd, fd_second_derivative(distance, 0.0, 1e-3), 1e-3) < FD_RTOL, x0
            assert rel_err(ydd, fd_derivative(rate, 0.0, 1.0, 1e-4)) < FD_RTOL, (x0, xd0)
            n_checked += 1
    assert n_checked == 2 * 2 * len(CHART_NORMS)


def test_moving_obstacle_activates_the_barrier_for_a_resting_tool(paper_sphere, rng):
    """SphereObstacles with ``velocities`` (m/s, tangent at the centre): for
    a tool at rest, an obstacle coming at it closes the distance at its speed
    and switches the barrier on; one moving away leaves its weight at zero, as
    does one at rest. A radial part of the velocity is ignored."""
    sp = paper_sphere
    centre_u = unit([-1, 0, 1.1])
    centre = sp.center + sp.radius * centre_u
    radius, speed, a, b, weight = 0.05, 0.2, 1.0, 3.0, 1.5
    for chart in CHARTS:
        for _ in range(3):
            t = random_tangent(rng, centre_u)
            ang = (radius + rng.uniform(0.005, 0.05)) / sp.radius
            u = np.cos(ang) * centre_u + np.sin(ang) * t  # the tool, near the obstacle
            st = sp.state(Sphere.coordinates(u, chart), np.zeros(2), chart)
            at_rest = SphereObstacles(sp, [centre], [radius], a=a, b=b, weight=weight,
                                        length_scale=1.0)  # y in metres
            assert np.array_equal(at_rest.terms(st)[1], [0.0])
            toward = unit(u - (u @ centre_u) * centre_u)  # tangent at the centre
            for sign, active in ((1.0, True), (-1.0, False)):
                vel = sign * speed * toward + 0.3 * centre_u
                obs = SphereObstacles(sp, [centre], [radius], a=a, b=b, weight=weight,
                                        velocities=[vel], length_scale=1.0)
                p = obs.defaults
                assert rel_err(p.velocities[0], sign * speed * toward) < 1e-14
                y, _, jdv, drift = obs.map.at(st, p.directions_T, p.radii, p.rates_T)
                assert abs(drift[0] + sign * speed) < 1e-12, drift  # d(distance)/dt
                J, W, bb = obs.terms(st)
                assert np.array_equal(W, [weight] if active else [0.0]), (sign, W)
                assert rel_err(bb + jdv, barrier_acceleration(y, drift, a, b)) < 1e-13
                # the same obstacle motion given as a parameter
                resolved = at_rest.terms(st, at_rest.resolve({"velocities": [vel]}))
                for x1, x2 in zip(resolved, (J, W, bb)):
                    assert np.array_equal(x1, x2)


@pytest.mark.parametrize("chart", CHARTS)
def test_half_squared_geodesic_distance_derivatives(paper_sphere, rng, chart):
    """Random points, and points 1e-3 rad (either side of the series switch),
    1e-2 rad and 1e-6 rad from the goal."""
    sp = paper_sphere
    goal_u = unit([0.3, -0.8, -0.4 if chart == NORTH else 0.4])  # |x| < 1 in ``chart``
    m = HalfSquaredGeodesicDistance(sp, sp.center + sp.radius * goal_u)
    xs = _chart_points(rng, chart, far_from=[goal_u], min_angle=0.1)
    for theta in (1e-6, 0.9e-3, 1e-3, 1.1e-3, 1e-2):
        tdir = random_tangent(rng, goal_u)
        xs.append(Sphere.coordinates(np.cos(theta) * goal_u + np.sin(theta) * tdir, chart))
    for x in xs:
        xd = rng.normal(size=2)
        u = Sphere.direction(x, chart)
        theta = np.arctan2(np.linalg.norm(np.cross(goal_u, u)), goal_u @ u)
        # y = d^2 / 2 is smooth through the goal: the same step everywhere
        y, J, jdv, eJ, ejdv = check_map_derivatives(m, x, xd, chart_in=chart, h=1e-4)
        assert eJ < FD_RTOL and ejdv < FD_RTOL, (theta, eJ, ejdv)
        assert rel_err(y, [0.5 * (sp.radius * theta) ** 2]) < 1e-12


@pytest.mark.parametrize("chart", CHARTS)
def test_half_squared_chordal_distance_derivatives(paper_sphere, rng, chart):
    """Random points, the goal itself and its antipode (where the chordal
    distance is smooth, unlike the geodesic one)."""
    sp = paper_sphere
    goal_u = unit([0.3, -0.8, -0.4 if chart == NORTH else 0.4])
    m = HalfSquaredChordalDistance(sp, sp.center + sp.radius * goal_u)
    xs = _chart_points(rng, chart) + [Sphere.coordinates(goal_u, chart),
                                      Sphere.coordinates(-goal_u, chart)]
    for x in xs:
        xd = rng.normal(size=2)
        u = Sphere.direction(x, chart)
        y, J, jdv, eJ, ejdv = check_map_derivatives(m, x, xd, chart_in=chart, h=1e-4)
        assert eJ < FD_RTOL and ejdv < FD_RTOL, (x, eJ, ejdv)
        np.testing.assert_allclose(y, [sp.radius ** 2 * (1.0 - goal_u @ u)], rtol=1e-12, atol=1e-15)


def test_joint_limit_distances_and_identity_derivatives(paper_sphere, rng):
    lo = -rng.uniform(0.5, 2.0, size=7)
    hi = rng.uniform(0.5, 2.0, size=7)
    m = JointLimitDistances(lo, hi)
    for _ in range(5):
        q = rng.uniform(-3, 3, size=7)
        qd = rng.normal(size=7)
        y, J, jdv, eJ, ejdv = check_map_derivatives(m, q, qd, h=1e-3)
        assert eJ < FD_RTOL and ejdv < FD_RTOL
        assert np.allclose(y, np.concatenate([q - lo, hi - q]), rtol=0, atol=1e-15)
    idr = Identity(Euclidean(4))
    for _ in range(3):
        x, xd = rng.normal(size=4), rng.normal(size=4)
        y, J, jdv, eJ, ejdv = check_map_derivatives(idr, x, xd, h=1e-3)
        assert eJ < FD_RTOL and ejdv < FD_RTOL and np.array_equal(y, x)
    ids = Identity(paper_sphere)
    for chart in CHARTS:
        for x in _chart_points(rng, chart):
            xd = rng.normal(size=2)
            y, J, jdv, eJ, ejdv = check_map_derivatives(ids, x, xd, chart_in=chart, h=1e-4)
            assert eJ < FD_RTOL and ejdv < FD_RTOL and np.array_equal(y, x)
            assert ids.evaluate(paper_sphere.state(x, xd, chart))[3] == chart
        with pytest.raises(ValueError, match="chart"):
            ids.evaluate(paper_sphere.state(np.zeros(2), np.zeros(2), chart), 1 - chart)


def test_barrier_is_the_obstacle_metric_geodesic():
    """The obstacle DS ydd = -Gamma yd^2 with Gamma = H'/(2H) of the metric
    H = exp(a / (b y^b)), from finite differences of log H."""
    for a, b in ((1.0, 3.0), (0.5, 2.0), (2.0, 1.5)):
        for y in (0.05, 0.2, 0.7, 2.0):
            yd = -0.8
            log_h = lambda yy: a / (b * yy**b)  # noqa: E731
            gamma = 0.5 * fd_derivative(log_h, y, 1.0, 1e-4 * y)
            assert rel_err(barrier_acceleration(np.array([y]), np.array([yd]), a, b),
                           [-gamma * yd * yd]) < FD_RTOL


# -- a nonlinear map R^7 -> R^3 with closed-form J and Jdot v (tree test) ------
class WarpedLinear:
    """y = y0 + M q + alpha sin(N q) (elementwise), a FunctionMap payload.

    J = M + alpha diag(cos(N q)) N,  Jdot qd = -alpha sin(N q) (N qd)^2.
    """

    def __init__(self, rng, y0, alpha=0.05):
        self.M = 0.3 * rng.normal(size=(3, 7))
        self.N = rng.normal(size=(3, 7))
        self.y0, self.alpha = np.asarray(y0, float), alpha

    def __call__(self, state):
        q, qd = state.x, state.xd
        nq, nqd = self.N @ q, self.N @ qd
        y = self.y0 + self.M @ q + self.alpha * np.sin(nq)
        J = self.M + self.alpha * np.cos(nq)[:, None] * self.N
        return y, J, -self.alpha * np.sin(nq) * nqd * nqd


def test_function_map_payload_derivatives(rng):
    """The test's own nonlinear map (used as a reference below) is right."""
    fm = FunctionMap(Euclidean(7), Euclidean(3), WarpedLinear(rng, np.zeros(3)))
    for _ in range(5):
        q, qd = rng.normal(size=7), rng.normal(size=7)
        _, _, jdv, eJ, ejdv = check_map_derivatives(fm, q, qd, h=1e-3)
        assert eJ < FD_RTOL and ejdv < FD_RTOL
        assert np.max(np.abs(jdv)) > 1e-3  # Jdot really is non-zero


# -- the leaf tasks encode the DS they document --------------------------------
def test_task_terms_encode_their_ds(paper_sphere, rng):
    """b = ydd_desired - Jdot yd with the documented ydd_desired and W."""
    sp = paper_sphere
    goal = sp.center + sp.radius * unit([-1, -1, 1])
    atts = [SphereAttractor(sp, goal, stiffness=7.0, damping=0.5, weight=2.0,
                            potential=potential) for potential in ("geodesic", "chordal")]
    damp = SphereDamping(sp, damping=4.0, weight=3.0)
    cen = sp.center + sp.radius * np.array([unit([-1, 0, 1.1]), unit([1, 1, 0])])
    obs = SphereObstacles(sp, cen, [0.05, 0.02], a=1.0, b=3.0, weight=1.5,
                            length_scale=1.0)  # y in metres, as the formula below
    sd = SpringDamper(SphereSurfaceDistance(sp), 30.0, 8.0, weight=4.0, target=[0.01])
    n_active = 0
    for chart in CHARTS:
        for x in _chart_points(rng, chart):
            xd = rng.normal(size=2)
            st = sp.state(x, xd, chart)
            for task, acc in (
                *((att, lambda y, yd: -7.0 - 0.5 * yd) for att in atts),
                (obs, lambda y, yd: 0.5 * 1.0 * np.maximum(y, 1e-6) ** -4.0 * yd * yd),
            ):
                y, J, jdv, _ = task.map.evaluate(st)
                yd = J @ xd
                Jt, W, b = task.terms(st)
                # (to the last bits: the obstacles' compiled kernel sums in its own order)
                np.testing.assert_allclose(Jt, J, rtol=1e-13, atol=1e-15)
                assert rel_err(b + jdv, acc(y, yd)) < 1e-13
                if task is obs:
                    assert np.array_equal(W, np.where(yd < 0, 1.5, 0.0))
                    n_active += int(np.sum(yd < 0))
                else:
                    assert np.array_equal(W, [2.0])
            Jt, W, b = damp.terms(st)
            assert np.array_equal(Jt, np.eye(2))
            assert rel_err(np.diag(W) if W.ndim == 1 else W, 3.0 * sp.metric(x)) < 1e-14
            assert rel_err(b, -4.0 * xd - sp.christoffel(x, xd)) < 1e-14
    assert n_active > 0
    for _ in range(5):
        p = sp.center + rng.uniform(0.5, 2.0) * sp.radius * unit(rng.normal(size=3))
        pd = rng.normal(size=3)
        st = EuclideanState(p, pd)
        y, J, jdv, _ = sd.map.evaluate(st)
        Jt, W, b = sd.terms(st)
        assert rel_err(b + jdv, -30.0 * (y - 0.01) - 8.0 * (J @ pd)) < 1e-13
        assert np.array_equal(W, [4.0])


# == 2. chart independence of the S^2 DS ======================================
def _s2_tasks(sp, suffix: str = ""):
    """Attractor, damping and three obstacles on ``sp``; ``suffix`` is appended
    to the task names (they are unique within a tree)."""
    goal = sp.center + sp.radius * unit([-1, -1, 1])
    cen = sp.center + sp.radius * np.array([unit([-1, 0, 1.1]), unit([1, 0.5, -0.2]),
                                            unit([0.2, 1, 0.1])])
    return [SphereAttractor(sp, goal, 10.0, damping=0.3, name="attractor" + suffix),
            SphereDamping(sp, 5.0, name="sphere_damping" + suffix),
            SphereObstacles(sp, cen, [0.05, 0.04, 0.06], a=1.0, b=3.0,
                              name="obstacles" + suffix)]


def _embedded_acceleration(sp, x, xd, xdd, chart):
    st = sp.state(x, xd, chart)
    return sp.radius * (st.E @ xdd + st.udd0)


def test_s2_ds_is_chart_independent(paper_sphere, rng):
    """The DS of an S^2 node pushed to R^3, pdd = r (E xdd + udd0), is the
    same whether computed in the north or in the south chart."""
    sp = paper_sphere
    tree = PbdsTree(sp, "S")
    for t in _s2_tasks(sp):
        tree.add_task("S", t)
    obs = tree.node("S").tasks[2]
    worst, n_obs_active = 0.0, 0
    for i in range(200):
        u = unit(rng.normal(size=3))
        while abs(u[2]) > 0.9:  # away from both poles
            u = unit(rng.normal(size=3))
        if i % 4 == 0:  # near an obstacle, heading for it
            c = unit(obs.centers[i % 3] - sp.center)
            t = random_tangent(rng, c)
            ang = (obs.radii[i % 3] + rng.uniform(0.005, 0.1)) / sp.radius
            u = np.cos(ang) * c + np.sin(ang) * t
            to_c = unit(c - (c @ u) * u)  # tangent at u, towards the centre
            v = rng.uniform(0.05, 0.5) * unit(to_c + 0.3 * random_tangent(rng, u))
        else:
            v = random_tangent(rng, u, rng.uniform(0.0, 1.0))
        pdd = []
        for chart in CHARTS:
            x, xd = chart_state(sp, u, v, chart)
            assert rel_err(sp.radius * sp.state(x, xd, chart).ud, v) < 1e-12
            xdd, c = tree.node_acceleration("S", x, xd, chart)
            assert c == chart
            pdd.append(_embedded_acceleration(sp, x, xd, xdd, chart))
        n_obs_active += int(np.any(obs.terms(sp.state(x, xd, chart))[1] > 0))
        worst = max(worst, rel_err(pdd[0], pdd[1]))
    assert worst < CHART_RTOL, worst
    assert n_obs_active > 50


def _r3_s2_tree(sp, chart):
    tree = PbdsTree(Euclidean(3), "R3")
    tree.add_task("R3", SpringDamper(SphereSurfaceDistance(sp), 50.0, 10.0))
    tree.add_node("S", "R3", SphereRetraction(sp), chart=chart)
    for t in _s2_tasks(sp):
        tree.add_task("S", t)
    return tree


def test_root_acceleration_is_chart_independent(paper_sphere, rng):
    """Root R^3 -> SphereRetraction -> S^2 node: the root acceleration does not
    depend on the chart the S^2 node is computed in."""
    sp = paper_sphere
    trees = {c: _r3_s2_tree(sp, c) for c in CHARTS}
    worst_root, worst_node = 0.0, 0.0
    for _ in range(100):
        u = unit(rng.normal(size=3))
        while abs(u[2]) > 0.9:
            u = unit(rng.normal(size=3))
        p = sp.center + rng.uniform(0.8, 1.25) * sp.radius * u
        pd = rng.normal(size=3)
        res = {c: trees[c].evaluate(p, pd, track=("S",)) for c in CHARTS}
        worst_root = max(worst_root, rel_err(res[NORTH].qdd, res[SOUTH].qdd))
        pdd_node = []
        for c in CHARTS:
            nr = res[c].nodes["S"]
            assert nr.chart == c
            pdd_node.append(_embedded_acceleration(sp, nr.x, nr.xd, nr.xdd, c))
        worst_node = max(worst_node, rel_err(*pdd_node))
    assert worst_root < CHART_RTOL, worst_root
    assert worst_node < CHART_RTOL, worst_node


# == 3. recursive tree == flat Eq. 5 ==========================================
class DenseWeightTask:
    """A Euclidean spring-damper on an identity map with a full SPD W matrix
    (exercises the matrix-W branch of the tree)."""

    def __init__(self, dim, rng, name="dense"):
        self.map = Identity(Euclidean(dim))
        self.name = name
        L = rng.normal(size=(dim, dim))
        self.W = L @ L.T + dim * np.eye(dim)
        self.target = rng.normal(size=dim)

    def terms(self, state, params=None):  # no ``defaults``: the tree passes None
        assert params is None
        return np.eye(len(state.x)), self.W, -3.0 * (state.x - self.target) - 2.0 * state.xd


def _build_three_level(rng, sp):
    """Root R^7 -> (warped linear) R^3 -> (retraction) S^2, tasks everywhere.

    Returns the tree and an independent description: edges in root-to-leaf
    order and the tasks of every node.
    """
    warped = WarpedLinear(rng, np.zeros(3))
    q0 = rng.normal(size=7) * 0.3
    w0 = sp.center + sp.radius * unit([-0.8, 0.5, 0.4])
    warped.y0 = w0 - (warped.M @ q0 + warped.alpha * np.sin(warped.N @ q0))
    lo, hi = q0 - rng.uniform(0.5, 1.0, size=7), q0 + rng.uniform(0.5, 1.0, size=7)
    edges = [
        ("X", "Q", FunctionMap(Euclidean(7), Euclidean(3), warped, name="warped"), None),
        ("S", "X", SphereRetraction(sp), None),
    ]
    tasks = {
        "Q": [SpringDamper(Identity(Euclidean(7)), 2.0, 1.5, weight=0.1, target=q0,
                           name="posture"),
              JointLimitBarrier(lo, hi, a=0.1, b=2.0)],
        "X": [SpringDamper(SphereSurfaceDistance(sp), 50.0, 10.0, weight=3.0),
              DenseWeightTask(3, rng)],
        "S": _s2_tasks(sp),
    }
    tree = PbdsTree(Euclidean(7), "Q")
    for name, parent, m, chart in edges:
        tree.add_node(name, parent, m, chart)
    for node, ts in tasks.items():
        for t in ts:
            tree.add_task(node, t)
    return tree, edges, tasks, q0


def _flat_eq5(edges, tasks, root_manifold, q, qd):
    """Eq. 5 over the composed root-to-leaf maps, with the chain rule:
    J_leaf∘f = J_leaf J_f, (Jdot qd)_leaf∘f = J_leaf (Jdot_f qd) + Jdot_leaf yd."""
    info = {"Q": (root_manifold.state(q, qd, None), np.eye(q.size), np.zeros(q.size))}
    for name, parent, m, chart in edges:
        pstate, Jp, jdvp = info[parent]
        y, Jf, jdvf, c = m.evaluate(pstate, chart)
        info[name] = (m.codomain.state(y, Jf @ pstate.xd, c), Jf @ Jp, Jf @ jdvp + jdvf)
    A = np.zeros((q.size, q.size))
    B = np.zeros(q.size)
    composed = {}
    for node, ts in tasks.items():
        state, Jn, jdvn = info[node]
        for t in ts:
            J_leaf, W, b_node = t.terms(state)
            jdv_leaf = t.map.evaluate(state)[2]
            ydd_desired = b_node + jdv_leaf
            J = J_leaf @ Jn
            jdv = J_leaf @ jdvn + jdv_leaf
            b = ydd_desired - jdv
            W = np.diag(W) if np.ndim(W) == 1 else W
            A += J.T @ W @ J
            B += J.T @ W @ b
        composed[node] = (state, Jn, jdvn)
    return np.linalg.solve(A, B), composed


def test_tree_equals_flat_eq5(paper_sphere, rng):
    sp = paper_sphere
    tree, edges, tasks, q0 = _build_three_level(rng, sp)
    worst, n_obs, n_lim = 0.0, 0, 0
    for _ in range(50):
        q = q0 + 0.1 * rng.normal(size=7)
        qd = rng.normal(size=7)
        res = tree.evaluate(q, qd, track=("Q", "X", "S"))
        ref, composed = _flat_eq5(edges, tasks, Euclidean(7), q, qd)
        worst = max(worst, rel_err(res.qdd, ref))
        assert rel_err(res.nodes["Q"].xdd, res.qdd) == 0.0
        for name in ("X", "S"):
            state, Jn, jdvn = composed[name]
            nr = res.nodes[name]
            assert rel_err(nr.x, state.x) < 1e-15 and rel_err(nr.xd, state.xd) < 1e-15
            assert rel_err(nr.J, Jn) < 1e-14 and rel_err(nr.Jdot_qd, jdvn) < 1e-14
            own, _ = tree.node_acceleration(name, nr.x, nr.xd, nr.chart)
            assert rel_err(nr.xdd, own) < 1e-14
        # Jdot qd of the composition really is the chain rule (against FD,
        # in the chart chosen at q)
        tree.node("S").chart = res.nodes["S"].chart
        jdv_fd = fd_derivative(lambda qq: tree.evaluate(qq, qd, track=("S",)).nodes["S"].J @ qd,
                               q, qd, 1e-4)
        tree.node("S").chart = None
        assert rel_err(res.nodes["S"].Jdot_qd, jdv_fd) < FD_RTOL
        n_obs += int(np.any(tasks["S"][2].terms(composed["S"][0])[1] > 0))
        n_lim += int(np.any(tasks["Q"][1].terms(Euclidean(7).state(q, qd))[1] > 0))
    assert worst < TREE_RTOL, worst
    assert n_obs > 10 and n_lim > 10  # the switched weights really were exercised


def test_sibling_subtrees_add_up(paper_sphere, rng):
    """A root with two children: the tree's normal equations at the root are
    the sum of what each subtree alone contributes."""
    sp = paper_sphere
    tree, edges, tasks, q0 = _build_three_level(rng, sp)
    sp2 = Sphere(sp.center + 0.1, 0.2)
    warped2 = WarpedLinear(rng, sp2.center + np.array([0.0, 0.2, 0.05]))
    fm2 = FunctionMap(Euclidean(7), Euclidean(3), warped2, name="warped2")
    tree.add_node("X2", "Q", fm2)
    tree.add_node("S2", "X2", SphereRetraction(sp2))
    t2 = {"X2": [SpringDamper(SphereSurfaceDistance(sp2), 20.0, 5.0, name="surface2")],
          "S2": _s2_tasks(sp2, "2")}
    for node, ts in t2.items():
        for t in ts:
            tree.add_task(node, t)
    edges2 = [("X2", "Q", fm2, None), ("S2", "X2", SphereRetraction(sp2), None)]
    for _ in range(10):
        q, qd = q0 + 0.1 * rng.normal(size=7), rng.normal(size=7)
        ref, _ = _flat_eq5(edges + edges2, {**tasks, **t2}, Euclidean(7), q, qd)
        assert rel_err(tree.evaluate(q, qd).qdd, ref) < TREE_RTOL


# == 4. the S^2 DS of the paper's scenario ====================================
def _geodesic(p, q_unit):
    return np.arctan2(np.linalg.norm(np.cross(p, q_unit), axis=-1), p @ q_unit)


@pytest.mark.slow  # integrates a closed loop or a DS fan
def test_fan_converges_and_avoids_the_obstacle(s2_scenario, s2_fan):
    sc = s2_scenario
    assert len(s2_fan) == 50
    n_switching = 0
    for v0, tr in s2_fan:
        assert np.all(np.isfinite(tr.p)) and np.all(np.isfinite(tr.pd))
        assert abs(tr.t[-1] - sc.duration) < 1e-9
        assert np.allclose(np.linalg.norm(tr.p, axis=1), 1.0, rtol=0, atol=1e-12)
        assert np.allclose(tr.pd[0], v0, rtol=0, atol=1e-12)
        d_goal = _geodesic(tr.p, sc.goal)
        assert d_goal[-1] < 1e-2, (v0, d_goal[-1])
        # and it stays there over the last second
        assert np.all(d_goal[tr.t >= sc.duration - 1.0] < 1e-2)
        clearance = _geodesic(tr.p, sc.obstacle) - sc.obstacle_radius
        assert clearance.min() > 0.0, (v0, clearance.min())
        n_switching += int(tr.switches > 0)
        assert tr.switches == int(np.sum(tr.chart[1:] != tr.chart[:-1]))
    assert n_switching >= 1


def _fixed_vs_switching(tree, sc, v0, duration, dt):
    """Max embedded position and velocity differences between the trajectories
    integrated with and without chart switching, and each one's integrator
    error estimate (dt against dt/2), over the samples where the fixed chart
    is still valid (|x| < 10)."""
    runs = {}
    for switch in (True, False):
        for step in (dt, dt / 2):
            runs[switch, step] = rollout_sphere_ds(tree, "S", sc.start, v0, step, duration,
                                                   switch_charts=switch)
    fixed = runs[False, dt]
    assert np.all(fixed.chart == fixed.chart[0])
    sphere = tree.node("S").manifold
    x_fixed = np.array([sphere.chart_point(p, fixed.chart[0])[0] for p in fixed.p])
    valid = np.cumprod(np.linalg.norm(x_fixed, axis=1) < 10.0).astype(bool)
    sw = runs[True, dt]
    first_switch = int(np.argmax(sw.chart != sw.chart[0]))
    assert sw.switches > 0 and valid[first_switch:].sum() > 50

    def diff(a, b, attr):
        gap = getattr(a, attr)[valid] - getattr(b, attr)[valid]
        return float(np.max(np.linalg.norm(gap, axis=1)))

    def err(switch, attr):
        fine = runs[switch, dt / 2]
        coarse = runs[switch, dt]
        return float(np.max(np.linalg.norm(
            getattr(coarse, attr)[valid] - getattr(fine, attr)[::2][valid], axis=1)))

    return {attr: (diff(sw, fixed, attr), err(True, attr), err(False, attr))
            for attr in ("p", "pd")}


@pytest.mark.slow  # integrates a closed loop or a DS fan
@pytest.mark.parametrize("obstacles", [True, False], ids=["obstacle", "no_obstacle"])
def test_chart_switching_matches_a_fixed_chart(s2_scenario, s2_fan, obstacles):
    """The trajectory integrated with chart switching is the one integrated in
    the start chart all along, within the integrator's own error."""
    sc = s2_scenario
    switching = [(v0, tr) for v0, tr in s2_fan if tr.switches > 0]
    # the fanned trajectory that goes deepest into the other hemisphere
    v0, _ = min(switching, key=lambda item: item[1].p[:, 2].min())
    out = _fixed_vs_switching(sc.make_tree(obstacles), sc, v0, 3.0, sc.dt)
    for attr, (d, e_sw, e_fx) in out.items():
        assert d < 1e-4, (attr, d)
        assert d < 2.0 * (e_sw + e_fx), (attr, d, e_sw, e_fx)


def test_rollout_is_fourth_order(s2_scenario):
    """On the smooth (obstacle-free) DS, with chart switches, halving dt
    divides the embedded error by ~16: RK4 is intact across the switches.
    (With the obstacle the ratio is ~2: its weight switches on and off at
    yd = 0, a discontinuous right-hand side.)"""
    sc = s2_scenario
    tree = sc.make_tree(obstacles=False)
    v0 = sc.fan_velocity(8)
    runs = {dt: rollout_sphere_ds(tree, "S", sc.start, v0, dt, 2.0) for dt in (0.02, 0.01, 0.005)}
    assert runs[0.005].switches > 0

    def diff(a, b):
        k = int(round(a / b))
        return np.max(np.linalg.norm(runs[a].p - runs[b].p[::k], axis=1))

    ratio = diff(0.02, 0.01) / diff(0.01, 0.005)
    assert 12.0 < ratio < 20.0, ratio


def _trajectory_energy(tree, sphere, tr):
    E, E_other = [], []
    for p, pd, c in zip(tr.p, tr.pd, tr.chart):
        x = sphere.chart_point(p, c)[0]
        xd = tangent_to_chart(sphere, x, c, pd)
        E.append(tree.energy("S", x, xd, c))
        xo, xdo = Sphere.transition(x, xd)
        E_other.append(tree.energy("S", xo, xdo, 1 - c))
    return np.array(E), np.array(E_other)


@pytest.mark.parametrize("potential, decay", [("geodesic", 0.05), ("chordal", 0.1)])
def test_energy_never_increases_without_obstacles(paper_sphere, s2_scenario, potential, decay):
    """On the paper's sphere (r = 0.3), without obstacles: the tree's energy is
    chart independent, never increases from one sample to the next, and
    decreases at exactly the rate of the damping task's dissipation,
    dE/dt = -w d |pd|^2 (the other tasks are conservative). The chordal
    potential pulls less from afar (its gradient r^2 sin theta, the geodesic
    one's r^2 theta): in 4 s it has lost less of its energy."""
    sc = s2_scenario
    sp = paper_sphere
    d, w, k = 5.0, 1.5, 2.0
    goal = sp.center + sp.radius * sc.goal
    tree = PbdsTree(sp, "S")
    tree.add_task("S", SphereAttractor(sp, goal, k, weight=1.0, potential=potential))
    tree.add_task("S", SphereDamping(sp, d, weight=w))
    p0 = sp.center + sp.radius * sc.start
    dt = sc.dt
    n_switching = 0
    for j in (8, 12, 29, 41):
        v0 = sp.radius * sc.fan_velocity(j)
        tr = rollout_sphere_ds(tree, "S", p0, v0, dt, 4.0)
        n_switching += int(tr.switches > 0)
        E, E_other = _trajectory_energy(tree, sp, tr)
        assert rel_err(E, E_other) < 1e-12
        dE = np.diff(E)
        assert np.all(dE <= 1e-8 * E[:-1]), (j, np.max(dE / E[:-1]))
        assert E[-1] < decay * E[0]
        # E(t) - E(0) = -w d int |pd|^2 dt (Simpson on pairs of steps; its
        # O(dt^4) quadrature error is ~5e-7 here, 16x less at dt / 2)
        power = w * d * np.sum(tr.pd**2, axis=1)
        m = (len(power) - 1) // 2 * 2
        dissipated = dt / 3.0 * np.sum(power[0:m:2] + 4 * power[1:m:2] + power[2:m + 1:2])
        assert rel_err(E[0] - E[m], dissipated) < 5e-6, (E[0] - E[m], dissipated)
    assert n_switching >= 1


# == 6. singular points give finite output ====================================
def _special_points(sc):
    g = sc.goal
    t = unit(np.cross(g, [0.0, 0.0, 1.0]))
    edge = unit([g[0], g[1], 0.0])  # u3 = 0: |x| = 1 in both charts
    return {
        "goal": g,
        "near_goal": unit(g + 1e-12 * t),
        "chart_edge": edge,
        "antipode": -g,
        "near_antipode": unit(-g + 1e-12 * t),
        "obstacle_centre": sc.obstacle,
    }


@pytest.mark.parametrize("which", ["goal", "near_goal", "chart_edge", "antipode",
                                   "near_antipode", "obstacle_centre"])
def test_singular_points_give_finite_output(s2_scenario, which):
    sc = s2_scenario
    sp = sc.sphere
    u = _special_points(sc)[which]
    tree = sc.make_tree(obstacles=True)
    r3 = _r3_s2_tree(sp, None)
    r3.add_task("S", SphereAttractor(sp, sc.goal, 3.0, name="attractor2"))
    tan = unit(np.cross(u, [0.3, -0.2, 1.0]))
    for v in (np.zeros(3), 0.7 * tan):
        for chart in CHARTS:
            x, xd = chart_state(sp, u, v, chart)
            if which == "chart_edge":
                assert abs(np.linalg.norm(x) - 1.0) < 1e-12
            xdd, _ = tree.node_acceleration("S", x, xd, chart)
            assert np.all(np.isfinite(xdd)), (which, chart, xdd)
            if which in ("goal", "near_goal") and not v.any():  # an equilibrium
                assert np.max(np.abs(xdd)) < 1e-9
        for scale in (1.0, 1.2):
            for chart in (None, NORTH, SOUTH):
                r3.node("S").chart = chart
                res = r3.evaluate(sp.center + scale * u, v + 0.1 * u, track=("R3", "S"))
                assert np.all(np.isfinite(res.qdd)), (which, chart, res.qdd)
                for nr in res.nodes.values():
                    for arr in (nr.x, nr.xd, nr.J, nr.Jdot_qd, nr.A, nr.B):
                        assert np.all(np.isfinite(arr)), (which, chart)


# == 7. bad input ==============================================================
def test_bad_input_raises(paper_sphere):
    sp = paper_sphere
    on = sp.center + sp.radius * unit([-1, -1, 1])
    off = sp.center + 1.1 * sp.radius * unit([-1, -1, 1])
    obs_on = sp.center + sp.radius * unit([-1, 0, 1.1])
    for r in (0.0, -0.3, np.nan, np.inf):
        with pytest.raises(ValueError, match="radius"):
            Sphere([0, 0, 0], r)
    for bad in (0.0, -1.0, np.nan, np.inf):
        with pytest.raises(ValueError, match="stiffness"):
            SphereAttractor(sp, on, bad)
        with pytest.raises(ValueError, match="weight"):
            SphereAttractor(sp, on, 1.0, weight=bad)
        with pytest.raises(ValueError, match="damping"):
            SphereDamping(sp, bad)
        with pytest.raises(ValueError, match="weight"):
            SphereDamping(sp, 1.0, weight=bad)
        with pytest.raises(ValueError, match="radii"):
            SphereObstacles(sp, [obs_on], [bad])
        with pytest.raises(ValueError, match=r"\ba must be"):
            SphereObstacles(sp, [obs_on], [0.05], a=bad)
        with pytest.raises(ValueError, match=r"\bb must be"):
            SphereObstacles(sp, [obs_on], [0.05], b=bad)
        with pytest.raises(ValueError, match="weight"):
            SphereObstacles(sp, [obs_on], [0.05], weight=bad)
        with pytest.raises(ValueError, match="weight"):
            SpringDamper(SphereSurfaceDistance(sp), 1.0, 1.0, weight=bad)
        with pytest.raises(ValueError, match=r"\ba must be"):
            JointLimitBarrier([-1.0], [1.0], a=bad, b=2.0)
        with pytest.raises(ValueError, match=r"\bb must be"):
            JointLimitBarrier([-1.0], [1.0], a=1.0, b=bad)
    for bad in (-1.0, np.nan):  # zero stiffness / damping is a valid spring-damper
        with pytest.raises(ValueError, match="stiffness"):
            SpringDamper(SphereSurfaceDistance(sp), bad, 1.0)
        with pytest.raises(ValueError, match="damping"):
            SpringDamper(SphereSurfaceDistance(sp), 1.0, bad)
        with pytest.raises(ValueError, match="damping"):
            SphereAttractor(sp, on, 1.0, damping=bad)
    with pytest.raises(ValueError, match="radii"):
        SphereObstacles(sp, [obs_on], [0.05, 0.06])  # one radius per centre
    with pytest.raises(ValueError, match="radii"):
        SphereObstacles(sp, [obs_on], [np.pi * sp.radius])  # covers the whole sphere
    with pytest.raises(ValueError, match="goal"):
        SphereAttractor(sp, off, 1.0)
    with pytest.raises(ValueError, match="cent"):
        SphereObstacles(sp, [obs_on, off], [0.05, 0.05])
    with pytest.raises(ValueError, match="points"):
        GeodesicDistances(sp, [off])


def test_domain_mismatch_is_rejected(paper_sphere):
    sp = paper_sphere
    tree = PbdsTree(Euclidean(7), "Q")
    with pytest.raises(ValueError, match="domain"):
        tree.add_node("S", "Q", SphereRetraction(sp))  # R^3 -> S^2 under R^7
    tree.add_node("X", "Q", FunctionMap(Euclidean(7), Euclidean(3), lambda s: None))
    tree.add_node("S", "X", SphereRetraction(sp))
    other = Sphere(sp.center, 2 * sp.radius)
    with pytest.raises(ValueError, match="domain"):
        tree.add_node("G", "S", GeodesicDistances(other, [other.center + [0, 0, other.radius]]))
    with pytest.raises(ValueError, match="domain"):
        tree.add_task("S", SphereDamping(other, 1.0))
    with pytest.raises(ValueError, match="domain"):
        tree.add_task("X", SpringDamper(Identity(Euclidean(7)), 1.0, 1.0))
    with pytest.raises(ValueError, match="chart"):
        tree.add_node("Y", "Q", FunctionMap(Euclidean(7), Euclidean(2), lambda s: None),
                      chart=NORTH)
    assert set(tree.nodes) == {"Q", "X", "S"}


def test_goal_given_through_parameters_equals_a_fresh_attractor(paper_sphere):
    """A goal given through the parameters (task.resolve, tree.resolve) gives
    exactly the DS of an attractor built at that goal; the task itself keeps
    its default goal, and a goal off the sphere is rejected."""
    sphere = paper_sphere
    c, r = sphere.center, sphere.radius
    old_goal = c + r * unit([-1, -1, 1])
    new_goal = c + r * unit([-1, 0.3, 0.2])
    moved = SphereAttractor(sphere, old_goal, stiffness=10.0)
    fresh = SphereAttractor(sphere, new_goal, stiffness=10.0)
    params = moved.resolve({"goal": new_goal})
    assert np.allclose(params.goal, new_goal)
    assert np.allclose(moved.goal, old_goal)  # the task is not mutated
    st = sphere.state(np.array([0.3, -0.2]), np.array([0.1, 0.4]), NORTH)
    for a, b in zip(moved.terms(st, params), fresh.terms(st)):
        assert np.array_equal(a, b)
    assert moved.energy(st, params) == fresh.energy(st)
    # the same through a tree: R^3 root -> S^2 node with attractor and damping
    trees = {}
    for which, att in (("moved", moved), ("fresh", fresh)):
        tree = PbdsTree(Euclidean(3), "R3")
        tree.add_task("R3", SpringDamper(SphereSurfaceDistance(sphere), 50.0, 10.0))
        tree.add_node("S", "R3", SphereRetraction(sphere))
        tree.add_task("S", att)
        tree.add_task("S", SphereDamping(sphere, 5.0))
        trees[which] = tree
    tp = trees["moved"].resolve({"attractor": {"goal": new_goal}})
    p = c + 1.1 * r * unit([-1, 1, 0.5])
    pd = np.array([0.2, -0.1, 0.3])
    a = trees["moved"].evaluate(p, pd, track=("S",), parameters=tp)
    b = trees["fresh"].evaluate(p, pd, track=("S",))
    assert np.array_equal(a.qdd, b.qdd)
    assert np.array_equal(a.nodes["S"].xdd, b.nodes["S"].xdd)
    assert not np.allclose(a.qdd, trees["moved"].evaluate(p, pd).qdd)  # the goal did move
    x, xd = st.x, st.xd
    assert np.array_equal(trees["moved"].node_acceleration("S", x, xd, NORTH, parameters=tp)[0],
                          trees["fresh"].node_acceleration("S", x, xd, NORTH)[0])
    assert (trees["moved"].energy("S", x, xd, NORTH, parameters=tp)
            == trees["fresh"].energy("S", x, xd, NORTH))
    off = c + 2 * r * unit([1, 0, 0])
    with pytest.raises(ValueError, match="goal"):
        moved.resolve({"goal": off})
    with pytest.raises(ValueError, match="goal"):
        trees["moved"].resolve({"attractor": {"goal": off}})
    assert np.allclose(moved.goal, old_goal)


def test_geodesic_circle_lies_at_its_radius(paper_sphere):
    sphere = paper_sphere
    d = np.array([-1.0, 0.3, 0.9])
    pts = sphere.geodesic_circle(d, 0.05, np.linspace(0, 2 * np.pi, 17))
    centre = sphere.center + sphere.radius * d / np.linalg.norm(d)
    assert np.allclose(np.linalg.norm(pts - sphere.center, axis=1), sphere.radius)
    assert np.allclose([sphere.geodesic_distance(p, centre) for p in pts], 0.05)
    assert np.ptp(pts, axis=0).max() > 0.05  # a circle, not one point repeated


def test_solve_psd_is_the_minimum_norm_least_squares_solution():
    """Full rank: A^-1 B; rank deficient or numerically so (cond > 1e10):
    the pseudo-inverse solution, by eigenvalues, for any symmetric PSD A."""
    rng = np.random.default_rng(3)
    for n in (2, 3, 7):
        B = rng.normal(size=n)
        X = rng.normal(size=(n, n))
        A = X @ X.T + 0.1 * np.eye(n)
        assert np.allclose(solve_psd(A, B), np.linalg.solve(A, B), rtol=1e-10, atol=0)
        for rank in range(n):
            Y = rng.normal(size=(n, rank))
            A = Y @ Y.T
            x = solve_psd(A, B)
            assert np.allclose(x, np.linalg.pinv(A, rcond=1e-10, hermitian=True) @ B,
                               rtol=1e-8, atol=1e-12), (n, rank)
        # one eigenvalue 1e-14 of the others: dropped, as in an exact rank n - 1
        V, _ = np.linalg.qr(rng.normal(size=(n, n)))
        w = np.ones(n)
        w[0] = 1e-14
        x = solve_psd((V * w) @ V.T, B)
        assert abs(V[:, 0] @ x) < 1e-8
        assert np.allclose(V[:, 1:].T @ x, V[:, 1:].T @ B, rtol=1e-8)


def test_scalar_maps_are_their_plain_formulas(rng, paper_sphere):
    """The scalar code kept for speed (chart_coordinates,
    SphereSurfaceDistance, HalfSquaredGeodesicDistance.at) against the
    formulas of their docstrings in plain numpy, on random inputs."""
    sp = paper_sphere
    surface = SphereSurfaceDistance(sp)
    for _ in range(30):
        u = unit(rng.normal(size=3))
        ud, udd = rng.normal(size=3), rng.normal(size=3)
        for chart in (None, NORTH, SOUTH):
            x, Jc, xdd, c = chart_coordinates(u, ud, udd, ANY_CHART if chart is None else chart)
            assert c == (Sphere.choose_chart(u) if chart is None else chart)
            s = 1.0 if c == NORTH else -1.0
            a, ad, add = 1.0 - s * u[2], -s * ud[2], -s * udd[2]
            assert rel_err(x, u[:2] / a) < 1e-14
            assert rel_err(Jc, np.hstack([np.eye(2) / a, s * u[:2, None] / a**2])) < 1e-14
            assert rel_err(xdd, udd[:2] / a - 2.0 * ud[:2] * ad / a**2
                           + u[:2] * (2.0 * ad**2 / a**3 - add / a**2)) < 1e-13

        p, pd = sp.center + rng.normal(0.0, 0.5, 3), rng.normal(size=3)
        y, J, jdv, _ = surface.evaluate(Euclidean(3).state(p, pd))
        w = p - sp.center
        n = np.linalg.norm(w)
        P = np.eye(3) - np.outer(w, w) / n**2
        assert rel_err(y, [n - sp.radius]) < 1e-14 and rel_err(J, [w / n]) < 1e-14
        assert rel_err(jdv, [(P @ pd) @ (P @ pd) / n]) < 1e-13

        st = sp.state(rng.uniform(-1.0, 1.0, 2), rng.normal(size=2), int(rng.integers(2)))
        g = unit(rng.normal(size=3))
        y, J, jdv, _ = HalfSquaredGeodesicDistance(sp, sp.center + sp.radius * g).at(st, g)
        theta = angle_between(st.u, g)
        ratio, r2 = theta / np.sin(theta), sp.radius**2
        kappa = (1.0 - theta / np.tan(theta)) / np.sin(theta) ** 2
        assert rel_err(y, [r2 * theta**2 / 2]) < 1e-14
        assert rel_err(J, [-r2 * ratio * (g @ st.E)]) < 1e-13
        assert rel_err(jdv, [r2 * (-ratio * (g @ st.udd0) + kappa * (g @ st.ud) ** 2)]) < 1e-12
