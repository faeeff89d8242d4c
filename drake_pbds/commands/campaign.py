"""Randomized reliability campaign: many random scenes, each run to the end.

Each run draws, from its own seed, a start and a goal on the sphere and 1-5
obstacles (the base scenario's obstacles are replaced; everything else, the
gains and the limits, is kept), builds the closed loop in a worker process
and simulates it for the whole duration. The figures of merit of
:func:`drake_pbds.analysis.metrics.compute_metrics` are collected per run and
summarized (``--json FILE`` writes the summary and every run).

Sampling (:class:`Space`): start and goal directions are uniform on the
part of the sphere that faces the robot's base and the arm reaches
(unit direction from the centre with x <= ``x_max`` and z >= ``z_min``);
obstacle radii are uniform in ``obstacle_radius``; most obstacles are
placed near the great-circle arc from the start to the goal (where they
matter), the others anywhere in the region. A draw is rejected, and drawn
again from the same generator, when it is geometrically impossible or
unreachable:

- start and goal closer than ``min_start_goal`` (geodesic);
- an obstacle within ``point_clearance`` of the start or the goal (distance
  to its boundary; 0 would be "covers it");
- two obstacles closer than ``obstacle_gap`` (boundary to boundary);
- inverse kinematics (tool point on the point, tool z-axis at the centre)
  fails for the start or for the goal (the goal seeded from the start's
  joints), or its solution lies within ``joint_margin`` of a joint limit;
- ``ConfigError`` from :func:`drake_pbds.scenario.config.validate`.

Determinism: run ``i`` of a campaign with seed ``S`` draws from
``numpy.random.default_rng(run_seed)``, ``run_seed`` derived from
``(S, i)`` by ``numpy.random.SeedSequence``; so the results depend on the
seed only, not on the number of workers or their scheduling, and
``--replay RUN_SEED`` runs one reported run again.

Converged: as :func:`drake_pbds.analysis.metrics.convergence` (within 5 mm of the
goal at the end and for the last 0.5 s). Limit violations are checked at
every control step against the robot's nominal limits (effort, velocity,
position, relative tolerance :data:`LIMIT_RTOL`), an obstacle
penetration is a negative minimum clearance (tool point inside an
obstacle's geodesic disc), a crash is any exception while building or
simulating an accepted draw (or a worker process that died).

Run with ``drake-pbds campaign --n 4 --seed 1`` or
``python -m drake_pbds.commands.campaign --n 4 --seed 1``.
"""

from __future__ import annotations

import argparse
import dataclasses as dc
import json
import math
import multiprocessing
import os
import signal
import sys
import threading
import time
import traceback
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

import numpy as np

from drake_pbds.core import angle_between

DEFAULT_SCENARIO = Path(__file__).resolve().parents[2] / "diagrams" / "iiwa_sphere_campaign.yaml"
LIMIT_RTOL = 0.0
"""Relative tolerance of the limit checks: none (the QP backs its velocity bound
off by the solver's tolerance)."""
CONVERGED_DEFINITION = ("tool point within metrics.GOAL_TOLERANCE_M (5 mm) of the goal at the end "
                        "and for the last metrics.SETTLE_S (0.5 s) of the run")


@dc.dataclass(frozen=True)
class Space:
    """What a campaign draws, and which draws it rejects (see module doc)."""

    x_max: float = -0.3
    """Start/goal unit directions from the centre: x component at most this."""
    z_min: float = 0.1
    """... and z component at least this."""
    min_start_goal: float = 0.10
    """m, geodesic."""
    obstacles: tuple[int, int] = (1, 5)
    obstacle_radius: tuple[float, float] = (0.03, 0.06)
    """m, geodesic."""
    near_path_fraction: float = 0.7
    """Probability that an obstacle is put near the start-goal arc."""
    path_offset: float = 0.05
    """m: an obstacle near the arc is at most this far to its side."""
    point_clearance: float = 0.02
    """m: start and goal at least this far outside every obstacle."""
    obstacle_gap: float = 0.01
    """m: between the boundaries of two obstacles."""
    joint_margin: float = 0.1
    """rad: IK solutions at least this far from every joint limit."""
    max_attempts: int = 1000


# -- drawing -----------------------------------------------------------------
def run_seed(seed: int, index: int) -> int:
    """The seed of run ``index`` of a campaign with seed ``seed``."""
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1, np.uint32)[0])


