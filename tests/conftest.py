"""Fixtures of the tests of the geometric core (tests/core/test_geometry.py)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from drake_pbds.core import Sphere
from drake_pbds.core import SphereObstacles, SphereAttractor, SphereDamping
from drake_pbds.core import PbdsTree


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


@pytest.fixture
def rng() -> np.random.Generator:
    """A fixed-seed generator, fresh for every test (order independent)."""
    return np.random.default_rng(20240611)


@pytest.fixture(scope="session")
def paper_sphere() -> Sphere:
    """The paper's sphere: centre (0.7, 0, 0.5) m, radius 0.3 m."""
    return Sphere([0.7, 0.0, 0.5], 0.3)


@pytest.fixture(scope="session")
def unit_sphere() -> Sphere:
    return Sphere(np.zeros(3), 1.0)


@pytest.fixture(scope="session")
def s2_scenario(unit_sphere):
    """The paper's S^2 scenario scaled to the unit sphere, and a tree factory.

    ``make_tree(obstacles=True)`` gives a tree whose root ``"S"`` is the
    sphere with the attractor, the damping and (optionally) the obstacle.
    """
    sc = SimpleNamespace(
        sphere=unit_sphere,
        start=_unit([-1.0, 1.0, 1.0]),
        goal=_unit([-1.0, -1.0, 1.0]),
        obstacle=_unit([-1.0, 0.0, 1.1]),
        obstacle_radius=0.05 / 0.3,  # the paper's 0.05 m on its 0.3 m sphere
        a=1.0,
        b=3.0,
        damping=5.0,
        stiffness=10.0,
        # Damping 5 stops a unit-speed start within ~0.2 rad: no fanned
        # trajectory reaches the other hemisphere below a speed of ~4.
        fan_speed=5.0,
        fan_size=50,
        dt=0.01,
        duration=6.0,
    )

    def make_tree(obstacles: bool = True) -> PbdsTree:
        tree = PbdsTree(sc.sphere, "S")
        tree.add_task("S", SphereAttractor(sc.sphere, sc.goal, sc.stiffness))
        tree.add_task("S", SphereDamping(sc.sphere, sc.damping))
        if obstacles:
            tree.add_task("S", SphereObstacles(sc.sphere, [sc.obstacle], [sc.obstacle_radius],
                                                 a=sc.a, b=sc.b))
        return tree

    def fan_velocity(j: int) -> np.ndarray:
        """Tangent velocity number j of the fan at the start (2 pi j / size)."""
        e1 = _unit(np.cross(sc.start, [0.0, 0.0, 1.0]))
        e2 = np.cross(sc.start, e1)
        ang = 2.0 * np.pi * j / sc.fan_size
        return sc.fan_speed * (np.cos(ang) * e1 + np.sin(ang) * e2)

    sc.make_tree = make_tree
    sc.fan_velocity = fan_velocity
    return sc


@pytest.fixture(scope="session")
def s2_fan(s2_scenario):
    """The fan of trajectories of the S^2 DS with the obstacle, chart switching
    at every step (computed once: it is the slowest part of the tests)."""
    from drake_pbds.analysis.ds_rollout import rollout_sphere_ds

    sc = s2_scenario
    tree = sc.make_tree(obstacles=True)
    return [
        (sc.fan_velocity(j),
         rollout_sphere_ds(tree, "S", sc.start, sc.fan_velocity(j), sc.dt, sc.duration))
        for j in range(sc.fan_size)
    ]


def _random_certified(rng, n=2, k=3, contraction=1.0):
    """A random LPV-DS with A_k = P^-1 (-Q_k + S_k) (Q_k > 0, S_k skew), so
    that A_k^T P + P A_k = -2 Q_k <= -2 contraction I."""
    Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    P = Q @ np.diag(rng.uniform(1.0, 2.0, n)) @ Q.T  # condition number <= 2
    A = []
    for _ in range(k):
        R = rng.normal(size=(n, n))
        S = rng.normal(size=(n, n))
        A.append(np.linalg.solve(P, -(R @ R.T + contraction * np.eye(n)) + (S - S.T)))
    covs = []
    for _ in range(k):
        L = 0.3 * rng.normal(size=(n, n))
        covs.append(L @ L.T + 0.05 * np.eye(n))
    from drake_pbds.core import LpvDs

    return LpvDs(rng.uniform(0.5, 1.0, k), rng.uniform(-1, 1, (k, n)), covs, A, P)


@pytest.fixture(scope="session")
def random_certified():
    """``f(rng, n=2, k=3, contraction=1.0)``: a random certified LpvDs
    (tests/core/test_learned_ds.py, tests/learning)."""
    return _random_certified
