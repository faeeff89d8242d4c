"""The compiled kernels (drake_pbds/core/kernels.py) against the numpy code
of the tasks they replace, on random inputs."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest

from drake_pbds.core import kernels
from drake_pbds.core.manifolds import Euclidean, Sphere
from drake_pbds.core.tasks import JointLimitBarrier, SphereObstacles

pytest.importorskip("numba", reason="the kernels need numba (the 'fast' extra)")
if os.environ.get("DRAKE_PBDS_KERNELS") == "numpy":
    pytest.skip("DRAKE_PBDS_KERNELS=numpy: the kernels are off", allow_module_level=True)


def _both(task, state, params=None):
    """The task's terms through its kernel and through its numpy code."""
    fast = task.terms(state, params)
    kernel, task._kernel = task._kernel, None
    try:
        slow = task.terms(state, params)
    finally:
        task._kernel = kernel
    assert kernel is not None
    return fast, slow


def _close(fast, slow):
    assert len(fast) == len(slow)
    for a, b in zip(fast, slow):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)


def _sphere_state(rng, sphere):
    chart = int(rng.integers(2))
    x = rng.uniform(-1.0, 1.0, 2)
    return sphere.state(x, rng.normal(0.0, 1.0, 2), chart)


@pytest.mark.parametrize("k", [1, 3, 8])
@pytest.mark.parametrize("moving", [False, True])
def test_geodesic_barrier_is_the_obstacle_task(rng, k, moving):
    sphere = Sphere([0.7, 0.0, 0.5], 0.3)
    dirs = rng.normal(size=(k, 3))
    centers = sphere.center + sphere.radius * dirs / np.linalg.norm(dirs, axis=1)[:, None]
    velocities = rng.normal(0.0, 0.3, (k, 3)) if moving else None
    task = SphereObstacles(sphere, centers, rng.uniform(0.01, 0.1, k), a=0.5, b=3.0,
                             weight=2.0, velocities=velocities, length_scale=0.7)
    approaching = 0
    for _ in range(30):
        fast, slow = _both(task, _sphere_state(rng, sphere))
        _close(fast, slow)
        approaching += int(np.count_nonzero(slow[1]))
    assert approaching > 0  # both branches of the approach-only weight were met


def test_geodesic_barrier_at_a_centre_and_inside_an_obstacle(rng):
    """At a point's centre (sin theta = 0: J = 0, Jdot v = 0) and inside an
    obstacle (y floored at 1e-6) the kernel is the numpy code too."""
    sphere = Sphere(np.zeros(3), 1.0)
    x = np.array([0.3, -0.2])
    state = sphere.state(x, np.array([0.4, 0.1]), 0)
    task = SphereObstacles(sphere, state.u[None, :], [0.2], a=1.0, b=3.0)
    _close(*_both(task, state))


def test_joint_limit_barrier_is_the_joint_limit_task(rng):
    lower, upper = -rng.uniform(1.0, 3.0, 7), rng.uniform(1.0, 3.0, 7)
    for L in (1.0, 0.3):
        task = JointLimitBarrier(lower, upper, 0.01, 2.0, 1.5, length_scale=L)
        for _ in range(30):
            # near, at and beyond the limits too (the floors)
            x = rng.uniform(lower - 0.01, upper + 0.01)
            fast, slow = _both(task, Euclidean(7).state(x, rng.normal(0.0, 1.0, 7)))
            _close(fast, slow)


def test_the_numpy_path_is_chosen_by_the_environment(monkeypatch):
    monkeypatch.setenv("DRAKE_PBDS_KERNELS", "numpy")
    assert kernels.compiled("geodesic_barrier") is None
    monkeypatch.delenv("DRAKE_PBDS_KERNELS")
    assert kernels.compiled("geodesic_barrier") is not None