def _unit(v) -> np.ndarray:
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def _region_direction(rng, space: Space) -> np.ndarray:
    while True:
        d = _unit(rng.normal(size=3))
        if d[0] <= space.x_max and d[2] >= space.z_min:
            return d


def _near_path(rng, start, goal, r, space: Space) -> np.ndarray:
    """A direction near the great-circle arc from start to goal."""
    total = angle_between(start, goal)
    axis = _unit(np.cross(start, goal))
    s = rng.uniform(0.2, 0.8) * total
    tangent = np.cross(axis, start)
    on_arc = math.cos(s) * start + math.sin(s) * tangent
    lateral = rng.uniform(-space.path_offset, space.path_offset) / r
    return _unit(math.cos(lateral) * on_arc + math.sin(lateral) * axis)


def draw_geometry(rng, r: float, space: Space, reject=None):
    """One candidate draw: start and goal directions and obstacles
    [(direction, radius)], or None. The number k of obstacles is drawn
    first; obstacles are drawn again (100 k draws in all) until k fit, so
    that rejections do not bias the draws towards fewer obstacles. ``reject(why)``
    counts the rejections."""
    reject = reject or (lambda why: None)
    start = _region_direction(rng, space)
    goal = _region_direction(rng, space)
    if r * angle_between(start, goal) < space.min_start_goal:
        reject("start and goal too close")
        return None
    k = int(rng.integers(space.obstacles[0], space.obstacles[1] + 1))
    obstacles = []
    for _ in range(100 * k):
        if len(obstacles) == k:
            break
        radius = float(rng.uniform(*space.obstacle_radius))
        if rng.uniform() < space.near_path_fraction:
            d = _near_path(rng, start, goal, r, space)
        else:
            d = _region_direction(rng, space)
        why = None
        for name, p in (("start", start), ("goal", goal)):
            if r * angle_between(d, p) - radius < space.point_clearance:
                why = f"obstacle covers or touches the {name}"
        for d2, r2 in obstacles:
            if r * angle_between(d, d2) - radius - r2 < space.obstacle_gap:
                why = "obstacles overlap"
        if why:
            reject(why)
        else:
            obstacles.append((d, radius))
    if len(obstacles) < k:
        reject(f"cannot place {k} obstacles")
        return None
    return start, goal, obstacles


_CACHE: dict = {}


def _base(path: str):
    """The base scenario and a controller plant for IK (once per process)."""
    if path not in _CACHE:
        from pydrake.multibody.plant import MultibodyPlant

        from drake_pbds.scenario.config import load_scenario
        from drake_pbds.scenario.diagram import make_plant, scenario_limits

        config = load_scenario(path)
        plant = MultibodyPlant(0.0)
        make_plant(config, plant, payload=False, file=path)
        _CACHE[path] = (config, plant, scenario_limits(plant, config, scaled=False, file=path))
    return _CACHE[path]


def scenario_for(base, start, goal, obstacles, duration=None):
    """A copy of the base ScenarioConfig with this draw's points."""
    from drake_pbds.scenario.config import ObstacleConfig, SpherePoint

    config = dc.replace(base)
    config.start = SpherePoint(direction=[float(x) for x in start])
    config.goal = SpherePoint(direction=[float(x) for x in goal])
    config.obstacles = [ObstacleConfig(SpherePoint(direction=[float(x) for x in d]), float(rr))
                        for d, rr in obstacles]
    # the draw's start is reached by IK: the base's fixed joints (if any) would
    # start every run from the base's own start
    config.initial = dc.replace(base.initial, q=[])
    if duration is not None:
        config.duration = float(duration)
    return config


def _ik(plant, config, limits, space: Space):
    """IK joints of config's start, or (None, reason)."""
    from drake_pbds.scenario.config import ConfigError
    from drake_pbds.scenario.diagram import initial_joints
    from drake_pbds.scenario.sphere_scene import geometry

    try:
        q = initial_joints(plant, config, geometry(config))
    except ConfigError:
        return None, "unreachable (IK fails)"
    margin = float(np.min(np.minimum(q - limits.q_min, limits.q_max - q)))
    if margin < space.joint_margin:
        return None, f"IK solution within {space.joint_margin:g} rad of a joint limit"
    return q, None


