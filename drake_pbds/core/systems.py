"""The two Drake LeafSystems of the control loop (paper Fig. 1).

``PbdsController`` (the PBDS block) evaluates the tree once per input state
and task parameters (a cache entry shared by all its output ports) and
outputs the desired joint acceleration and what the QP needs of the tracked
node.

``QpInverseDynamicsController`` (the QP block) solves Eq. 5-7 in a periodic
discrete update at the control period and holds its torque until the next
one (zero-order hold). With Drake's discrete MultibodyPlant, the update
stamped t_k reads the state the plant has just computed for the next step,
so the torque of each plant step is computed from the state at its start
(observed with drake 1.58; see ``test_each_controller_runs_once_per_control_period``).
Because the PBDS outputs are direct feedthrough of the state, the PBDS block
runs exactly when the QP samples it: once per control period. The QP keeps
the PBDS references it used on its ``reference`` port, for logging.

The sources of the PBDS block's ``task_parameters`` input are in
:mod:`drake_pbds.core.sources`.

Run state lives in the Context, as Drake expects (a diagram can be simulated
twice, its Context copied or reset): the QP block's torque, warm start,
counters, hold torque and disturbance-observer memory are discrete state,
its limits a parameter; each block queries the controller plant through a
:class:`~drake_pbds.core.robot.ModelWorkspace` of its own, a cache entry of
its Context (the plant Context is scratch: it holds nothing between steps).
"""

from __future__ import annotations

import math
import time
from typing import NamedTuple

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import (
    AbstractParameterIndex,
    BasicVector,
    LeafSystem,
    ValueProducer,
)

from drake_pbds.core.compiled import compiled, kernel
from drake_pbds.core.linalg import total
from drake_pbds.core.observer import DisturbanceObserver
from drake_pbds.core.qp import LIMIT_KINDS, InverseDynamicsQp, QpLimits
from drake_pbds.core.robot import RobotModel
from drake_pbds.core.tree import NodeResult, PbdsTree, TaskParameters
from drake_pbds.core.whole_body import ObstaclePairs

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
    "clearance_rows",     # QP clearance rows this step (pairs within activation whose row can bind)
    "clearance_slack",    # m/s^2: how far the clearance rows were relaxed this step (0: held hard)
    "box_slack",          # rad/s^2: how far the acceleration box was widened this step (0: held hard)
)
_NOT_SOLVED = (0.0, 0.0, 0.0, 0.0)  # success, fallback, iterations, slack_norm
_NO_MASKS = (0.0,) * len(LIMIT_KINDS)
_sum = np.add.reduce  # ndarray.sum without its Python wrapper (~1 us per call in the loop)
assert list(DIAGNOSTICS[6:10]) == [f"{k}_active" for k in LIMIT_KINDS]


@kernel
def sum_is_finite(x, qdd_d, xdd_d, J, jdv, S):
    """Whether the sum of the QP block's inputs is finite (a sum is finite
    iff every term is, short of an overflow): one check for all of them."""
    return math.isfinite(total(x) + total(qdd_d) + total(xdd_d) + total(J) + total(jdv)
                         + total(S))


class TaskReference(NamedTuple):
    """What the QP block needs of the PBDS block in one step, as one value:
    ``qdd_d`` (the tree's desired joint acceleration, Eq. 8), ``xdd_d`` (the
    tracked node's own DS), its Jacobian ``J`` (m x n, w.r.t. v), ``Jdot_qd``
    and its metric ``A`` (m x m; the weight of the task residual, the
    paper's slack). The value type of the
    PBDS block's ``task_reference`` output and of the QP block's input of
    that name: one port read per step instead of five (each vector port is
    a Python call and a copy). Immutable; a named tuple because one is made
    every step (a third of a frozen dataclass's cost)."""

    qdd_d: np.ndarray
    xdd_d: np.ndarray
    J: np.ndarray
    Jdot_qd: np.ndarray
    A: np.ndarray


