"""The sphere S^2 as a task manifold: its two stereographic charts, the
embedding of a chart point into R^3 with its derivatives (the state every
map and task on a sphere node reads), and its round metric (paper Eq. 1-2
need G and Gamma).

Each formula is one kernel (:mod:`~drake_pbds.core.compiled`): the chart
with its derivatives (:func:`chart_coordinates`), the embedding
(:func:`sphere_embedding`), the conformal factor (:func:`metric_scale`) and
the Christoffel term (:func:`christoffel`); :class:`Sphere` and the maps
and tasks of :mod:`~drake_pbds.core.sphere_maps` and
:mod:`~drake_pbds.core.sphere_tasks` call them.
"""

from __future__ import annotations

import numpy as np

from drake_pbds.core.compiled import compiled, kernel
from drake_pbds.core.linalg import tangent_basis
from drake_pbds.core.manifolds import angle_between

NORTH = 0
"""Stereographic chart projecting from the north pole (singular there)."""
SOUTH = 1
"""Stereographic chart projecting from the south pole (singular there)."""
CHART_NAMES = {NORTH: "north", SOUTH: "south"}
ANY_CHART = -1  # a kernel's ``chart`` argument for "the one valid at the value"
ON_SPHERE = 1e-6
"""Relative distance from the surface within which a point is on the sphere."""


@kernel
def chart_sign(chart):
    """+1 for the north chart, -1 for the south one."""
    return 1.0 if chart == NORTH else -1.0


@kernel
def chart_coordinates(u, ud, udd, chart):
    """``(x, Jc, xdd, chart)``: chart coordinates of a moving unit vector u
    on S^2 (unit sphere), given u, its rate ud and its second derivative
    udd (3-vectors). ``chart``: NORTH, SOUTH or :data:`ANY_CHART` (the
    chart whose pole is in the other hemisphere, :meth:`Sphere.choose_chart`).
    In the chart with sign s (north +1, south -1), with a = 1 - s u3:
    x = (u1, u2) / a, Jc = dx/du = [I/a | s u12 / a^2] and
    xdd = udd12 / a - 2 ud12 adot / a^2 + u12 (2 adot^2 / a^3 - addot / a^2).
    A map whose u depends on its input through du/dz has J = Jc du/dz and
    Jdot*v = xdd (with udd at zdd = 0)."""
    if chart < 0:
        chart = NORTH if u[2] <= 0.0 else SOUTH
    s = chart_sign(chart)
    ia = 1.0 / (1.0 - s * u[2])
    ad, add = -s * ud[2], -s * udd[2]
    k1 = -2.0 * ad * ia * ia
    k2 = -add * ia * ia + 2.0 * ad * ad * ia * ia * ia
    Jc = np.array([[ia, 0.0, s * u[0] * ia * ia], [0.0, ia, s * u[1] * ia * ia]])
    x = np.empty(2)
    xdd = np.empty(2)
    for i in range(2):
        x[i] = u[i] * ia
        xdd[i] = udd[i] * ia + ud[i] * k1 + u[i] * k2
    return x, Jc, xdd, chart


@kernel
def sphere_embedding(x, xd, sign):
    """``(F, scale)`` of :meth:`Sphere.state` in the chart of sign s (north
    +1, south -1), with q = 1 / (1 + |x|^2): u = [2 q x, s (1 - 2 q)],
    E = du/dx = [2 q I - 4 q^2 x x^T; 4 s q^2 x^T], ud = E xd and
    udd0 = Edot xd = [4 qd xd + 2 qdd x, -2 s qdd] (qd, qdd the derivatives
    of q at xdd = 0); F = rows [u, ud, udd0, E^T], scale = 2 q."""
    x0, x1, v0, v1 = x[0], x[1], xd[0], xd[1]
    q = 1.0 / (1.0 + x0 * x0 + x1 * x1)
    sd = 2.0 * (x0 * v0 + x1 * v1)
    qq = q * q
    qd = -sd * qq
    qdd = -2.0 * (v0 * v0 + v1 * v1) * qq + 2.0 * sd * sd * qq * q
    f = 4.0 * qq
    F = np.empty((5, 3))
    F[0, 0], F[0, 1], F[0, 2] = 2.0 * x0 * q, 2.0 * x1 * q, sign * (1.0 - 2.0 * q)
    F[3, 0], F[3, 1], F[3, 2] = 2.0 * q - f * x0 * x0, -f * x0 * x1, sign * f * x0  # E^T
    F[4, 0], F[4, 1], F[4, 2] = -f * x0 * x1, 2.0 * q - f * x1 * x1, sign * f * x1
    for j in range(3):
        F[1, j] = F[3, j] * v0 + F[4, j] * v1
    F[2, 0], F[2, 1], F[2, 2] = 4.0 * v0 * qd + 2.0 * x0 * qdd, 4.0 * v1 * qd + 2.0 * x1 * qdd, \
        -2.0 * sign * qdd
    return F, 2.0 * q