def draw_scenario(base_path: str, seed: int, space: Space = Space(), duration=None):
    """The accepted ScenarioConfig of a run seed, and the rejections
    {reason: count} on the way. Raises RuntimeError after max_attempts."""
    from drake_pbds.scenario.config import ConfigError, validate

    base, plant, limits = _base(base_path)
    rng = np.random.default_rng(seed)
    rejected: dict[str, int] = {}

    def reject(why):
        rejected[why] = rejected.get(why, 0) + 1

    for _ in range(space.max_attempts):
        draw = draw_geometry(rng, base.sphere.radius, space, reject)
        if draw is None:
            continue
        start, goal, obstacles = draw
        config = scenario_for(base, start, goal, obstacles, duration)
        try:
            validate(config, f"<run seed {seed}>")
        except ConfigError as err:
            reject(f"config: {str(err).split(': ', 2)[-1]}")
            continue
        q0, why = _ik(plant, config, limits, space)
        if q0 is None:
            reject(f"start {why}")
            continue
        at_goal = scenario_for(base, goal, goal, [], duration)
        at_goal.initial.ik_seed = q0.tolist()
        qg, why = _ik(plant, at_goal, limits, space)
        if qg is None:
            reject(f"goal {why}")
            continue
        config.initial.q = q0.tolist()
        return config, rejected
    raise RuntimeError(f"run seed {seed}: no acceptable draw in {space.max_attempts} attempts "
                       f"(rejections: {rejected})")


# -- one run -----------------------------------------------------------------
def describe(config) -> dict:
    """The drawn part of a scenario, in world coordinates."""
    from drake_pbds.scenario.sphere_scene import geometry

    geo = geometry(config)
    return {
        "start": np.round(geo.start, 6).tolist(),
        "goal": np.round(geo.goal, 6).tolist(),
        "start_direction": np.round(_unit(geo.start - geo.sphere.center), 6).tolist(),
        "goal_direction": np.round(_unit(geo.goal - geo.sphere.center), 6).tolist(),
        "start_goal_geodesic_m": round(geo.sphere.geodesic_distance(geo.start, geo.goal), 6),
        "obstacles": [{"center": np.round(c, 6).tolist(), "radius": round(float(r), 6)}
                      for c, r in zip(geo.obstacle_centers, geo.obstacle_radii)],
        "q0": np.round(np.asarray(config.initial.q), 6).tolist(),
    }


def safety(sim, logs, metrics: dict) -> dict:
    """Limit and obstacle checks of a finished run, on every logged step."""
    n = sim.q0.size
    lim = sim.nominal_limits
    q, v, tau = logs["state"][:, :n], logs["state"][:, n:], logs["tau"]
    tol = 1.0 + LIMIT_RTOL
    span = lim.q_max - lim.q_min
    viol = {
        "torque": int(np.count_nonzero(np.any(np.abs(tau) > lim.tau_max * tol, axis=1))),
        "velocity": int(np.count_nonzero(np.any(np.abs(v) > lim.v_max * tol, axis=1))),
        "position": int(np.count_nonzero(np.any((q < lim.q_min - LIMIT_RTOL * span)
                                                | (q > lim.q_max + LIMIT_RTOL * span), axis=1))),
    }
    nonfinite = int(np.count_nonzero(~np.all(np.isfinite(logs["state"]), axis=1)))
    return {"limit_violation_steps": viol, "nonfinite_state_steps": nonfinite,
            "obstacle_penetration": bool(metrics["obstacle_clearance_min_m"] < 0.0)}


