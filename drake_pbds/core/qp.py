"""The inverse-dynamics QP of the paper (Eq. 4-7), built once, updated per step.

The paper's QP is over [qdd, tau, xi] (joint accelerations, torques, task
slack):

    min  1/2 qdd^T Q qdd - qdd_d^T Q qdd + 1/2 tau^T R tau + 1/2 w xi^T S xi
    s.t. M qdd + h = tau                          (dynamics, Eq. 4)
         J qdd + xi = b,   b = xdd_d - Jdot qd    (task tracking, Eq. 7)
         -tau_max <= tau <= tau_max,   qdd_lo <= qdd <= qdd_hi

Both equalities are solved exactly, so the program OSQP sees has the n
joint accelerations as its only unknowns. tau = M qdd + h gives
tau^T R tau = qdd^T (M R M) qdd + 2 (M R h)^T qdd + const; xi = b - J qdd
gives xi^T S xi = qdd^T (J^T S J) qdd - 2 (J^T S b)^T qdd + const. The QP
solved is

    min  1/2 qdd^T H qdd + g^T qdd
         H = Q + M R M + w J^T S J,   g = M R h - Q qdd_d - w J^T S b
    s.t. -tau_max - h <= M qdd <= tau_max - h     (torque rows)
         qdd_lo <= qdd <= qdd_hi                  (acceleration box)
         J_d qdd >= lb_d                          (clearance rows, optional)

and tau = M qdd + h, xi = b - J qdd are recovered from its solution. It has
the paper's minimizer (tests/core/test_qp_speed_structure.py) with n unknowns and
2n rows (7 and 14 for the iiwa) instead of 2n + m and 3n + m (17 and 24):
OSQP's setup, which Drake redoes at every Solve, is smaller, and there are
no equality rows for ADMM to meet iteratively. OSQP's relative tolerance
now measures the residuals against a gradient that carries w J^T S J; on
the paper's files the solutions are closer to the exact optimum than with
the slack as an unknown (see DEFAULT_OSQP_OPTIONS).

The acceleration box merges, joint by joint, the acceleration limits, the
velocity limits one step ahead ((+-v_max - v) / dt, v_max backed off by
VELOCITY_MARGIN for the solver's tolerance) and viable position
bounds: after this step the joint must still be able to stop before its
limit braking at ``a_brake``. With the simulator's semi-implicit Euler
(v' = v + dt qdd, q' = q + dt v'), v'^2 <= 2 a_brake (q_max - q') gives

    v' <= -a_brake dt + sqrt(a_brake^2 dt^2 + 2 a_brake (q_max - q)),

which also implies q' <= q_max (and symmetrically at q_min). When the state
is outside the viable set (after a push), acceleration limits win: the box is
clamped into [-a_max, a_max], i.e. the joint brakes as hard as allowed.

Clearance (optional, :class:`ClearanceConstraints`): per active pair of a
distance d between the robot and an obstacle (ddd = J_d qdd + bias_d, from
the PBDS block), the second-order control barrier function row

    ddd + k1 dd + k2 (d - d_min) >= 0,  i.e.  J_d qdd >= -k1 dd - k2 (d - d_min) - bias_d,

hard while it can be met. A row can bind only if its bound exceeds
the least J_d qdd over the acceleration box, sum_j min(J_dj lo_j, J_dj hi_j);
the others hold for every qdd in the box and are left out, which leaves the
feasible set as it is. Each step has one row per remaining pair, at most
``max_pairs`` (the nearest ones); with none, no row.

Priority (:mod:`~drake_pbds.core.qp_relaxed`). When the hard program
fails, the step is solved again with the constraints relaxed in a fixed
order, each by its least amount and reported: the torque rows never give;
the acceleration box gives first where the torques cannot meet it (a fast
arm's bias torques can leave no torque that holds a joint at its velocity
bound: :class:`LeastBoxSlack`, ``QpSolution.box_slack``, rad/s^2); then,
within that box, the clearance rows, all by one slack s >= 0
(:class:`RelaxedClearance`, ``QpSolution.clearance_slack``, m/s^2). Braking
instead stops the arm in front of a ball that is closing on it, and its
clipped torques let a joint run past its velocity bound.

S is the tracked node's metric (its A in the PBDS tree) or the paper's I;
H is positive definite (Q is) even where S is singular: a task direction
the tracked node's metric does not weigh is left to the joint-space cost.
The program is built once; each step updates the cost (H, g), the torque
rows, the acceleration bounds and the clearance rows, and OSQP is
warm-started from the previous solution. The object keeps no run state:
the warm start comes in with each solve and the solution goes out with it
(the QP block keeps it in its Context), and the limits come in as
:class:`LimitBounds` (computed once per set of limits). If OSQP fails on the relaxed programs
too, or returns non-finite numbers, the fallback torque is the inverse
dynamics of a brake qdd = clip(-v / dt, acceleration box), clipped to the
torque limits.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.solvers import (
    MathematicalProgram,
    MathematicalProgramResult,
    OsqpSolver,
    SolverOptions,
)

from drake_pbds.core.compiled import compiled
from drake_pbds.core.qp_kernels import (acceleration_box, active_limits, clearance_bounds,
                                        qp_recovery, qp_terms)
from drake_pbds.core.qp_relaxed import LeastBoxSlack, RelaxedClearance

DEFAULT_OSQP_OPTIONS = {
    # 1e-5: 25 iterations instead of 50; closed-loop metrics move by < 1e-8.
    # Replaying the paper's 10 s of QP inputs, |qdd - tight solution| is
    # 5e-8 at p99 (2e-6 when xi was an unknown), 2e-5 at the cold first
    # step. eps_rel = 0 (absolute only) gives 6e-10 for 40 % more iterations
    # there, but 3x the iterations and a failure (max_iter) where tight limits
    # make the demand infeasible; check_termination 15 (OSQP's 25) saves ~2 us
    # per solve at 7e-6 (p99); rho, adaptive rho and warm_starting change
    # nothing measurable (Drake warm-starts the primal from the guess anyway;
    # adaptive_rho 0, adaptive_rho_interval 25, warm_starting 0: the same qdd
    # to the bit). Of a Solve's time, OSQP's setup is ~1/4, its 25 iterations
    # ~2/5, Drake's own parsing and result ~1/3 (OsqpSolverDetails' times)
    "eps_abs": 1e-5,
    "eps_rel": 1e-5,
    # nominal steps take 25; a hard step (tight limits, a stale active set)
    # can take thousands. Past 2000, the relaxed programs (Clarabel, ~10-20
    # interior-point iterations, qp_relaxed) solve the step exactly, at a
    # fraction of the time OSQP would spend (set time_limit on hardware too)
    "max_iter": 2000,
    "polishing": 0,  # OSQP prints a line per solve when polishing is on
    # no Ruiz equilibration: Drake sets OSQP up at every Solve, so its 10
    # passes cost ~6 us per step; with tau eliminated it changed neither the
    # iteration counts (25, p99 25-50) nor, beyond 2e-6, a 12-run campaign;
    # with xi eliminated too it takes 3x the iterations and stops ~0.1 rad/s^2
    # from the optimum
    "scaling": 0,
    "verbose": 0,
}


@dataclass
class QpLimits:
    """Per-joint limits: torques, accelerations, velocities and positions."""

    tau_max: np.ndarray
    qdd_max: np.ndarray
    v_max: np.ndarray
    q_min: np.ndarray
    q_max: np.ndarray
    a_brake: np.ndarray

    def __post_init__(self):
        n = np.asarray(self.tau_max).size
        for key in ("tau_max", "qdd_max", "v_max", "q_min", "q_max", "a_brake"):
            val = np.asarray(getattr(self, key), float).reshape(-1)
            if val.size != n or not np.all(np.isfinite(val)):
                raise ValueError(f"QpLimits: {key} must be {n} finite numbers, got {val}")
            setattr(self, key, val)
        for key in ("tau_max", "qdd_max", "v_max", "a_brake"):
            if np.any(getattr(self, key) <= 0):
                raise ValueError(f"QpLimits: {key} must be positive, got {getattr(self, key)}")
        if np.any(self.a_brake > self.qdd_max):
            raise ValueError(f"QpLimits: a_brake {self.a_brake} must not exceed qdd_max "
                             f"{self.qdd_max} (the position bounds assume that braking)")
        if np.any(self.q_max <= self.q_min):
            raise ValueError(f"QpLimits: q_max {self.q_max} must exceed q_min {self.q_min}")


@dataclass(frozen=True)
class ClearanceConstraints:
    """The QP's hard clearance rows (see the module docstring): gains
    ``k1`` (1/s) and ``k2`` (1/s^2), margin ``d_min`` (m), at most
    ``max_pairs`` rows, for the pairs of the tree's task named ``task``
    (a :class:`~drake_pbds.core.whole_body.WholeBodyObstacles`; the PBDS
    block reads it). k1 = 2 sqrt(k2) is critically damped."""

    task: str
    k1: float = 20.0
    k2: float = 100.0
    d_min: float = 0.01
    max_pairs: int = 32

    def __post_init__(self):
        for key in ("k1", "k2"):
            if not (math.isfinite(getattr(self, key)) and getattr(self, key) > 0):
                raise ValueError(f"ClearanceConstraints: {key} must be positive, got "
                                 f"{getattr(self, key)!r}")
        if not (math.isfinite(self.d_min) and self.d_min >= 0):
            raise ValueError(f"ClearanceConstraints: d_min must be a non-negative margin, m "
                             f"(a negative one allows penetration), got {self.d_min!r}")
        if int(self.max_pairs) != self.max_pairs or self.max_pairs < 1:
            raise ValueError(f"ClearanceConstraints: max_pairs must be a positive integer, "
                             f"got {self.max_pairs!r}")


@contextlib.contextmanager
def _c_stdout_silenced():
    """Send the C library's stdout (file descriptor 1) to /dev/null."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


