"""Run state in the Context: a diagram simulated twice, interleaved or from
a copied Context gives the same run; task parameters on an input port."""

from pathlib import Path

import numpy as np
import pytest
from pydrake.systems.analysis import InitializeParams, Simulator
from pydrake.systems.primitives import ConstantVectorSource

from drake_pbds.core import DIAGNOSTICS
from drake_pbds.scenario.config import load_scenario
from drake_pbds.core import TaskParameterMux
from drake_pbds.core import TaskParameters
from drake_pbds.scenario.diagram import build, simulate
from drake_pbds.scenario.sphere_scene import ATTRACTOR, OBSTACLES

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "diagrams" / "iiwa_sphere_obstacles.yaml"


@pytest.fixture(scope="module")
def paper_sim():
    return build(load_scenario(PAPER))


def _advance(sim, simulator, t):
    simulator.AdvanceTo(t)
    sim.diagram.ForcedPublish(simulator.get_context())
    return sim.logs(simulator)


@pytest.mark.slow
def test_the_same_diagram_simulated_twice_gives_identical_logs(paper_sim):
    """Every piece of run state (observer memory, warm start, counters, hold
    torque) starts from the default Context again: the second run is the
    first, to the last bit."""
    _, first = simulate(paper_sim, 1.0)
    _, second = simulate(paper_sim, 1.0)
    for key in ("tau", "state", "diagnostics"):
        d = first[key] - second[key]
        if key == "diagnostics":  # wall-clock timings differ, nothing else may
            timed = [i for i, n in enumerate(DIAGNOSTICS) if n.endswith("_us")]
            d = np.delete(d, timed, axis=1)
        assert np.max(np.abs(d)) == 0.0, key


@pytest.mark.slow
def test_two_simulators_interleaved_equal_each_alone(paper_sim):
    _, alone = simulate(paper_sim, 0.6)
    a, b = paper_sim.simulator(), paper_sim.simulator()
    for t in np.arange(1, 13) / 20:  # exactly 0.6 at the end, as simulate's
        a.AdvanceTo(t)
        b.AdvanceTo(t)
    for sim_ in (a, b):
        paper_sim.diagram.ForcedPublish(sim_.get_context())
        logs = paper_sim.logs(sim_)
        assert np.max(np.abs(logs["tau"] - alone["tau"])) == 0.0


@pytest.mark.slow
def test_a_copied_context_continues_as_the_original(paper_sim):
    simulator = paper_sim.simulator()
    simulator.AdvanceTo(0.3)
    copy = Simulator(paper_sim.diagram, simulator.get_context().Clone())
    copy.Initialize(InitializeParams(suppress_initialization_events=True))  # mid-run
    simulator.AdvanceTo(0.6)
    copy.AdvanceTo(0.6)
    qp = paper_sim.qp
    tau = [qp.GetOutputPort("actuation").Eval(qp.GetMyContextFromRoot(s.get_context()))
           for s in (simulator, copy)]
    assert np.array_equal(tau[0], tau[1])


def _pbds_context(sim):
    """The PBDS block alone at the start pose, moving with velocity v."""
    pbds = sim.pbds
    ctx = pbds.CreateDefaultContext()
    return pbds, ctx


def _outputs(pbds, ctx):
    return np.concatenate([pbds.GetOutputPort(n).Eval(ctx)
                           for n in ("desired_acceleration", "task_acceleration")])


def test_unconnected_or_empty_parameters_are_the_defaults(paper_sim):
    pbds, ctx = _pbds_context(paper_sim)
    x = np.concatenate([paper_sim.q0, np.full(7, 0.1)])
    pbds.GetInputPort("estimated_state").FixValue(ctx, x)
    unconnected = _outputs(pbds, ctx)
    pbds.GetInputPort("task_parameters").FixValue(ctx, TaskParameters())
    assert np.array_equal(_outputs(pbds, ctx), unconnected)


