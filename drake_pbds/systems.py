"""The two Drake LeafSystems of the control loop (paper Fig. 1).

``PbdsController`` (the PBDS block) evaluates the tree once per input state
(a cache entry shared by all its output ports) and outputs the desired joint
acceleration and what the QP needs of the tracked node.

``QpInverseDynamicsController`` (the QP block) solves Eq. 5-7 in a periodic
discrete update at the control period and holds its torque until the next
one (zero-order hold). With Drake's discrete MultibodyPlant, the update
stamped t_k reads the state the plant has just computed for the next step,
so the torque of each plant step is computed from the state at its start
(observed with drake 1.58; see ``test_each_controller_runs_once_per_control_period``).
Because the PBDS outputs are direct feedthrough of the state, the PBDS block
runs exactly when the QP samples it: once per control period. The QP keeps
the PBDS references it used on its ``reference`` port, for logging.

Both read the same :class:`~drake_pbds.kinematics.RobotModel` (the MODEL
block, a controller plant separate from the simulated one), so the state is
set and the kinematics queried once per step.
"""

from __future__ import annotations

import math
import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from drake_pbds.kinematics import RobotModel
from drake_pbds.manifolds import Sphere
from drake_pbds.observer import DisturbanceObserver
from drake_pbds.qp import LIMIT_KINDS, InverseDynamicsQp
from drake_pbds.tree import NodeResult, PbdsTree

DIAGNOSTICS = (
    "success",            # 1 if OSQP solved this step
    "fallback",           # 1 if the fallback torque was used
    "failures",           # solver failures so far
    "iterations",         # OSQP iterations this step
    "slack_norm",         # |xi|, m/s^2
    "step_time_us",       # wall time of this update: PBDS (via its ports) + QP
    "torque_active",      # joints at each kind of limit, as a bit mask
    "acceleration_active",  # (bit i set: joint i + 1 is at that limit)
    "velocity_active",
    "position_active",
    "invalid_state",      # 1 if the estimated state was not finite
    "invalid_states",     # invalid states so far
    "pbds_us",            # wall time reading the inputs (the PBDS tree runs there)
    "qp_update_us",       # wall time updating the QP's bounds and coefficients
    "qp_solve_us",        # wall time of OSQP's Solve (Drake's setup included)
)
_D = {name: i for i, name in enumerate(DIAGNOSTICS)}
_sum = np.add.reduce  # ndarray.sum without its Python wrapper (~1 us per call in the loop)
assert list(DIAGNOSTICS[6:10]) == [f"{k}_active" for k in LIMIT_KINDS]


class PbdsController(LeafSystem):
    """The PBDS block.

    Input ``estimated_state`` [q, v]. Outputs ``desired_acceleration``
    (qdd_d, Eq. 8 on the tree), ``task_acceleration`` (the tracked node's own
    DS xdd_d), ``task_jacobian`` (its J w.r.t. v, row-major), ``task_bias``
    (Jdot v), ``task_metric`` (its accumulated A, row-major: the metric in
    which the QP weighs the task slack) and ``task_state`` [x, xd] of the
    tracked node, for logging.
    A non-finite state repeats the last valid outputs (zeros before the
    first valid state).
    """

    def __init__(self, model: RobotModel, tree: PbdsTree, tracked_node: str):
        super().__init__()
        self.model, self.tree, self.tracked = model, tree, tracked_node
        n = model.nq
        m = tree.node(tracked_node).manifold.dim
        if isinstance(tree.node(tracked_node).manifold, Sphere):
            raise ValueError(f"PbdsController: tracked node {tracked_node!r} must be Euclidean "
                             "(its coordinates are the QP's task space)")
        self.n, self.m = n, m
        self.evaluations = 0
        self._state_port = self.DeclareVectorInputPort("estimated_state", 2 * n)
        # outputs before the first valid state: zero accelerations, J = 0
        zero = NodeResult(np.zeros(m), np.zeros(m), None, np.zeros(m), np.zeros((m, n)),
                          np.zeros(m), np.zeros((m, m)), np.zeros(m))
        self._last = (np.zeros(n), zero)
        self._cache = self.DeclareCacheEntry(
            "pbds_tree_result",
            ValueProducer(allocate=lambda: AbstractValue.Make(object()), calc=self._calc),
            {self._state_port.ticket()},
        )
        self._track = (tracked_node,)

        def port(name, size, getter):
            def calc(context, output: BasicVector):
                output.SetFromVector(getter(self._cache.Eval(context)))
            self.DeclareVectorOutputPort(name, size, calc, {self._cache.ticket()})

        port("desired_acceleration", n, lambda r: r[0])
        port("task_acceleration", m, lambda r: r[1].xdd)
        port("task_jacobian", m * n, lambda r: r[1].J.reshape(-1))
        port("task_bias", m, lambda r: r[1].Jdot_qd)
        port("task_metric", m * m, lambda r: r[1].A.reshape(-1))
        port("task_state", 2 * m, lambda r: np.concatenate([r[1].x, r[1].xd]))

    def _calc(self, context, value):
        # a copy: tasks and tracked results may keep the state they were given
        x = np.array(self._state_port.EvalBasicVector(context).get_value())
        if not math.isfinite(_sum(x)):
            value.set_value(self._last)
            return
        n = self.n
        result = self.tree.evaluate(x[:n], x[n:], track=self._track)
        self.evaluations += 1
        self._last = (result.qdd, result.nodes[self.tracked])
        value.set_value(self._last)


