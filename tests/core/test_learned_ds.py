"""The certified LPV-DS field and the LearnedDs leaf (drake_pbds.core.learned_ds):
the certificate refuses what is not stable, V decreases along every
certified field, the leaf's rollout in a tree obeys udd = -d (ud - f(u))
(finite differences), and the leaf composed with a plane and a ball in one
tree converges without touching the ball."""

import numpy as np
import pytest

from drake_pbds.core import (
    BallObstacles,
    Euclidean,
    FunctionMap,
    Identity,
    LearnedDs,
    LpvDs,
    PbdsTree,
    PlaneDistance,
    SpringDamper,
    certificate,
)
from drake_pbds.learning.evaluation import rollout  # RK4


def test_the_certificate_refuses_an_unstable_field():
    good = dict(priors=[1.0], means=[[0.0, 0.0]], covariances=[np.eye(2)], P=np.eye(2))
    LpvDs(A=[-np.eye(2)], **good)
    with pytest.raises(ValueError, match="not negative definite"):
        LpvDs(A=[np.diag([-1.0, 0.2])], **good)
    with pytest.raises(ValueError, match="not negative definite"):  # within the margin
        LpvDs(A=[np.diag([-1.0, -1e-5])], **good)
    with pytest.raises(ValueError, match="not positive definite"):
        LpvDs(priors=[1.0], means=[[0.0, 0.0]], covariances=[np.eye(2)], A=[-np.eye(2)],
              P=np.diag([1.0, -0.1]))
    with pytest.raises(ValueError, match="covariance"):
        LpvDs(priors=[1.0], means=[[0.0, 0.0]], covariances=[np.diag([1.0, -1.0])],
              A=[-np.eye(2)], P=np.eye(2))


@pytest.mark.parametrize("n", [2, 3])
def test_v_decreases_along_every_certified_field(n, random_certified):
    rng = np.random.default_rng(n)
    for _ in range(5):
        ds = random_certified(rng, n=n, k=4)
        assert max(certificate(ds.A, ds.P)["lyapunov_max_eigenvalues"]) < -ds.margin
        x = rng.normal(scale=3.0, size=(2000, n))
        vdot = 2.0 * np.einsum("ni,ij,nj->n", x, ds.P, ds.velocity(x))
        assert np.all(vdot <= -ds.margin * np.sum(x * x, axis=1) + 1e-12)
        g = ds.gammas(x)
        assert np.allclose(g.sum(axis=1), 1.0) and np.all(g >= 0)


def _warp(state):
    """R^2 -> R^2: y = (q0 + 0.3 sin q1, q1 + 0.2 q0^2), with J and Jdot qd."""
    q, qd = state.x, state.xd
    y = np.array([q[0] + 0.3 * np.sin(q[1]), q[1] + 0.2 * q[0] ** 2])
    J = np.array([[1.0, 0.3 * np.cos(q[1])], [0.4 * q[0], 1.0]])
    jdv = np.array([-0.3 * np.sin(q[1]) * qd[1] ** 2, 0.4 * qd[0] ** 2])
    return y, J, jdv


def test_the_leaf_in_a_tree_follows_its_ds_by_finite_differences(random_certified):
    """Root q in R^2, the leaf on a node reached by a nonlinear map: the
    rolled-out node path satisfies udd = -d (ud - s f(u / s)), its ud and
    udd by central differences of the path."""
    rng = np.random.default_rng(7)
    ds = random_certified(rng)
    tree = PbdsTree(Euclidean(2, "Q"))
    tree.add_node("y", "q", FunctionMap(Euclidean(2, "Q"), Euclidean(2), _warp))
    task = LearnedDs(Identity(Euclidean(2)), ds, origin=[0.1, -0.2], scale=0.5, damping=6.0,
                     speed=1.5)
    tree.add_task("y", task)
    dt = 2e-3
    path = rollout(lambda s: np.concatenate([s[2:], tree.evaluate(s[:2], s[2:]).qdd]),
                np.array([0.6, 0.4, 0.0, 0.0]), dt, 150)

    class S:  # the map's state argument
        def __init__(self, x):
            self.x, self.xd = x[:2], x[2:]

    y = np.array([_warp(S(s))[0] for s in path])
    u = task.leaf_point(y)
    ud = (u[2:] - u[:-2]) / (2 * dt)
    udd = (u[2:] - 2 * u[1:-1] + u[:-2]) / dt ** 2
    expected = -6.0 * (ud - task.field(u[1:-1]))
    assert np.max(np.abs(udd - expected)) < 1e-3 * max(1.0, np.max(np.abs(udd)))
    assert np.allclose(task.field(u[5]), 1.5 * 0.5 * ds.velocity(u[5] / 0.5))