def test_tool_axis_alignment_kernel_is_the_map(rng):
    from drake_pbds.scenario.config import load_scenario
    from drake_pbds.scenario.diagram import build
    from drake_pbds.core.robot import ToolAxisAlignment

    sim = build(load_scenario(Path(__file__).resolve().parents[2] / "diagrams"
                              / "iiwa_sphere_obstacles.yaml"))
    task_map = ToolAxisAlignment(sim.model, [0.7, 0.0, 0.5])
    ws = sim.model.workspace()
    for _ in range(20):
        q = sim.q0 + rng.uniform(-0.5, 0.5, 7)
        v = rng.normal(0.0, 1.0, 7)
        ws.set_state(q, v)
        state = Euclidean(7).state(q, v)
        state.robot = ws
        fast = task_map.evaluate(state)
        kernel, task_map._kernel = task_map._kernel, None
        slow = task_map.evaluate(state)
        task_map._kernel = kernel
        assert kernel is not None
        _close(fast[:3], slow[:3])


def test_spd_solve_is_the_inverse_and_refuses_what_solve_psd_refuses(rng):
    """Well conditioned: A^-1 B (against numpy); singular, indefinite or
    conditioned beyond 1e10: not ok (the caller takes the pseudo-inverse)."""
    spd = kernels.compiled("spd_solve")
    for n in (2, 3, 7):
        for _ in range(10):
            X = rng.normal(size=(n, n))
            A, B = X @ X.T + 0.1 * np.eye(n), rng.normal(size=n)
            x, ok = spd(A, B, 1e-10)
            assert ok
            np.testing.assert_allclose(x, np.linalg.solve(A, B), rtol=1e-10, atol=1e-12)
        V = np.linalg.qr(rng.normal(size=(n, n)))[0]
        for w in (np.r_[np.ones(n - 1), 0.0], np.r_[np.ones(n - 1), -1.0],
                  np.r_[np.ones(n - 1), 1e-12]):
            assert not spd((V * w) @ V.T, rng.normal(size=n), 1e-10)[1], w