@kernel
def metric_scale(x, radius):
    """lambda^2, the conformal factor of the round metric G = lambda^2 I,
    lambda = 2 r / (1 + |x|^2) (the same in both charts)."""
    lam = 2.0 * radius / (1.0 + x[0] * x[0] + x[1] * x[1])
    return lam * lam


@kernel
def christoffel(x, xd):
    """Gamma(x)(xd, xd) of the round metric (independent of the radius):
    2 xd (xd . k x) - |xd|^2 k x with k x = grad sigma = -2 x / (1 + |x|^2),
    sigma = log(lambda)."""
    k = -2.0 / (1.0 + x[0] * x[0] + x[1] * x[1])
    vs = k * (xd[0] * x[0] + xd[1] * x[1])
    vv = k * (xd[0] * xd[0] + xd[1] * xd[1])
    return np.array([2.0 * xd[0] * vs - vv * x[0], 2.0 * xd[1] * vs - vv * x[1]])


class SphereState:
    """Point on S^2 in one stereographic chart, with its embedding.

    Attributes: ``x``, ``xd`` chart coordinates and velocity; ``chart``;
    ``u`` unit vector from the centre (p = c + r u); ``E`` = du/dx (3x2);
    ``ud`` = E xd; ``udd0`` = Edot xd (the second derivative of u when
    xdd = 0); ``p`` the embedded point. ``vectors`` (5x3) holds the rows
    u, ud, udd0, E[:, 0], E[:, 1] (the others are views of it), so that a
    map takes all its dot products with a direction g in one product.
    ``scale`` = 2 / (1 + |x|^2): the charts are conformal, E^T E = scale^2 I.
    """

    __slots__ = ("x", "xd", "chart", "vectors", "scale", "_sphere")

    def __init__(self, x, xd, chart, vectors, scale, sphere):
        self.x, self.xd, self.chart, self._sphere = x, xd, chart, sphere
        self.vectors, self.scale = vectors, scale

    # views of ``vectors``, made when read (the compiled tasks read only it)
    u = property(lambda self: self.vectors[0])
    ud = property(lambda self: self.vectors[1])
    udd0 = property(lambda self: self.vectors[2])
    E = property(lambda self: self.vectors[3:].T)

    @property
    def p(self) -> np.ndarray:
        return self._sphere.center + self._sphere.radius * self.u


