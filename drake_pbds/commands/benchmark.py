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
  of clearance rows (the pairs within the activation distance whose row can
  bind over the acceleration box, at most ClearanceConstraints.max_pairs) and
  the per-row cost (the least-squares slope of the median step over the rows).

Every per-step time series (the controller step from the diagnostics'
``step_time_us``; the whole loop's wall time per simulator step, from a
Simulator monitor) is summed up by :func:`latency`: median, p99, p99.9, max
and the steps over 1 ms per 10 000. ``python_calls_per_step`` is cProfile's
``total_calls`` (Python functions and the C functions Python calls) over
``--call-steps`` steps of a fresh run, per step: deterministic for a code
version. ``--realtime`` (with ``--priority``, ``--cpu``) sets the process up
as ``drake-pbds control --realtime`` does (:class:`~drake_pbds.hardware.lcm_control.RealTime`)
and reports the cyclic garbage a full collection finds at the end.

``--compare VERSION [VERSION ...] --rounds N``: each VERSION is a folder
holding ``drake_pbds/`` or a git revision of this checkout (exported with
``git archive``); rounds of the paper's scene (:func:`paper_round`) alternate
between them (ABBA order), each in a subprocess running this file with
PYTHONPATH at the version's tree, so that every version's library is
measured by the same benchmark code; it prints each figure's median over
the rounds per version (with ``--whole-body``, each round also times the
K x N table, ``--scaling-steps`` steps per cell).