def _diagnosis(sim, logs, metrics) -> str:
    """Why a run did not converge, as far as its logs tell."""
    n = sim.q0.size
    lim = sim.nominal_limits
    p, pd = logs["ee_p"], logs["ee_v"]
    dist = np.linalg.norm(p - sim.geometry.goal, axis=1)
    speed = float(np.linalg.norm(pd[-1]))
    parts = [f"final goal distance {dist[-1] * 1e3:.1f} mm (closest {dist.min() * 1e3:.1f} mm)"]
    ref = metrics["reference"]
    if ref["failed"]:
        parts.append(f"the pure S^2 DS cannot be integrated: {ref['failed']}")
    elif not ref["converged"]:
        parts.append(f"the pure S^2 DS from the same start is itself "
                     f"{ref['goal_distance_final_m'] * 1e3:.1f} mm from the goal at the end "
                     "(the DS, not the robot, is too slow or stuck)")
    else:
        parts.append(f"the pure S^2 DS converges; the robot ends "
                     f"{ref['deviation_final_m'] * 1e3:.1f} mm from it "
                     f"(tracking RMSE max {max(metrics['tracking_rmse_m'].values()) * 1e3:.1f} mm)")
    parts.append(f"tool speed at the end {speed * 1e3:.1f} mm/s"
                 + (" (stalled)" if metrics["stalled"] else " (still moving)"))
    if metrics["chattering"]:
        parts.append(f"chattering ({metrics['acceleration_sign_changes_per_s_max']:.0f} "
                     "acceleration sign changes per second)")
    q = logs["state"][-1, :n]
    margin = np.minimum(q - lim.q_min, lim.q_max - q)
    near = [f"joint {j + 1} {margin[j]:.3f} rad from its limit"
            for j in np.flatnonzero(margin < 0.1)]
    if near:
        parts.append(", ".join(near))
    geo = sim.geometry
    if len(geo.obstacle_radii):
        gap = geo.obstacle_gaps(p[-1])[0]
        j = int(np.argmin(gap))
        parts.append(f"nearest obstacle {j} {gap[j] * 1e3:.1f} mm away")
    if metrics["sphere_deviation_max_m"] > 0.01:
        parts.append(f"left the sphere by up to {metrics['sphere_deviation_max_m'] * 1e3:.1f} mm")
    if metrics["qp_failures"]:
        parts.append(f"{metrics['qp_failures']} QP fallbacks")
    return "; ".join(parts)


def run_one(job: dict) -> dict:
    """Draw, build and simulate one run (in a worker process). Never raises."""
    from drake_pbds.scenario.diagram import build, simulate
    from drake_pbds.analysis.metrics import compute_metrics

    t0 = time.perf_counter()
    out = {"index": job["index"], "seed": job["seed"], "converged": False, "crashed": False,
           "reason": None}
    try:
        config, rejected = draw_scenario(job["base"], job["seed"], Space(**job.get("space", {})),
                                         job.get("duration"))
    except Exception as err:  # no draw: reported, not a crash of the controller
        out.update(draw_failed=True, reason=f"no scenario: {err}")
        out["wall_s"] = time.perf_counter() - t0
        return out
    out["rejected_draws"] = rejected
    out["scenario"] = describe(config)
    try:
        sim = build(config, file=f"<run seed {job['seed']}>")
        _, logs = simulate(sim)
        metrics = compute_metrics(sim, logs)
        out["metrics"] = metrics
        out.update(safety(sim, logs, metrics))
        out["converged"] = metrics["converged"]
        if not out["converged"]:
            out["reason"] = "not converged: " + _diagnosis(sim, logs, metrics)
    except Exception as err:
        out["crashed"] = True
        out["reason"] = f"crash: {type(err).__name__}: {err}"
        out["traceback"] = traceback.format_exc(limit=8)
    out["wall_s"] = time.perf_counter() - t0
    return out


# -- campaign ----------------------------------------------------------------
def _ignore_sigint() -> None:
    # Ctrl-C reaches the whole process group: the parent handles it
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _pool(workers: int) -> ProcessPoolExecutor:
    return ProcessPoolExecutor(max_workers=workers, initializer=_ignore_sigint,
                               mp_context=multiprocessing.get_context("spawn"))


def run_campaign(n: int, seed: int, base: str | os.PathLike = DEFAULT_SCENARIO,
                 duration: float | None = None, workers: int = 2, space: dict | None = None,
                 on_result=None, runner=None) -> list[dict]:
    """Results of runs 0..n-1, sorted by index. ``workers=0`` runs them in
    this process. A worker process that dies takes its pool with it: the
    runs it had not finished are run again, each alone in a fresh pool, and
    one that kills that too is reported as a crash. ``runner`` (a picklable
    module-level function of a job, default :func:`run_one`) is for tests."""
    runner = run_one if runner is None else runner
    jobs = _jobs(n, seed, base, duration, space)
    results: dict[int, dict] = {}

    def done(res):
        results[res["index"]] = res
        if on_result is not None:
            on_result(res, len(results), n)

    if workers <= 0:
        for job in jobs:
            done(runner(job))
        return [results[i] for i in range(n)]

    broken: list[dict] = []
    with _pool(min(workers, n) or 1) as ex:
        futures = {ex.submit(runner, job): job for job in jobs}
        try:
            for f in as_completed(futures):
                try:
                    done(f.result())
                except BrokenProcessPool:
                    broken.append(futures[f])
        except KeyboardInterrupt:  # Ctrl-C or SIGTERM: drop what has not started
            ex.shutdown(wait=True, cancel_futures=True)
            raise
    for job in sorted(broken, key=lambda j: j["index"]):  # each alone
        with _pool(1) as ex:
            try:
                done(ex.submit(runner, job).result())
            except BrokenProcessPool:
                done({"index": job["index"], "seed": job["seed"], "converged": False,
                      "crashed": True, "reason": "crash: the worker process died"})
    return [results[i] for i in range(n)]


