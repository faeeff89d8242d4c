"""The inverse-dynamics QP with its clearance rows relaxed: the program
:class:`~drake_pbds.core.qp.InverseDynamicsQp` solves on the steps where the
hard one fails (:mod:`drake_pbds.core.qp`, "Clearance").

Priority. The torque rows and the acceleration box (acceleration limits,
velocity limits one step ahead, viable position bounds) are the robot's
limits and stay hard; the clearance rows J_d qdd >= lb_d give, all by one
slack s >= 0 (m/s^2, the clearance's second derivative):

    min  1/2 s^2 + eps (1/2 qdd^T H qdd + g^T qdd)
    s.t. -tau_max - h <= M qdd <= tau_max - h,   qdd_lo <= qdd <= qdd_hi
         J_d qdd + s >= lb_d,   s >= 0

with H, g the hard program's cost and eps = EPS_COST / max(1, |H|, |g|), so
that the cost moves the slack by ~EPS_COST m/s^2 at most: the least
relaxation first (the rows' worst shortfall), then, among the accelerations
that reach it, the task's. Always feasible when the box is (s large enough).
The alternative, braking (the QP's fallback), stops the arm in front of a
ball that is closing on it.

The program is built once and set up only on the steps that need it (a
failure of the hard program is rare and already costs OSQP's iterations),
so nominal steps pay nothing for it.
"""

from __future__ import annotations

import numpy as np
from pydrake.solvers import MathematicalProgram, MathematicalProgramResult, OsqpSolver

EPS_COST = 1e-3
"""m/s^2: how much the step's cost may move the slack from its least value."""

SLACK_TOL = 1e-4
"""m/s^2: a slack below this is the solver's tolerance, not a relaxation."""


class RelaxedClearance:
    """The relaxed program over y = [qdd (n), s] (module docstring)."""

    def __init__(self, n: int):
        self.n = n
        self.prog = prog = MathematicalProgram()
        self.y = prog.NewContinuousVariables(n + 1, "qdd_s")
        self._cost = prog.AddQuadraticCost(np.eye(n + 1), np.zeros(n + 1), self.y,
                                           is_convex=True).evaluator()
        self._torque = prog.AddLinearConstraint(np.zeros((n, n + 1)), -np.ones(n), np.ones(n),
                                                self.y).evaluator()
        self._box = prog.AddBoundingBoxConstraint(-np.ones(n + 1), np.ones(n + 1),
                                                  self.y).evaluator()
        self._rows = prog.AddLinearConstraint(np.zeros((1, n + 1)), np.zeros(1),
                                              np.full(1, np.inf), self.y).evaluator()
        self._solver = OsqpSolver()
        self._result = MathematicalProgramResult()

    def solve(self, H, g, M, lb, ub, lo, hi, J_rows, lb_rows, options):
        """(qdd, s, iterations) of the relaxed step, or None if OSQP fails:
        H, g the hard program's cost, lb <= M qdd <= ub its torque rows,
        [lo, hi] its box, J_rows qdd >= lb_rows its clearance rows."""
        n = self.n
        eps = EPS_COST / max(1.0, float(np.abs(H).max()), float(np.abs(g).max()))
        Hy = np.zeros((n + 1, n + 1))
        Hy[:n, :n] = eps * H
        Hy[n, n] = 1.0
        self._cost.UpdateCoefficients(Hy, np.append(eps * g, 0.0), 0.0, True)
        self._torque.UpdateCoefficients(np.hstack([M, np.zeros((n, 1))]), lb, ub)
        self._box.set_bounds(np.append(lo, 0.0), np.append(hi, np.inf))
        k = len(lb_rows)
        self._rows.UpdateCoefficients(np.hstack([J_rows, np.ones((k, 1))]), lb_rows,
                                      np.full(k, np.inf))
        # a feasible start: qdd = 0 clipped into the box, s its rows' worst shortfall
        qdd0 = np.clip(np.zeros(n), lo, hi)
        guess = np.append(qdd0, max(0.0, float(np.max(lb_rows - J_rows @ qdd0))))
        self._solver.Solve(self.prog, guess, options, self._result)
        y = self._result.get_x_val()
        if not self._result.is_success() or not np.all(np.isfinite(y)):
            return None
        slack = float(y[n])
        return y[:n], (slack if slack > SLACK_TOL else 0.0), \
            self._result.get_solver_details().iter
