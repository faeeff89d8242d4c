"""System-level tests of the two LeafSystems (each alone, with fixed
inputs, against hand-computed values and Drake's inverse dynamics), the QP
and the closed loop of the paper's files."""

import json
from pathlib import Path

import numpy as np
import pytest
from pydrake.multibody.tree import JacobianWrtVariable, MultibodyForces
from pydrake.solvers import ClarabelSolver, MathematicalProgram

from drake_pbds.scenario.config import load_scenario
from drake_pbds.core import Euclidean
from drake_pbds.core import DisturbanceObserver
from drake_pbds.core import InverseDynamicsQp, QpLimits
from drake_pbds.core import ToolPosition
from drake_pbds.core import DIAGNOSTICS, PbdsController, QpInverseDynamicsController
from drake_pbds.core import Identity
from drake_pbds.core import SpringDamper
from drake_pbds.core import PbdsTree
from drake_pbds.scenario.diagram import build, simulate
from drake_pbds.analysis.metrics import compute_metrics

DIAGRAMS = Path(__file__).resolve().parents[2] / "diagrams"
PAPER = DIAGRAMS / "iiwa_sphere_obstacles.yaml"


@pytest.fixture(scope="module")
def paper_sim():
    return build(load_scenario(PAPER))


def test_yaml_osqp_settings_reach_the_solver_with_their_types(tmp_path):
    """YAML configs give every qp.osqp value as a float; OSQP rejects 4000.0
    for an integer setting, so those must reach it as integers."""
    f = tmp_path / "osqp.yaml"
    f.write_text(PAPER.read_text() + "qp:\n  osqp: {max_iter: 4000, scaling: 5, rho: 1}\n")
    sim = build(load_scenario(f))
    options = sim.qp.qp._options.options["OSQP"]
    assert options["max_iter"] == 4000 and type(options["max_iter"]) is int
    assert options["scaling"] == 5 and type(options["scaling"]) is int
    assert options["rho"] == 1.0 and type(options["rho"]) is float
    _, logs = simulate(sim, 0.01)
    assert logs["diagnostics"][-1, DIAGNOSTICS.index("failures")] == 0


@pytest.mark.parametrize("period", [1e-3, 2e-3])
def test_each_controller_runs_once_per_control_period(period, monkeypatch):
    config = load_scenario(PAPER)
    config.control_period = period
    sim = build(config)
    calls = {"tree": 0, "qp": 0}

    def counted(key, fn):
        def wrapper(*args, **kwargs):
            calls[key] += 1
            return fn(*args, **kwargs)
        return wrapper

    monkeypatch.setattr(sim.pbds.tree, "evaluate", counted("tree", sim.pbds.tree.evaluate))
    monkeypatch.setattr(sim.qp.qp, "solve", counted("qp", sim.qp.qp.solve))
    duration = 0.05
    simulate(sim, duration)
    periods = int(round(duration / period))
    # one update per period, plus the initialization update at t = 0 and
    # simulate's warm-up step (in a scratch Context) before the loop
    assert calls == {"tree": periods + 2, "qp": periods + 2}


def _dynamics_at(sim, q, v):
    ws = sim.model.workspace()
    ws.set_state(q, v)
    M, h = ws.dynamics()
    return M.copy(), h.copy()


def _drake_inverse_dynamics(sim, q, v, vdot):
    plant = sim.model.plant
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, q)
    plant.SetVelocities(ctx, v)
    forces = MultibodyForces(plant)
    plant.CalcForceElementsContribution(ctx, forces)  # gravity
    return plant.CalcInverseDynamics(ctx, vdot, forces)