# OSQP meets the acceleration box only to its tolerance (~1e-3 rad/s^2 at
# eps 1e-5): the velocity bound is backed off by this fraction so that the
# solver's error never takes a joint past its velocity limit.
VELOCITY_MARGIN = 1e-3

# rad/s^2: a box widened by LeastBoxSlack is widened this much more, so that
# the solver's tolerance on the least slack leaves the widened box feasible.
BOX_WIDENING = 1e-3

# Relative tolerance of "at a limit" in QpSolution.active.
_ACTIVE_TOL = 1e-6

# Indices of limit kinds in QpSolution.active (per joint booleans).
LIMIT_KINDS = ("torque", "acceleration", "velocity", "position")


@dataclass
class QpSolution:
    qdd: np.ndarray
    tau: np.ndarray
    xi: np.ndarray
    success: bool
    fallback: bool
    iterations: int
    active: np.ndarray = field(default_factory=lambda: np.zeros((4, 0), bool))
    z: np.ndarray | None = None  # OSQP's last finite qdd iterate: the next warm start
    clearance_rows: int = 0      # clearance rows in use this step
    update_us: float = 0.0       # wall time updating the program
    solve_us: float = 0.0        # wall time of OSQP's Solve (Drake's setup included)
    slack_norm: float = 0.0      # |xi|
    clearance_slack: float = 0.0  # m/s^2: how far the clearance rows were relaxed (0: hard)
    box_slack: float = 0.0        # rad/s^2: how far the acceleration box was widened (0: hard)


