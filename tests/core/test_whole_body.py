"""Whole-body avoidance of ball obstacles (drake_pbds.core.whole_body) and the
QP's hard clearance rows: the pairs' distances against the URDF's spheres,
their J and Jdot*v against finite differences, the QP with clearance rows,
and closed loops with a moving obstacle."""

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from pydrake.solvers import ClarabelSolver
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput
from pydrake.trajectories import PiecewisePolynomial

from drake_pbds.core.builder import add_pbds_qp_controller, plant_limits
from drake_pbds.core import (
    DIAGNOSTICS,
    MODELS_ENV,
    ClearanceConstraints,
    Euclidean,
    Identity,
    InverseDynamicsQp,
    ObstacleTrajectorySource,
    PbdsTree,
    QpLimits,
    SceneRobotModel,
    SpringDamper,
    WholeBodyObstacles,
    add_robot,
    make_scene_plant,
)
from drake_pbds.core.whole_body import LOOKAHEAD, ObstaclePairs

URL = "package://drake_models/iiwa_description/urdf/iiwa14_spheres_collision.urdf"
Q0 = np.array([0.0, 0.6, 0.0, -1.2, 0.0, 0.8, 0.0])
TASK = "obstacles"


def _add(plant):
    return add_robot(plant, URL, "base")


@pytest.fixture(scope="module")
def model():
    diagram, plant = make_scene_plant(_add)
    return SceneRobotModel(diagram, plant, "iiwa_link_7")


def _urdf_spheres():
    """(link name, centre in the link frame, radius) of every collision
    sphere, read from the URDF file itself."""
    import os

    path = Path(os.environ[MODELS_ENV]) / re.sub("^package://drake_models/", "", URL)
    out = []
    for link in ET.parse(path).getroot().iter("link"):
        for col in link.iter("collision"):
            sphere = col.find("geometry/sphere")
            if sphere is not None:
                xyz = np.array(col.find("origin").get("xyz").split(), float)
                out.append((link.get("name"), xyz, float(sphere.get("radius"))))
    return out


def _pairs(task, q, v, params, ws):
    ws.set_state(q, v)
    state = Euclidean(7).state(q, v)
    state.robot = ws
    return task.pairs(state, params)


def _random_obstacles(rng, model, q, count):
    """Balls near the arm's spheres at q, moving with random velocities and
    accelerations."""
    ws = model.workspace()
    ws.set_state(q, np.zeros(7))
    geo, plant = model.geometry, model.plant
    s = np.array([plant.CalcPointsPositions(ws.context, geo.frames[b], p, plant.world_frame())[:, 0]
                  for b, p in zip(geo.body, geo.p_BS)])
    centers = s[rng.integers(len(s), size=count)] + rng.normal(scale=0.15, size=(count, 3))
    return dict(centers=centers, radii=rng.uniform(0.02, 0.1, count),
                velocities=rng.normal(scale=0.5, size=(count, 3)),
                accelerations=rng.normal(scale=2.0, size=(count, 3)))


def test_only_movable_collision_spheres_are_pairs(model):
    geo = model.geometry
    assert len(geo) == 12 and geo.sphere.all()  # the base's cylinder is welded: dropped
    assert sorted(geo.radius) == sorted(r for _, _, r in _urdf_spheres())


