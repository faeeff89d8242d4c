"""``drake-pbds benchmark``: the controller's cost per step, measured in one run.

All figures come from one process:

- the paper's scenario closed loop for ``--steps`` control steps: the QP
  controller's update split into PBDS evaluation (reading its inputs, which
  runs the tree), QP assembly/update, OSQP solve and the rest (Drake ports,
  diagnostics), from the diagnostics log; and the real-time factor of the
  whole diagram (plant, both controllers, loggers);
- a baseline in the same run: the same plant closed by Drake's C++
  ``InverseDynamicsController`` tracking the joint trajectory our run just
  produced; ``baseline_ratio`` is our loop's wall time per step over the
  baseline loop's (both whole diagrams at 1 kHz);
- scaling: the controller step with 1, 5, 20 and 50 obstacles, and the
  least-squares growth per obstacle;
- with ``--whole-body``: whole-body avoidance (:mod:`drake_pbds.core.collision`)
  on a resting iiwa with K collision spheres (1, 3, 12 of
  ``iiwa14_spheres_collision.urdf``, from the tool inwards) against N static
  balls (1, 5, 20, 50) scattered within reach of them, the QP's clearance
  rows on: median and p99 of the controller step (PBDS + QP), the mean number
  of clearance rows (the pairs within the activation distance, at most
  ClearanceConstraints.max_pairs) and the per-pair cost (the least-squares
  slope of the median step over the rows).

Wall-clock figures depend on the machine and its load; the JSON records
them, nothing asserts them.
"""

from __future__ import annotations

import argparse
import copy
import json
import time
from pathlib import Path

import numpy as np
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.controllers import InverseDynamicsController
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from drake_pbds.config import ObstacleConfig, ScenarioConfig, SpherePoint, load_scenario
from drake_pbds.diagram import build, make_plant
from drake_pbds.core.systems import DIAGNOSTICS

DEFAULT_DIAGRAM = Path(__file__).resolve().parents[1] / "diagrams" / "iiwa_sphere_obstacles.yaml"
OBSTACLE_COUNTS = (1, 5, 20, 50)
_COL = {name: i for i, name in enumerate(DIAGNOSTICS)}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("diagram", nargs="?", default=str(DEFAULT_DIAGRAM),
                        help="scenario YAML (default: the paper's scenario)")
    parser.add_argument("--steps", type=int, default=5000,
                        help="control steps of the main run (default 5000)")
    parser.add_argument("--scaling-steps", type=int, default=1000,
                        help="control steps of each obstacle-scaling run (default 1000)")
    parser.add_argument("--json", help="write the figures to this JSON file")
    parser.add_argument("--whole-body", action="store_true",
                        help="also time whole-body obstacle avoidance, K spheres x N balls")


def _closed_loop(config: ScenarioConfig, steps: int):
    """Run ``steps`` control steps; returns (sim, logs, wall seconds)."""
    sim = build(config)
    simulator = sim.simulator()
    duration = steps * config.control_period
    t0 = time.perf_counter()
    simulator.AdvanceTo(duration)
    wall = time.perf_counter() - t0
    return sim, sim.logs(simulator), wall


def _step_stats(diag: np.ndarray) -> dict:
    d = diag[1:]  # the initialization update is not a control step
    step = d[:, _COL["step_time_us"]]
    parts = {k: d[:, _COL[k]] for k in ("pbds_us", "qp_update_us", "qp_solve_us")}
    rest = step - sum(parts.values())
    return {
        "controller_step_us": {"median": float(np.median(step)),
                               "p99": float(np.percentile(step, 99)),
                               "max": float(np.max(step))},
        **{k: float(np.median(v)) for k, v in parts.items()},
        "system_overhead_us": float(np.median(rest)),
    }


def _baseline(config: ScenarioConfig, t: np.ndarray, x: np.ndarray, steps: int) -> float:
    """Wall time per step of the plant closed by Drake's C++ inverse dynamics
    controller tracking the joint trajectory (t, x = [q, v])."""
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, time_step=config.time_step)
    robot = make_plant(config, plant, payload=False)
    model = MultibodyPlant(0.0)
    make_plant(config, model, payload=False)
    n = model.num_positions()
    ctrl = builder.AddSystem(InverseDynamicsController(
        model, kp=np.full(n, 100.0), ki=np.zeros(n), kd=np.full(n, 20.0),
        has_reference_acceleration=False))
    ref = builder.AddSystem(TrajectorySource(PiecewisePolynomial.FirstOrderHold(t, x.T)))
    builder.Connect(plant.get_state_output_port(robot), ctrl.get_input_port_estimated_state())
    builder.Connect(ref.get_output_port(), ctrl.get_input_port_desired_state())
    builder.Connect(ctrl.get_output_port_control(), plant.get_actuation_input_port(robot))
    LogVectorOutput(plant.get_state_output_port(robot), builder, config.control_period)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    ctx = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    plant.SetPositions(ctx, robot, x[0, :n])
    simulator.Initialize()
    t0 = time.perf_counter()
    simulator.AdvanceTo(steps * config.time_step)
    return (time.perf_counter() - t0) / steps * 1e6