class InverseDynamicsQp:
    """Eq. 5-7 as a Drake MathematicalProgram solved by OSQP."""

    def __init__(self, n: int, task_dim: int, limits: QpLimits, dt: float,
                 q_weight=1.0, r_weight=0.0, slack_weight=1.0, osqp_options=None,
                 clearance: ClearanceConstraints | None = None):
        if not dt > 0:
            raise ValueError(f"InverseDynamicsQp: dt must be positive, got {dt!r}")
        if not slack_weight > 0:
            raise ValueError(f"InverseDynamicsQp: slack_weight must be positive, got {slack_weight!r}")
        Q = np.broadcast_to(np.asarray(q_weight, float), (n,)).copy()
        R = np.broadcast_to(np.asarray(r_weight, float), (n,)).copy()
        if np.any(Q <= 0) or np.any(R < 0):
            raise ValueError(f"InverseDynamicsQp: q_weight must be > 0 and r_weight >= 0, "
                             f"got {q_weight!r}, {r_weight!r}")
        self.n, self.m, self.dt, self.limits = n, task_dim, float(dt), limits
        self._Q, self._R = Q, R
        self.prog = prog = MathematicalProgram()
        self.qdd = prog.NewContinuousVariables(n, "qdd")
        # the one cost 1/2 qdd^T H qdd + g^T qdd (set per step)
        self._Qm = np.diag(Q)
        self._cost = prog.AddQuadraticCost(self._Qm, np.zeros(n), self.qdd,
                                           is_convex=True).evaluator()
        self._slack_weight = float(slack_weight)
        self._identity = np.eye(task_dim)
        # torque rows M qdd (Drake's M is Fortran-ordered: updated without a copy)
        self._torque = prog.AddLinearConstraint(np.zeros((n, n)), -limits.tau_max,
                                                limits.tau_max, self.qdd).evaluator()
        self._qdd_box = prog.AddBoundingBoxConstraint(-limits.qdd_max, limits.qdd_max,
                                                      self.qdd).evaluator()
        self.clearance = clearance
        # no clearance row: the rows' arrays of a step without them
        self._no_rows = np.zeros((0, n), order="F"), np.zeros(0)
        self._relaxed = RelaxedClearance(n)
        self._least_box = LeastBoxSlack(n)
        if clearance is not None:
            # as many rows as this step's pairs (Drake leaves out a constraint
            # added with none: it starts with one row that never binds)
            self._ubcbf = np.full(int(clearance.max_pairs), np.inf)
            self._cbf = prog.AddLinearConstraint(np.zeros((1, n)), -self._ubcbf[:1],
                                                 self._ubcbf[:1], self.qdd).evaluator()
        self._solver = OsqpSolver()
        self._options = SolverOptions()
        for key, value in {**DEFAULT_OSQP_OPTIONS, **(osqp_options or {})}.items():
            self._options.SetOption(OsqpSolver.id(), key, value)
        self._result = MathematicalProgramResult()
        self._box_kernel = compiled(acceleration_box)
        self._active_kernel = compiled(active_limits)
        self._terms_kernel = compiled(qp_terms)
        self._recovery_kernel = compiled(qp_recovery)
        self._clearance_kernel = compiled(clearance_bounds)
        # the kernels' outputs within one solve (the object keeps no run state):
        # the terms [H (Fortran-ordered), g, lb, ub, b] and the box [lo, hi, kinds]
        self._scratch = (np.zeros((n, n), order="F"), np.zeros(n), np.zeros(n), np.zeros(n),
                         np.zeros(task_dim))
        self._box_scratch = (np.zeros(n), np.zeros(n), np.zeros((3, 2, n)))
        self.bounds = self.prepare(limits)
        self._check_options(osqp_options)

    def _check_options(self, osqp_options) -> None:
        """Solve a trivial instance once, so that option values OSQP rejects
        fail here rather than at every control step."""
        try:
            with _c_stdout_silenced():  # OSQP prints its own errors; we raise ours
                self._solver.Solve(self.prog, np.zeros(self.n), self._options,
                                   self._result)
        except RuntimeError as err:
            raise ValueError(f"InverseDynamicsQp: OSQP rejected the options {osqp_options}: "
                             f"{err}") from None
        if not self._result.is_success():
            raise ValueError(f"InverseDynamicsQp: OSQP cannot solve a trivial problem with "
                             f"the options {osqp_options} "
                             f"({self._result.get_solution_result()})")

    def prepare(self, limits: QpLimits) -> "LimitBounds":
        """The constants of ``limits`` the per-step bounds are computed from."""
        if limits.tau_max.size != self.n:
            raise ValueError(f"InverseDynamicsQp: limits for {limits.tau_max.size} joints, "
                             f"expected {self.n}")
        return LimitBounds(limits, self.dt)

    def acceleration_bounds(self, q: np.ndarray, v: np.ndarray, bounds=None, out=None):
        """The merged acceleration box (lo, hi) and the bounds it was merged
        from: ``kinds[k, s]`` bounds the acceleration towards the upper
        (s = 0) or lower (s = 1) limit, i.e. side * qdd, for the kinds
        k = acceleration, velocity, position. ``bounds``: from
        :meth:`prepare` (None: the constructor's limits). ``out``: arrays
        (lo, hi, kinds) to write into and return (None: new ones)."""
        c = self.bounds if bounds is None else bounds
        lo, hi, kinds = out or (np.empty(self.n), np.empty(self.n), np.empty((3, 2, self.n)))
        self._box_kernel(q, v, c.sides_dt, c.v_max_dt, c.a_max, c.limit, c.sides, c.two_a_dt2,
                         c.a_brake2, c.a_brake, c.neg_a_max, lo, hi, kinds)
        return lo, hi, kinds

    def solve(self, M, h, J, Jdot_qd, qdd_d, xdd_d, q, v, task_metric=None, guess=None,
              bounds=None, pairs=None) -> QpSolution:
        """One control step.

        ``task_metric`` (m x m, symmetric PSD; None: the identity) weights
        the task residual xi = xdd_d - Jdot_qd - J qdd (the paper's slack,
        eliminated). It is the tracked node's
        own metric, so that an infeasible task demand is given up first in
        the directions the tree weights least (along the sphere, not off it).
        ``guess`` warm-starts OSQP (the previous solution's ``z``; None:
        zeros); ``bounds`` as for :meth:`acceleration_bounds`; ``pairs``
        (an :class:`~drake_pbds.core.whole_body.ObstaclePairs`, or None: no
        pair) fills the clearance rows, when the QP has them.
        """
        t0 = time.perf_counter()
        c = self.bounds if bounds is None else bounds
        if task_metric is None:
            task_metric = self._identity
        H, g, lb, ub, b = self.terms(M, h, J, xdd_d, Jdot_qd, qdd_d, task_metric, c)
        self._cost.UpdateCoefficients(H, g, 0.0, True)
        self._torque.UpdateCoefficients(M, lb, ub)
        lo, hi, kinds = self.acceleration_bounds(q, v, c, self._box_scratch)
        self._qdd_box.set_bounds(lo, hi)
        rows = 0 if self.clearance is None else self._update_clearance(pairs, lo, hi)
        res = self._result
        if guess is None:
            guess = np.zeros(self.n)
        t1 = time.perf_counter()
        self._solver.Solve(self.prog, guess, self._options, res)
        t2 = time.perf_counter()
        update_us, solve_us = (t1 - t0) * 1e6, (t2 - t1) * 1e6
        qdd = res.get_x_val()
        iterations = res.get_solver_details().iter
        finite, xi, tau, slack_norm = self.recover(qdd, M, h, J, b, c)
        if res.is_success() and finite:
            return QpSolution(qdd, tau, xi, True, False, iterations,
                              self._active(qdd, tau, lo, hi, kinds, c), qdd, rows, update_us,
                              solve_us, slack_norm)
        sol = self._relax(H, g, M, h, lb, ub, lo, hi, kinds, J, b, c, rows)
        if sol is not None:
            sol.iterations += iterations
            sol.update_us, sol.solve_us = update_us, (time.perf_counter() - t1) * 1e6
            return sol
        sol = self.fallback(M, h, v, lo, hi, iterations, c)
        sol.clearance_rows = rows
        # even a failed solve's last iterate is the best warm start
        sol.z = qdd if finite else guess
        sol.update_us, sol.solve_us = update_us, solve_us
        return sol

    def terms(self, M, h, J, xdd_d, Jdot_qd, qdd_d, task_metric, bounds):
        """The step's terms (H, g, lb, ub, b) of the program (module
        docstring): b = xdd_d - Jdot_qd, the cost's H and g, the torque
        rows' bounds lb <= M qdd <= ub (:func:`~drake_pbds.core.qp_kernels.qp_terms`):
        this object's scratch arrays, overwritten by the next call."""
        self._terms_kernel(M, h, J, xdd_d, Jdot_qd, qdd_d, task_metric, self._Q, self._R,
                           self._slack_weight, bounds.tau_max, *self._scratch)
        return self._scratch

    def recover(self, qdd, M, h, J, b, bounds):
        """(finite, xi, tau, |xi|) of OSQP's ``qdd``: whether it is finite,
        the task residual xi = b - J qdd and the torque tau = M qdd + h,
        clipped to the limits (OSQP meets the torque rows to its tolerance
        only)."""
        return self._recovery_kernel(qdd, M, h, J, b, bounds.tau_max)

    def _relax(self, H, g, M, h, lb, ub, lo, hi, kinds, J, b, c, rows) -> "QpSolution | None":
        """The step relaxed in priority order (:mod:`~drake_pbds.core.qp_relaxed`),
        after the hard program failed: the box by its least slack within the
        torque limits, then the step within that box, its clearance rows (if
        any) by their least slack; None if a program fails."""
        found = self._least_box.solve(M, lb, ub, lo, hi)
        if found is None:
            return None
        e, iterations = found
        widened = e + np.where(e > 0.0, BOX_WIDENING, 0.0)
        found = self._relaxed.solve(H, g, M, lb, ub, lo - widened, hi + widened,
                                    *(self._rows if rows else self._no_rows))
        if found is None:
            return None
        qdd, slack, more = found
        iterations += more
        finite, xi, tau, slack_norm = self.recover(qdd, M, h, J, b, c)
        if not finite:
            return None
        return QpSolution(qdd, tau, xi, True, False, iterations,
                          self._active(qdd, tau, lo, hi, kinds, c), qdd,
                          rows, 0.0, 0.0, slack_norm, slack, float(e.max(initial=0.0)))

    def _update_clearance(self, pairs, lo, hi) -> int:
        """Set the clearance rows to those of ``pairs`` that can bind within
        the acceleration box [lo, hi] (the nearest max_pairs when there are
        more); returns their number."""
        cfg = self.clearance
        if pairs is None or not len(pairs.d):
            self._cbf.UpdateCoefficients(self._no_rows[0], self._ubcbf[:0], self._ubcbf[:0])
            return 0
        J, d = pairs.J, pairs.d
        lb, binds = self._clearance_kernel(J, pairs.dd, d, pairs.bias, lo, hi, cfg.k1, cfg.k2,
                                           cfg.d_min)
        rows = np.flatnonzero(binds)
        k = min(len(rows), len(self._ubcbf))
        if len(rows) > k:
            rows = rows[np.argpartition(d[rows], k - 1)[:k]]
        self._rows = np.asfortranarray(J[rows]), lb[rows]
        self._cbf.UpdateCoefficients(self._rows[0], self._rows[1], self._ubcbf[:k])
        return k

    def fallback(self, M, h, v, lo, hi, iterations=0, bounds=None) -> QpSolution:
        """Brake within the acceleration box, torques clipped to their limits."""
        n = self.n
        tau_max = (self.bounds if bounds is None else bounds).tau_max
        qdd = np.clip(-v / self.dt, lo, hi)
        tau = np.clip(M @ qdd + h, -tau_max, tau_max)
        qdd = np.linalg.solve(M, tau - h)
        return QpSolution(qdd, tau, np.zeros(self.m), False, True, iterations,
                          np.zeros((4, n), bool))

    def _active(self, qdd, tau, lo, hi, kinds, c) -> np.ndarray:
        return self._active_kernel(qdd, tau, lo, hi, kinds, c.tau_active, c.box_tol)