def test_pair_distances_equal_the_urdf_spheres_world_distances(model):
    """Independent of the code's arithmetic: each URDF sphere's centre put
    in the world by the link's pose, sphere-sphere distances by hand; a
    moving ball is paired from activation + LOOKAHEAD x its speed."""
    rng = np.random.default_rng(0)
    task = WholeBodyObstacles(model, activation=0.25, name=TASK)
    plant = model.plant
    ctx = plant.CreateDefaultContext()
    spheres = _urdf_spheres()
    for _ in range(5):
        q = Q0 + rng.uniform(-0.8, 0.8, 7)
        obs = _random_obstacles(rng, model, q, 6)
        pairs = _pairs(task, q, np.zeros(7), task.resolve(obs), model.workspace())
        plant.SetPositions(ctx, q)
        expected = []
        for j, (c, r, u) in enumerate(zip(obs["centers"], obs["radii"], obs["velocities"])):
            reach = 0.25 + LOOKAHEAD * np.linalg.norm(u)
            for link, xyz, rs in spheres:
                X = plant.EvalBodyPoseInWorld(ctx, plant.GetBodyByName(link))
                d = np.linalg.norm(X.multiply(xyz) - c) - rs - r
                if link != "iiwa_link_0" and d <= reach:
                    expected.append((j, d))
        got = sorted(zip(pairs.obstacle.tolist(), pairs.d.tolist()))
        assert len(got) == len(expected) > 0
        assert np.allclose(np.array(got), np.array(sorted(expected)), atol=1e-12, rtol=0)


def test_pair_jacobians_and_bias_match_finite_differences(model):
    """J by central differences in q (obstacles still); dd and the
    Jdot*v-like term by differences along q + t v, c + t cd + t^2 cdd / 2
    (qdd = 0): d' = dd, d'' = bias."""
    rng = np.random.default_rng(1)
    task = WholeBodyObstacles(model, activation=0.3, name=TASK)
    worst = {"J": 0.0, "dd": 0.0, "bias": 0.0}
    for _ in range(5):
        q = Q0 + rng.uniform(-0.8, 0.8, 7)
        v = rng.normal(scale=0.8, size=7)
        obs = _random_obstacles(rng, model, q, 4)
        ref = _pairs(task, q, v, task.resolve(obs), model.workspace())
        assert len(ref) > 0
        key = list(zip(ref.geometry.tolist(), ref.obstacle.tolist()))

        def d_at(qt, t=0.0, static=False):
            c, cd, cdd = obs["centers"], obs["velocities"], obs["accelerations"]
            moved = dict(obs, centers=c if static else c + t * cd + 0.5 * t * t * cdd,
                         velocities=cd + t * cdd)
            p = task.resolve(dict(moved, activation=1.0))  # every reference pair stays in
            got = _pairs(task, qt, v, p, model.workspace())
            table = dict(zip(zip(got.geometry.tolist(), got.obstacle.tolist()), got.d))
            return np.array([table[k] for k in key])

        h = 1e-6
        J = np.column_stack([(d_at(q + h * e, static=True) - d_at(q - h * e, static=True))
                             / (2 * h) for e in np.eye(7)])
        worst["J"] = max(worst["J"], np.max(np.abs(J - ref.J)) / np.max(np.abs(ref.J)))
        dd = (d_at(q + h * v, h) - d_at(q - h * v, -h)) / (2 * h)
        worst["dd"] = max(worst["dd"], np.max(np.abs(dd - ref.dd)) / np.max(np.abs(ref.dd)))
        h = 1e-4
        ddd = (d_at(q + h * v, h) - 2 * d_at(q) + d_at(q - h * v, -h)) / h ** 2
        worst["bias"] = max(worst["bias"],
                            np.max(np.abs(ddd - ref.bias)) / np.max(np.abs(ref.bias)))
    print("worst relative errors", worst)
    assert worst["J"] < 1e-7 and worst["dd"] < 1e-7 and worst["bias"] < 1e-5, worst


