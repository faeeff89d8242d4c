"""System-level tests of the two LeafSystems, the QP and the closed loop."""

import json
from pathlib import Path

import numpy as np
import pytest
from pydrake.multibody.tree import MultibodyForces
from pydrake.solvers import ClarabelSolver, MathematicalProgram

from drake_pbds.config import load_scenario
from drake_pbds.diagram import build, simulate
from drake_pbds.metrics import compute_metrics
from drake_pbds.qp import InverseDynamicsQp, QpLimits

DIAGRAMS = Path(__file__).resolve().parents[1] / "diagrams"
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
    simulator = sim.simulator()
    simulator.AdvanceTo(0.01)
    assert sim.qp.qp.failures == 0


def test_ports_have_names_and_sizes(paper_sim):
    pbds, qp = paper_sim.pbds, paper_sim.qp
    outs = {pbds.get_output_port(i).get_name(): pbds.get_output_port(i).size()
            for i in range(pbds.num_output_ports())}
    assert outs == {"desired_acceleration": 7, "task_acceleration": 3, "task_jacobian": 21,
                    "task_bias": 3, "task_metric": 9, "task_state": 6}
    assert pbds.get_input_port(0).get_name() == "estimated_state"
    assert pbds.get_input_port(0).size() == 14
    ins = {qp.get_input_port(i).get_name(): qp.get_input_port(i).size()
           for i in range(qp.num_input_ports())}
    assert ins == {"estimated_state": 14, "desired_acceleration": 7, "task_acceleration": 3,
                   "task_jacobian": 21, "task_bias": 3, "task_metric": 9}
    outs = {qp.get_output_port(i).get_name(): qp.get_output_port(i).size()
            for i in range(qp.num_output_ports())}
    assert outs["actuation"] == 7 and outs["qp_acceleration"] == 7 and "diagnostics" in outs


@pytest.mark.parametrize("period", [1e-3, 2e-3])
def test_each_controller_runs_once_per_control_period(period):
    config = load_scenario(PAPER)
    config.control_period = period
    sim = build(config)
    duration = 0.05
    simulate(sim, duration)
    periods = int(round(duration / period))
    # one update per period, plus the initialization update at t = 0
    assert sim.qp.updates == periods + 1
    assert sim.pbds.evaluations == periods + 1


def _dynamics_at(sim, q, v):
    sim.model.set_state(q, v)
    M, h = sim.model.dynamics()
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


def test_active_torque_limit_is_respected_and_optimal(paper_sim):
    lim = paper_sim.limits
    q, v = paper_sim.q0, np.array([0.2, -0.1, 0.1, 0.3, -0.2, 0.1, 0.0])
    M, h = _dynamics_at(paper_sim, q, v)
    qdd_d = np.array([8.0, 8.0, -8.0, 8.0, 8.0, 8.0, 8.0])
    tau_max = lim.tau_max.copy()
    tau_max[1] = 0.5 * abs(M[1] @ qdd_d + h[1])  # make joint 2's limit bind
    limits = QpLimits(tau_max, lim.qdd_max * 10, lim.v_max * 100, lim.q_min - 10,
                      lim.q_max + 10, lim.a_brake * 10)
    qp = InverseDynamicsQp(7, 3, limits, 1e-3, r_weight=0.0,
                           osqp_options={"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 50000})
    sol = qp.solve(M, h, np.zeros((3, 7)), np.zeros(3), qdd_d, np.zeros(3), q, v)
    assert sol.success
    assert np.all(np.abs(sol.tau) <= tau_max)
    assert sol.active[0, 1]
    # reference: the same problem (min |qdd - qdd_d|^2, |M qdd + h| <= tau_max) by Clarabel
    prog = MathematicalProgram()
    x = prog.NewContinuousVariables(7)
    prog.AddQuadraticErrorCost(np.eye(7), qdd_d, x)
    prog.AddLinearConstraint(M, -tau_max - h, tau_max - h, x)
    ref = ClarabelSolver().Solve(prog)
    assert ref.is_success()
    best = np.sum((ref.GetSolution(x) - qdd_d) ** 2)
    ours = np.sum((sol.qdd - qdd_d) ** 2)
    assert ours <= best * (1 + 1e-5) + 1e-9
    assert np.allclose(sol.qdd, ref.GetSolution(x), atol=1e-4)
    # and the torque really is the dynamics of the returned acceleration
    assert np.allclose(M @ sol.qdd + h, sol.tau, atol=1e-5)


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


def test_closed_loop_reaches_goal_on_sphere(closed_loop):
    sim, logs, m, _ = closed_loop
    assert m["duration_s"] == pytest.approx(10.0)
    assert m["goal_distance_final_m"] < 5e-3
    assert m["sphere_deviation_max_m"] < 5e-3
    for axis in "xyz":
        assert m["tracking_rmse_m"][axis] <= 5e-3, axis


def test_closed_loop_avoids_obstacles(closed_loop):
    assert closed_loop[2]["obstacle_clearance_min_m"] > 0.0


def test_closed_loop_respects_limits(closed_loop):
    sim, logs, m, _ = closed_loop
    assert m["torque_ratio_max"] <= 1.0
    assert m["velocity_ratio_max"] <= 1.0
    assert m["joint_limit_margin_min_rad"] > 0.0
    assert m["qp_failures"] == 0 and m["nan_outputs"] == 0 and m["invalid_states"] == 0


def _numbers(d, prefix=""):
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _numbers(v, f"{prefix}{k}.")
        else:
            yield f"{prefix}{k}", v


def test_speedups_leave_the_closed_loop_unchanged(closed_loop):
    """Issue 5: speed-ups leave every closed-loop metric within 1e-6 of
    tests/data/closed_loop_reference.json (see its provenance: retaken once,
    for an intended change of the loop)."""
    _, _, m, name = closed_loop
    reference = json.loads((Path(__file__).parent / "data" / "closed_loop_reference.json")
                           .read_text())[name]
    now = dict(_numbers(m))
    assert set(now) == {key for key, _ in _numbers(reference)}
    for key, value in _numbers(reference):
        assert abs(now[key] - value) <= 1e-6, (key, now[key], value)


def test_disturbance_observer_converges_to_a_constant_torque():
    from drake_pbds.observer import DisturbanceObserver

    rng = np.random.default_rng(1)
    n, dt = 3, 1e-3
    d = np.array([2.0, -1.0, 0.5])  # unmodelled torque
    obs = DisturbanceObserver(n, dt, time_constant=0.02)
    v = np.zeros(n)
    for _ in range(300):  # 15 time constants
        X = rng.normal(size=(n, n))
        M, h = X @ X.T + n * np.eye(n), rng.normal(size=n)
        obs.update(v, M, h)
        tau = rng.normal(size=n)
        obs.applied(tau)
        v = v + dt * np.linalg.solve(M, tau + d - h)  # the true (disturbed) step
    assert np.allclose(obs.update(v, M, h), d, atol=1e-6)
    # each step pairs one measurement with the torque applied after it
    obs.applied(tau)
    with pytest.raises(RuntimeError, match="before update"):
        obs.applied(tau)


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