@pytest.fixture(scope="module")
def page(random_certified):
    """A leaf drawn on the plane z = 0.3 (axes x, y), a ball on the page,
    the plane held by a spring-damper, in one tree on a point in R^3."""
    rng = np.random.default_rng(3)
    ds = random_certified(rng, contraction=2.0)
    point = Euclidean(3, "P")
    tree = PbdsTree(point, "p")
    origin = np.array([0.5, 0.0, 0.3])
    axes = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
    leaf = LearnedDs(Identity(point), ds, origin, axes, scale=0.15,
                     damping=8.0)
    tree.add_task("p", leaf)
    tree.add_task("p", SpringDamper(PlaneDistance([0, 0, 1], origin), 400.0, 40.0, 10.0,
                                    name="page"))
    ball = np.array([[0.5 + 0.06, 0.05, 0.3]])
    tree.add_task("p", BallObstacles(ball, [0.02], a=0.04, b=3.0, name="ball"))
    return tree, leaf, ball


def test_the_leaf_composed_with_a_plane_and_a_ball_converges(page):
    tree, leaf, ball = page
    rng = np.random.default_rng(0)
    for _ in range(2):
        start = np.concatenate([leaf.world_point(rng.uniform(-0.15, 0.15, 2)), [0, 0, 0]])
        start[2] += 0.01  # off the page
        if np.linalg.norm(start[:3] - ball[0]) < 0.04:
            continue
        path = rollout(lambda s: np.concatenate([s[3:], tree.evaluate(s[:3], s[3:]).qdd]),
                    start, 1e-2, 600)
        assert np.all(np.isfinite(path))
        clearance = np.linalg.norm(path[:, :3] - ball[0], axis=1) - 0.02
        assert clearance.min() > 0.0
        assert np.linalg.norm(path[-1, :3] - leaf.origin) < 2e-3
        assert np.linalg.norm(path[-1, 3:]) < 1e-2
        assert abs(path[-1, 2] - 0.3) < 1e-4


def test_the_sphere_log_chart_is_the_log_map_with_its_jacobians_by_finite_differences():
    """SphereLogChart: exp then log is the identity, |y| / r is the geodesic
    angle to the attractor, and J, Jdot*v match central differences, near
    the attractor (its series) and far from it, on and off the sphere."""
    from types import SimpleNamespace as State

    from drake_pbds.core import Sphere, SphereLogChart

    sphere = Sphere([0.7, 0.0, 0.5], 0.3)
    chart = SphereLogChart(sphere, [-1.0, 0.5, 2.0])
    rng = np.random.default_rng(5)
    h = 1e-6
    for theta in (1e-4, 0.01, 0.03, 0.6, 2.5):
        d = rng.normal(size=2)
        y0 = theta * sphere.radius * d / np.linalg.norm(d)
        p = chart.point(y0)
        assert np.allclose(chart.evaluate(State(x=p, xd=np.zeros(3)))[0], y0, atol=1e-12)
        u = (p - sphere.center) / sphere.radius
        assert np.isclose(np.arccos(np.clip(u @ chart.attractor, -1, 1)), theta, atol=1e-6)
        p = sphere.center + (p - sphere.center) * rng.uniform(0.8, 1.2)  # off the sphere
        v = rng.normal(size=3)
        y, J, jdv, _ = chart.evaluate(State(x=p, xd=v))
        at = lambda x: chart.evaluate(State(x=x, xd=v))  # noqa: E731
        J_fd = np.column_stack([(at(p + h * e)[0] - at(p - h * e)[0]) / (2 * h)
                                for e in np.eye(3)])
        jdv_fd = (at(p + h * v)[1] @ v - at(p - h * v)[1] @ v) / (2 * h)
        assert np.allclose(J, J_fd, atol=1e-6), theta
        assert np.allclose(jdv, jdv_fd, atol=1e-5 * (1 + np.abs(jdv).max())), theta
