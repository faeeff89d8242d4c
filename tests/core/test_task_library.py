"""The task library (issue 13, item 2): body frames, the maps out of the
configuration space (BodyPoint, BodyAxis, FrameRotation), the maps on R^3
(PlaneDistance, BallDistances) and the leaf tasks on them.

Every J and Jdot*v is checked against 5-point finite differences at random
states; the tasks against properties they must have (chart independence,
convergence, bounded gradient, non-increasing energy), never against their
own formulas.
"""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RotationMatrix
from pydrake.multibody.plant import MultibodyPlant

from drake_pbds.scenario.config import ScenarioConfig
from drake_pbds.core import (
    NORTH,
    SOUTH,
    BallDistances,
    BallObstacles,
    BodyAxis,
    BodyFrame,
    BodyPoint,
    DistanceBarrier,
    Euclidean,
    EuclideanAttractor,
    FrameRotation,
    Identity,
    OrientationAttractor,
    PlaneDistance,
    RobotModel,
    Sphere,
    SphereAttractor,
    SphereDamping,
    SphereSurfaceDistance,
    SpringDamper,
    ToolPosition,
    rotation_error_angle,
)
from drake_pbds.core.tree import PbdsTree
from drake_pbds.scenario.diagram import make_plant
from test_geometry import check_map_derivatives, fd_derivative, fd_jacobian, rel_err

FD_RTOL = 1e-7  # 5-point differences: ~1e-10 is typical, see the worst printed on failure
SEEDS = range(6)


@pytest.fixture(scope="module")
def model():
    plant = MultibodyPlant(0.0)
    make_plant(ScenarioConfig(), plant, payload=False)
    return RobotModel(plant, "iiwa_link_7", [0.0, 0.0, 0.1])


@pytest.fixture(scope="module")
def elbow(model):
    """A frame on link 4, offset and rotated: nothing about it is special."""
    R = RotationMatrix(AngleAxis(0.7, np.array([1.0, 2.0, -0.5]) / np.sqrt(5.25)))
    return BodyFrame(model.plant, "iiwa_link_4", [0.05, -0.02, 0.12], R)


def _robot_state(model, ws, q, v):
    st = Euclidean(model.nq).state(q, v)
    ws.set_state(q, v)
    st.robot = ws
    return st


def _q_errors(task_map, q, v, chart=None, h=1e-4):
    """Relative errors of J and Jdot*v of a map out of Q against finite
    differences (the output chart pinned to the one chosen at q)."""
    ws = task_map.model.workspace()

    def ev(qq, vv):
        return task_map.evaluate(_robot_state(task_map.model, ws, qq, vv), chart)

    y, J, jdv, chart = ev(q, v)
    J, jdv = np.array(J), np.array(jdv)
    J_fd = fd_jacobian(lambda qq: np.array(ev(qq, v)[0]), q, h)
    jdv_fd = fd_derivative(lambda qq: ev(qq, v)[1] @ v, q, v, h)
    return rel_err(J, J_fd), rel_err(jdv, jdv_fd), chart