def test_qp_torque_equals_drake_inverse_dynamics(paper_sim):
    rng = np.random.default_rng(0)
    lim = paper_sim.limits
    big = QpLimits(lim.tau_max * 1e3, lim.qdd_max * 1e3, lim.v_max * 1e3,
                   lim.q_min - 10, lim.q_max + 10, lim.a_brake * 1e3)
    qp = InverseDynamicsQp(7, 3, big, 1e-3, q_weight=1.0, r_weight=0.0, slack_weight=1.0,
                           osqp_options={"eps_abs": 1e-8, "eps_rel": 1e-8})
    for _ in range(5):
        q = paper_sim.q0 + rng.uniform(-0.3, 0.3, 7)
        v = rng.uniform(-0.5, 0.5, 7)
        qdd_d = rng.uniform(-2, 2, 7)
        M, h = _dynamics_at(paper_sim, q, v)
        # no task constraint: J = 0 and a zero right-hand side
        sol = qp.solve(M, h, np.zeros((3, 7)), np.zeros(3), qdd_d, np.zeros(3), q, v)
        assert sol.success and not sol.active.any()
        tau_id = _drake_inverse_dynamics(paper_sim, q, v, qdd_d)
        assert np.linalg.norm(sol.tau - tau_id) <= 1e-6 * np.linalg.norm(tau_id)
        assert np.allclose(sol.qdd, qdd_d, atol=1e-6)


def test_viable_position_bounds_stop_before_the_limit():
    n = 1
    lim = QpLimits([100.0], [10.0], [2.0], [-1.0], [1.0], [5.0])
    qp = InverseDynamicsQp(n, 1, lim, 1e-3)
    q, v, dt = np.array([0.0]), np.array([1.9]), 1e-3
    for _ in range(3000):  # push towards q_max as hard as allowed
        lo, hi, _ = qp.acceleration_bounds(q, v)
        assert lo[0] <= hi[0]
        v = v + dt * hi
        q = q + dt * v
        assert q[0] <= 1.0 and abs(v[0]) <= 2.0 + 1e-12
    assert q[0] > 0.99  # it does get close: the bound is not needlessly conservative


@pytest.mark.parametrize("kind, q, v", [
    ("acceleration", [0.0, 0.0], [0.0, 0.0]),
    ("velocity", [0.0, 0.0], [1.999, -1.999]),    # 1 mm/s under v_max (backed off 0.1 %)
    ("position", [0.999, -0.999], [0.1, -0.1]),   # must brake now to stop at the limit
])
def test_active_limit_kind_is_the_one_that_binds(kind, q, v):
    """Joint 1 is pushed up, joint 2 down: each sits on the bound of ``kind``
    on its side, and exactly that kind is flagged."""
    lim = QpLimits([1e3, 1e3], [10.0, 10.0], [2.0, 2.0], [-1.0, -1.0], [1.0, 1.0], [5.0, 5.0])
    qp = InverseDynamicsQp(2, 1, lim, 1e-3, r_weight=0.0,
                           osqp_options={"eps_abs": 1e-9, "eps_rel": 1e-9})
    q, v = np.array(q), np.array(v)
    sol = qp.solve(np.eye(2), np.zeros(2), np.zeros((1, 2)), np.zeros(1),
                   np.array([100.0, -100.0]), np.zeros(1), q, v)
    lo, hi, _ = qp.acceleration_bounds(q, v)
    assert sol.success and np.allclose(sol.qdd, [hi[0], lo[1]], atol=1e-6)
    expected = np.zeros((4, 2), bool)
    expected[1 + ("acceleration", "velocity", "position").index(kind)] = True
    assert np.array_equal(sol.active, expected), sol.active


CLOSED_LOOP = ["iiwa_sphere_obstacles.yaml", "iiwa_sphere_three_obstacles.yaml"]


@pytest.fixture(scope="module", params=CLOSED_LOOP)
def closed_loop(request):
    sim = build(load_scenario(DIAGRAMS / request.param))
    _, logs = simulate(sim)
    return sim, logs, compute_metrics(sim, logs), request.param


@pytest.mark.slow
def test_closed_loop_reaches_goal_on_sphere(closed_loop):
    sim, logs, m, _ = closed_loop
    assert m["duration_s"] == pytest.approx(10.0)
    assert m["goal_distance_final_m"] < 5e-3
    assert m["sphere_deviation_max_m"] < 5e-3
    for axis in "xyz":
        assert m["tracking_rmse_m"][axis] <= 5e-3, axis


@pytest.mark.slow
def test_closed_loop_avoids_obstacles(closed_loop):
    assert closed_loop[2]["obstacle_clearance_min_m"] > 0.0