def test_an_obstacle_approaching_the_resting_arm_turns_the_leaf_on(model):
    rng = np.random.default_rng(2)
    task = WholeBodyObstacles(model, activation=0.3, name=TASK)
    obs = _random_obstacles(rng, model, Q0, 1)
    ws = model.workspace()
    ws.set_state(Q0, np.zeros(7))
    state = Euclidean(7).state(Q0, np.zeros(7))
    state.robot = ws
    still = task.resolve(obs | {"velocities": np.zeros((1, 3))})
    _, W, _ = task.terms(state, still)
    assert len(W) > 0 and not W.any()  # at rest: no pair approaches
    pairs = task.pairs(state, still)
    k = int(np.argmin(pairs.d))
    geo, plant = model.geometry, model.plant
    g = pairs.geometry[k]
    s = plant.CalcPointsPositions(ws.context, geo.frames[geo.body[g]], geo.p_BS[g],
                                  plant.world_frame())[:, 0]
    c = obs["centers"][0]
    moving = task.resolve(obs | {"velocities": [0.3 * (s - c) / np.linalg.norm(s - c)]})
    _, W, b = task.terms(state, moving)
    assert W[k] > 0 and b[k] > 0  # approaching: weighted, pushed apart


def test_a_moving_ball_is_paired_from_its_lookahead_distance(model):
    """A ball 0.1 m beyond the activation distance of the arm: no pair at
    rest or with lookahead 0; a pair at 0.5 m/s (0.3 s x 0.5 m/s = 0.15 m
    of lookahead), whichever way it moves."""
    ws = model.workspace()
    ws.set_state(Q0, np.zeros(7))
    geo, plant = model.geometry, model.plant
    s = np.array([plant.CalcPointsPositions(ws.context, geo.frames[b], p, plant.world_frame())
                  [:, 0] for b, p in zip(geo.body, geo.p_BS)])
    far = s[:, 0].argmax()  # the sphere farthest out along +x: nothing else nearer
    centre, radius = s[far] + [geo.radius[far] + 0.15 + 0.1 + 0.05, 0.0, 0.0], 0.05
    for lookahead, velocity, paired in ((0.3, [0.0, 0.0, 0.0], False),
                                        (0.0, [0.5, 0.0, 0.0], False),
                                        (0.3, [0.5, 0.0, 0.0], True),
                                        (0.3, [0.0, -0.5, 0.0], True)):
        task = WholeBodyObstacles(model, activation=0.15, lookahead=lookahead, name=TASK)
        pairs = _pairs(task, Q0, np.zeros(7), task.resolve(dict(
            centers=[centre], radii=[radius], velocities=[velocity])), ws)
        assert (len(pairs) > 0) == paired, (lookahead, velocity)
        if paired:
            assert pairs.d.min() == pytest.approx(0.25, abs=1e-9)