class Sphere:
    """The sphere S^2 of centre ``center`` and radius ``radius`` in R^3.

    Two stereographic charts of the unit direction u = (p - c) / r:
    north ``x = (u1, u2) / (1 - u3)`` and south ``x = (u1, u2) / (1 + u3)``.
    Their transition is the inversion ``x' = x / |x|^2`` (both ways).
    ``choose_chart`` picks the chart whose singular pole is in the other
    hemisphere, so the coordinates of the chosen chart satisfy |x| <= 1.

    The round metric is conformal in both charts,
    ``G = lambda^2 I`` with ``lambda = 2 r / (1 + |x|^2)``; with
    ``sigma = log(lambda)`` the Christoffel term is
    ``Gamma(v, v)^k = 2 v_k (v . grad sigma) - |v|^2 d_k sigma``.
    """

    dim = 2
    is_euclidean = False
    has_charts = True  # states need a chart index (NORTH or SOUTH)

    def __init__(self, center, radius: float, name: str = "S^2"):
        center = np.asarray(center, dtype=float)
        if center.shape != (3,) or not np.all(np.isfinite(center)):
            raise ValueError(f"Sphere: center must be 3 finite numbers, got {center!r}")
        if not np.isfinite(radius) or radius <= 0:
            raise ValueError(f"Sphere: radius must be positive, got {radius!r}")
        self.center = center
        self.radius = float(radius)
        self.name = name
        self._embedding = compiled(sphere_embedding)

    # -- charts ------------------------------------------------------------
    @staticmethod
    def choose_chart(u: np.ndarray) -> int:
        """Chart valid at unit direction ``u``: away from its singular pole."""
        return NORTH if u[2] <= 0.0 else SOUTH

    @staticmethod
    def coordinates(u: np.ndarray, chart: int) -> np.ndarray:
        """Chart coordinates of the unit direction ``u``: x = u12 / a,
        a = 1 - s u3, divided (the reference DS rollouts start from it;
        :func:`chart_coordinates`, which maps moving vectors, multiplies
        by 1 / a and may differ from it in the last bit)."""
        return u[:2] / (1.0 - chart_sign(chart) * u[2])

    @staticmethod
    def direction(x: np.ndarray, chart: int) -> np.ndarray:
        """Unit direction u of chart coordinates ``x`` (inverse projection,
        the u of :func:`sphere_embedding`)."""
        x = np.asarray(x, float)
        return sphere_embedding(x, np.zeros(2), chart_sign(chart))[0][0].copy()

    @staticmethod
    def transition(x: np.ndarray, xd: np.ndarray | None = None):
        """Coordinates (and velocity) in the other chart: x' = x / |x|^2.

        Returns ``(x', T)`` with ``T = dx'/dx``, or ``(x', xd')`` when a
        velocity is given.
        """
        s = x @ x
        xn = x / s
        T = np.eye(2) / s - 2.0 * np.outer(x, x) / (s * s)
        if xd is None:
            return xn, T
        return xn, T @ xd

    def point(self, x: np.ndarray, chart: int) -> np.ndarray:
        """Embedded point p = c + r u(x) in R^3."""
        return self.center + self.radius * self.direction(x, chart)

    def chart_point(self, p: np.ndarray, chart: int | None = None):
        """Chart and coordinates of an embedded point (radially projected)."""
        w = np.asarray(p, dtype=float) - self.center
        u = w / np.linalg.norm(w)
        chart = self.choose_chart(u) if chart is None else chart
        return self.coordinates(u, chart), chart

    # -- state with embedding derivatives -----------------------------------
    def state(self, x: np.ndarray, xd: np.ndarray, chart: int) -> SphereState:
        """The state at chart coordinates ``x`` and velocity ``xd``
        (:func:`sphere_embedding`)."""
        F, scale = self._embedding(x, xd, chart_sign(chart))
        return SphereState(x, xd, chart, F, scale, self)

    # -- Riemannian structure -----------------------------------------------
    def metric(self, x: np.ndarray) -> np.ndarray:
        return self.metric_scale(x) * np.eye(2)

    def metric_scale(self, x: np.ndarray) -> float:
        """lambda^2, the conformal factor of G = lambda^2 I (:func:`metric_scale`)."""
        return metric_scale(x, self.radius)

    christoffel = staticmethod(christoffel)

    def same_as(self, other) -> bool:
        return (
            isinstance(other, Sphere)
            and np.allclose(other.center, self.center, rtol=0, atol=1e-12)
            and abs(other.radius - self.radius) <= 1e-12
        )

    def on_sphere(self, p, tol: float = ON_SPHERE) -> bool:
        return abs(np.linalg.norm(np.asarray(p, float) - self.center) - self.radius) <= tol * max(
            1.0, self.radius
        )

    def geodesic_distance(self, p1, p2) -> float:
        """Great-circle distance between two points (radially projected)."""
        a = np.asarray(p1, float) - self.center
        b = np.asarray(p2, float) - self.center
        return self.radius * angle_between(a, b)

    def geodesic_circle(self, direction, rho: float, angles, lift: float = 1.0) -> np.ndarray:
        """Points (k, 3) at geodesic distance ``rho`` (m) from the point in
        ``direction``, at the given angles around it, drawn at ``lift * r``."""
        d = np.asarray(direction, float)
        d = d / np.linalg.norm(d)
        e1, e2 = tangent_basis(d)
        a = rho / self.radius
        phi = np.asarray(angles, float)
        ring = np.cos(a) * d + np.sin(a) * (np.outer(np.cos(phi), e1) + np.outer(np.sin(phi), e2))
        return self.center + lift * self.radius * ring

    def __repr__(self) -> str:
        c = ", ".join(f"{v:g}" for v in self.center)
        return f"{self.name}(c=({c}), r={self.radius:g})"


def unit_directions(sphere: Sphere, points, who: str, what: str = "points") -> np.ndarray:
    """Unit directions from the centre of points that must lie on the sphere.

    ``what`` names the caller's parameter in the error messages.
    """
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    if pts.ndim != 2 or pts.shape[1] != 3 or not np.all(np.isfinite(pts)):
        raise ValueError(f"{who}: {what} must be finite 3-vectors, got {points!r}")
    w = pts - sphere.center
    n = np.linalg.norm(w, axis=1)
    bad = np.abs(n - sphere.radius) > ON_SPHERE * max(1.0, sphere.radius)
    if np.any(bad):
        raise ValueError(
            f"{who}: {what} {pts[np.argmax(bad)].tolist()} is not on {sphere} "
            f"(distance to centre {n[np.argmax(bad)]:.6g})"
        )
    return w / n[:, None]