@pytest.mark.slow
def test_closed_loop_respects_limits(closed_loop):
    sim, logs, m, _ = closed_loop
    assert m["torque_ratio_max"] <= 1.0
    assert m["velocity_ratio_max"] <= 1.0
    assert m["joint_limit_margin_min_rad"] > 0.0
    assert m["qp_failures"] == 0 and m["nan_outputs"] == 0 and m["invalid_states"] == 0


# the figures the regression check pins (the bars above are the physics)
REGRESSION = ("goal_distance_final_m", "tracking_rmse_m.y", "torque_ratio_max")


@pytest.mark.slow
def test_closed_loop_figures_did_not_move(closed_loop):
    """A narrow regression check: three figures of each paper file stay
    within 1e-6 of tests/data/closed_loop_reference.json (OSQP's tolerance
    moves them by ~1e-7; an intended change of the loop retakes the file)."""
    _, _, m, name = closed_loop
    reference = json.loads((Path(__file__).resolve().parents[1] / "data" / "closed_loop_reference.json")
                           .read_text())[name]
    for key in REGRESSION:
        now, ref = m, reference
        for part in key.split("."):
            now, ref = now[part], ref[part]
        assert abs(now - ref) <= 1e-6, (key, now, ref)


def test_disturbance_observer_converges_to_a_constant_torque():
    rng = np.random.default_rng(1)
    n, dt = 3, 1e-3
    d = np.array([2.0, -1.0, 0.5])  # unmodelled torque
    obs = DisturbanceObserver(n, dt, time_constant=0.02)
    memory = obs.initial()
    v = np.zeros(n)
    for _ in range(300):  # 15 time constants
        X = rng.normal(size=(n, n))
        M, h = X @ X.T + n * np.eye(n), rng.normal(size=n)
        estimate = obs.estimate(memory, v, M, h)
        tau = rng.normal(size=n)
        obs.remember(memory, estimate, v, M, h, tau)
        v = v + dt * np.linalg.solve(M, tau + d - h)  # the true (disturbed) step
    assert np.allclose(obs.estimate(memory, v, M, h), d, atol=1e-6)
    # after an invalid step the estimate is kept but not updated from it
    obs.forget(memory)
    assert np.array_equal(obs.estimate(memory, v + 1.0, M, h), memory[:n])


def test_limits_reject_braking_beyond_the_acceleration_limit():
    n = 2
    with pytest.raises(ValueError, match="a_brake"):
        QpLimits(np.ones(n), np.ones(n), np.ones(n), -np.ones(n), np.ones(n), 2 * np.ones(n))


def test_obstacle_gaps_are_geodesic_distances_to_the_boundaries(paper_sim):
    geo = paper_sim.geometry
    rng = np.random.default_rng(2)
    pts = geo.sphere.center + rng.normal(size=(20, 3)) * 0.4  # off the sphere too
    gaps = geo.obstacle_gaps(pts)
    for p, row in zip(pts, gaps):
        for c, rho, g in zip(geo.obstacle_centers, geo.obstacle_radii, row):
            assert g == pytest.approx(geo.sphere.geodesic_distance(p, c) - rho, abs=1e-12)
    assert geo.clearance(pts) == pytest.approx(gaps.min())
    assert geo.clearance(geo.obstacle_centers) == pytest.approx(-geo.obstacle_radii.max())


# -- each LeafSystem alone, inputs fixed ------------------------------------------------
def _drake_tool(plant, q, v, offset):
    """Tool point, translational Jacobian and bias from Drake directly."""
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, q)
    plant.SetVelocities(ctx, v)
    frame, W = plant.GetFrameByName("iiwa_link_7"), plant.world_frame()
    p = plant.CalcPointsPositions(ctx, frame, offset, W)[:, 0]
    J = plant.CalcJacobianTranslationalVelocity(ctx, JacobianWrtVariable.kV, frame, offset, W, W)
    a = plant.CalcBiasTranslationalAcceleration(ctx, JacobianWrtVariable.kV, frame, offset,
                                                W, W)[:, 0]
    return p, J, a