Wall-clock figures depend on the machine and its load; the JSON records
them, nothing asserts them.
"""

from __future__ import annotations

import argparse
import copy
import cProfile
import gc
import io
import json
import os
import pstats
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.controllers import InverseDynamicsController
from pydrake.systems.framework import DiagramBuilder, EventStatus
from pydrake.systems.primitives import LogVectorOutput, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from drake_pbds.scenario.errors import UserError
from drake_pbds.scenario.config import ObstacleConfig, ScenarioConfig, SpherePoint, load_scenario
from drake_pbds.scenario.diagram import build, make_plant
from drake_pbds.core import DIAGNOSTICS

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_DIAGRAM = ROOT / "diagrams" / "iiwa_sphere_obstacles.yaml"
OBSTACLE_COUNTS = (1, 5, 20, 50)
LATENCY_LIMIT_US = 1000.0  # a step over this misses a 1 kHz tick
CALLS_WARMUP_STEPS = 10    # steps run before cProfile counts
_COL = {name: i for i, name in enumerate(DIAGNOSTICS)}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("diagram", nargs="?",
                        help="scenario YAML (default: the paper's scenario; with --compare, "
                             "each version's own copy of it)")
    parser.add_argument("--steps", type=int, default=5000,
                        help="control steps of the main run (default 5000)")
    parser.add_argument("--scaling-steps", type=int, default=1000,
                        help="control steps of each obstacle-scaling run (default 1000)")
    parser.add_argument("--json", help="write the figures to this JSON file")
    parser.add_argument("--whole-body", action="store_true",
                        help="also time whole-body obstacle avoidance, K spheres x N balls")
    parser.add_argument("--call-steps", type=int, default=1000, metavar="N",
                        help="control steps cProfile counts the Python calls over (default "
                             "1000)")
    parser.add_argument("--compare", nargs="+", metavar="VERSION",
                        help="interleave rounds of the paper's scene between these versions "
                             "(folders holding drake_pbds/, or git revisions)")
    parser.add_argument("--rounds", type=int, default=3, metavar="N",
                        help="with --compare: rounds per version (default 3)")
    # imported here and in run(): a --compare worker runs this file against
    # versions of drake_pbds that may not have them
    from drake_pbds.hardware.lcm_control import add_realtime_arguments

    add_realtime_arguments(parser)


def _closed_loop(config: ScenarioConfig, steps: int):
    """Run ``steps`` control steps; returns (logs, wall seconds, the wall
    time of each simulator step in us)."""
    sim = build(config)
    simulator = sim.simulator()
    clock, stamps, succeeded = time.perf_counter, [], EventStatus.Succeeded()
    simulator.set_monitor(lambda context: stamps.append(clock()) or succeeded)
    # the heap frozen, as diagram.simulate runs the loop (frozen_heap; inline:
    # --compare runs this against versions that may not have it)
    gc.collect()
    gc.freeze()
    try:
        t0 = clock()
        simulator.AdvanceTo(steps * config.control_period)
        wall = clock() - t0
    finally:
        gc.unfreeze()
    simulator.clear_monitor()
    return sim.logs(simulator), wall, np.diff([t0, *stamps]) * 1e6


def latency(us) -> dict:
    """Jitter of per-step times ``us``: median, p99, p99.9, max, and the
    steps over :data:`LATENCY_LIMIT_US` per 10 000 steps."""
    us = np.asarray(us, float)
    p99, p99_9 = np.percentile(us, (99, 99.9))
    return {"median": float(np.median(us)), "p99": float(p99), "p99_9": float(p99_9),
            "max": float(np.max(us)),
            "over_1ms_per_10k": float(np.count_nonzero(us > LATENCY_LIMIT_US) * 1e4 / us.size)}


def _step_stats(diag: np.ndarray) -> dict:
    d = diag[1:]  # the initialization update is not a control step
    step = d[:, _COL["step_time_us"]]
    parts = {k: d[:, _COL[k]] for k in ("pbds_us", "qp_update_us", "qp_solve_us")}
    rest = step - sum(parts.values())
    return {
        "controller_step_us": latency(step),
        **{k: float(np.median(v)) for k, v in parts.items()},
        "system_overhead_us": float(np.median(rest)),
    }


def calls_per_step(config: ScenarioConfig, steps: int) -> float:
    """cProfile's ``total_calls`` per control step over ``steps`` steps of
    a fresh closed loop, after its first :data:`CALLS_WARMUP_STEPS`."""
    sim = build(config)
    simulator = sim.simulator()
    simulator.AdvanceTo(CALLS_WARMUP_STEPS * config.control_period)
    profile = cProfile.Profile()
    profile.enable()
    simulator.AdvanceTo((CALLS_WARMUP_STEPS + steps) * config.control_period)
    profile.disable()
    return pstats.Stats(profile).total_calls / steps


def paper_round(config: ScenarioConfig, steps: int, call_steps: int) -> dict:
    """The closed loop's figures for ``steps`` control steps: the
    controller step (:func:`latency`) and its parts, the loop's per-step
    jitter and real-time factor, the C++ baseline, the Python calls per step."""
    logs, wall, loop = _closed_loop(config, steps)
    loop_us = wall / steps * 1e6
    baseline_us = _baseline(config, logs["t"], logs["state"], steps)
    return {
        **_step_stats(logs["diagnostics"]),
        "steps": steps,
        "loop_step_us": loop_us,
        "loop_jitter_us": latency(loop),
        "realtime_factor": steps * config.control_period / wall,
        "baseline_step_us": baseline_us,
        "baseline_ratio": loop_us / baseline_us,
        "python_calls_per_step": calls_per_step(config, call_steps),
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
    steps = int(args.steps)
    if steps < 10:
        raise UserError("--steps: must be at least 10")
    if args.call_steps < 1:
        raise UserError("--call-steps: must be at least 1")
    from drake_pbds.hardware.lcm_control import RealTime, realtime_request

    request = realtime_request(args)
    if args.compare:
        if request is not None:
            raise UserError("--compare: measures each version without the real-time setup "
                           "(no --realtime)")
        return compare(args)
    diagram = args.diagram or str(DEFAULT_DIAGRAM)
    config = load_scenario(diagram)
    print(f"benchmark: {diagram}, {steps} steps at {1e3 * config.control_period:g} ms")
    realtime = RealTime(*request, log=print) if request is not None else None
    result = paper_round(config, steps, args.call_steps)
    scaling = {}
    for count in OBSTACLE_COUNTS:
        slogs, _, _ = _closed_loop(_with_obstacles(config, count), args.scaling_steps)
        scaling[str(count)] = _step_stats(slogs["diagnostics"])["controller_step_us"]["median"]
    result["obstacle_scaling"] = scaling
    result["per_obstacle_us"] = float(np.polyfit(np.array(OBSTACLE_COUNTS, float),
                                                 np.array(list(scaling.values())), 1)[0])
    if args.whole_body:
        result["whole_body"] = whole_body(args.scaling_steps)
    if realtime is not None:
        result["realtime"] = {"setup": realtime.lines, "cyclic_garbage_objects": gc.collect()}
    _print_table(result)
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


def _jitter(s: dict) -> str:
    return (f"median {s['median']:.0f} us   p99 {s['p99']:.0f}   p99.9 {s['p99_9']:.0f}   "
            f"max {s['max']:.0f}   > 1 ms: {s['over_1ms_per_10k']:.1f} per 10k steps")


def _print_table(r: dict) -> None:
    rows = [
        ("controller step (PBDS + QP)", _jitter(r["controller_step_us"])),
        ("  PBDS evaluation", f"median {r['pbds_us']:.0f} us"),
        ("  QP assembly/update", f"median {r['qp_update_us']:.0f} us"),
        ("  QP solve (OSQP)", f"median {r['qp_solve_us']:.0f} us"),
        ("  system overhead", f"median {r['system_overhead_us']:.0f} us"),
        ("closed loop per step", f"{r['loop_step_us']:.0f} us   real-time factor "
                                 f"{r['realtime_factor']:.2f}"),
        ("  wall time per step", _jitter(r["loop_jitter_us"])),
        ("Python calls per step (cProfile)", f"{r['python_calls_per_step']:.1f}"),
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
    rt = r.get("realtime")
    if rt:
        print(f"realtime: cyclic garbage found at the end: {rt['cyclic_garbage_objects']} "
              "objects")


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

    from drake_pbds.core import add_pbds_qp_controller, plant_limits
    from drake_pbds.core import SceneRobotModel, WholeBodyObstacles, make_scene_plant
    from drake_pbds.core import Euclidean
    from drake_pbds.core import ClearanceConstraints
    from drake_pbds.core import Identity
    from drake_pbds.core import SpringDamper
    from drake_pbds.core import PbdsTree
    from drake_pbds.core import add_robot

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


# -- --compare ---------------------------------------------------------------------
COMPARED = (  # the table's rows: (label, key path in paper_round's figures)
    ("step median, us", "controller_step_us.median"),
    ("step p99, us", "controller_step_us.p99"),
    ("step p99.9, us", "controller_step_us.p99_9"),
    ("step max, us", "controller_step_us.max"),
    ("steps > 1 ms per 10k", "controller_step_us.over_1ms_per_10k"),
    ("PBDS, us", "pbds_us"),
    ("QP update, us", "qp_update_us"),
    ("OSQP solve, us", "qp_solve_us"),
    ("loop per step, us", "loop_step_us"),
    ("loop step max, us", "loop_jitter_us.max"),
    ("loop steps > 1 ms per 10k", "loop_jitter_us.over_1ms_per_10k"),
    ("real-time factor", "realtime_factor"),
    ("ratio to the C++ baseline", "baseline_ratio"),
    ("Python calls per step", "python_calls_per_step"),
)


def _tree(version: str, dest: Path) -> tuple[Path, str]:
    """The source tree of a --compare version and what it is: a folder
    holding drake_pbds/, else a git revision of this checkout exported
    into ``dest``."""
    folder = Path(version)
    if (folder / "drake_pbds" / "__init__.py").is_file():
        return folder.resolve(), str(folder.resolve())
    git = ["git", "-C", str(ROOT)]
    rev = subprocess.run(git + ["rev-parse", "--verify", "--quiet", f"{version}^{{commit}}"],
                         capture_output=True, text=True)
    if rev.returncode:
        raise UserError(f"--compare {version}: neither a folder holding drake_pbds/ nor a git "
                       f"revision of {ROOT}")
    sha = rev.stdout.strip()
    archive = subprocess.run(git + ["archive", "--format=tar", sha], capture_output=True,
                             check=True)
    dest.mkdir(parents=True)
    with tarfile.open(fileobj=io.BytesIO(archive.stdout)) as tar:
        tar.extractall(dest, filter="data")
    return dest, f"{version} = {sha[:10]}"


def _round_in(tree: Path, diagram: Path, steps: int, call_steps: int, whole_body_steps: int,
              out: Path) -> dict:
    """:func:`paper_round` (and, with ``whole_body_steps`` > 0, :func:`whole_body`)
    in a subprocess importing ``tree``'s drake_pbds."""
    # each version's own worker (the module moved into commands/ with the layers)
    worker = next(w for w in (tree / "drake_pbds" / "commands" / "benchmark.py",
                              tree / "drake_pbds" / "benchmark.py", Path(__file__))
                  if w.is_file())
    res = subprocess.run([sys.executable, "-P", str(worker), str(diagram), str(steps),
                          str(call_steps), str(whole_body_steps), str(out)],
                         env={**os.environ, "PYTHONPATH": str(tree)},
                         capture_output=True, text=True)
    if res.returncode:
        raise UserError(f"--compare: the round in {tree} failed:\n{res.stderr.strip()[-3000:]}")
    got = json.loads(out.read_text())
    if not Path(got["drake_pbds"]).resolve().is_relative_to(tree):
        raise UserError(f"--compare: the round in {tree} imported {got['drake_pbds']}")
    return got["round"]