def _random_qv(seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(-1.5, 1.5, 7), rng.uniform(-1.0, 1.0, 7)


def _worst(errors):
    worst = np.max(errors, axis=0)
    return worst, f"worst relative errors (J, Jdot v): {worst[0]:.2e}, {worst[1]:.2e}"


# == derivatives against finite differences =====================================================
@pytest.mark.parametrize("which", ["tool", "elbow"])
def test_body_point_derivatives(model, elbow, which):
    frame = model.tool if which == "tool" else elbow
    errors = [_q_errors(BodyPoint(model, frame), *_random_qv(s))[:2] for s in SEEDS]
    worst, msg = _worst(errors)
    assert np.all(worst < FD_RTOL), msg


def test_tool_position_is_the_body_point_of_the_tool(model):
    q, v = _random_qv(1)
    ws = model.workspace()
    st = _robot_state(model, ws, q, v)
    a, b = ToolPosition(model).evaluate(st), BodyPoint(model, model.tool).evaluate(st)
    for x, y in zip(a[:3], b[:3]):
        assert np.array_equal(x, y)


@pytest.mark.parametrize("chart", [NORTH, SOUTH])
def test_body_axis_derivatives_in_both_charts(model, elbow, chart):
    rng = np.random.default_rng(7)
    errors = []
    for s in SEEDS:
        axis = rng.normal(size=3)
        q, v = _random_qv(20 + s)
        m = BodyAxis(model, elbow if s % 2 else model.tool, axis)
        # the chart is singular at one pole only: skip states within 0.3 rad of it
        ws = model.workspace()
        ws.set_state(q, v)
        a = ws.kinematics(m.frame).R @ m.axis
        if (a[2] if chart == NORTH else -a[2]) > np.cos(0.3):
            continue
        errors.append(_q_errors(m, q, v, chart)[:2])
    assert len(errors) >= 3
    worst, msg = _worst(errors)
    assert np.all(worst < FD_RTOL), msg


def test_body_axis_picks_the_chart_away_from_its_pole(model):
    for s in SEEDS:
        q, v = _random_qv(s)
        m = BodyAxis(model, model.tool, [0.3, -0.2, 1.0])
        ws = model.workspace()
        x, _, _, chart = m.evaluate(_robot_state(model, ws, q, v))
        assert x @ x <= 1.0 + 1e-12  # the chart whose pole is in the other hemisphere
        a = ws.kinematics(model.tool).R @ m.axis
        assert np.allclose(Sphere.direction(x, chart), a, atol=1e-12)


@pytest.mark.parametrize("which", ["tool", "elbow"])
def test_frame_rotation_derivatives(model, elbow, which):
    frame = model.tool if which == "tool" else elbow
    errors = [_q_errors(FrameRotation(model, frame), *_random_qv(40 + s))[:2] for s in SEEDS]
    worst, msg = _worst(errors)
    assert np.all(worst < FD_RTOL), msg


def test_frame_rotation_is_the_frames_rotation(model, elbow):
    q, v = _random_qv(3)
    ws = model.workspace()
    y = FrameRotation(model, elbow).evaluate(_robot_state(model, ws, q, v))[0]
    X = elbow.frame.CalcPoseInWorld(ws.context)
    R = X.rotation().matrix() @ elbow.rotation
    assert np.allclose(y.reshape(3, 3).T, R, atol=1e-14)  # the columns, stacked


R3_MAPS = {
    "plane": lambda rng: PlaneDistance([0.3, -1.0, 2.0], [0.1, 0.2, 0.3]),
    "balls": lambda rng: BallDistances(rng.normal(size=(4, 3)), [0.1, 0.0, 0.3, 0.05]),
}


@pytest.mark.parametrize("name", sorted(R3_MAPS))
def test_r3_map_derivatives_at_rest(name):
    rng = np.random.default_rng(6)
    task_map = R3_MAPS[name](rng)
    errors = [check_map_derivatives(task_map, rng.normal(size=3), rng.normal(size=3))[3:]
              for _ in SEEDS]
    worst, msg = _worst(errors)
    assert np.all(worst < FD_RTOL), msg


def test_plane_distance_is_signed_along_the_normal():
    plane = PlaneDistance([0.0, 0.0, 2.0], [0.1, 0.2, 0.3])
    for x, y in (([5.0, -3.0, 0.8], 0.5), ([0.0, 0.0, 0.0], -0.3)):
        assert plane.evaluate(Euclidean(3).state(np.array(x), np.zeros(3)))[0] \
            == pytest.approx([y])


def test_ball_distances_with_moving_centres():
    """y(t) for p(t) = p + t pd and c_i(t) = c_i + t v_i: the rate at zero
    node velocity is the drift, the full rate J pd + drift, and its own
    rate (at pdd = 0) Jdot*v."""
    rng = np.random.default_rng(8)
    h = 1e-4
    errors = []
    for _ in SEEDS:
        C, r, V = rng.normal(size=(5, 3)), rng.uniform(0, 0.2, 5), rng.normal(size=(5, 3))
        p, pd = rng.normal(size=3), rng.normal(size=3)
        bd = BallDistances(C, r)

        def at(t, pdot):
            return bd.at(Euclidean(3).state(p + t * pd, pdot), C + t * V, r, V)

        y, J, jdv, drift = at(0.0, pd)
        y_fd = fd_jacobian(lambda pp: bd.at(Euclidean(3).state(pp, pd), C, r, V)[0], p, h)
        drift_fd = fd_derivative(lambda t: bd.at(Euclidean(3).state(p, pd), C + t[0] * V, r,
                                                 V)[0], [0.0], [1.0], h)
        rate_fd = fd_derivative(lambda t: at(t[0], pd)[1] @ pd + at(t[0], pd)[3],
                                [0.0], [1.0], h)
        errors.append((max(rel_err(J, y_fd), rel_err(drift, drift_fd)), rel_err(jdv, rate_fd)))
    worst, msg = _worst(errors)
    assert np.all(worst < FD_RTOL), msg


def test_ball_distances_vanish_at_a_centre():
    bd = BallDistances([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], [0.1, 0.2])
    y, J, jdv, drift = bd.at(Euclidean(3).state(np.zeros(3), np.ones(3)), bd.centers,
                             bd.radii, np.ones((2, 3)))
    assert np.allclose(y, [-0.1, 0.8]) and np.all(np.isfinite(jdv))
    assert np.array_equal(J[0], np.zeros(3)) and jdv[0] == 0.0 and drift[0] == 0.0


def test_sphere_surface_distance_is_one_ball():
    rng = np.random.default_rng(9)
    for _ in range(20):
        c, r = rng.normal(size=3), rng.uniform(0.05, 1.0)
        st = Euclidean(3).state(rng.normal(size=3), rng.normal(size=3))
        a = SphereSurfaceDistance(Sphere(c, r)).evaluate(st)
        b = BallDistances([c], [r]).evaluate(st)
        for x, y in zip(a[:3], b[:3]):
            assert np.allclose(x, y, rtol=1e-13, atol=1e-14)


# == tasks ==========================================================================================
def _axis_tree(model, chart):
    """An S^2 node on the tool's z-axis (chart forced), an attractor and
    damping on it, joint damping at the root."""
    s2 = Sphere(np.zeros(3), 1.0)
    tree = PbdsTree(Euclidean(7), "q")
    tree.add_node("axis", "q", BodyAxis(model, model.tool), chart=chart)
    tree.add_task("axis", SphereAttractor(s2, np.array([0.6, 0.0, -0.8]), 4.0,
                                         potential="chordal"))
    tree.add_task("axis", SphereDamping(s2, 2.0))
    tree.add_task("q", SpringDamper(Identity(Euclidean(7)), 0.0, 1.0, 0.01, name="joints"))
    return tree


def test_body_axis_node_gives_the_same_acceleration_in_both_charts(model):
    trees = [_axis_tree(model, c) for c in (NORTH, SOUTH)]
    ws = model.workspace()
    checked = 0
    for s in range(12):
        q, v = _random_qv(60 + s)
        ws.set_state(q, v)
        if abs((ws.tool().R[:, 2])[2]) > 0.95:  # near a pole: one chart is ill-conditioned
            continue
        qdd = [t.evaluate(q, v, robot=ws).qdd for t in trees]
        assert rel_err(qdd[0], qdd[1], 1.0) < 1e-9
        checked += 1
    assert checked >= 6


def _integrate(tree, q, v, dt, steps, ws):
    for _ in range(steps):
        qdd = tree.evaluate(q, v, robot=ws).qdd
        v = v + dt * qdd
        q = q + dt * v
    return q, v


def test_orientation_attractor_converges(model):
    rng = np.random.default_rng(11)
    q0 = rng.uniform(-1.0, 1.0, 7)
    ws = model.workspace()
    ws.set_state(q0 + rng.uniform(-0.6, 0.6, 7), np.zeros(7))
    target = ws.tool().R.copy()  # a reachable orientation
    tree = PbdsTree(Euclidean(7), "q")
    tree.add_task("q", OrientationAttractor(FrameRotation(model, model.tool),
                                            RotationMatrix(target), stiffness=20.0, damping=9.0))
    tree.add_task("q", SpringDamper(Identity(Euclidean(7)), 0.0, 1.0, 1e-3, name="joints"))
    ws.set_state(q0, np.zeros(7))
    start = rotation_error_angle(ws.tool().R, target)
    assert start > 0.3
    q, v = _integrate(tree, q0, np.zeros(7), 2e-3, 1500, ws)
    ws.set_state(q, v)
    assert rotation_error_angle(ws.tool().R, target) < 1e-3


def test_orientation_potential_is_the_angle():
    """phi = k |R - R*|_F^2 / 2 = 2 k (1 - cos theta): the energy at rest,
    against the angle of Drake's AngleAxis."""
    rng = np.random.default_rng(12)
    task = OrientationAttractor(Identity(Euclidean(9)), np.eye(3), stiffness=3.0)
    for theta in (1e-9, 1e-4, 0.5, 2.0, np.pi - 1e-4, np.pi - 1e-9):
        axis = rng.normal(size=3)
        R0 = RotationMatrix(AngleAxis(rng.uniform(0, 3), axis / np.linalg.norm(axis)))
        R = R0.multiply(RotationMatrix(AngleAxis(theta, axis / np.linalg.norm(axis))))
        # the target R0, the state R: the error is theta about `axis`
        assert rotation_error_angle(R, R0) == pytest.approx(theta, rel=1e-9, abs=1e-14)
        p = task.resolve({"target": R0})
        e = task.energy(Euclidean(9).state(R.matrix().T.reshape(9), np.zeros(9)), p)
        assert e == pytest.approx(2 * 3.0 * (1 - np.cos(theta)), rel=1e-6, abs=1e-14)


def test_soft_norm_gradient_is_continuous_bounded_and_the_potentials():
    rng = np.random.default_rng(13)
    k, l = 7.0, 0.05
    task = EuclideanAttractor(Identity(Euclidean(3)), np.zeros(3), k, length_scale=l)
    for scale in (1e-6, 1e-3, l, 1.0, 1e3):
        for _ in range(20):
            e1 = scale * rng.normal(size=3)
            e2 = e1 + 1e-3 * scale * rng.normal(size=3)
            g1, g2 = task.gradient(e1, k), task.gradient(e2, k)
            assert np.linalg.norm(g1) < k * l  # bounded everywhere ...
            assert np.linalg.norm(g1 - g2) <= k * np.linalg.norm(e1 - e2) * (1 + 1e-9)  # k-Lipschitz
            fd = fd_jacobian(lambda x: np.atleast_1d(task.potential_energy(x, k)), e1,
                             1e-3 * scale)[0]
            assert rel_err(g1, fd, 1e-12) < 1e-6  # ... and the gradient of phi
    e = 1e-4 * l * unit3(rng)
    assert task.potential_energy(e, k) == pytest.approx(0.5 * k * e @ e, rel=1e-7)


def unit3(rng):
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


@pytest.mark.slow  # integrates a closed loop or a DS fan
@pytest.mark.parametrize("potential", ["soft_norm", "quadratic"])
def test_euclidean_attractor_energy_decreases_and_speed_is_bounded(potential):
    k, d, l = 10.0, 4.0, 0.1
    goal = np.array([0.3, -0.2, 0.5])
    tree = PbdsTree(Euclidean(3), "p")
    tree.add_task("p", EuclideanAttractor(Identity(Euclidean(3)), goal, k, d, potential=potential,
                                          length_scale=l))
    x, v = goal + np.array([0.6, 0.3, -0.45]), np.zeros(3)
    dt, energies, speeds = 1e-3, [], []
    for _ in range(8000):  # RK4
        def f(xx, vv):
            return vv, tree.evaluate(xx, vv).qdd
        k1 = f(x, v)
        k2 = f(x + dt / 2 * k1[0], v + dt / 2 * k1[1])
        k3 = f(x + dt / 2 * k2[0], v + dt / 2 * k2[1])
        k4 = f(x + dt * k3[0], v + dt * k3[1])
        x = x + dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        v = v + dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        energies.append(tree.energy("p", x, v))
        speeds.append(np.linalg.norm(v))
    assert np.all(np.diff(energies) <= 1e-12 * energies[0])
    assert np.linalg.norm(x - goal) < 1e-3
    if potential == "soft_norm":  # from rest: d|v|/dt <= k l - d |v|
        assert max(speeds) < k * l / d
    else:
        assert max(speeds) > 3 * k * l / d


def test_ball_obstacles_approach_only_and_moving_balls():
    task = BallObstacles([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]], [0.2, 0.5], a=0.1, b=2.0)
    at_rest = Euclidean(3).state(np.zeros(3), np.zeros(3))
    J, W, b = task.terms(at_rest)
    assert np.all(W == 0.0)  # nothing approaches
    moving = task.resolve({"velocities": [[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]})
    J, W, b = task.terms(at_rest, moving)
    assert W[0] == 1.0 and W[1] == 0.0  # the first ball comes, the second leaves
    assert b[0] > 0.0  # the distance to it is pushed up
    towards = Euclidean(3).state(np.zeros(3), np.array([0.0, 0.5, 0.0]))
    J, W, b = task.terms(towards)
    assert W.tolist() == [0.0, 1.0] and b[1] > 0.0


def test_distance_barrier_on_a_plane_pushes_back_only_while_approaching():
    task = DistanceBarrier(PlaneDistance([0, 0, 1], [0, 0, 0]), a=1.0, b=3.0)
    st = Euclidean(3).state(np.array([0.0, 0.0, 0.1]), np.array([0.0, 0.0, -1.0]))
    J, W, b = task.terms(st)
    assert W[0] == 1.0 and b[0] > 0.0
    J, W, b = task.terms(Euclidean(3).state(st.x, -st.xd))
    assert W[0] == 0.0


# == bad inputs =====================================================================================
def test_bad_inputs_name_the_parameter(model):
    I3 = Identity(Euclidean(3))
    bad = [
        (lambda: OrientationAttractor(Identity(Euclidean(9)), 1.01 * np.eye(3), 1.0), "target"),
        (lambda: OrientationAttractor(Identity(Euclidean(9)), np.diag([1.0, 1.0, -1.0]), 1.0),
         "target"),
        (lambda: OrientationAttractor(Identity(Euclidean(9)), np.eye(3), 1.0).resolve(
            {"target": np.zeros(9)}), "target"),
        (lambda: PlaneDistance([0.0, 0.0, 0.0], [0.0, 0.0, 0.0]), "normal"),
        (lambda: BallDistances([[0.0, 0.0, 0.0]], [-0.1]), "radii"),
        (lambda: BallObstacles([[0.0, 0.0, 0.0]], [-0.1], 1.0, 3.0), "radii"),
        (lambda: BallObstacles([[0.0, 0.0, 0.0]], [0.1, 0.2], 1.0, 3.0), "radius"),
        (lambda: BallObstacles([[0.0, 0.0, 0.0]], [0.1], 1.0, 3.0).resolve(
            {"velocities": [1.0, 2.0]}), "velocities"),
        (lambda: EuclideanAttractor(I3, [0.0, 1.0], 1.0), "goal"),
        (lambda: EuclideanAttractor(I3, np.zeros(3), 1.0).resolve({"goal": [1, 2, 3, 4]}),
         "goal"),
        (lambda: EuclideanAttractor(I3, np.zeros(3), 1.0).resolve({"gaol": [1, 2, 3]}), "gaol"),
        (lambda: EuclideanAttractor(I3, np.zeros(3), 1.0, potential="cubic"), "potential"),
        (lambda: EuclideanAttractor(I3, np.zeros(3), -1.0), "stiffness"),
        (lambda: DistanceBarrier(PlaneDistance([0, 0, 1], [0, 0, 0]), 1.0, 0.0), "b"),
        (lambda: BodyFrame(model.plant, "iiwa_link_7", rotation=2 * np.eye(3)), "rotation"),
        (lambda: BodyFrame(model.plant, "iiwa_link_7", offset=[0.0, np.nan, 0.0]), "offset"),
        (lambda: BodyAxis(model, model.tool, [0.0, 0.0, 0.0]), "axis"),
        (lambda: RobotModel(model.plant, "iiwa_link_7", tool_rotation=np.ones((3, 3))),
         "rotation"),
    ]
    for make, match in bad:
        with pytest.raises(ValueError, match=match):
            make()


def test_an_unknown_frame_lists_available_ones(model):
    with pytest.raises(ValueError, match=r"'iiwa_lnk_7'.*iiwa_link_7"):
        BodyFrame(model.plant, "iiwa_lnk_7")
    with pytest.raises(ValueError, match="nope"):
        BodyFrame(model.plant, "iiwa_link_7", model_instance="nope")
