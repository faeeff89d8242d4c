"""The inverse-dynamics QP relaxed in priority order: the programs
:class:`~drake_pbds.core.qp.InverseDynamicsQp` solves on the steps where the
hard one fails (:mod:`drake_pbds.core.qp`, "Priority").

Priority: the torque rows (what the motors can give) are never relaxed;
then the acceleration box (acceleration limits, velocity limits one step
ahead, viable position bounds); then the clearance rows; then the task.

The box. It is built from the joints' own limits, so it can ask for more
than the torques can give: a fast arm's bias torques can leave no torque
within the limits that holds a joint at its velocity bound. Then
(:class:`LeastBoxSlack`) the box gives by the least amount, one slack
per joint, e_j >= 0 (rad/s^2):

    min  1/2 |e|^2
    s.t. -tau_max - h <= M qdd <= tau_max - h,   qdd_lo - e <= qdd <= qdd_hi + e

(always feasible: the torque rows alone are, M being invertible), and the
step goes on with the box widened by e (the program below, with or without
clearance rows: without, it is the hard program on the widened box). Braking instead (the old fallback,
its torques clipped to the limits) lets the velocity run further past its
bound than any torque-feasible acceleration must.

The clearance rows. With the box met (or widened), the clearance rows
J_d qdd >= lb_d give, all by one slack s >= 0 (m/s^2, the clearance's
second derivative) (:class:`RelaxedClearance`):

    min  1/2 s^2 + eps (1/2 qdd^T H qdd + g^T qdd)
    s.t. -tau_max - h <= M qdd <= tau_max - h,   qdd_lo <= qdd <= qdd_hi
         J_d qdd + s >= lb_d,   s >= 0

with H, g the hard program's cost and eps = EPS_COST / max(1, |H|, |g|), so
that the cost moves the slack by ~EPS_COST m/s^2 at most: the least
relaxation first (the rows' worst shortfall), then, among the accelerations
that reach it, the task's. Always feasible when the box is (s large enough).
The alternative, braking (the QP's fallback), stops the arm in front of a
ball that is closing on it.

The programs are built once and set up only on the steps that need them (a
failure of the hard program is rare and already costs OSQP's iterations),
so nominal steps pay nothing for them. Clarabel (interior point) solves
them: OSQP, fast on the hard program from a warm start, takes its 20,000
iterations on these (a thin torque-feasible set, a cost scaled by eps)
without meeting its tolerance, where Clarabel takes ~10-20.
"""

from __future__ import annotations

import numpy as np
from pydrake.solvers import ClarabelSolver, MathematicalProgram, MathematicalProgramResult

EPS_COST = 1e-3
"""m/s^2: how much the step's cost may move the slack from its least value."""

SLACK_TOL = 1e-4
"""m/s^2: a slack below this is the solver's tolerance, not a relaxation."""


def _solved(solver, prog, result):
    """The solution of ``prog`` by ``solver`` into ``result``, or None if it
    failed or is not finite."""
    solver.Solve(prog, None, None, result)
    y = result.get_x_val()
    return y if result.is_success() and np.all(np.isfinite(y)) else None


def cost_weight(H, g) -> float:
    """eps of the programs above: the step's cost moves the least slack by
    ~EPS_COST at most."""
    return EPS_COST / max(1.0, float(np.abs(H).max()), float(np.abs(g).max()))


class LeastBoxSlack:
    """The box's least relaxation within the torque limits, over
    y = [qdd (n), e (n)] (module docstring, "The box")."""

    def __init__(self, n: int):
        self.n = n
        self.prog = prog = MathematicalProgram()
        self.y = prog.NewContinuousVariables(2 * n, "qdd_e")
        eye = np.eye(n)
        # 1/2 |e|^2 (the cost does not enter: it would buy slack of ~eps |grad|)
        prog.AddQuadraticCost(np.diag(np.append(np.zeros(n), np.ones(n))), np.zeros(2 * n),
                              self.y, is_convex=True)
        self._torque = prog.AddLinearConstraint(np.zeros((n, 2 * n)), -np.ones(n), np.ones(n),
                                                self.y).evaluator()
        # qdd + e >= lo and qdd - e <= hi, e >= 0
        self._lower = prog.AddLinearConstraint(np.hstack([eye, eye]), np.zeros(n),
                                               np.full(n, np.inf), self.y).evaluator()
        self._upper = prog.AddLinearConstraint(np.hstack([eye, -eye]), np.full(n, -np.inf),
                                               np.zeros(n), self.y).evaluator()
        prog.AddBoundingBoxConstraint(np.append(np.full(n, -np.inf), np.zeros(n)),
                                      np.full(2 * n, np.inf), self.y)
        self._solver = ClarabelSolver()
        self._result = MathematicalProgramResult()

    def solve(self, M, lb, ub, lo, hi):
        """(e, iterations): the least per-joint slack e that lets the box
        [lo, hi] meet the torque rows lb <= M qdd <= ub (zero, below
        SLACK_TOL, where it does), or None if the solver fails."""
        n = self.n
        self._torque.UpdateCoefficients(np.hstack([M, np.zeros((n, n))]), lb, ub)
        self._lower.set_bounds(lo, np.full(n, np.inf))
        self._upper.set_bounds(np.full(n, -np.inf), hi)
        y = _solved(self._solver, self.prog, self._result)
        if y is None:
            return None
        return np.where(y[n:] > SLACK_TOL, y[n:], 0.0), \
            self._result.get_solver_details().iterations


class RelaxedClearance:
    """The relaxed program over y = [qdd (n), s] (module docstring); with
    no clearance row (s = 0), the hard program on the box it is given."""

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
        self._solver = ClarabelSolver()
        self._result = MathematicalProgramResult()

    def solve(self, H, g, M, lb, ub, lo, hi, J_rows, lb_rows):
        """(qdd, s, iterations) of the relaxed step, or None if the solver fails:
        H, g the hard program's cost, lb <= M qdd <= ub its torque rows,
        [lo, hi] its box, J_rows qdd >= lb_rows its clearance rows."""
        n = self.n
        eps = cost_weight(H, g)
        Hy = np.zeros((n + 1, n + 1))
        Hy[:n, :n] = eps * H
        Hy[n, n] = 1.0
        self._cost.UpdateCoefficients(Hy, np.append(eps * g, 0.0), 0.0, True)
        self._torque.UpdateCoefficients(np.hstack([M, np.zeros((n, 1))]), lb, ub)
        self._box.set_bounds(np.append(lo, 0.0), np.append(hi, np.inf))
        k = len(lb_rows)
        self._rows.UpdateCoefficients(np.hstack([J_rows, np.ones((k, 1))]), lb_rows,
                                      np.full(k, np.inf))
        y = _solved(self._solver, self.prog, self._result)
        if y is None:
            return None
        slack = float(y[n])
        return y[:n], (slack if slack > SLACK_TOL else 0.0), \
            self._result.get_solver_details().iterations