def join_pairs(found: list) -> ObstaclePairs:
    """Several tasks' :class:`ObstaclePairs` as one (their rows stacked)."""
    return ObstaclePairs(*(np.concatenate([getattr(p, f) for p in found])
                           for f in ("geometry", "obstacle", "d", "dd", "J", "bias")))


def declare_workspace(system: LeafSystem, model: RobotModel):
    """A cache entry holding this Context's ModelWorkspace: allocated with
    the Context (and copied with it), never out of date (it is scratch)."""
    return system.DeclareCacheEntry(
        "model_workspace",
        ValueProducer(allocate=lambda: AbstractValue.Make(model.workspace()),
                      calc=lambda context, value: None),
        {system.nothing_ticket()},
    )


class PbdsController(LeafSystem):
    """The PBDS block.

    Inputs ``estimated_state`` [q, v] and, optionally, ``task_parameters``
    (a :class:`~drake_pbds.core.tree.TaskParameters`: overrides by task name
    of goals, obstacles and gains, applied at every evaluation; unconnected,
    the tasks' own values hold). Outputs ``desired_acceleration`` (qdd_d,
    Eq. 8 on the tree), ``task_acceleration`` (the tracked node's own DS
    xdd_d), ``task_jacobian`` (its J w.r.t. v, row-major), ``task_bias``
    (Jdot v), ``task_metric`` (its accumulated A, row-major: the metric in
    which the QP weighs the task slack) and ``task_state`` [x, xd] of the
    tracked node, for logging; ``task_reference`` carries the first five as
    one :class:`TaskReference` (what the builder connects to the QP block).
    With ``clearance_task`` (the name of a tree task with ``pairs``, e.g. a
    :class:`~drake_pbds.core.whole_body.WholeBodyObstacles`, or a tuple of
    such names), the abstract output ``clearance_pairs`` carries that task's
    :class:`~drake_pbds.core.whole_body.ObstaclePairs` at the state (the
    same computation as the tree's; several tasks' joined), for the QP's
    clearance rows.
    A non-finite state gives NaN outputs (and no pair): the QP block then
    holds the arm.
    """

    def __init__(self, model: RobotModel, tree: PbdsTree, tracked_node: str,
                 clearance_task: str | tuple | None = None):
        super().__init__()
        self.model, self.tree, self.tracked = model, tree, tracked_node
        n = model.nq
        manifold = tree.node(tracked_node).manifold
        if not manifold.is_euclidean:
            raise ValueError(f"PbdsController: tracked node {tracked_node!r} must be Euclidean "
                             f"(its coordinates are the QP's task space), not {manifold}")
        if tree.root.manifold.dim != n:
            raise ValueError(f"PbdsController: the tree's root {tree.root.manifold} does not "
                             f"match the model's {n} joints")
        m = manifold.dim
        self.n, self.m = n, m
        self._state_port = self.DeclareVectorInputPort("estimated_state", 2 * n)
        self._params_port = self.DeclareAbstractInputPort(
            "task_parameters", AbstractValue.Make(TaskParameters()))
        self._workspace = declare_workspace(self, model)
        self._params = self.DeclareCacheEntry(
            "resolved_task_parameters",
            ValueProducer(allocate=lambda: AbstractValue.Make(object()), calc=self._resolve),
            {self._params_port.ticket()},
        )
        nan = np.full
        self._invalid = (nan(n, np.nan), NodeResult(
            nan(m, np.nan), nan(m, np.nan), None, nan(m, np.nan), nan((m, n), np.nan),
            nan(m, np.nan), nan((m, m), np.nan), nan(m, np.nan)))
        self._cache = self.DeclareCacheEntry(
            "pbds_tree_result",
            ValueProducer(allocate=lambda: AbstractValue.Make(object()), calc=self._calc),
            {self._state_port.ticket(), self._params.ticket()},
        )
        self._track = (tracked_node,)
        self._clearance = None
        if clearance_task is not None:
            self._declare_clearance(clearance_task)
        self._declare_outputs(n, m)

    def _declare_clearance(self, clearance_task) -> None:
        """The ``clearance_pairs`` output: the pairs of the task named
        ``clearance_task`` (or of each task of a tuple of names, joined) at
        the state."""
        names = (clearance_task,) if isinstance(clearance_task, str) else tuple(clearance_task)
        tasks = [self.tree.tasks.get(name) for name in names]
        for name, task in zip(names, tasks):
            if not hasattr(task, "pairs"):
                raise ValueError(f"PbdsController: clearance_task {name!r} is not a task of "
                                 f"the tree with pairs (have {sorted(self.tree.tasks)})")
        self._clearance = tasks
        self._no_pairs = ObstaclePairs.empty(self.n)
        self.DeclareAbstractOutputPort(
            "clearance_pairs", lambda: AbstractValue.Make(self._no_pairs),
            lambda context, out: out.set_value(self._cache.Eval(context)[2]),
            {self._cache.ticket()})
        self._invalid = (*self._invalid, self._no_pairs)

    def _declare_outputs(self, n: int, m: int) -> None:
        """The reference outputs, all computed from the one cached tree result."""

        def port(name, size, getter):
            def calc(context, output: BasicVector):
                output.SetFromVector(getter(self._cache.Eval(context)))
            self.DeclareVectorOutputPort(name, size, calc, {self._cache.ticket()})

        self.DeclareAbstractOutputPort(
            "task_reference", lambda: AbstractValue.Make(self._reference(self._invalid)),
            lambda context, out: out.set_value(self._reference(self._cache.Eval(context))),
            {self._cache.ticket()})
        port("desired_acceleration", n, lambda r: r[0])
        port("task_acceleration", m, lambda r: r[1].xdd)
        port("task_jacobian", m * n, lambda r: r[1].J.reshape(-1))
        port("task_bias", m, lambda r: r[1].Jdot_qd)
        port("task_metric", m * m, lambda r: r[1].A.reshape(-1))
        port("task_state", 2 * m, lambda r: np.concatenate([r[1].x, r[1].xd]))

    @staticmethod
    def _reference(result) -> TaskReference:
        qdd, node = result[0], result[1]
        return TaskReference(qdd, node.xdd, node.J, node.Jdot_qd, node.A)

    def _resolve(self, context, value):
        port = self._params_port
        value.set_value(self.tree.resolve(port.Eval(context) if port.HasValue(context) else None))

    def _calc(self, context, value):
        # a copy: tasks and tracked results may keep the state they were given
        x = np.array(self._state_port.EvalBasicVector(context).get_value())
        if not math.isfinite(_sum(x)):
            value.set_value(self._invalid)
            return
        n = self.n
        params, ws = self._params.Eval(context), self._workspace.Eval(context)
        result = self.tree.evaluate(x[:n], x[n:], track=self._track, parameters=params,
                                    robot=ws)
        if self._clearance is None:
            value.set_value((result.qdd, result.nodes[self.tracked]))
            return
        # the workspace is at this state: the pairs the tree used, memoized there
        state = self.tree.root.manifold.state(x[:n], x[n:])
        state.robot = ws
        found = [task.pairs(state, params[task.name]) for task in self._clearance]
        pairs = found[0] if len(found) == 1 else join_pairs(found)
        value.set_value((result.qdd, result.nodes[self.tracked], pairs))