class QpInverseDynamicsController(LeafSystem):
    """The QP block (Eq. 5-7).

    Inputs ``estimated_state``, ``desired_acceleration``,
    ``task_acceleration``, ``task_jacobian``, ``task_bias`` and, optionally,
    ``task_metric`` (unconnected: the paper's isotropic slack). Outputs
    ``actuation`` (tau, held between updates), ``qp_acceleration`` (the
    QP's qdd), ``reference`` ([qdd_d, xdd_d] it was given) and
    ``diagnostics`` (fields in :data:`DIAGNOSTICS`).

    With a :class:`~drake_pbds.observer.DisturbanceObserver`, the QP's
    dynamics use h minus the estimated unmodelled torque.

    A non-finite state or PBDS input: the torque is the last valid gravity
    compensation tau = -h(q, 0) (clipped to the limits; before any valid
    state, that of ``initial_q``, or zero), flagged as ``invalid_state``;
    the QP resumes as soon as the inputs are finite.
    """

    def __init__(self, model: RobotModel, qp: InverseDynamicsQp, control_period: float,
                 observer: DisturbanceObserver | None = None, initial_q=None):
        super().__init__()
        if not control_period > 0:
            raise ValueError(f"QpInverseDynamicsController: control_period must be positive, "
                             f"got {control_period!r}")
        self.model, self.qp, self.period = model, qp, float(control_period)
        self.observer = observer
        n, m = qp.n, qp.m
        self.n = n
        self.updates = 0
        self._in = {
            name: self.DeclareVectorInputPort(name, size)
            for name, size in (("estimated_state", 2 * n), ("desired_acceleration", n),
                               ("task_acceleration", m), ("task_jacobian", m * n),
                               ("task_bias", m), ("task_metric", m * m))
        }
        self._tau = self.DeclareDiscreteState(n)
        self._qdd = self.DeclareDiscreteState(n)
        self._ref = self.DeclareDiscreteState(n + m)
        self._diag = self.DeclareDiscreteState(len(DIAGNOSTICS))
        self.DeclareStateOutputPort("actuation", self._tau)
        self.DeclareStateOutputPort("qp_acceleration", self._qdd)
        self.DeclareStateOutputPort("reference", self._ref)
        self.DeclareStateOutputPort("diagnostics", self._diag)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._update)
        # the safe torque until the first valid state: hold the arm where it starts
        self._gravity_force = np.zeros(n)  # tau_g; the hold torque is -tau_g
        if initial_q is not None:
            model.set_state(np.asarray(initial_q, float), np.zeros(n))
            model.dynamics()
            self._gravity_force = model.tau_g
        self._bits = 2.0 ** np.arange(n)
        self._identity = np.eye(m).reshape(-1)  # the metric when task_metric is unconnected
        self._invalid = 0

    def _update(self, context, discrete_state):
        t0 = time.perf_counter()
        n, m, ports = self.n, self.qp.m, self._in
        # read-only views of the port values (Port.Eval would copy each through
        # numpy.copy's Python wrapper), valid during this update only: the
        # QP, the model and the observer copy what they read later
        x = ports["estimated_state"].EvalBasicVector(context).get_value()
        qdd_d = ports["desired_acceleration"].EvalBasicVector(context).get_value()
        xdd_d = ports["task_acceleration"].EvalBasicVector(context).get_value()
        J = ports["task_jacobian"].EvalBasicVector(context).get_value()
        jdv = ports["task_bias"].EvalBasicVector(context).get_value()
        metric_port = ports["task_metric"]
        S = (metric_port.EvalBasicVector(context).get_value()
             if metric_port.HasValue(context) else self._identity)
        diag = np.zeros(len(DIAGNOSTICS))
        diag[_D["pbds_us"]] = (time.perf_counter() - t0) * 1e6
        # a sum is finite iff every term is (one check for all the inputs)
        if not math.isfinite(_sum(np.concatenate((x, qdd_d, xdd_d, J, jdv, S)))):
            self._invalid += 1
            if self.observer is not None:
                self.observer.reset()
            tau = np.clip(-self._gravity_force, -self.qp.limits.tau_max, self.qp.limits.tau_max)
            qdd = np.zeros(n)
            diag[_D["invalid_state"]] = 1.0
        else:
            q, v = x[:n], x[n:]
            self.model.set_state(q, v)
            M, h = self.model.dynamics()
            if self.observer is not None:
                h = h - self.observer.update(v, M, h)
            sol = self.qp.solve(M, h, J.reshape(m, n), jdv, qdd_d, xdd_d, q, v, S.reshape(m, m))
            tau, qdd = sol.tau, sol.qdd
            if self.observer is not None:
                self.observer.applied(tau)
            self._gravity_force = self.model.tau_g  # of this step's dynamics()
            diag[_D["success"]] = sol.success
            diag[_D["fallback"]] = sol.fallback
            diag[_D["iterations"]] = sol.iterations
            diag[_D["slack_norm"]] = sol.slack_norm
            diag[_D["qp_update_us"]] = self.qp.update_us
            diag[_D["qp_solve_us"]] = self.qp.solve_us
            diag[_D["torque_active"]:_D["position_active"] + 1] = sol.active @ self._bits
        diag[_D["failures"]] = self.qp.failures
        diag[_D["invalid_states"]] = self._invalid
        self.updates += 1
        diag[_D["step_time_us"]] = (time.perf_counter() - t0) * 1e6
        discrete_state.set_value(self._tau, tau)
        discrete_state.set_value(self._qdd, qdd)
        discrete_state.set_value(self._ref, np.concatenate([qdd_d, xdd_d]))
        discrete_state.set_value(self._diag, diag)