def test_accumulate_adds_the_pairs_terms(model):
    """The leaf's accumulate is its terms summed into Eq. 8 (and nothing
    without a pair)."""
    rng = np.random.default_rng(4)
    task = WholeBodyObstacles(model, activation=0.3, name=TASK)
    params = task.resolve(_random_obstacles(rng, model, Q0, 4))
    for trial in range(4):
        q, v = Q0 + rng.normal(0.0, 0.1, 7), rng.normal(size=7)
        ws = model.workspace()
        ws.set_state(q, v)
        state = Euclidean(7).state(q, v)
        state.robot = ws
        J, W, b = task.terms(state, params)
        A0, B0 = rng.normal(size=(7, 7)), rng.normal(size=7)
        A, B = A0.copy(), B0.copy()
        task.accumulate(A, B, state, params)
        np.testing.assert_allclose(A, A0 + J.T @ (W[:, None] * J), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(B, B0 + J.T @ (W * b), rtol=1e-12, atol=1e-12)
    far = task.resolve(dict(centers=[[5.0, 0, 0]], radii=[0.1]))
    A = np.zeros((7, 7))
    task.accumulate(A, np.zeros(7), state, far)
    assert not A.any()


def test_far_obstacles_add_no_pair(model):
    task = WholeBodyObstacles(model, activation=0.2, name=TASK)
    far = task.resolve(dict(centers=[[5.0, 0, 0], [0, 5.0, 1.0]], radii=[0.1, 0.3]))
    pairs = _pairs(task, Q0, np.zeros(7), far, model.workspace())
    assert len(pairs) == 0 and pairs.J.shape == (0, 7)


# -- the QP with clearance rows --------------------------------------------------------
def _qp_problem(rng, n=7, P=5):
    X = rng.normal(size=(n, n))
    M = X @ X.T + n * np.eye(n)
    h = rng.normal(size=n)
    pairs = ObstaclePairs(np.arange(P), np.zeros(P, int), rng.uniform(0.0, 0.1, P),
                          rng.normal(size=P), rng.normal(size=(P, n)), rng.normal(size=P))
    return M, h, pairs


def test_qp_clearance_rows_hold_at_the_solution_and_match_clarabel():
    rng = np.random.default_rng(3)
    n = 7
    lim = QpLimits(np.full(n, 1e3), np.full(n, 50.0), np.full(n, 5.0), np.full(n, -3.0),
                   np.full(n, 3.0), np.full(n, 25.0))
    cfg = ClearanceConstraints(TASK, k1=20.0, k2=100.0, d_min=0.02, max_pairs=8)
    tight = {"eps_abs": 1e-9, "eps_rel": 1e-9}
    qp = InverseDynamicsQp(n, 3, lim, 1e-3, osqp_options=tight, clearance=cfg)
    plain = InverseDynamicsQp(n, 3, lim, 1e-3, osqp_options=tight)
    binding = 0
    for _ in range(5):
        M, h, pairs = _qp_problem(rng)
        q, v = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)
        J, jdv, xdd = rng.normal(size=(3, n)), rng.normal(size=3), rng.normal(size=3)
        qdd_d = rng.normal(scale=5.0, size=n)
        args = (M, h, J, jdv, qdd_d, xdd, q, v)
        sol = qp.solve(*args, pairs=pairs)
        assert sol.success and sol.clearance_rows == 5
        lb = -cfg.k1 * pairs.dd - cfg.k2 * (pairs.d - cfg.d_min) - pairs.bias
        assert np.all(pairs.J @ sol.qdd >= lb - 1e-6)
        binding += int(np.sum(np.abs(pairs.J @ sol.qdd - lb) < 1e-5))
        # the same program (coefficients as OSQP had them) by an interior-point solver
        other = ClarabelSolver().Solve(qp.prog)
        assert other.is_success()
        assert np.allclose(other.GetSolution(qp.qdd), sol.qdd, atol=1e-5)
        # no pair: the rows are relaxed and the solution is the plain QP's
        free = qp.solve(*args, pairs=None)
        ref = plain.solve(*args)
        assert free.clearance_rows == 0
        assert np.allclose(free.qdd, ref.qdd, atol=1e-6)
    assert binding > 0  # the rows did constrain something


def test_more_pairs_than_rows_keep_the_nearest():
    rng = np.random.default_rng(4)
    n = 7
    lim = QpLimits(np.full(n, 1e3), np.full(n, 50.0), np.full(n, 5.0), np.full(n, -3.0),
                   np.full(n, 3.0), np.full(n, 25.0))
    qp = InverseDynamicsQp(n, 3, lim, 1e-3, clearance=ClearanceConstraints(TASK, max_pairs=3))
    M, h, pairs = _qp_problem(rng, P=6)
    sol = qp.solve(M, h, np.zeros((3, n)), np.zeros(3), np.zeros(n), np.zeros(3),
                   np.zeros(n), np.zeros(n), pairs=pairs)
    assert sol.clearance_rows == 3
    used = {tuple(row) for row in np.round(qp._cbf.GetDenseA(), 12)}
    nearest = np.argsort(pairs.d)[:3]
    assert used == {tuple(row) for row in np.round(pairs.J[nearest], 12)}


