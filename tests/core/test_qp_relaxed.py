"""The clearance rows under saturation (drake_pbds.core.qp, "Clearance";
drake_pbds.core.qp_relaxed): a row the acceleration box cannot meet is
relaxed by the least slack, the limits are kept, and the step says so."""

import numpy as np
from pydrake.solvers import ClarabelSolver, MathematicalProgram

from drake_pbds.core.qp import ClearanceConstraints, InverseDynamicsQp, QpLimits
from drake_pbds.core.whole_body import ObstaclePairs

N, TASK = 7, 3


def _qp():
    limits = QpLimits(np.full(N, 1e3), np.full(N, 10.0), np.full(N, 1.0), -np.full(N, 2.5),
                      np.full(N, 2.5), np.full(N, 5.0))
    return InverseDynamicsQp(N, TASK, limits, 1e-3, slack_weight=1e4,
                             clearance=ClearanceConstraints("balls"))


def _instance(rng):
    X = rng.normal(size=(N, N))
    Y = rng.normal(size=(TASK, TASK))
    # joints 1-3 at their velocity limit: the box lets them only slow down
    v = np.array([0.9995, 0.9995, -0.9995, 0.2, -0.1, 0.3, 0.0])
    return dict(M=np.asfortranarray(0.1 * X @ X.T + 0.5 * np.eye(N)), h=rng.normal(size=N),
                J=rng.normal(size=(TASK, N)), Jdot_qd=rng.normal(size=TASK),
                qdd_d=rng.normal(size=N), xdd_d=rng.normal(size=TASK), q=np.zeros(N), v=v,
                task_metric=Y @ Y.T)


def _pairs(qp, x, J, shortfall):
    """Pairs whose rows ask ``shortfall`` more than the box's best J_d qdd."""
    lo, hi, _ = qp.acceleration_bounds(x["q"], x["v"])
    cap = np.maximum(J * lo, J * hi).sum(axis=1)
    c = qp.clearance
    d, dd = np.full(len(J), 0.021), np.full(len(J), -0.3)
    bias = -c.k1 * dd - c.k2 * (d - c.d_min) - (cap + shortfall)
    return ObstaclePairs(np.arange(len(J)), np.arange(len(J)), d, dd, J, bias), lo, hi


def _least_slack(J, lb, lo, hi, M, h, tau_max):
    """min s s.t. J qdd + s >= lb, the box and the torque rows (Clarabel)."""
    prog = MathematicalProgram()
    qdd, s = prog.NewContinuousVariables(N), prog.NewContinuousVariables(1)
    prog.AddLinearCost([1.0], 0.0, s)
    prog.AddBoundingBoxConstraint(lo, hi, qdd)
    prog.AddLinearConstraint(M, -tau_max - h, tau_max - h, qdd)
    prog.AddLinearConstraint(np.hstack([J, np.ones((len(J), 1))]), lb,
                             np.full(len(J), np.inf), np.concatenate([qdd, s]))
    res = ClarabelSolver().Solve(prog)
    assert res.is_success()
    return res.GetSolution(s)[0]


def test_a_row_the_box_cannot_meet_is_relaxed_by_the_least_slack_within_the_limits():
    rng = np.random.default_rng(3)
    qp, x = _qp(), _instance(rng)
    J = rng.normal(size=(2, N))
    pairs, lo, hi = _pairs(qp, x, J, np.array([0.5, -3.0]))  # the first cannot be met
    sol = qp.solve(**x, pairs=pairs)
    assert sol.success and not sol.fallback and sol.clearance_rows == 2
    c = qp.clearance
    lb = -c.k1 * pairs.dd - c.k2 * (pairs.d - c.d_min) - pairs.bias
    least = _least_slack(J, lb, lo, hi, x["M"], x["h"], qp.limits.tau_max)
    assert least > 0.4
    assert abs(sol.clearance_slack - least) < 2e-3
    # the limits hold: the box (velocity bounds included) and the torques
    # (to OSQP's tolerance, ~1e-3 rad/s^2, which VELOCITY_MARGIN covers)
    assert np.all(sol.qdd >= lo - 1e-3) and np.all(sol.qdd <= hi + 1e-3)
    assert np.all(np.abs(sol.tau) <= qp.limits.tau_max)
    # every row is met but for the one slack (shared: the rows' worst shortfall)
    assert np.all(J @ sol.qdd >= lb - sol.clearance_slack - 1e-3)