def _with_obstacles(config: ScenarioConfig, count: int, seed: int = 0) -> ScenarioConfig:
    """The scenario with ``count`` small obstacles on the sphere's far half
    (x > centre), away from the start, the goal and the path."""
    c = copy.deepcopy(config)
    rng = np.random.default_rng(seed)
    dirs = rng.normal(size=(count, 3))
    dirs[:, 0] = np.abs(dirs[:, 0]) + 0.5
    c.obstacles = [ObstacleConfig(center=SpherePoint(direction=d.tolist()), radius=0.005)
                   for d in dirs]
    return c


def run(args) -> int:
    config = load_scenario(args.diagram)
    steps = int(args.steps)
    if steps < 10:
        raise SystemExit("error: --steps must be at least 10")
    print(f"benchmark: {args.diagram}, {steps} steps at {1e3 * config.control_period:g} ms")
    sim, logs, wall = _closed_loop(config, steps)
    stats = _step_stats(logs["diagnostics"])
    loop_us = wall / steps * 1e6
    sim_time = steps * config.control_period
    baseline_us = _baseline(config, logs["t"], logs["state"], steps)
    scaling = {}
    for count in OBSTACLE_COUNTS:
        _, slogs, _ = _closed_loop(_with_obstacles(config, count), args.scaling_steps)
        scaling[str(count)] = _step_stats(slogs["diagnostics"])["controller_step_us"]["median"]
    slope = float(np.polyfit(np.array(OBSTACLE_COUNTS, float),
                             np.array(list(scaling.values())), 1)[0])
    result = {
        **stats,
        "steps": steps,
        "loop_step_us": loop_us,
        "realtime_factor": sim_time / wall,
        "baseline_step_us": baseline_us,
        "baseline_ratio": loop_us / baseline_us,
        "obstacle_scaling": scaling,
        "per_obstacle_us": slope,
    }
    if args.whole_body:
        result["whole_body"] = whole_body(args.scaling_steps)
    _print_table(result)
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


def _print_table(r: dict) -> None:
    s = r["controller_step_us"]
    rows = [
        ("controller step (PBDS + QP)", f"median {s['median']:.0f} us   p99 {s['p99']:.0f} us   "
                                        f"max {s['max']:.0f} us"),
        ("  PBDS evaluation", f"median {r['pbds_us']:.0f} us"),
        ("  QP assembly/update", f"median {r['qp_update_us']:.0f} us"),
        ("  QP solve (OSQP)", f"median {r['qp_solve_us']:.0f} us"),
        ("  system overhead", f"median {r['system_overhead_us']:.0f} us"),
        ("closed loop per step", f"{r['loop_step_us']:.0f} us   real-time factor "
                                 f"{r['realtime_factor']:.2f}"),
        ("baseline (C++ InverseDynamicsController)", f"{r['baseline_step_us']:.0f} us per step"),
        ("ratio ours / baseline", f"{r['baseline_ratio']:.1f}x"),
        ("obstacle scaling (median step)", "   ".join(
            f"{k}: {v:.0f} us" for k, v in r["obstacle_scaling"].items())),
        ("per extra obstacle", f"{r['per_obstacle_us']:.2f} us"),
    ]
    width = max(len(k) for k, _ in rows)
    for k, v in rows:
        print(f"{k:<{width}}  {v}")
    wb = r.get("whole_body")
    if wb:
        print("whole body (K spheres x N balls): step median / p99, mean clearance rows")
        for cell in wb["table"]:
            print(f"  K {cell['spheres']:>2}  N {cell['obstacles']:>2}  "
                  f"{cell['median_us']:6.0f} / {cell['p99_us']:6.0f} us  "
                  f"{cell['rows']:6.1f} rows")
        print(f"  per pair (row) {wb['per_row_us']:.2f} us")


WHOLE_BODY_URL = "package://drake_models/iiwa_description/urdf/iiwa14_spheres_collision.urdf"
SPHERE_COUNTS = (1, 3, 12)
WHOLE_BODY_Q0 = np.array([0.0, 0.6, 0.0, -1.2, 0.0, 0.8, 0.0])
WHOLE_BODY_TASK = "obstacles"