# -- closed loops ----------------------------------------------------------------------
def _closed_loop(speed, a, weight, clearance):
    """A resting iiwa (posture spring-damper, the tracked node its joints)
    and a 0.1 m ball crossing its elbow along +y, 3 cm above its centre;
    returns the independent minimum clearance over the run and the QP's
    diagnostics log."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(MultibodyPlant(1e-3))  # no geometry: the ball never touches
    robot = _add(plant)
    plant.Finalize()
    diagram, cplant = make_scene_plant(_add)
    model = SceneRobotModel(diagram, cplant, "iiwa_link_7")
    tree = PbdsTree(Euclidean(7), "q")
    tree.add_task("q", SpringDamper(Identity(Euclidean(7)), 25.0, 10.0, 1.0, target=Q0,
                                    name="posture"))
    tree.add_task("q", WholeBodyObstacles(model, activation=0.2, a=a, weight=weight, name=TASK))
    ctrl = add_pbds_qp_controller(builder, model, tree, plant_limits(cplant, 10.0), 1e-3,
                                  tracked_node="q", plant=plant, model_instance=robot,
                                  clearance=clearance, initial_q=Q0)
    geo = model.geometry
    ctx = cplant.CreateDefaultContext()

    def centres(q):
        cplant.SetPositions(ctx, q)
        return np.array([cplant.CalcPointsPositions(ctx, geo.frames[b], p,
                                                    cplant.world_frame())[:, 0]
                         for b, p in zip(geo.body, geo.p_BS)])

    elbow = centres(Q0)[int(np.flatnonzero(geo.body == cplant.GetBodyByName(
        "iiwa_link_4").index())[-1])]
    start = elbow + [0.0, -0.4, 0.03]
    duration = 0.8 / speed
    path = PiecewisePolynomial.FirstOrderHold([0.0, duration],
                                              np.column_stack([start, start + [0, 0.8, 0]]))
    source = builder.AddSystem(ObstacleTrajectorySource(TASK, [0.1], path))
    builder.Connect(source.get_output_port(), ctrl.task_parameters_input)
    states = LogVectorOutput(plant.get_state_output_port(robot), builder, 1e-3)
    diag = LogVectorOutput(ctrl.diagnostics_output, builder, 1e-3)
    sim = Simulator(builder.Build())
    plant.SetPositions(plant.GetMyMutableContextFromRoot(sim.get_mutable_context()), robot, Q0)
    sim.Initialize()
    sim.AdvanceTo(duration)
    log = states.FindLog(sim.get_context())
    clearance_min = min(
        np.min(np.linalg.norm(centres(x[:7]) - path.value(t)[:, 0], axis=1) - geo.radius) - 0.1
        for t, x in zip(log.sample_times(), log.data().T))
    return clearance_min, diag.FindLog(sim.get_context()).data().T


@pytest.mark.slow
def test_a_ball_approaching_the_resting_arm_is_avoided_without_contact():
    clearance, diag = _closed_loop(0.3, a=1.0, weight=1.0, clearance=None)
    print(f"min clearance {clearance:.4f} m")
    assert clearance > 0.0
    assert diag[-1, DIAGNOSTICS.index("failures")] == 0


@pytest.mark.slow
def test_the_clearance_rows_hold_where_the_metric_alone_fails():
    """A weak metric (a = 1e-4, w = 1e-3) lets a 0.5 m/s ball into the
    elbow; the same with the QP's clearance rows keeps d >= d_min."""
    weak = dict(speed=0.5, a=1e-4, weight=1e-3)
    alone, _ = _closed_loop(**weak, clearance=None)
    cfg = ClearanceConstraints(TASK, k1=20.0, k2=100.0, d_min=0.02, max_pairs=16)
    held, diag = _closed_loop(**weak, clearance=cfg)
    print(f"min clearance: metric alone {alone:.4f} m, with clearance rows {held:.4f} m")
    assert alone < 0.0
    assert held >= cfg.d_min - 1e-3
    assert diag[-1, DIAGNOSTICS.index("failures")] == 0
    assert diag[:, DIAGNOSTICS.index("clearance_rows")].max() > 0
