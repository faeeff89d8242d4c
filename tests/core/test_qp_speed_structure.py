"""The QP's structure (drake_pbds.core.qp's docstring): the program OSQP
solves has the joint accelerations as its only unknowns, the torque and
the task slack eliminated exactly, and it has the paper's minimizer, which
Clarabel finds on the paper's own program over [qdd, tau, xi]."""

import numpy as np
import pytest
from pydrake.solvers import ClarabelSolver, MathematicalProgram, SolverOptions

from drake_pbds.core.whole_body import ObstaclePairs
from drake_pbds.core.qp import ClearanceConstraints, InverseDynamicsQp, QpLimits

N, TASK = 7, 3
# absolute tolerances (the cost has w J^T S J in it), polished onto the active set
TIGHT = {"eps_abs": 1e-8, "eps_rel": 0.0, "max_iter": 100000, "polishing": 1}


def _limits(rng, tau_max=50.0):
    return QpLimits(np.full(N, tau_max), np.full(N, 20.0), np.full(N, 2.0), -np.full(N, 2.5),
                    np.full(N, 2.5), np.full(N, 10.0))


def _instance(rng, scale=1.0):
    X = rng.normal(size=(N, N))
    M = np.asfortranarray(0.1 * X @ X.T + 0.5 * np.eye(N))
    Y = rng.normal(size=(TASK, TASK))
    return dict(M=M, h=rng.normal(size=N), J=rng.normal(size=(TASK, N)),
                Jdot_qd=rng.normal(size=TASK), qdd_d=scale * rng.normal(size=N),
                xdd_d=scale * rng.normal(size=TASK), q=rng.uniform(-1, 1, N),
                v=rng.uniform(-1, 1, N), task_metric=Y @ Y.T)


def _paper_program(qp, x, pairs=None):
    """The paper's QP over [qdd, tau, xi] (both equalities as constraints),
    with the same weights, box and slack metric; Clarabel's optimum."""
    n, m = qp.n, qp.m
    S = qp._slack_weight * x["task_metric"]
    prog = MathematicalProgram()
    qdd, tau, xi = (prog.NewContinuousVariables(k) for k in (n, n, m))
    prog.AddQuadraticCost(np.diag(qp._Q), -qp._Q * x["qdd_d"], qdd)
    if qp._R.any():
        prog.AddQuadraticCost(np.diag(qp._R), np.zeros(n), tau)
    prog.AddQuadraticCost(S, np.zeros(m), xi)
    prog.AddLinearEqualityConstraint(np.hstack([x["M"], -np.eye(n)]), -x["h"],
                                     np.concatenate([qdd, tau]))
    prog.AddLinearEqualityConstraint(np.hstack([x["J"], np.eye(m)]),
                                     x["xdd_d"] - x["Jdot_qd"], np.concatenate([qdd, xi]))
    prog.AddBoundingBoxConstraint(-qp.limits.tau_max, qp.limits.tau_max, tau)
    lo, hi, _ = qp.acceleration_bounds(x["q"], x["v"])
    prog.AddBoundingBoxConstraint(lo, hi, qdd)
    if pairs is not None:
        c = qp.clearance
        prog.AddLinearConstraint(pairs.J, -c.k1 * pairs.dd - c.k2 * (pairs.d - c.d_min)
                                 - pairs.bias, np.full(len(pairs.d), np.inf), qdd)
    options = SolverOptions()
    for key in ("tol_gap_abs", "tol_gap_rel", "tol_feas"):
        options.SetOption(ClarabelSolver.id(), key, 1e-12)
    res = ClarabelSolver().Solve(prog, None, options)
    assert res.is_success()
    return res.GetSolution(qdd), res.GetSolution(tau), res.GetSolution(xi)


def _assert_same_optimum(sol, ref, tol):
    qdd, tau, xi = ref
    assert sol.success and not sol.fallback
    np.testing.assert_allclose(sol.qdd, qdd, atol=tol)
    np.testing.assert_allclose(sol.tau, tau, atol=tol * 10)
    np.testing.assert_allclose(sol.xi, xi, atol=tol * 10)


def test_the_program_has_only_the_accelerations_as_unknowns():
    qp = InverseDynamicsQp(N, TASK, _limits(None), 1e-3)
    rows = sum(b.evaluator().num_constraints() for b in qp.prog.GetAllConstraints())
    assert qp.prog.num_vars() == N and rows == 2 * N  # torque rows and the box
    assert len(qp.prog.GetAllCosts()) == 1