def _jobs(n, seed, base, duration, space) -> list[dict]:
    return [{"index": i, "seed": run_seed(seed, i), "base": str(base), "duration": duration,
             "space": dict(space or {})} for i in range(n)]


class EngineError(RuntimeError):
    """The Ray engine cannot start (Ray missing, no cluster at the address)."""


def run_campaign_ray(n: int, seed: int, base: str | os.PathLike = DEFAULT_SCENARIO,
                     duration: float | None = None, space: dict | None = None,
                     address: str | None = None, on_result=None, runner=None,
                     progress: bool = True) -> list[dict]:
    """:func:`run_campaign` on a Ray cluster: the same jobs, one Ray task
    each, so the same results for the same seed. ``address`` is an existing
    cluster's (``ray://head:10001`` or ``auto``); None starts a local
    instance unless one is already running in this process. Every node needs
    drake_pbds installed and the base file and DRAKE_PBDS_MODELS_DIR (passed
    on to the workers) at the same paths. A task whose worker dies is
    reported as a crash of its run only."""
    try:
        import ray
    except ImportError:
        raise EngineError("--engine ray needs Ray: pip install 'drake_pbds[cluster]'") from None
    runner = run_one if runner is None else runner
    started = not ray.is_initialized()  # a local instance of ours: shut down at the end
    if started:
        env = {k: os.environ[k] for k in ("DRAKE_PBDS_MODELS_DIR",) if k in os.environ}
        try:
            ray.init(address=address, runtime_env={"env_vars": env}, log_to_driver=False,
                     **({} if address else {"include_dashboard": False}))
        except (ConnectionError, RuntimeError, ValueError) as err:
            raise EngineError(f"--address {address}: cannot connect to a Ray cluster: "
                              f"{err}") from None
    try:
        return _gather_ray(ray, ray.remote(runner), _jobs(n, seed, base, duration, space),
                           on_result, progress)
    finally:
        if started:
            ray.shutdown()


def _gather_ray(ray, task, job_list, on_result, progress) -> list[dict]:
    from tqdm import tqdm

    n = len(job_list)
    jobs = {task.remote(job): job for job in job_list}
    results: dict[int, dict] = {}
    pending = list(jobs)
    with tqdm(total=n, desc="campaign (ray)", unit="run", file=sys.stderr,
              disable=not progress, dynamic_ncols=True) as bar:
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            job = jobs[ready[0]]
            try:
                res = ray.get(ready[0])
            except ray.exceptions.RayError as err:  # the task's worker died
                res = {"index": job["index"], "seed": job["seed"], "converged": False,
                       "crashed": True, "reason": f"crash: the Ray task failed: "
                                                  f"{type(err).__name__}"}
            results[res["index"]] = res
            bar.update(1)
            if on_result is not None:
                on_result(res, len(results), n)
    return [results[i] for i in range(n)]