class LimitBounds:
    """The constants of one set of :class:`QpLimits` at period ``dt`` that
    the per-step acceleration box and torque rows are computed from
    (:meth:`InverseDynamicsQp.prepare`)."""

    def __init__(self, limits: QpLimits, dt: float):
        L = self.limits = limits
        # per side (rows: upper, lower limit), in coordinates side * q
        self.sides = np.array([[1.0], [-1.0]])
        self.limit = np.vstack([L.q_max, -L.q_min])
        # the velocity and position bounds divided by dt, as accelerations
        self.sides_dt = self.sides / dt
        self.v_max_dt = np.tile(L.v_max * (1.0 - VELOCITY_MARGIN) / dt, (2, 1))
        self.a_max = np.tile(L.qdd_max, (2, 1))
        self.neg_a_max = -L.qdd_max
        self.a_brake = np.tile(L.a_brake, (2, 1))
        self.a_brake2 = self.a_brake * self.a_brake
        self.two_a_dt2 = 2.0 * self.a_brake / (dt * dt)
        self.tau_max = L.tau_max
        self.neg_tau_max = -L.tau_max
        self.tau_active = L.tau_max * (1.0 - _ACTIVE_TOL)
        self.box_tol = _ACTIVE_TOL * (1.0 + L.qdd_max)