@pytest.mark.parametrize("r_weight, slack_weight", [(0.0, 1.0), (0.0, 1e4), (1e-3, 10.0)])
def test_eliminating_tau_and_xi_keeps_the_papers_minimizer(r_weight, slack_weight):
    """Random instances, loose limits and limits that bind (a small torque
    limit, a large qdd_d that meets the box), random PSD task metrics."""
    rng = np.random.default_rng(18)
    active = {"torque": 0, "box": 0}
    for i in range(12):
        tau_max = (50.0, 2.0)[i % 2]
        qp = InverseDynamicsQp(N, TASK, _limits(rng, tau_max), 1e-3, 1.0, r_weight,
                               slack_weight, TIGHT)
        x = _instance(rng, scale=(1.0, 40.0)[i // 6])
        sol = qp.solve(**x)
        _assert_same_optimum(sol, _paper_program(qp, x), 1e-5)
        np.testing.assert_allclose(sol.xi, x["xdd_d"] - x["Jdot_qd"] - x["J"] @ sol.qdd,
                                   atol=1e-12)
        active["torque"] += sol.active[0].any()
        active["box"] += sol.active[1:].any()
    assert active["torque"] >= 3 and active["box"] >= 3  # the limits did bind


def test_a_singular_task_metric_still_has_the_papers_minimizer():
    rng = np.random.default_rng(3)
    qp = InverseDynamicsQp(N, TASK, _limits(rng), 1e-3, slack_weight=1e4, osqp_options=TIGHT)
    x = _instance(rng)
    x["task_metric"] = np.diag([2.0, 0.5, 0.0])
    _assert_same_optimum(qp.solve(**x), _paper_program(qp, x), 1e-5)


def test_unconstrained_optimum_is_the_closed_form():
    """Nothing binds: (Q + M R M + w J^T S J) qdd = Q qdd_d - M R h + w J^T S b."""
    rng = np.random.default_rng(7)
    r, w = 1e-3, 100.0
    big = QpLimits(np.full(N, 1e6), np.full(N, 1e6), np.full(N, 1e6), -np.full(N, 1e3),
                   np.full(N, 1e3), np.full(N, 1e5))
    qp = InverseDynamicsQp(N, TASK, big, 1e-3, 1.0, r, w, TIGHT)
    x = _instance(rng)
    M, J, S = x["M"], x["J"], w * x["task_metric"]
    b = x["xdd_d"] - x["Jdot_qd"]
    expected = np.linalg.solve(np.eye(N) + r * M @ M + J.T @ S @ J,
                               x["qdd_d"] - r * M @ x["h"] + J.T @ S @ b)
    sol = qp.solve(**x)
    assert sol.success and not sol.active.any()
    np.testing.assert_allclose(sol.qdd, expected, atol=1e-7)


def _clearance_qp(rng, max_pairs):
    """A QP with clearance rows, an instance and its optimum without pairs."""
    cfg = ClearanceConstraints("obstacles", max_pairs=max_pairs)
    qp = InverseDynamicsQp(N, TASK, _limits(rng), 1e-3, slack_weight=1e4, osqp_options=TIGHT,
                           clearance=cfg)
    x = _instance(rng, scale=5.0)
    return cfg, qp, x, qp.solve(**x).qdd


def test_clearance_rows_of_the_nearest_pairs_keep_the_papers_minimizer():
    rng = np.random.default_rng(11)
    cfg, qp, x, free = _clearance_qp(rng, 4)
    # six pairs, each with its distance closing at the free optimum, so that they bind
    J = rng.normal(size=(6, N))
    bias = rng.normal(size=6)
    d = np.array([0.02, 0.03, 0.5, 0.04, 0.6, 0.05])
    dd = -0.5 * np.ones(6)
    lb = -cfg.k1 * dd - cfg.k2 * (d - cfg.d_min) - bias
    bias += J @ free - lb + 1.0  # at the free optimum each row misses its bound by 1
    pairs = ObstaclePairs(np.arange(6), np.arange(6), d, dd, J, bias)
    sol = qp.solve(**x, pairs=pairs)
    assert sol.clearance_rows == 4
    nearest = np.argsort(d)[:4]
    kept = ObstaclePairs(nearest, nearest, d[nearest], dd[nearest], J[nearest], bias[nearest])
    _assert_same_optimum(sol, _paper_program(qp, x, kept), 1e-5)
    lb = -cfg.k1 * dd - cfg.k2 * (d - cfg.d_min) - bias
    assert np.all(J[nearest] @ sol.qdd >= lb[nearest] - 1e-6)
    assert np.any(J[nearest] @ sol.qdd <= lb[nearest] + 1e-6)  # a row binds


def test_clearance_rows_the_box_implies_are_left_out_and_the_optimum_stays():
    """Rows whose bound lies below the least J_d qdd over the acceleration box
    hold for every qdd in it: they are not rows of the program, the other
    pairs' are (even when the left-out ones are nearer), and the optimum is
    that of the program with every pair's row."""
    rng = np.random.default_rng(12)
    cfg, qp, x, free = _clearance_qp(rng, 3)
    lo, hi, _ = qp.acceleration_bounds(x["q"], x["v"])
    J = rng.normal(size=(5, N))
    floor = np.minimum(J * lo, J * hi).sum(axis=1)
    d = np.array([0.02, 0.03, 0.3, 0.04, 0.5])
    dd = np.zeros(5)
    # bounds: three pairs far below the box's floor (the three nearest), two
    # that the free optimum misses by 1
    lb = np.where(np.isin(np.arange(5), [0, 1, 3]), floor - 1.0, J @ free + 1.0)
    bias = -cfg.k1 * dd - cfg.k2 * (d - cfg.d_min) - lb
    pairs = ObstaclePairs(np.arange(5), np.arange(5), d, dd, J, bias)
    sol = qp.solve(**x, pairs=pairs)
    assert sol.clearance_rows == 2
    rows = sum(b.evaluator().num_constraints() for b in qp.prog.GetAllConstraints())
    assert rows == 2 * N + 2
    kept = {tuple(r) for r in np.round(qp._cbf.GetDenseA(), 12)}
    assert kept == {tuple(r) for r in np.round(J[[2, 4]], 12)}
    _assert_same_optimum(sol, _paper_program(qp, x, pairs), 1e-5)
    assert np.all(J @ sol.qdd >= lb - 1e-6)