def test_an_obstacle_moved_through_the_port_changes_the_outputs_with_the_state_fixed(
        paper_sim):
    """The tool moves towards the goal; an obstacle put right in its way (a
    parameter change only) activates the barrier, which the output cache
    sees; moving it back restores the outputs exactly."""
    sim = paper_sim
    pbds, ctx = _pbds_context(sim)
    geo = sim.geometry
    ws = sim.model.workspace()
    ws.set_state(sim.q0, np.zeros(7))
    J = ws.tool().Jv.copy()
    towards = geo.goal - geo.start
    v = np.linalg.lstsq(J, 0.2 * towards / np.linalg.norm(towards), rcond=None)[0]
    pbds.GetInputPort("estimated_state").FixValue(ctx, np.concatenate([sim.q0, v]))
    port = pbds.GetInputPort("task_parameters")
    port.FixValue(ctx, TaskParameters())
    before = _outputs(pbds, ctx)
    ahead = geo.sphere.geodesic_circle(geo.start - geo.sphere.center, 0.04,
                                       [0.0])  # any point 4 cm away ...
    # ... on the great circle to the goal: 4 cm along the way
    u0 = (geo.start - geo.sphere.center) / geo.sphere.radius
    t0 = towards - (towards @ u0) * u0
    t0 /= np.linalg.norm(t0)
    a = 0.04 / geo.sphere.radius
    ahead = geo.sphere.center + geo.sphere.radius * (np.cos(a) * u0 + np.sin(a) * t0)
    port.FixValue(ctx, TaskParameters({OBSTACLES: {"centers": [ahead], "radii": [0.01]}}))
    moved = _outputs(pbds, ctx)
    assert np.linalg.norm(moved - before) > 1.0
    # the tool point is braked: its desired acceleration along the way is negative
    xdd = pbds.GetOutputPort("task_acceleration").Eval(ctx)
    xdd_before = before[7:]
    assert (xdd - xdd_before) @ t0 < -1.0
    port.FixValue(ctx, TaskParameters({OBSTACLES: {"centers": geo.obstacle_centers,
                                                   "radii": geo.obstacle_radii}}))
    assert np.array_equal(_outputs(pbds, ctx), before)