def summarize(results: list[dict]) -> dict:
    """The campaign's figures over its runs (see module doc for definitions)."""
    ran = [r for r in results if "metrics" in r]
    ms = [r["metrics"] for r in ran]
    n = len(results)

    def agg(key, fn, default=None):
        vals = [m[key] for m in ms if m.get(key) is not None]
        return float(fn(vals)) if vals else default

    kinds = ("torque", "velocity", "position")
    by_kind = {k: sum(1 for r in ran if r["limit_violation_steps"][k] > 0) for k in kinds}
    goal = np.array([m["goal_distance_final_m"] for m in ms]) if ms else np.zeros(0)
    rmse = [max(m["tracking_rmse_m"].values()) for m in ms
            if m["tracking_rmse_m"]["x"] is not None]
    conv = [r for r in results if r["converged"]]
    t_conv = [r["metrics"]["time_to_goal_s"] for r in conv]
    rejected: dict[str, int] = {}
    for r in results:
        for why, c in r.get("rejected_draws", {}).items():
            rejected[why] = rejected.get(why, 0) + c
    return {
        "runs": n,
        "converged": len(conv),
        "converged_fraction": len(conv) / n if n else 0.0,
        "converged_definition": CONVERGED_DEFINITION,
        "obstacle_clearance_min_m": agg("obstacle_clearance_min_m", min),
        "obstacle_penetrations": sum(1 for r in ran if r["obstacle_penetration"]),
        "limit_violations": sum(1 for r in ran
                                if any(r["limit_violation_steps"][k] for k in kinds)),
        "limit_violations_by_kind": by_kind,
        "limit_violation_definition": (
            "runs with at least one control step where |tau| > effort limit, |v| > velocity "
            f"limit or q outside its limits (nominal limits, relative tolerance {LIMIT_RTOL:g})"),
        "qp_fallbacks": int(sum(m["qp_failures"] for m in ms)),
        "runs_with_qp_fallbacks": sum(1 for m in ms if m["qp_failures"]),
        "nan_outputs": int(sum(m["nan_outputs"] for m in ms)),
        "nonfinite_state_steps": int(sum(r["nonfinite_state_steps"] for r in ran)),
        "invalid_states": int(sum(m["invalid_states"] for m in ms)),
        "crashes": sum(1 for r in results if r["crashed"]),
        "draw_failures": sum(1 for r in results if r.get("draw_failed")),
        "torque_ratio_max": agg("torque_ratio_max", max),
        "velocity_ratio_max": agg("velocity_ratio_max", max),
        "joint_limit_margin_min_rad": agg("joint_limit_margin_min_rad", min),
        "sphere_deviation_max_m": agg("sphere_deviation_max_m", max),
        "tracking_rmse_max_m": max(rmse) if rmse else None,
        "tracking_rmse_median_m": float(np.median(rmse)) if rmse else None,
        "goal_distance_final_m": ({"median": float(np.median(goal)),
                                   "p90": float(np.percentile(goal, 90)),
                                   "max": float(goal.max())} if goal.size else None),
        "failures_where_ds_itself_does_not_converge": sum(
            1 for r in ran if not r["converged"] and not r["metrics"]["reference"]["converged"]),
        "time_to_goal_s": ({"median": float(np.median(t_conv)), "max": float(max(t_conv))}
                           if t_conv else None),
        "obstacles_per_run": ({str(k): sum(1 for r in ran if len(r["scenario"]["obstacles"]) == k)
                               for k in range(Space.obstacles[0], Space.obstacles[1] + 1)}),
        "rejected_draws": dict(sorted(rejected.items(), key=lambda kv: -kv[1])),
        "failures": [{"index": r["index"], "seed": r["seed"], "reason": r["reason"],
                      **({"scenario": r["scenario"]} if "scenario" in r else {})}
                     for r in results if not r["converged"]],
    }


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", nargs="?", default=str(DEFAULT_SCENARIO),
                        help="base scenario YAML (gains, limits, sphere; its obstacles are "
                             "replaced) [default: %(default)s]")
    parser.add_argument("--n", type=int, default=20, help="number of runs [%(default)s]")
    parser.add_argument("--seed", type=int, default=0, help="campaign seed [%(default)s]")
    parser.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1),
                        help="worker processes of the local engine; 0 runs in this process "
                             "[%(default)s]")
    parser.add_argument("--engine", choices=("local", "ray"), default="local",
                        help="where the runs go: worker processes on this machine, or a Ray "
                             "cluster (pip install 'drake_pbds[cluster]') [%(default)s]")
    parser.add_argument("--address", default=None,
                        help="with --engine ray: the cluster's address (e.g. "
                             "ray://head:10001, or auto); default: a local Ray instance")
    parser.add_argument("--duration", type=float, default=None,
                        help="simulated seconds per run [the scenario's duration]")
    parser.add_argument("--json", metavar="FILE", default=None,
                        help="write the summary and every run's results as JSON")
    parser.add_argument("--replay", metavar="RUN_SEED", type=int, default=None,
                        help="run only the draw of this run seed (as reported in failures)")
    parser.add_argument("--min-converged", type=float, default=0.0, metavar="FRACTION",
                        help="exit 1 if the converged fraction is below this [%(default)s]")
    parser.add_argument("--quiet", action="store_true", help="no per-run progress lines")