def test_normal_equations_and_pullback_are_eq8_and_the_chain_rule(rng):
    """Against the numpy products the tree uses without numba, for tasks of
    several sizes (and Fortran-ordered Jacobians)."""
    normal_equations = kernels.compiled("normal_equations")
    pullback = kernels.compiled("pullback")
    for n in (2, 3, 7):
        Js = (rng.normal(size=(3, n)), np.asfortranarray(rng.normal(size=(n, n))),
              rng.normal(size=(1, n)))
        Ws = tuple(np.where(rng.random(len(J)) < 0.3, 0.0, rng.random(len(J))) for J in Js)
        bs = tuple(rng.normal(size=len(J)) for J in Js)
        A, B = np.zeros((n, n)), np.zeros(n)
        for J, W, b in zip(Js, Ws, bs):
            normal_equations(A, B, J, W, b)
        J, W, b = np.concatenate(Js), np.concatenate(Ws), np.concatenate(bs)
        np.testing.assert_allclose(A, (J.T * W) @ J, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(B, (J.T * W) @ b, rtol=1e-12, atol=1e-12)
        for m in (1, 2, 3):
            Je = rng.normal(size=(m, n)) if m != 2 else np.asfortranarray(rng.normal(size=(m, n)))
            X = rng.normal(size=(m, m))
            Ac, Bc, jdv = X @ X.T, rng.normal(size=m), rng.normal(size=m)
            A2, B2 = A.copy(), B.copy()
            pullback(A2, B2, Je, Ac, Bc, jdv)
            np.testing.assert_allclose(A2, A + Je.T @ Ac @ Je, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(B2, B + Je.T @ (Bc - Ac @ jdv), rtol=1e-12, atol=1e-12)


def test_a_tree_evaluates_the_same_with_and_without_the_kernels(monkeypatch):
    """The three-level test tree of tests/test_geometry.py (Fortran-ordered
    and transposed Jacobians, dense and diagonal weights, spheres in both
    charts) gives the same results built with the kernels and built after
    DRAKE_PBDS_KERNELS=numpy (its tasks, maps and sphere then numpy too)."""
    from test_geometry import _build_three_level

    def evaluations():
        rng = np.random.default_rng(7)
        tree, _, _, q0 = _build_three_level(rng, Sphere([0.7, 0.0, 0.5], 0.3))
        states = [(q0 + rng.normal(0.0, 0.05, 7), rng.normal(0.0, 1.0, 7)) for _ in range(10)]
        return tree, [tree.evaluate(q, qd, track=("X", "S")) for q, qd in states]

    fast_tree, fast = evaluations()
    monkeypatch.setenv("DRAKE_PBDS_KERNELS", "numpy")
    slow_tree, slow = evaluations()
    assert fast_tree._pullback is not None and slow_tree._pullback is None
    assert slow_tree.node("S").manifold._kernel is None
    for a, b in zip(fast, slow):
        np.testing.assert_allclose(a.qdd, b.qdd, rtol=1e-10, atol=1e-10)
        for name in ("X", "S"):
            for key in ("x", "xd", "xdd", "J", "Jdot_qd", "A", "B"):
                np.testing.assert_allclose(getattr(a.nodes[name], key),
                                           getattr(b.nodes[name], key), rtol=1e-10,
                                           atol=1e-10, err_msg=f"{name}.{key}")


def test_spring_damper_kernel_is_the_task(rng):
    from drake_pbds.core.task_maps import SphereSurfaceDistance
    from drake_pbds.core.tasks import SpringDamper
    from drake_pbds.core.manifolds import EuclideanState

    sp = Sphere([0.7, 0.0, 0.5], 0.3)
    task = SpringDamper(SphereSurfaceDistance(sp), 30.0, 8.0, weight=4.0, target=[0.01])
    for _ in range(20):
        state = EuclideanState(sp.center + rng.normal(0.0, 0.4, 3), rng.normal(size=3))
        _close(*_both(task, state))


def test_acceleration_box_kernel_is_the_qp_s_box(rng):
    """Inside and outside the viable set, near every limit."""
    from drake_pbds.core.qp import InverseDynamicsQp, QpLimits

    n = 7
    limits = QpLimits(np.full(n, 50.0), rng.uniform(5, 15, n), rng.uniform(1, 2, n),
                      -rng.uniform(1, 3, n), rng.uniform(1, 3, n), np.full(n, 4.0))
    qp = InverseDynamicsQp(n, 3, limits, 1e-3)
    for _ in range(50):
        q = rng.uniform(limits.q_min - 0.05, limits.q_max + 0.05)
        v = rng.normal(0.0, 2.0, n)
        fast = qp.acceleration_bounds(q, v)
        kernel, qp._box_kernel = qp._box_kernel, None
        slow = qp.acceleration_bounds(q, v)
        # both write into the arrays they are given, and return those
        for qp._box_kernel in (kernel, None):
            out = (np.full(n, np.nan), np.full(n, np.nan), np.full((3, 2, n), np.nan))
            written = qp.acceleration_bounds(q, v, out=out)
            assert all(a is b for a, b in zip(written, out))
            _close(out, slow)
        qp._box_kernel = kernel
        assert kernel is not None
        _close(fast, slow)


def test_active_limits_kernel_is_the_qp_s_flags(rng):
    """On, near and off every side of the box and the torque limits."""
    from drake_pbds.core.qp import InverseDynamicsQp, QpLimits

    n = 7
    limits = QpLimits(np.full(n, 50.0), rng.uniform(5, 15, n), rng.uniform(1, 2, n),
                      -rng.uniform(1, 3, n), rng.uniform(1, 3, n), np.full(n, 4.0))
    qp = InverseDynamicsQp(n, 3, limits, 1e-3)
    flagged = 0
    for _ in range(50):
        q = rng.uniform(limits.q_min - 0.05, limits.q_max + 0.05)
        v = rng.normal(0.0, 2.0, n)
        lo, hi, kinds = qp.acceleration_bounds(q, v)
        qdd = np.where(rng.random(n) < 0.5, np.where(rng.random(n) < 0.5, lo, hi),
                       rng.uniform(lo, hi))
        tau = np.where(rng.random(n) < 0.3, 50.0, rng.uniform(-49, 49, n))
        fast = qp._active(qdd, tau, lo, hi, kinds, qp.bounds)
        kernel, qp._active_kernel = qp._active_kernel, None
        slow = qp._active(qdd, tau, lo, hi, kinds, qp.bounds)
        qp._active_kernel = kernel
        assert kernel is not None
        np.testing.assert_array_equal(fast, slow)
        flagged += int(slow[1:].sum())
    assert flagged > 0


def test_kernels_propagate_nan_as_numpy_does(rng):
    """A NaN in the state is not made finite by a kernel (the QP block
    refuses such states before, but the library's functions stand alone)."""
    from drake_pbds.core.qp import InverseDynamicsQp, QpLimits

    n = 7
    limits = QpLimits(np.full(n, 50.0), np.full(n, 10.0), np.full(n, 1.5), -np.full(n, 2.0),
                      np.full(n, 2.0), np.full(n, 4.0))
    qp = InverseDynamicsQp(n, 3, limits, 1e-3)
    v = rng.normal(size=n)
    v[2] = np.nan
    fast = qp.acceleration_bounds(np.zeros(n), v)
    qp._box_kernel = None
    slow = qp.acceleration_bounds(np.zeros(n), v)
    for a, b in zip(fast, slow):
        np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
    task = JointLimitBarrier(-np.ones(n), np.ones(n), 0.01, 2.0)
    x = np.zeros(n)
    x[1] = np.nan
    fast, slow = _both(task, Euclidean(n).state(x, -np.ones(n)))
    # numpy's J @ x spreads the NaN over every row (0 * NaN); the kernel keeps
    # it on the joint's two rows: NaN where it belongs, nothing made finite
    for a, b in zip(fast[1:], slow[1:]):
        assert np.isnan(a[[1, n + 1]]).all() and np.isnan(b[[1, n + 1]]).all()


def test_a_cache_that_cannot_be_written_compiles_in_memory():
    """numba refuses cache=True where no cache directory is writable
    (RuntimeError "cannot cache ... no locator"): the kernel is then
    compiled without a disk cache, not an error."""
    import numba

    class ReadOnlyNumba:
        @staticmethod
        def njit(function=None, cache=False):
            if cache:
                raise RuntimeError("cannot cache function: no locator available")
            return numba.njit(function)

    spd = kernels._jit(ReadOnlyNumba, kernels.spd_solve.py_func
                       if hasattr(kernels.spd_solve, "py_func") else kernels.spd_solve)
    x, ok = spd(np.eye(2) * 2.0, np.ones(2), 1e-10)
    assert ok and np.allclose(x, 0.5)



# -- a task's accumulate: its kernel and its term of Eq. 8 in one call ----------


def _accumulate_cases(rng):
    """(task, draw a state) of every task with ``accumulate``, on random parameters."""
    from drake_pbds.core.manifolds import EuclideanState
    from drake_pbds.core.task_maps import Identity, SphereSurfaceDistance
    from drake_pbds.core.tasks import SphereAttractor, SphereDamping, SpringDamper

    sphere = Sphere([0.7, 0.0, 0.5], 0.3)
    n = 7
    lower, upper = -rng.uniform(1.0, 3.0, n), rng.uniform(1.0, 3.0, n)

    def on_sphere():
        return _sphere_state(rng, sphere)

    def k_centers(k):
        dirs = rng.normal(size=(k, 3))
        return sphere.center + sphere.radius * dirs / np.linalg.norm(dirs, axis=1)[:, None]

    yield (SpringDamper(SphereSurfaceDistance(sphere), rng.uniform(1, 50), rng.uniform(0, 10),
                        rng.uniform(0.5, 5), [rng.uniform(-0.02, 0.02)]),
           lambda: EuclideanState(sphere.center + rng.normal(0.0, 0.4, 3), rng.normal(size=3)))
    yield (SpringDamper(Identity(Euclidean(n)), rng.uniform(0, 5), rng.uniform(0, 5),
                        rng.uniform(0.01, 1), rng.normal(size=n), name="posture"),
           lambda: Euclidean(n).state(rng.normal(size=n), rng.normal(size=n)))
    yield (JointLimitBarrier(lower, upper, rng.uniform(0.005, 0.05), rng.uniform(1, 3),
                             rng.uniform(0.5, 2), length_scale=rng.uniform(0.3, 1)),
           lambda: Euclidean(n).state(rng.uniform(lower - 0.01, upper + 0.01),
                                      rng.normal(size=n)))
    for k, moving in ((1, False), (3, False), (4, True)):
        yield (SphereObstacles(sphere, k_centers(k), rng.uniform(0.01, 0.1, k),
                                 a=rng.uniform(0.1, 1), b=rng.uniform(1, 4),
                                 weight=rng.uniform(0.5, 3),
                                 velocities=rng.normal(0.0, 0.3, (k, 3)) if moving else None),
               on_sphere)
    yield (SphereAttractor(sphere, k_centers(1)[0], rng.uniform(1, 20), rng.uniform(0, 5),
                          rng.uniform(0.5, 3)), on_sphere)
    yield (SphereDamping(sphere, rng.uniform(0.5, 10), rng.uniform(0.1, 3)), on_sphere)


def test_accumulate_adds_the_numpy_terms_to_the_normal_equations(rng):
    """A task's accumulate into a random (A, B) is A + J^T diag(W) J,
    B + J^T diag(W) b of its numpy terms (its kernel off)."""
    names = []
    for task, draw in _accumulate_cases(rng):
        assert task.accumulate is not None, task.name
        names.append(type(task).__name__)
        for _ in range(20):
            state = draw()
            m = state.xd.size
            A0, B0 = rng.normal(size=(m, m)), rng.normal(size=m)
            A, B = A0.copy(), B0.copy()
            task.accumulate(A, B, state)
            kernel, task._kernel = task._kernel, None
            try:
                J, W, b = task.terms(state)
            finally:
                task._kernel = kernel
            _close((A, B), (A0 + J.T @ (W[:, None] * J), B0 + J.T @ (W * b)))
    assert set(names) == {"SpringDamper", "JointLimitBarrier", "SphereObstacles",
                          "SphereAttractor", "SphereDamping"}


def test_tasks_without_a_fused_kernel_have_no_accumulate(monkeypatch):
    """The chordal attractor (no kernel) and every task built with the
    kernels off: the tree sums their terms."""
    from drake_pbds.core.tasks import SphereAttractor, SpringDamper
    from drake_pbds.core.task_maps import Identity

    sphere = Sphere([0.7, 0.0, 0.5], 0.3)
    goal = sphere.center + [0.0, 0.0, 0.3]
    assert SphereAttractor(sphere, goal, 1.0, potential="chordal").accumulate is None
    monkeypatch.setenv("DRAKE_PBDS_KERNELS", "numpy")
    assert SphereAttractor(sphere, goal, 1.0).accumulate is None
    assert SpringDamper(Identity(Euclidean(2)), 1.0, 1.0).accumulate is None


def test_a_subclass_that_overrides_terms_alone_gets_its_terms_summed():
    """accumulate is SpringDamper's own sum: a subclass with other terms
    must not be summed by it."""
    from drake_pbds.core.tasks import SpringDamper
    from drake_pbds.core.task_maps import Identity
    from drake_pbds.core.tree import PbdsTree

    class Doubled(SpringDamper):
        def terms(self, state, p=None):
            J, W, b = super().terms(state, p)
            return J, W, 2.0 * b

    R2 = Euclidean(2)
    for task, factor in ((SpringDamper(Identity(R2), 3.0, 1.0, target=[1.0, 0.0]), 1.0),
                         (Doubled(Identity(R2), 3.0, 1.0, target=[1.0, 0.0]), 2.0)):
        tree = PbdsTree(R2)
        tree.add_task("q", task)
        qdd = tree.evaluate([0.0, 0.0], [0.0, 0.0]).qdd
        np.testing.assert_allclose(qdd, [3.0 * factor, 0.0], rtol=1e-12)


def test_the_in_place_kernels_refuse_sizes_that_do_not_match():
    """numba does not check indices: a mismatch is a ValueError, as in numpy,
    not a write past the arrays."""
    J = np.ones((3, 5))
    with pytest.raises(ValueError, match="normal_equations"):
        kernels.compiled("normal_equations")(np.zeros((2, 2)), np.zeros(2), J, np.ones(3),
                                             np.ones(3))
    with pytest.raises(ValueError, match="normal_equations"):
        kernels.compiled("normal_equations")(np.zeros((5, 5)), np.zeros(5), J, np.ones(2),
                                             np.ones(3))
    with pytest.raises(ValueError, match="pullback"):
        kernels.compiled("pullback")(np.zeros((5, 5)), np.zeros(5), J, np.eye(2), np.zeros(2),
                                     np.zeros(2))
    with pytest.raises(ValueError, match="add_diagonal"):
        kernels.compiled("add_diagonal")(np.zeros((2, 2)), np.zeros(2), np.ones(4), np.ones(4),
                                         1.0)


def test_a_task_whose_jacobian_does_not_fit_its_node_is_refused():
    """A custom task's J with the wrong number of columns: a ValueError
    from the tree with the kernels and without (numpy's own)."""
    from drake_pbds.core.task_maps import Identity
    from drake_pbds.core.tree import PbdsTree

    class Wrong:
        name, map = "wrong", Identity(Euclidean(2))

        def terms(self, state, p=None):
            return np.ones((3, 50)), np.ones(3), np.ones(3)

    tree = PbdsTree(Euclidean(2))
    tree.add_task("q", Wrong())
    for kernel in (tree._normal_equations, None):
        tree._normal_equations = kernel
        with pytest.raises(ValueError):
            tree.evaluate([0.0, 0.0], [0.0, 0.0])


@pytest.mark.parametrize("compiled_too", [False, True])
def test_the_geodesic_ratios_are_their_closed_forms_either_side_of_the_series(compiled_too):
    """theta / sin and kappa = (1 - theta cot theta) / sin^2 either side of
    the switch to their series at 1e-3, against the closed form where it is
    accurate and the Taylor series (1 + theta^2/6, 1/3 + 2 theta^2/15; the
    next terms are below 1e-12 there) near 0. The kernel and the numpy code
    share this function, so their comparisons cannot catch a fault in it."""
    ratios = kernels.compiled("geodesic_ratios") if compiled_too else \
        getattr(kernels.geodesic_ratios, "py_func", kernels.geodesic_ratios)
    for theta in (1e-9, 1e-6, 5e-4, 0.999e-3, 1.001e-3, 2e-3, 0.1, 1.0, 2.5, 3.1):
        ratio, kappa = ratios(theta, math.cos(theta), math.sin(theta))
        if theta < 0.05:
            want = (1.0 + theta ** 2 / 6.0, 1.0 / 3.0 + 2.0 * theta ** 2 / 15.0)
            tol = 1e-9 if theta > 1e-3 else 1e-12  # the closed form loses digits near 0
        else:
            want = (theta / math.sin(theta),
                    (1.0 - theta / math.tan(theta)) / math.sin(theta) ** 2)
            tol = 1e-12
        np.testing.assert_allclose((ratio, kappa), want, rtol=tol)


# -- the S^2 node's kernels (issue 18, speed from structure) --------------------


def test_sphere_embedding_kernel_is_the_sphere_state(rng):
    sphere = Sphere([0.7, 0.0, 0.5], 0.3)
    kernel = sphere._kernel
    assert kernel is not None
    for _ in range(30):
        chart, x, xd = int(rng.integers(2)), rng.uniform(-1.5, 1.5, 2), rng.normal(size=2)
        fast = sphere.state(x, xd, chart)
        sphere._kernel = None
        slow = sphere.state(x, xd, chart)
        sphere._kernel = kernel
        _close((fast.vectors, fast.scale, fast.E, fast.p), (slow.vectors, slow.scale, slow.E,
                                                            slow.p))


def test_sphere_retraction_kernel_is_the_map_and_the_state(rng):
    """The map (any chart asked, or none) and the sphere's state at its value."""
    from drake_pbds.core.manifolds import EuclideanState
    from drake_pbds.core.task_maps import SphereRetraction

    sphere = Sphere([0.7, 0.0, 0.5], 0.3)
    retraction = SphereRetraction(sphere)
    kernel, sphere_kernel = retraction._kernel, sphere._kernel
    assert kernel is not None and sphere_kernel is not None
    for _ in range(30):
        state = EuclideanState(sphere.center + rng.normal(0.0, 0.4, 3), rng.normal(size=3))
        for chart in (None, 0, 1):
            results = []
            # the numpy side with the sphere's own numpy state too
            for retraction._kernel, sphere._kernel in ((kernel, sphere_kernel), (None, None)):
                (x, J, jdv, c), (st, J2, jdv2) = (retraction.evaluate(state, chart),
                                                  retraction.evaluate_state(state, chart))
                assert c == st.chart
                results.append((c, (x, J, jdv, st.x, st.xd, st.vectors, st.scale, J2, jdv2)))
            (fast_chart, fast), (slow_chart, slow) = results
            assert fast_chart == slow_chart
            _close(fast, slow)


@pytest.mark.parametrize("where", ["anywhere", "goal", "near_goal", "antipode"])
def test_geodesic_attractor_kernel_is_the_attractor_task(rng, where):
    from drake_pbds.core.tasks import SphereAttractor

    sphere = Sphere([0.7, 0.0, 0.5], 0.3)
    for _ in range(20):
        state = _sphere_state(rng, sphere)
        goal = {"anywhere": sphere.point(rng.uniform(-1.0, 1.0, 2), int(rng.integers(2))),
                "goal": state.p,
                "near_goal": sphere.center + sphere.radius * (state.u + 1e-4 * state.E[:, 0])
                / np.linalg.norm(state.u + 1e-4 * state.E[:, 0]),
                "antipode": sphere.center - sphere.radius * state.u}[where]
        task = SphereAttractor(sphere, goal, stiffness=3.0, damping=1.5, weight=2.0)
        _close(*_both(task, state))


def test_sphere_damping_kernel_is_the_damping_task(rng):
    from drake_pbds.core.tasks import SphereDamping

    sphere = Sphere([0.7, 0.0, 0.5], 0.3)
    task = SphereDamping(sphere, damping=4.0, weight=0.5)
    for _ in range(30):
        _close(*_both(task, _sphere_state(rng, sphere)))

def _qp_instance(rng, n=7, m=3):
    X = rng.normal(size=(n, n))
    Y = rng.normal(size=(m, m))
    return dict(M=np.asfortranarray(0.1 * X @ X.T + 0.5 * np.eye(n)), h=rng.normal(0, 20, n),
                J=rng.normal(size=(m, n)), xdd_d=rng.normal(size=m), Jdot_qd=rng.normal(size=m),
                qdd_d=rng.normal(0, 5, n), task_metric=Y @ Y.T)


@pytest.mark.parametrize("r_weight", [0.0, 0.01])
def test_qp_terms_kernel_is_the_qp_s_terms(rng, r_weight):
    from drake_pbds.core.qp import InverseDynamicsQp, QpLimits

    n = 7
    limits = QpLimits(np.full(n, 50.0), np.full(n, 10.0), np.full(n, 1.5), -np.full(n, 2.0),
                      np.full(n, 2.0), np.full(n, 4.0))
    qp = InverseDynamicsQp(n, 3, limits, 1e-3, q_weight=rng.uniform(0.5, 2, n),
                           r_weight=r_weight, slack_weight=30.0)
    for _ in range(20):
        x = _qp_instance(rng)
        args = (x["M"], x["h"], x["J"], x["xdd_d"], x["Jdot_qd"], x["qdd_d"],
                x["task_metric"], qp.bounds)
        fast = [a.copy(order="K") for a in qp.terms(*args)]
        kernel, qp._terms_kernel = qp._terms_kernel, None
        slow = qp.terms(*args)
        qp._terms_kernel = kernel
        assert kernel is not None and fast[0].flags.f_contiguous  # as Drake takes H
        _close(fast, slow)


def test_qp_recovery_kernel_is_the_qp_s_recovery(rng):
    """Within and beyond the torque limits, and a non-finite qdd."""
    from drake_pbds.core.qp import InverseDynamicsQp, QpLimits

    n = 7
    limits = QpLimits(np.full(n, 50.0), np.full(n, 10.0), np.full(n, 1.5), -np.full(n, 2.0),
                      np.full(n, 2.0), np.full(n, 4.0))
    qp = InverseDynamicsQp(n, 3, limits, 1e-3)
    clipped = 0
    for trial in range(30):
        x = _qp_instance(rng)
        qdd = rng.normal(0, 50, n)
        if trial % 10 == 9:
            qdd[trial % n] = (np.nan, np.inf, -np.inf)[trial // 10]
        b = x["xdd_d"] - x["Jdot_qd"]
        fast = qp.recover(qdd, x["M"], x["h"], x["J"], b, qp.bounds)
        kernel, qp._recovery_kernel = qp._recovery_kernel, None
        slow = qp.recover(qdd, x["M"], x["h"], x["J"], b, qp.bounds)
        qp._recovery_kernel = kernel
        assert kernel is not None and fast[0] == slow[0]
        if slow[0]:
            _close(fast[1:], slow[1:])
            clipped += int(np.count_nonzero(np.abs(slow[2]) == 50.0))
    assert clipped > 0
    h = x["h"].copy()
    h[2] = np.nan  # a NaN torque stays NaN: the clip does not make it finite
    fast = qp.recover(np.zeros(n), x["M"], h, x["J"], b, qp.bounds)[2]
    qp._recovery_kernel = None
    slow = qp.recover(np.zeros(n), x["M"], h, x["J"], b, qp.bounds)[2]
    np.testing.assert_array_equal(np.isnan(fast), np.isnan(slow))
    assert np.isnan(fast[2])


def test_observer_kernels_are_the_observer(rng):
    """The estimate with and without a previous step, and the memory written."""
    from drake_pbds.core.observer import DisturbanceObserver

    n = 7
    obs = DisturbanceObserver(n, 1e-3, 0.02)
    for trial in range(20):
        x = _qp_instance(rng)
        memory = rng.normal(size=obs.size)
        memory[-1] = float(trial % 3 != 0)
        v, tau = rng.normal(size=n), rng.normal(0, 20, n)
        kernels_on = obs._estimate_kernel, obs._remember_kernel
        fast = obs.estimate(memory, v, x["M"], x["h"])
        fast_memory = memory.copy()
        obs.remember(fast_memory, fast, v, x["M"], x["h"], tau)
        obs._estimate_kernel = obs._remember_kernel = None
        slow = obs.estimate(memory, v, x["M"], x["h"])
        slow_memory = memory.copy()
        obs.remember(slow_memory, slow, v, x["M"], x["h"], tau)
        obs._estimate_kernel, obs._remember_kernel = kernels_on
        assert None not in kernels_on
        _close((fast, fast_memory), (slow, slow_memory))


def test_input_check_kernel_is_the_qp_block_s(rng):
    """Finite inputs, one NaN or infinity anywhere; read-only views as Drake's
    ports give, J and S as matrices."""
    from drake_pbds.core.systems import _sum_is_finite

    kernel = kernels.compiled("sum_is_finite")
    shapes = ((14,), (7,), (3,), (3, 7), (3,), (3, 3))
    for trial in range(40):
        inputs = [rng.normal(size=k) for k in shapes]
        if trial % 2:
            which = inputs[int(rng.integers(len(shapes)))].reshape(-1)
            which[rng.integers(which.size)] = (np.nan, np.inf, -np.inf)[trial % 3]
        inputs[0].flags.writeable = False
        assert kernel(*inputs) == _sum_is_finite(*inputs) == (trial % 2 == 0)


def test_qp_kernels_refuse_arrays_of_the_wrong_size(rng):
    """numba does not check indices: a wrong size raises, as numpy does,
    instead of reading or writing past an array."""
    from drake_pbds.core.observer import DisturbanceObserver
    from drake_pbds.core.qp import InverseDynamicsQp, QpLimits

    n = 7
    limits = QpLimits(np.full(n, 50.0), np.full(n, 10.0), np.full(n, 1.5), -np.full(n, 2.0),
                      np.full(n, 2.0), np.full(n, 4.0))
    qp = InverseDynamicsQp(n, 3, limits, 1e-3)
    x = _qp_instance(rng)
    h = np.append(x["h"], 1.0)  # one joint too many
    for kernel in (qp._terms_kernel, None):
        qp._terms_kernel = kernel
        with pytest.raises(ValueError):
            qp.terms(x["M"], h, x["J"], x["xdd_d"], x["Jdot_qd"], x["qdd_d"], x["task_metric"],
                     qp.bounds)
    with pytest.raises(ValueError, match="q's"):  # a box of one joint too few
        qp.acceleration_bounds(np.zeros(n), np.zeros(n),
                               out=(np.empty(n - 1), np.empty(n), np.empty((3, 2, n))))
    obs = DisturbanceObserver(n, 1e-3, 0.02)
    v = np.zeros(n + 1)  # one joint too many for the memory
    for kernel in (obs._remember_kernel, None):
        obs._remember_kernel = kernel
        with pytest.raises(ValueError):
            obs.remember(obs.initial(), v, v, np.eye(n + 1), v, v)