def whole_body_loop(spheres: int, centers: np.ndarray, radii: np.ndarray, steps: int,
                    activation: float = 0.2):
    """``steps`` control steps of a resting iiwa whose controller model
    keeps its ``spheres`` most distal collision spheres, balls at
    ``centers``, clearance rows on; returns the diagnostics log."""
    from pydrake.systems.framework import DiagramBuilder as Builder

    from drake_pbds.core.builder import add_pbds_qp_controller, plant_limits
    from drake_pbds.core.collision import SceneRobotModel, WholeBodyObstacles, make_scene_plant
    from drake_pbds.core.manifolds import Euclidean
    from drake_pbds.core.qp import ClearanceConstraints
    from drake_pbds.core.task_maps import Identity
    from drake_pbds.core.tasks import SpringDamper
    from drake_pbds.core.tree import PbdsTree
    from drake_pbds.models import add_robot

    def add(plant):
        return add_robot(plant, WHOLE_BODY_URL, "base")

    # the distal spheres: those of the bodies farthest down the chain first
    probe = SceneRobotModel(*make_scene_plant(add), "iiwa_link_7").geometry
    kept = {tuple(probe.names[i].split(":", 1))
            for i in np.argsort(-probe.body, kind="stable")[:spheres]}
    diagram, cplant = make_scene_plant(add, keep=lambda body, name: (body.name(), name) in kept)
    model = SceneRobotModel(diagram, cplant, "iiwa_link_7")
    builder = Builder()
    plant = builder.AddSystem(MultibodyPlant(1e-3))
    robot = add(plant)
    plant.Finalize()
    tree = PbdsTree(Euclidean(7), "q")
    tree.add_task("q", SpringDamper(Identity(Euclidean(7)), 25.0, 10.0, 1.0,
                                    target=WHOLE_BODY_Q0, name="posture"))
    tree.add_task("q", WholeBodyObstacles(model, centers, radii, activation=activation,
                                          name=WHOLE_BODY_TASK))
    ctrl = add_pbds_qp_controller(builder, model, tree, plant_limits(cplant, 10.0), 1e-3,
                                  tracked_node="q", plant=plant, model_instance=robot,
                                  clearance=ClearanceConstraints(WHOLE_BODY_TASK),
                                  initial_q=WHOLE_BODY_Q0)
    log = LogVectorOutput(ctrl.diagnostics_output, builder, 1e-3)
    sim = Simulator(builder.Build())
    plant.SetPositions(plant.GetMyMutableContextFromRoot(sim.get_mutable_context()), robot,
                       WHOLE_BODY_Q0)
    sim.Initialize()
    sim.AdvanceTo(steps * 1e-3)
    return log.FindLog(sim.get_context()).data().T


def main() -> int:
    parser = argparse.ArgumentParser(prog="drake-pbds benchmark", description=__doc__)
    add_arguments(parser)
    return run(parser.parse_args())


if __name__ == "__main__":
    raise SystemExit(main())


def whole_body(steps: int, seed: int = 0) -> dict:
    """The K x N table of :func:`whole_body_loop` (balls of radius 2-5 cm
    scattered 5-20 cm from the surface of the kept spheres, at rest)."""
    from drake_pbds.core.collision import SceneRobotModel, make_scene_plant
    from drake_pbds.models import add_robot

    rng = np.random.default_rng(seed)
    geo = SceneRobotModel(*make_scene_plant(lambda p: add_robot(p, WHOLE_BODY_URL, "base")),
                          "iiwa_link_7")
    plant, ctx = geo.plant, geo.plant.CreateDefaultContext()
    plant.SetPositions(ctx, WHOLE_BODY_Q0)
    g = geo.geometry
    centres = np.array([plant.CalcPointsPositions(ctx, g.frames[b], p, plant.world_frame())[:, 0]
                        for b, p in zip(g.body, g.p_BS)])
    distal = np.argsort(-g.body, kind="stable")
    table = []
    for k in SPHERE_COUNTS:
        for n in OBSTACLE_COUNTS:
            balls, radii = _scatter(rng, centres, g.radius, distal[:k], n)
            d = whole_body_loop(k, balls, radii, steps)[1:]
            step = d[:, _COL["step_time_us"]]
            table.append({"spheres": k, "obstacles": n, "median_us": float(np.median(step)),
                          "failures": int(d[-1, _COL["failures"]]),
                          "iterations": float(np.median(d[:, _COL["iterations"]])),
                          "p99_us": float(np.percentile(step, 99)),
                          "rows": float(np.mean(d[:, _COL["clearance_rows"]]))})
    rows = np.array([c["rows"] for c in table])
    median = np.array([c["median_us"] for c in table])
    return {"table": table, "per_row_us": float(np.polyfit(rows, median, 1)[0])}


def _scatter(rng, centres, sphere_radii, kept, n):
    """n balls (radius 2-5 cm) each 5-20 cm from the surface of one of the
    ``kept`` spheres and at least 5 cm from every robot sphere (so that no
    clearance row starts violated)."""
    balls, radii = [], []
    while len(balls) < n:
        i = kept[rng.integers(len(kept))]
        u = rng.normal(size=3)
        r, gap = rng.uniform(0.02, 0.05), rng.uniform(0.05, 0.2)
        c = centres[i] + u / np.linalg.norm(u) * (sphere_radii[i] + r + gap)
        if np.min(np.linalg.norm(centres - c, axis=1) - sphere_radii - r) >= 0.05:
            balls.append(c)
            radii.append(r)
    return np.array(balls), np.array(radii)