def _median(rounds: list):
    """The median over rounds of every figure of a (nested) figures dict."""
    if isinstance(rounds[0], dict):
        return {k: _median([r[k] for r in rounds]) for k in rounds[0]}
    if isinstance(rounds[0], list):  # e.g. the whole-body table: cell by cell
        return [_median([r[i] for r in rounds]) for i in range(len(rounds[0]))]
    return float(np.median(rounds))


def _figure(figures: dict, path: str) -> float:
    for part in path.split("."):
        figures = figures[part]
    return figures


def compare(args) -> int:
    """``--compare``: see the module's docstring."""
    if args.rounds < 1:
        raise UserError("--rounds: must be at least 1")
    with tempfile.TemporaryDirectory(prefix="drake-pbds-compare-") as tmp:
        tmp = Path(tmp)
        versions = []
        for i, version in enumerate(args.compare):
            tree, what = _tree(version, tmp / f"v{i}")
            diagram = Path(args.diagram).resolve() if args.diagram else \
                tree / DEFAULT_DIAGRAM.relative_to(ROOT)
            versions.append({"version": what, "tree": tree, "diagram": diagram, "rounds": []})
        print(f"benchmark --compare: {args.rounds} rounds of {args.steps} steps, "
              f"{len(versions)} versions interleaved")
        for r in range(args.rounds):
            for v in versions if r % 2 == 0 else versions[::-1]:
                figures = _round_in(v["tree"], v["diagram"], args.steps, args.call_steps,
                                    args.scaling_steps if args.whole_body else 0,
                                    tmp / "round.json")
                v["rounds"].append(figures)
                print(f"  round {r + 1}: {v['version']}: step median "
                      f"{figures['controller_step_us']['median']:.0f} us, real-time factor "
                      f"{figures['realtime_factor']:.2f}", flush=True)
    for v in versions:
        v["median"] = _median(v["rounds"])
    width = max(len(label) for label, _ in COMPARED)
    print(f"median over {args.rounds} rounds")
    for i, v in enumerate(versions):
        print(f"  [{i + 1}] {v['version']}")
    print(f"{'':<{width}}" + "".join(f"{f'[{i + 1}]':>12}" for i in range(len(versions))))
    for label, path in COMPARED:
        print(f"{label:<{width}}" + "".join(f"{_figure(v['median'], path):12.1f}"
                                            for v in versions))
    if args.whole_body:
        print("whole body, step median (p99), us")
        for c, cell in enumerate(versions[0]["median"]["whole_body"]["table"]):
            label = f"  K {cell['spheres']:.0f} x N {cell['obstacles']:.0f}"
            print(f"{label:<{width}}" + "".join(
                f"{v['median']['whole_body']['table'][c]['median_us']:7.0f} "
                f"({v['median']['whole_body']['table'][c]['p99_us']:3.0f})" for v in versions))
    if args.json:
        Path(args.json).write_text(json.dumps(
            {"rounds": args.rounds, "versions": [
                {k: str(x) if isinstance(x, Path) else x for k, x in v.items() if k != "tree"}
                for v in versions]}, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


def whole_body(steps: int, seed: int = 0) -> dict:
    """The K x N table of :func:`whole_body_loop` (balls of radius 2-5 cm
    scattered 5-20 cm from the surface of the kept spheres, at rest)."""
    from drake_pbds.core import SceneRobotModel, make_scene_plant
    from drake_pbds.core import add_robot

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


def _worker(argv: list[str]) -> int:
    """``python -P benchmark.py DIAGRAM STEPS CALL_STEPS WHOLE_BODY_STEPS OUT.json``:
    one :func:`paper_round` (and :func:`whole_body` when WHOLE_BODY_STEPS > 0)
    with the drake_pbds that PYTHONPATH names, written to OUT.json (a
    --compare round)."""
    import drake_pbds

    diagram, steps, call_steps, whole_body_steps, out = argv
    figures = paper_round(load_scenario(diagram), int(steps), int(call_steps))
    if int(whole_body_steps):
        figures["whole_body"] = whole_body(int(whole_body_steps))
    Path(out).write_text(json.dumps({"drake_pbds": drake_pbds.__file__, "round": figures}))
    return 0


if __name__ == "__main__":  # a --compare worker (see _worker)
    raise SystemExit(_worker(sys.argv[1:]))
