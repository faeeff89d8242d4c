"""Task manifolds in local coordinates: Euclidean R^n and the sphere S^2.

A manifold turns coordinates ``x`` (in a chart) and their velocity ``xd``
into a *state* object that the task maps leaving the node read. The sphere's
state also carries the embedding into R^3 and its derivatives, computed once
per evaluation and shared by every map and task on that node.

The paper's DS (Eq. 1-2) needs the metric G and the Christoffel term
Gamma(x)(xd, xd) of the manifold; both are here in closed form.
"""

from __future__ import annotations

import numpy as np

from drake_pbds.core.kernels import compiled
from drake_pbds.core.linalg import tangent_basis

NORTH = 0
"""Stereographic chart projecting from the north pole (singular there)."""
SOUTH = 1
"""Stereographic chart projecting from the south pole (singular there)."""
CHART_NAMES = {NORTH: "north", SOUTH: "south"}


def angle_between(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two 3-vectors, accurate near 0 and pi (unlike arccos)."""
    return float(np.arctan2(np.linalg.norm(np.cross(a, b)), a @ b))


class EuclideanState:
    """Point and velocity on R^n (no chart).

    ``robot`` is set on the root's state only: the
    :class:`~drake_pbds.core.robot.ModelWorkspace` of the system evaluating
    the tree, which the maps out of the configuration space query.
    """

    __slots__ = ("x", "xd", "chart", "robot")

    def __init__(self, x: np.ndarray, xd: np.ndarray):
        self.x = x
        self.xd = xd
        self.chart = None
        self.robot = None


class Euclidean:
    """R^n with the identity metric (Christoffel symbols vanish)."""

    is_euclidean = True  # its coordinates are a vector space (a QP task space)
    has_charts = False   # one global chart: states need no chart index

    def __init__(self, dim: int, name: str | None = None):
        if int(dim) != dim or dim < 1:
            raise ValueError(f"Euclidean: dim must be a positive integer, got {dim!r}")
        self.dim = int(dim)
        self.name = name or f"R^{self.dim}"

    def state(self, x: np.ndarray, xd: np.ndarray, chart=None) -> EuclideanState:
        return EuclideanState(x, xd)

    def metric(self, x: np.ndarray) -> np.ndarray:
        return np.eye(self.dim)

    def christoffel(self, x: np.ndarray, xd: np.ndarray) -> np.ndarray:
        return np.zeros(self.dim)

    def same_as(self, other) -> bool:
        return isinstance(other, Euclidean) and other.dim == self.dim

    def __repr__(self) -> str:
        return self.name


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
        self._kernel = compiled("sphere_embedding")

    # -- charts ------------------------------------------------------------
    @staticmethod
    def choose_chart(u: np.ndarray) -> int:
        """Chart valid at unit direction ``u``: away from its singular pole."""
        return NORTH if u[2] <= 0.0 else SOUTH

    @staticmethod
    def coordinates(u: np.ndarray, chart: int) -> np.ndarray:
        """Chart coordinates of the unit direction ``u``."""
        sign = 1.0 if chart == NORTH else -1.0
        return u[:2] / (1.0 - sign * u[2])

    @staticmethod
    def direction(x: np.ndarray, chart: int) -> np.ndarray:
        """Unit direction u of chart coordinates ``x`` (inverse projection)."""
        sign = 1.0 if chart == NORTH else -1.0
        s = x @ x
        q = 1.0 / (1.0 + s)
        return np.array([2.0 * x[0] * q, 2.0 * x[1] * q, sign * (1.0 - 2.0 * q)])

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
        """The state at chart coordinates ``x`` and velocity ``xd``. With
        q = 1 / (1 + |x|^2) and the chart's sign s (north +1, south -1):
        u = [2 q x, s (1 - 2 q)], E = du/dx = [2 q I - 4 q^2 x x^T; 4 s q^2 x^T],
        ud = E xd, udd0 = Edot xd = [4 qd xd + 2 qdd x, -2 s qdd] (qd, qdd
        the derivatives of q at xdd = 0), scale = 2 q. Compiled
        (core/kernels.py ``sphere_embedding``) when numba is there."""
        sign = 1.0 if chart == NORTH else -1.0
        if self._kernel is not None:
            F, scale = self._kernel(x, xd, sign)
            return SphereState(x, xd, chart, F, scale, self)
        q = 1.0 / (1.0 + x @ x)
        sd = 2.0 * (x @ xd)
        qd = -sd * q * q
        qdd = -2.0 * (xd @ xd) * q * q + 2.0 * sd * sd * q * q * q
        E = np.vstack([2.0 * q * np.eye(2) - 4.0 * q * q * np.outer(x, x), 4.0 * sign * q * q * x])
        u = np.append(2.0 * q * x, sign * (1.0 - 2.0 * q))
        udd0 = np.append(4.0 * qd * xd + 2.0 * qdd * x, -2.0 * sign * qdd)
        return SphereState(x, xd, chart, np.vstack([u, E @ xd, udd0, E.T]), 2.0 * q, self)

    # -- Riemannian structure -----------------------------------------------
    def metric(self, x: np.ndarray) -> np.ndarray:
        return self.metric_scale(x) * np.eye(2)

    def metric_scale(self, x: np.ndarray) -> float:
        """lambda^2, the conformal factor of G = lambda^2 I."""
        lam = 2.0 * self.radius / (1.0 + x @ x)
        return lam * lam

    @staticmethod
    def christoffel(x: np.ndarray, xd: np.ndarray) -> np.ndarray:
        """Gamma(x)(xd, xd) of the round metric (independent of the radius):
        2 xd (xd . grad sigma) - |xd|^2 grad sigma, grad sigma = -2 x / (1 + |x|^2)."""
        grad = (-2.0 / (1.0 + x @ x)) * x
        return 2.0 * (xd @ grad) * xd - (xd @ xd) * grad

    def same_as(self, other) -> bool:
        return (
            isinstance(other, Sphere)
            and np.allclose(other.center, self.center, rtol=0, atol=1e-12)
            and abs(other.radius - self.radius) <= 1e-12
        )

    def on_sphere(self, p, tol: float = 1e-6) -> bool:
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