def test_pbds_block_alone_matches_the_hand_computed_two_task_tree(paper_sim):
    """A spring-damper on the tool point and one on the joints: Eq. 8 by hand
    from Drake's own kinematics, against every output port."""
    model = paper_sim.model
    rng = np.random.default_rng(3)
    q = paper_sim.q0 + rng.uniform(-0.2, 0.2, 7)
    v = rng.uniform(-0.5, 0.5, 7)
    p_goal, q_rest = np.array([0.5, 0.1, 0.7]), paper_sim.q0
    (k1, d1, w1), (k2, d2, w2) = (30.0, 4.0, 5.0), (2.0, 3.0, 0.5)
    tree = PbdsTree(Euclidean(7), "q")
    tree.add_node("ee", "q", ToolPosition(model))
    tree.add_task("ee", SpringDamper(Identity(Euclidean(3)), k1, d1, w1, target=p_goal,
                                     name="reach"))
    tree.add_task("q", SpringDamper(Identity(Euclidean(7)), k2, d2, w2, target=q_rest,
                                    name="posture"))
    pbds = PbdsController(model, tree, "ee")
    ctx = pbds.CreateDefaultContext()
    pbds.GetInputPort("estimated_state").FixValue(ctx, np.concatenate([q, v]))

    p, J, a = _drake_tool(model.plant, q, v, model.tool.offset)
    b1 = -k1 * (p - p_goal) - d1 * (J @ v) - a
    b2 = -k2 * (q - q_rest) - d2 * v
    qdd = np.linalg.solve(w1 * J.T @ J + w2 * np.eye(7), w1 * J.T @ b1 + w2 * b2)
    out = {name: pbds.GetOutputPort(name).Eval(ctx) for name in (
        "desired_acceleration", "task_acceleration", "task_jacobian", "task_bias",
        "task_metric", "task_state")}
    assert np.allclose(out["desired_acceleration"], qdd, rtol=1e-9, atol=1e-9)
    assert np.allclose(out["task_acceleration"], -k1 * (p - p_goal) - d1 * (J @ v), atol=1e-9)
    assert np.allclose(out["task_jacobian"].reshape(3, 7), J, atol=1e-12)
    assert np.allclose(out["task_bias"], a, atol=1e-12)
    assert np.allclose(out["task_metric"].reshape(3, 3), w1 * np.eye(3), atol=1e-12)
    assert np.allclose(out["task_state"], np.concatenate([p, J @ v]), atol=1e-12)


def _qp_block(sim, r_weight=0.0, slack_weight=1.0, limits=None):
    lim = sim.limits
    loose = QpLimits(lim.tau_max * 1e3, lim.qdd_max * 1e3, lim.v_max * 1e3, lim.q_min - 10,
                     lim.q_max + 10, lim.a_brake * 1e3)
    qp = InverseDynamicsQp(7, 3, limits or loose, 1e-3, q_weight=1.0, r_weight=r_weight,
                           slack_weight=slack_weight,
                           osqp_options={"eps_abs": 1e-10, "eps_rel": 1e-10, "max_iter": 100000})
    block = QpInverseDynamicsController(sim.model, qp, 1e-3)
    return block, block.CreateDefaultContext()


def _fix_and_update(block, ctx, q, v, qdd_d, J=np.zeros((3, 7)), jdv=np.zeros(3),
                    xdd_d=np.zeros(3), metric=None):
    for name, value in (("estimated_state", np.concatenate([q, v])),
                        ("desired_acceleration", qdd_d), ("task_acceleration", xdd_d),
                        ("task_jacobian", J.reshape(-1)), ("task_bias", jdv)):
        block.GetInputPort(name).FixValue(ctx, value)
    if metric is not None:
        block.GetInputPort("task_metric").FixValue(ctx, metric.reshape(-1))
    values = block.EvalUniquePeriodicDiscreteUpdate(ctx)
    tau, qdd = values.get_vector(0).get_value(), values.get_vector(1).get_value()
    diag = values.get_vector(3).get_value()
    return tau.copy(), qdd.copy(), diag.copy()


