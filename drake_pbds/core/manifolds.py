"""Task manifolds in local coordinates: Euclidean R^n here, the sphere S^2
in :mod:`drake_pbds.core.sphere`.

A manifold turns coordinates ``x`` (in a chart) and their velocity ``xd``
into a *state* object that the task maps leaving the node read. The paper's
DS (Eq. 1-2) needs the metric G and the Christoffel term Gamma(x)(xd, xd)
of the manifold; on R^n they are I and 0.
"""

from __future__ import annotations

import numpy as np

from drake_pbds.core.linalg import cross


def angle_between(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two 3-vectors, accurate near 0 and pi (unlike arccos)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.arctan2(np.linalg.norm(cross(a, b)), a @ b))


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
