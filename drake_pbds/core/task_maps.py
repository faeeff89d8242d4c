"""Task maps: the edges of the PBDS tree, and the maps between Euclidean
spaces.

A task map f: M -> N is any object with ``domain`` and ``codomain``
manifolds and ``evaluate(state, chart=None)`` returning
``(y, J, Jdot_v, chart)``: the value in local coordinates of N, the Jacobian
J = dy/dx (dim N x dim M), the velocity product Jdot * xd and the chart of N
the value is expressed in (``None`` for Euclidean codomains). ``chart``
requests a chart of N; ``None`` lets the map pick one valid at the value.
A map may also offer ``evaluate_state(state, chart=None)`` returning
``(state of N at the value, J, Jdot_v)``, which the tree then calls instead
(:class:`~drake_pbds.core.sphere_maps.SphereRetraction`: the map and the
sphere's state in one call).

Here: :class:`Identity`, :class:`FunctionMap` (any callable that returns
``(y, J, Jdot_v)``) and the distances in R^3 (:class:`PlaneDistance`,
:class:`BallDistances`, :class:`SphereSurfaceDistance`). The maps onto and
on the sphere are in :mod:`drake_pbds.core.sphere_maps`, the joint limits'
in :mod:`drake_pbds.core.joint_limits`, the robot's forward kinematics
(computed by Drake) in :mod:`drake_pbds.core.robot`.
"""

from __future__ import annotations

from typing import Callable, Protocol

import numpy as np

from drake_pbds.core.compiled import compiled, kernel
from drake_pbds.core.linalg import TINY, dot3, norm3
from drake_pbds.core.manifolds import Euclidean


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


@kernel
def ball_distances(p, pd, centers, radii, velocities, moving):
    """``(y, J, Jdot_v, drift)`` of :class:`BallDistances`: per ball i,
    w = p - c_i, n = |w|, y_i = n - r_i, J_i = u^T (u = w / n), with the
    velocity relative to the centre e = pd - v_i (e = pd when not
    ``moving``): Jdot*v_i = (|e|^2 - (u.e)^2) / n and drift_i = -u.v_i.
    Where n < TINY (at a centre) J_i, Jdot*v_i and drift_i are 0."""
    k = radii.shape[0]
    y, jdv, drift = np.empty(k), np.zeros(k), np.zeros(k)
    J = np.zeros((k, 3))
    w, e = np.empty(3), np.empty(3)
    for i in range(k):
        for j in range(3):
            w[j] = p[j] - centers[i, j]
            e[j] = pd[j] - velocities[i, j] if moving else pd[j]
        n = norm3(w)
        y[i] = n - radii[i]
        if n >= TINY:
            u = w / n
            J[i] = u
            ue = dot3(u, e)
            jdv[i] = (dot3(e, e) - ue * ue) / n
            if moving:
                drift[i] = -dot3(u, velocities[i])
    return y, J, jdv, drift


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
    One compiled call (:func:`ball_distances`).
    """

    def __init__(self, centers, radii):
        self.centers, self.radii = balls(centers, radii, "BallDistances")
        if np.any(self.radii < 0.0):
            raise ValueError(f"BallDistances: radii must be non-negative, got "
                             f"{self.radii.tolist()}")
        self.domain = Euclidean(3)
        self.codomain = Euclidean(len(self.radii))
        self._rest = np.zeros((len(self.radii), 3))
        self._kernel = compiled(ball_distances)

    def evaluate(self, state, chart=None):
        y, J, jdv, _ = self._kernel(state.x, state.xd, self.centers, self.radii, self._rest,
                                    False)
        return y, J, jdv, None

    def at(self, state, centers: np.ndarray, radii: np.ndarray, velocities=None):
        """(y, J, Jdot_v, drift) for balls ``centers`` (k, 3), ``radii`` (k,)
        whose centres move at ``velocities`` (k, 3; None: at rest, and
        ``drift`` is None), all k in one pass."""
        moving = velocities is not None
        y, J, jdv, drift = self._kernel(state.x, state.xd, centers, radii,
                                        velocities if moving else np.zeros((len(radii), 3)),
                                        moving)
        return y, J, jdv, drift if moving else None


class SphereSurfaceDistance(BallDistances):
    """R^3 -> R: signed distance y = |p - c| - r to the sphere's surface,
    the :class:`BallDistances` of one ball (J = u^T,
    Jdot*v = |(I - u u^T) pd|^2 / |p - c|)."""

    def __init__(self, sphere):
        super().__init__(sphere.center[None, :], [sphere.radius])
        self.sphere = sphere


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