def test_rows_the_box_can_meet_stay_hard_and_report_no_slack():
    rng = np.random.default_rng(4)
    qp, x = _qp(), _instance(rng)
    J = rng.normal(size=(2, N))
    pairs, _, _ = _pairs(qp, x, J, np.array([-6.0, -8.0]))
    sol = qp.solve(**x, pairs=pairs)
    assert sol.success and not sol.fallback and sol.clearance_slack == 0.0
    c = qp.clearance
    lb = -c.k1 * pairs.dd - c.k2 * (pairs.d - c.d_min) - pairs.bias
    assert np.all(J @ sol.qdd >= lb - 1e-4)


# -- the box the torque limits cannot meet ---------------------------------------------------
def _least_box_slack(lo, hi, M, h, tau_max):
    """min |e|^2 s.t. lo - e <= qdd <= hi + e, e >= 0 and the torque rows (Clarabel)."""
    prog = MathematicalProgram()
    qdd, e = prog.NewContinuousVariables(N), prog.NewContinuousVariables(N)
    prog.AddQuadraticCost(np.eye(N), np.zeros(N), e, is_convex=True)
    prog.AddBoundingBoxConstraint(0.0, np.inf, e)
    prog.AddLinearConstraint(np.hstack([np.eye(N), np.eye(N)]), lo, np.full(N, np.inf),
                             np.concatenate([qdd, e]))
    prog.AddLinearConstraint(np.hstack([np.eye(N), -np.eye(N)]), np.full(N, -np.inf), hi,
                             np.concatenate([qdd, e]))
    prog.AddLinearConstraint(M, -tau_max - h, tau_max - h, qdd)
    res = ClarabelSolver().Solve(prog)
    assert res.is_success()
    return res.GetSolution(e)


def _unholdable(rng, qp):
    """Joints 1-3 at their velocity bound, and a bias torque on joint 1 that
    its torque limit cannot hold: the box and the torque rows do not meet."""
    x = _instance(rng)
    x["h"] = x["h"].copy()
    x["h"][0] = -2.5 * qp.limits.tau_max[0]  # pushes joint 1 on, beyond its torque limit
    return x


def _torque_limited_qp(tau_max=20.0):
    limits = QpLimits(np.full(N, tau_max), np.full(N, 10.0), np.full(N, 1.0),
                      -np.full(N, 2.5), np.full(N, 2.5), np.full(N, 5.0))
    return InverseDynamicsQp(N, TASK, limits, 1e-3, slack_weight=1e4,
                             clearance=ClearanceConstraints("balls"))


def test_a_box_the_torques_cannot_meet_gives_by_its_least_slack_and_the_torques_hold():
    rng = np.random.default_rng(5)
    qp = _torque_limited_qp()
    x = _unholdable(rng, qp)
    lo, hi, _ = qp.acceleration_bounds(x["q"], x["v"])
    least = _least_box_slack(lo, hi, x["M"], x["h"], qp.limits.tau_max)
    assert least.max() > 1.0, "the instance was meant to make the box infeasible"
    sol = qp.solve(**x)
    # solved (not the brake), the box widened by its least slack, reported
    assert sol.success and not sol.fallback
    assert abs(sol.box_slack - least.max()) < 2e-3
    assert np.all(np.abs(sol.tau) <= qp.limits.tau_max)
    # each joint within its least widening, to OSQP's tolerance (relative
    # 1e-5 of the ~1e3 torque rows: ~1e-2 rad/s^2, 1e-5 rad/s in a step)
    assert np.all(sol.qdd >= lo - least - 2e-2) and np.all(sol.qdd <= hi + least + 2e-2)
    # joint 1 runs past its velocity bound by less than the brake lets it
    brake = qp.fallback(x["M"], x["h"], x["v"], lo, hi)
    v_next, v_brake = x["v"] + qp.dt * sol.qdd, x["v"] + qp.dt * brake.qdd
    over = np.abs(v_next) - qp.limits.v_max
    assert over.max() <= np.maximum(np.abs(v_brake) - qp.limits.v_max, 0.0).max() + 1e-9
    assert over.max() <= qp.dt * least.max() + 2e-5


def test_with_the_box_widened_the_clearance_rows_give_next_and_both_are_reported():
    rng = np.random.default_rng(6)
    qp = _torque_limited_qp()
    x = _unholdable(rng, qp)
    J = rng.normal(size=(2, N))
    pairs, lo, hi = _pairs(qp, x, J, np.array([0.5, -3.0]))
    sol = qp.solve(**x, pairs=pairs)
    assert sol.success and not sol.fallback and sol.clearance_rows == 2
    assert sol.box_slack > 1.0 and sol.clearance_slack > 0.0
    assert np.all(np.abs(sol.tau) <= qp.limits.tau_max)
    c = qp.clearance
    lb = -c.k1 * pairs.dd - c.k2 * (pairs.d - c.d_min) - pairs.bias
    assert np.all(J @ sol.qdd >= lb - sol.clearance_slack - 1e-3)