def test_an_obstacle_approaching_the_resting_tool_activates_the_barrier(paper_sim):
    """At rest the approach-only barrier is off for a static obstacle; the
    same obstacle moving towards the tool (its velocity on the port) turns
    it on and pushes the tool away from it."""
    sim = paper_sim
    pbds, ctx = _pbds_context(sim)
    geo = sim.geometry
    sphere = geo.sphere
    pbds.GetInputPort("estimated_state").FixValue(ctx, np.concatenate([sim.q0, np.zeros(7)]))
    u0 = (geo.start - sphere.center) / sphere.radius
    side = np.cross(u0, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    a = 0.05 / sphere.radius
    near = sphere.center + sphere.radius * (np.cos(a) * u0 + np.sin(a) * side)
    toward = -(np.cos(a) * side - np.sin(a) * u0)  # tangent at `near`, towards the tool
    port = pbds.GetInputPort("task_parameters")
    port.FixValue(ctx, TaskParameters({OBSTACLES: {"centers": [near], "radii": [0.02]}}))
    static = pbds.GetOutputPort("task_acceleration").Eval(ctx).copy()
    port.FixValue(ctx, TaskParameters({OBSTACLES: {"centers": [near], "radii": [0.02],
                                                   "velocities": [0.3 * toward]}}))
    moving = pbds.GetOutputPort("task_acceleration").Eval(ctx)
    away = -side
    assert (moving - static) @ away > 0.5


def test_bad_task_parameters_name_the_task_and_the_key(paper_sim):
    pbds, ctx = _pbds_context(paper_sim)
    pbds.GetInputPort("estimated_state").FixValue(ctx, np.concatenate([paper_sim.q0,
                                                                       np.zeros(7)]))
    port = pbds.GetInputPort("task_parameters")
    for params, match in ((TaskParameters({"nope": {"goal": [0, 0, 0]}}), "'nope'"),
                          (TaskParameters({ATTRACTOR: {"gaol": [0, 0, 0]}}), "gaol"),
                          (TaskParameters({ATTRACTOR: {"goal": [9.0, 0, 0]}}), "not on"),
                          (TaskParameters({ATTRACTOR: {"stiffness": -1.0}}), "positive")):
        port.FixValue(ctx, params)
        with pytest.raises(ValueError, match=match):
            pbds.GetOutputPort("desired_acceleration").Eval(ctx)


@pytest.mark.slow
def test_a_goal_from_a_drake_source_moves_the_tool_to_it():
    """A ConstantVectorSource, through TaskParameterMux, sets a goal other
    than the file's; the tool goes there, not to the file's goal."""
    config = load_scenario(PAPER)
    from drake_pbds.scenario.sphere_scene import geometry

    geo = geometry(config)
    sphere = geo.sphere
    d = np.array([-1.0, -0.5, 0.3])
    new_goal = sphere.center + sphere.radius * d / np.linalg.norm(d)

    def source(builder):
        const = builder.AddSystem(ConstantVectorSource(new_goal))
        mux = builder.AddSystem(TaskParameterMux([(ATTRACTOR, "goal", 3)]))
        builder.Connect(const.get_output_port(), mux.GetInputPort(f"{ATTRACTOR}.goal"))
        return mux.get_output_port()

    sim = build(config, task_parameters=source)
    _, logs = simulate(sim, 4.0)
    assert np.linalg.norm(logs["ee_p"][-1] - new_goal) < 5e-3
    assert np.linalg.norm(logs["ee_p"][-1] - geo.goal) > 0.05


def test_the_qp_block_reads_the_same_references_from_either_input():
    """The builder connects the PBDS block's one-value ``task_reference``;
    the QP block's vector inputs, fed the PBDS block's vector outputs at the
    same state, give the same torque to the last bit."""
    from drake_pbds.core import TaskReference

    sim = build(load_scenario(PAPER))
    pbds, qp = sim.pbds, sim.qp
    rng = np.random.default_rng(7)
    x = np.concatenate([sim.q0 + rng.uniform(-0.2, 0.2, 7), rng.uniform(-0.5, 0.5, 7)])
    pctx = pbds.CreateDefaultContext()
    pbds.GetInputPort("estimated_state").FixValue(pctx, x)
    ref = pbds.GetOutputPort("task_reference").Eval(pctx)
    assert isinstance(ref, TaskReference)
    torques = []
    for route in ("abstract", "vectors"):
        ctx = qp.CreateDefaultContext()
        qp.GetInputPort("estimated_state").FixValue(ctx, x)
        if route == "abstract":
            qp.GetInputPort("task_reference").FixValue(ctx, ref)
        else:
            for name in ("desired_acceleration", "task_acceleration", "task_jacobian",
                         "task_bias", "task_metric"):
                qp.GetInputPort(name).FixValue(ctx, pbds.GetOutputPort(name).Eval(pctx))
        torques.append(qp.EvalUniquePeriodicDiscreteUpdate(ctx).get_vector(0).get_value().copy())
    assert np.array_equal(torques[0], torques[1])
    np.testing.assert_array_equal(ref.qdd_d, pbds.GetOutputPort("desired_acceleration").Eval(pctx))


def test_warm_up_runs_a_step_outside_the_diagram_s_context():
    """warm_up evaluates one control step in a scratch Context: a run after
    it is the run without it, to the last bit."""
    sim = build(load_scenario(PAPER))
    _, before = simulate(sim, 0.05)
    sim.controller.warm_up(sim.q0)
    _, after = simulate(sim, 0.05)
    assert np.array_equal(before["tau"], after["tau"])