def test_qp_block_alone_with_a_torque_weight_equals_drake_inverse_dynamics(paper_sim):
    """R > 0, nothing bound: the optimum of |qdd - qdd_d|^2 + r |tau|^2 with
    tau = M qdd + h is (I + r M M) qdd = qdd_d - r M h; its torque is
    Drake's CalcInverseDynamics of that qdd."""
    r = 1e-3
    block, ctx = _qp_block(paper_sim, r_weight=r)
    rng = np.random.default_rng(4)
    q = paper_sim.q0 + rng.uniform(-0.3, 0.3, 7)
    v = rng.uniform(-0.5, 0.5, 7)
    qdd_d = rng.uniform(-3, 3, 7)
    tau, qdd, diag = _fix_and_update(block, ctx, q, v, qdd_d)
    M, h = _dynamics_at(paper_sim, q, v)
    expected = np.linalg.solve(np.eye(7) + r * M @ M, qdd_d - r * M @ h)
    assert diag[DIAGNOSTICS.index("success")] == 1.0
    assert np.allclose(qdd, expected, atol=1e-6)
    assert not np.allclose(qdd, qdd_d, atol=1e-3)  # the torque weight did act
    tau_id = _drake_inverse_dynamics(paper_sim, q, v, qdd)
    assert np.allclose(tau, tau_id, rtol=1e-6, atol=1e-6)


def test_qp_block_alone_with_a_torque_limit_set_in_its_context_is_optimal(paper_sim):
    """A torque limit cut through the block's Context parameter binds, and
    the block's answer is the optimum Clarabel finds for the same problem."""
    block, ctx = _qp_block(paper_sim)
    q, v = paper_sim.q0, np.array([0.2, -0.1, 0.1, 0.3, -0.2, 0.1, 0.0])
    qdd_d = np.array([8.0, 8.0, -8.0, 8.0, 8.0, 8.0, 8.0])
    M, h = _dynamics_at(paper_sim, q, v)
    loose = block.limits(ctx)
    tau_max = loose.tau_max.copy()
    tau_max[1] = 0.5 * abs(M[1] @ qdd_d + h[1])
    block.set_limits(ctx, QpLimits(tau_max, loose.qdd_max, loose.v_max, loose.q_min,
                                   loose.q_max, loose.a_brake))
    tau, qdd, diag = _fix_and_update(block, ctx, q, v, qdd_d)
    assert np.all(np.abs(tau) <= tau_max)
    assert int(diag[DIAGNOSTICS.index("torque_active")]) == 1 << 1  # joint 2, only
    prog = MathematicalProgram()
    x = prog.NewContinuousVariables(7)
    prog.AddQuadraticErrorCost(np.eye(7), qdd_d, x)
    prog.AddLinearConstraint(M, -tau_max - h, tau_max - h, x)
    ref = ClarabelSolver().Solve(prog)
    assert ref.is_success()
    assert np.allclose(qdd, ref.GetSolution(x), atol=1e-4)
    assert np.allclose(tau, _drake_inverse_dynamics(paper_sim, q, v, qdd), atol=1e-5)


def test_qp_block_weighs_the_slack_in_the_task_metric(paper_sim):
    """min |qdd - qdd_d|^2 + w xi^T S xi, J qdd + xi = r: the optimum is
    (I + w J^T S J) qdd = qdd_d + w J^T S r, and an anisotropic S gives
    another answer than I."""
    w = 10.0
    block, ctx = _qp_block(paper_sim, slack_weight=w)
    rng = np.random.default_rng(5)
    q, v = paper_sim.q0, np.zeros(7)
    qdd_d = rng.uniform(-2, 2, 7)
    J = rng.normal(size=(3, 7))
    jdv, xdd_d = rng.normal(size=3), rng.normal(size=3)
    r = xdd_d - jdv
    answers = []
    for S in (np.diag([1.0, 30.0, 0.1]), np.eye(3)):
        _, qdd, diag = _fix_and_update(block, ctx, q, v, qdd_d, J, jdv, xdd_d, metric=S)
        expected = np.linalg.solve(np.eye(7) + w * J.T @ S @ J, qdd_d + w * J.T @ S @ r)
        assert diag[DIAGNOSTICS.index("success")] == 1.0
        assert np.allclose(qdd, expected, atol=1e-6)
        answers.append(qdd)
    assert np.linalg.norm(answers[0] - answers[1]) > 1e-2