def _progress(res: dict, k: int, n: int) -> None:
    if res.get("crashed"):
        status = res["reason"]
    elif res.get("draw_failed"):
        status = res["reason"]
    else:
        m = res["metrics"]
        status = (f"{'converged' if res['converged'] else 'NOT converged'} "
                  f"goal {m['goal_distance_final_m'] * 1e3:.2f} mm, "
                  f"clearance {m['obstacle_clearance_min_m'] * 1e3:.1f} mm, "
                  f"tau {m['torque_ratio_max']:.2f}, v {m['velocity_ratio_max']:.2f}, "
                  f"fallbacks {m['qp_failures']}")
    print(f"[{k}/{n}] run {res['index']} seed {res['seed']}: {status} "
          f"({res.get('wall_s', 0):.1f} s)", file=sys.stderr, flush=True)


def _terminate(signum, frame):
    raise KeyboardInterrupt(f"signal {signum}")


def run(args) -> int:
    """The ``campaign`` command. Exit code 0 if no run crashed, violated a
    limit, entered an obstacle or output NaN (and the converged fraction is
    at least --min-converged); 1 otherwise; 2 for bad arguments."""
    from drake_pbds.scenario.config import ConfigError, load_scenario
    from drake_pbds.scenario.diagram import initial_joints
    from drake_pbds.core import ModelError
    from drake_pbds.scenario.sphere_scene import geometry

    base = Path(args.scenario)
    try:
        base_config = load_scenario(base)
        # what the file alone decides (robot frames, models, IK seed, limits)
        # fails here once, not as a failure of every run
        _, plant, _ = _base(str(base))
        initial_joints(plant, base_config, geometry(base_config))
    except (ConfigError, ModelError) as err:
        msg = str(err)
        print(f"error: {msg if msg.startswith(str(base)) else f'{base}: {msg}'}",
              file=sys.stderr)
        return 2
    if args.n < 1 and args.replay is None:
        print("error: --n must be at least 1", file=sys.stderr)
        return 2
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        print("error: --duration must be positive", file=sys.stderr)
        return 2
    duration = base_config.duration if args.duration is None else args.duration
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _terminate)
    t0 = time.perf_counter()
    on_result = None if args.quiet else _progress
    if args.replay is not None:
        res = run_one({"index": 0, "seed": args.replay, "base": str(base), "duration": duration})
        if on_result:
            on_result(res, 1, 1)
        results = [res]
    else:
        try:
            if args.engine == "ray":
                results = run_campaign_ray(args.n, args.seed, base, duration,
                                           address=args.address, on_result=on_result,
                                           progress=not args.quiet)
            else:
                results = run_campaign(args.n, args.seed, base, duration, args.workers,
                                       on_result=on_result)
        except EngineError as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            print("campaign: interrupted; no report written", file=sys.stderr)
            return 130
    summary = {
        "command": " ".join([Path(sys.argv[0]).name if sys.argv else "campaign"] + sys.argv[1:]),
        "seed": args.seed if args.replay is None else None,
        "replay": args.replay,
        "base_scenario": str(base),
        "duration_s": duration,
        "engine": args.engine,
        "workers": args.workers if args.engine == "local" else None,
        "space": dc.asdict(Space()),
        **summarize(results),
        "wall_time_s": time.perf_counter() - t0,
    }
    brief = {k: v for k, v in summary.items() if k not in ("failures", "space")}
    print(json.dumps(brief, indent=2))
    for f in summary["failures"]:
        print(f"FAILED run {f['index']} (seed {f['seed']}): {f['reason']}", file=sys.stderr)
    if args.json:
        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({**summary, "results": results}, indent=2) + "\n")
    bad = (summary["crashes"] or summary["limit_violations"] or summary["obstacle_penetrations"]
           or summary["nan_outputs"] or summary["nonfinite_state_steps"]
           or summary["draw_failures"])
    if bad or summary["converged_fraction"] < args.min_converged:
        return 1
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m drake_pbds.commands.campaign",
                                     description=__doc__.split("\n\n")[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    # through the package module, so that spawned workers unpickle
    # drake_pbds.commands.campaign.run_one, not __main__'s copy
    from drake_pbds.commands import campaign as _campaign

    sys.exit(_campaign.main())