class QpInverseDynamicsController(LeafSystem):
    """The QP block (Eq. 5-7).

    Inputs ``estimated_state`` and the PBDS references: either the
    abstract ``task_reference`` (a :class:`TaskReference`, one value; the
    builder connects it) or, when that is unconnected, the vector inputs
    ``desired_acceleration``, ``task_acceleration``, ``task_jacobian``,
    ``task_bias`` and, optionally, ``task_metric`` (unconnected: the paper's
    isotropic weight of the task residual). Outputs
    ``actuation`` (tau, held between updates), ``qp_acceleration`` (the
    QP's qdd), ``reference`` ([qdd_d, xdd_d] it was given) and
    ``diagnostics`` (fields in :data:`DIAGNOSTICS`). The limits are a
    parameter of the Context (:meth:`set_limits`, e.g. a torque cut at run
    time); the default is the QP's own.

    With clearance rows (``qp.clearance``), the abstract input
    ``clearance_pairs`` (the PBDS block's output of that name) fills them;
    unconnected, no pair.

    With a :class:`~drake_pbds.core.observer.DisturbanceObserver`, the QP's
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
        if qp.n != model.nv:
            raise ValueError(f"QpInverseDynamicsController: the QP has {qp.n} joints, the "
                             f"model {model.nv}")
        self.model, self.qp, self.period = model, qp, float(control_period)
        self.observer = observer
        n, m = qp.n, qp.m
        self.n = n
        self._in = {
            name: self.DeclareVectorInputPort(name, size)
            for name, size in (("estimated_state", 2 * n), ("desired_acceleration", n),
                               ("task_acceleration", m), ("task_jacobian", m * n),
                               ("task_bias", m), ("task_metric", m * m))
        }
        self._reference = self.DeclareAbstractInputPort(
            "task_reference", AbstractValue.Make(TaskReference(
                np.zeros(n), np.zeros(m), np.zeros((m, n)), np.zeros(m), np.eye(m))))
        self._pairs = None
        if qp.clearance is not None:
            self._pairs = self.DeclareAbstractInputPort(
                "clearance_pairs", AbstractValue.Make(ObstaclePairs.empty(n)))
        self._limits = self.DeclareAbstractParameter(AbstractValue.Make(qp.limits))
        self._bounds = self.DeclareCacheEntry(
            "limit_bounds",
            ValueProducer(allocate=lambda: AbstractValue.Make(object()),
                          calc=lambda context, value: value.set_value(
                              qp.prepare(self.limits(context)))),
            {self.abstract_parameter_ticket(AbstractParameterIndex(self._limits))},
        )
        self._workspace = declare_workspace(self, model)
        self._declare_state(n, m, initial_q)
        self.DeclareStateOutputPort("actuation", self._tau)
        self.DeclareStateOutputPort("qp_acceleration", self._qdd)
        self.DeclareStateOutputPort("reference", self._ref)
        self.DeclareStateOutputPort("diagnostics", self._diag)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._update)
        self._bits = 2.0 ** np.arange(n)
        self._identity = np.eye(m)  # the metric when task_metric is unconnected
        self._inputs_finite = compiled(sum_is_finite)

    def _declare_state(self, n: int, m: int, initial_q) -> None:
        """The discrete state: the outputs, and the memory of the next step."""
        # the safe torque until the first valid state: hold the arm where it starts
        gravity_force = np.zeros(n)  # tau_g; the hold torque is -tau_g
        if initial_q is not None:
            ws = self.model.workspace()
            ws.set_state(np.asarray(initial_q, float), np.zeros(n))
            ws.dynamics()
            gravity_force = ws.tau_g
        self._tau = self.DeclareDiscreteState(n)
        self._qdd = self.DeclareDiscreteState(n)
        self._ref = self.DeclareDiscreteState(n + m)
        self._diag = self.DeclareDiscreteState(len(DIAGNOSTICS))
        # what the next update needs, in one group (one read, one write per step):
        # [failures, invalid states, OSQP's warm start (the last qdd, n), tau_g of
        # the last valid state (n), the observer's memory]
        self._z = slice(2, 2 + n)
        self._g = slice(2 + n, 2 + 2 * n)
        self._obs = slice(2 + 2 * n, None)
        observer = self.observer
        memory = np.concatenate(([0.0, 0.0], np.zeros(n), gravity_force,
                                 observer.initial() if observer is not None else []))
        self._memory = self.DeclareDiscreteState(memory)

    def limits(self, context) -> QpLimits:
        """The limits in this system's ``context``."""
        return context.get_abstract_parameter(self._limits).get_value()

    def set_limits(self, context, limits: QpLimits) -> None:
        """Replace the limits in this system's ``context`` (e.g. a torque cut)."""
        self.qp.prepare(limits)  # checks the joint count
        context.get_mutable_abstract_parameter(self._limits).set_value(limits)

    def _references(self, context):
        """(qdd_d, xdd_d, J, Jdot_qd, S): from ``task_reference`` when it is
        connected, else from the vector inputs; read-only views of the port
        values (Port.Eval would copy each through numpy.copy's Python
        wrapper), valid during this update only: the QP, the model and the
        observer copy what they read later."""
        if self._reference.HasValue(context):
            r = self._reference.Eval(context)
            return r.qdd_d, r.xdd_d, r.J, r.Jdot_qd, r.A
        n, m, ports = self.n, self.qp.m, self._in
        metric_port = ports["task_metric"]
        return (ports["desired_acceleration"].EvalBasicVector(context).get_value(),
                ports["task_acceleration"].EvalBasicVector(context).get_value(),
                ports["task_jacobian"].EvalBasicVector(context).get_value().reshape(m, n),
                ports["task_bias"].EvalBasicVector(context).get_value(),
                (metric_port.EvalBasicVector(context).get_value().reshape(m, m)
                 if metric_port.HasValue(context) else self._identity))

    def _hold(self, memory, bounds):
        """The step for inputs that are not finite: count it, let the
        observer forget, and hold the last valid gravity compensation."""
        memory[1] += 1
        if self.observer is not None:
            self.observer.forget(memory[self._obs])
        return np.clip(-memory[self._g], bounds.neg_tau_max, bounds.tau_max)

    def _update(self, context, discrete_state):
        t0 = time.perf_counter()
        n = self.n
        x = self._in["estimated_state"].EvalBasicVector(context).get_value()
        qdd_d, xdd_d, J, jdv, S = self._references(context)
        pbds_us = (time.perf_counter() - t0) * 1e6
        # updated in place: Drake starts discrete_state as a copy of the current one
        memory = discrete_state.get_mutable_value(self._memory)
        bounds = self._bounds.Eval(context)
        observer = self.observer
        if not self._inputs_finite(x, qdd_d, xdd_d, J, jdv, S):
            tau = self._hold(memory, bounds)
            qdd = np.zeros(n)
            ref = None  # the reference port keeps the last valid one
            solved, invalid = _NOT_SOLVED, 1.0
            masks, qp_us, rows, relaxed, widened = _NO_MASKS, (0.0, 0.0), 0, 0.0, 0.0
        else:
            q, v = x[:n], x[n:]
            ws = self._workspace.Eval(context)
            ws.set_state_vector(x)
            M, h = ws.dynamics()
            h_qp = h
            if observer is not None:
                estimate = observer.estimate(memory[self._obs], v, M, h)
                h_qp = h - estimate
            pairs = (self._pairs.Eval(context)
                     if self._pairs is not None and self._pairs.HasValue(context) else None)
            sol = self.qp.solve(M, h_qp, J, jdv, qdd_d, xdd_d, q, v, S, memory[self._z], bounds,
                                pairs)
            tau, qdd = sol.tau, sol.qdd
            if observer is not None:
                observer.remember(memory[self._obs], estimate, v, M, h, tau)
            memory[self._z] = sol.z
            memory[self._g] = ws.tau_g
            memory[0] += not sol.success
            ref = np.concatenate([qdd_d, xdd_d])
            solved, invalid = (sol.success, sol.fallback, sol.iterations, sol.slack_norm), 0.0
            # ndarray.dot: @ takes numpy's slower path for a bool by a float array (~1 us)
            masks, qp_us = sol.active.dot(self._bits).tolist(), (sol.update_us, sol.solve_us)
            rows, relaxed, widened = sol.clearance_rows, sol.clearance_slack, sol.box_slack
        step_us = (time.perf_counter() - t0) * 1e6
        success, fallback, iterations, slack = solved
        diag = np.array((success, fallback, memory[0], iterations, slack, step_us, *masks,
                         invalid, memory[1], pbds_us, *qp_us, rows, relaxed, widened))  # DIAGNOSTICS order
        discrete_state.set_value(self._tau, tau)
        discrete_state.set_value(self._qdd, qdd)
        if ref is not None:
            discrete_state.set_value(self._ref, ref)
        discrete_state.set_value(self._diag, diag)
