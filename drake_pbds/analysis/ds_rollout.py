"""Integration of a node's own flowing DS on S^2 (or R^3), without the robot.

Used for the paper's Fig. 4a (trajectories from a fan of initial
velocities) and as the reference of Fig. 4c (the end effector against the
pure S^2 DS from the same initial state).

:func:`integrate_node_ds` is the one the figures use: Drake's
error-controlled third-order Runge-Kutta integrator on :class:`NodeDsSystem`, with an
error estimate, and an error (not a figure) when the DS cannot be
integrated. :func:`rollout_sphere_ds` is classic fixed-step RK4 with an
optional fixed chart, for the chart-consistency tests. Both switch the
chart (the transition x' = x / |x|^2 and its Jacobian) once the point has
crossed into the other chart's hemisphere.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import LogVectorOutput

from drake_pbds.core import Euclidean, Sphere
from drake_pbds.core import PbdsTree


@dataclass
class SphereTrajectory:
    t: np.ndarray       # (N,) s
    p: np.ndarray       # (N, 3) embedded points, m
    pd: np.ndarray      # (N, 3) embedded velocities, m/s
    chart: np.ndarray   # (N,) chart used at each sample
    switches: int       # number of chart changes


def tangent_to_chart(sphere: Sphere, x: np.ndarray, chart: int, v: np.ndarray) -> np.ndarray:
    """Chart velocity of the embedded tangent velocity v (least squares)."""
    E = sphere.radius * sphere.state(x, np.zeros(2), chart).E
    return np.linalg.solve(E.T @ E, E.T @ np.asarray(v, float))


def rollout_sphere_ds(tree: PbdsTree, node: str, p0, v0, dt: float, duration: float,
                      switch_charts: bool = True, chart: int | None = None) -> SphereTrajectory:
    """Integrate the DS of sphere node ``node`` from point p0, velocity v0.

    ``chart`` fixes the starting chart (default: the one valid at p0); with
    ``switch_charts=False`` the whole trajectory stays in it.
    """
    sphere = tree.node(node).manifold
    if not isinstance(sphere, Sphere):
        raise ValueError(f"rollout_sphere_ds: node {node!r} is not a sphere")
    if not dt > 0 or not duration > 0:
        raise ValueError(f"rollout_sphere_ds: dt and duration must be positive, got {dt}, {duration}")
    x, chart = sphere.chart_point(p0, chart)
    xd = tangent_to_chart(sphere, x, chart, v0)
    steps = int(round(duration / dt))

    def f(x, xd):
        return tree.node_acceleration(node, x, xd, chart)[0]

    ps, pds, charts = [], [], []
    switches = 0
    for k in range(steps + 1):
        st = sphere.state(x, xd, chart)
        ps.append(st.p)
        pds.append(sphere.radius * st.ud)
        charts.append(chart)
        if k == steps:
            break
        a1 = f(x, xd)
        a2 = f(x + 0.5 * dt * xd, xd + 0.5 * dt * a1)
        a3 = f(x + 0.5 * dt * (xd + 0.5 * dt * a1), xd + 0.5 * dt * a2)
        a4 = f(x + dt * (xd + 0.5 * dt * a2), xd + dt * a3)
        x = x + dt * xd + dt * dt / 6.0 * (a1 + a2 + a3)
        xd = xd + dt / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        if switch_charts and x @ x > 1.0:
            x, xd = Sphere.transition(x, xd)
            chart = 1 - chart
            switches += 1
    return SphereTrajectory(np.arange(len(ps)) * dt, np.array(ps), np.array(pds),
                            np.array(charts), switches)


class DsIntegrationError(RuntimeError):
    """The pure DS could not be integrated to the asked accuracy (it blew up,
    or needed a step below the integrator's minimum)."""


class NodeDsSystem(LeafSystem):
    """A node's own flowing DS (on S^2, or on R^3: a point) as a Drake
    system, for Drake's error-controlled integrators.

    Continuous state [x, xd]. On a sphere, in the chart held in a discrete
    state; at every ``check_period`` an unrestricted update moves the state
    to the other chart when the point has crossed into the other chart's
    hemisphere (|x| > 1: the chart stays valid far beyond, so nothing is
    integrated near its pole). Output ``point`` [p, pd], embedded (m, m/s).
    """

    def __init__(self, tree: PbdsTree, node: str, check_period: float, parameters=None):
        super().__init__()
        self.tree, self.node, self.parameters = tree, node, parameters
        self.sphere = tree.node(node).manifold
        n = self.sphere.dim
        self._x = self.DeclareContinuousState(n, n, 0)
        self._chart = self.DeclareDiscreteState(1)
        self.DeclareVectorOutputPort("point", 6, self._point)
        if self.sphere.has_charts:
            self.DeclarePeriodicUnrestrictedUpdateEvent(check_period, 0.0, self._switch)

    def _chart_of(self, context):
        if not self.sphere.has_charts:
            return None
        return int(context.get_discrete_state(self._chart).get_value()[0])

    def DoCalcTimeDerivatives(self, context, derivatives):
        s = context.get_continuous_state_vector().CopyToVector()
        n = self.sphere.dim
        xdd, _ = self.tree.node_acceleration(self.node, s[:n], s[n:], self._chart_of(context),
                                             self.parameters)
        derivatives.get_mutable_vector().SetFromVector(np.concatenate([s[n:], xdd]))

    def _switch(self, context, state):
        s = context.get_continuous_state_vector().CopyToVector()
        x, xd = s[:2], s[2:]
        if x @ x > 1.0:
            x, xd = Sphere.transition(x, xd)
            chart = 1 - int(context.get_discrete_state(self._chart).get_value()[0])
            state.get_mutable_continuous_state().SetFromVector(np.concatenate([x, xd]))
            state.get_mutable_discrete_state(self._chart).SetFromVector([chart])

    def _point(self, context, output):
        s = context.get_continuous_state_vector().CopyToVector()
        if not self.sphere.has_charts:
            output.SetFromVector(s)
            return
        st = self.sphere.state(s[:2], s[2:], self._chart_of(context))
        output.SetFromVector(np.concatenate([st.p, self.sphere.radius * st.ud]))

    def set_initial(self, context, p0, v0) -> None:
        if not self.sphere.has_charts:
            context.SetContinuousState(np.concatenate([p0, v0]))
            return
        x, chart = self.sphere.chart_point(p0)
        xd = tangent_to_chart(self.sphere, x, chart, v0)
        context.SetContinuousState(np.concatenate([x, xd]))
        context.SetDiscreteState(self._chart, [float(chart)])


@dataclass
class ReferenceTrajectory(SphereTrajectory):
    error_estimate: float = 0.0  # m, max distance to the same DS integrated 100x tighter
    steps: int = 0               # integrator steps taken


def _integrate(tree, node, p0, v0, duration, sample_period, accuracy, parameters):
    system = NodeDsSystem(tree, node, sample_period, parameters)
    builder = DiagramBuilder()
    builder.AddSystem(system)
    logger = LogVectorOutput(system.get_output_port(), builder, sample_period)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    integrator = ResetIntegratorFromFlags(simulator, "runge_kutta3", sample_period)
    integrator.set_target_accuracy(accuracy)
    integrator.set_requested_minimum_step_size(1e-12)
    integrator.set_throw_on_minimum_step_size_violation(True)
    root = simulator.get_mutable_context()
    system.set_initial(system.GetMyMutableContextFromRoot(root), p0, v0)
    simulator.Initialize()
    try:
        simulator.AdvanceTo(duration)
    except RuntimeError as err:
        raise DsIntegrationError(f"the pure DS cannot be integrated to accuracy {accuracy:g} "
                                 f"(at t = {root.get_time():.4g} s): {err}") from None
    diagram.ForcedPublish(simulator.get_context())
    log = logger.FindLog(simulator.get_context())
    t, data = log.sample_times(), log.data().T
    keep = np.concatenate([np.diff(t) > 1e-12, [True]])  # the forced sample repeats the last
    t, data = t[keep], data[keep]
    if not np.all(np.isfinite(data)):
        raise DsIntegrationError("the pure DS blew up (non-finite state)")
    return t, data, integrator.get_num_steps_taken()


def integrate_node_ds(tree: PbdsTree, node: str, p0, v0, duration: float,
                      sample_period: float, accuracy: float = 1e-6,
                      parameters=None) -> ReferenceTrajectory:
    """The DS of node ``node`` (a sphere or R^3) from point p0, velocity v0,
    by Drake's error-controlled RungeKutta3Integrator at ``accuracy``,
    sampled every ``sample_period``; chart switches as in
    :class:`NodeDsSystem`.

    The error estimate is the largest distance to the same DS integrated
    at accuracy / 100 (sampled 10x less often). DsIntegrationError if the
    integration fails or is non-finite.
    """
    sphere = tree.node(node).manifold
    if not (isinstance(sphere, Sphere) or sphere.same_as(Euclidean(3))):
        raise ValueError(f"integrate_node_ds: node {node!r} is {sphere}, not a sphere or R^3")
    if not (sample_period > 0 and duration > 0 and accuracy > 0):
        raise ValueError(f"integrate_node_ds: sample_period, duration and accuracy must be "
                         f"positive, got {sample_period}, {duration}, {accuracy}")
    t, data, steps = _integrate(tree, node, p0, v0, duration, sample_period, accuracy,
                                parameters)
    coarse = 10 * sample_period
    tc, dc, _ = _integrate(tree, node, p0, v0, duration, coarse, accuracy / 100, parameters)
    idx = np.minimum(np.searchsorted(t, tc - 1e-9), len(t) - 1)
    error = float(np.max(np.linalg.norm(data[idx, :3] - dc[:, :3], axis=1)))
    charts = np.array([sphere.chart_point(p)[1] for p in data[:, :3]]) if sphere.has_charts \
        else np.full(len(t), -1)
    return ReferenceTrajectory(t, data[:, :3], data[:, 3:], charts,
                               int(np.count_nonzero(np.diff(charts))), error, steps)
