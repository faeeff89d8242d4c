"""A randomized reliability campaign: many random scenes
(:mod:`drake_pbds.analysis.campaign_draws`), each built and simulated to the
end in a worker process (or a Ray task), their figures summarized.

Per run (:func:`run_one`): the figures of merit of
:func:`drake_pbds.analysis.metrics.compute_metrics` and the safety checks
of :func:`safety`. Converged: as :func:`drake_pbds.analysis.metrics.convergence`
(within 5 mm of the goal at the end and for the last 0.5 s). Limit
violations are checked at every control step against the robot's nominal
limits (effort, velocity, position, relative tolerance :data:`LIMIT_RTOL`),
an obstacle penetration is a negative minimum clearance (tool point inside
an obstacle's geodesic disc), a crash is any exception while building or
simulating an accepted draw (or a worker process that died).
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
import time
import traceback
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool

import numpy as np

from drake_pbds.analysis.campaign_draws import (DEFAULT_SCENARIO, Space, describe,
                                                draw_scenario, run_seed)

LIMIT_RTOL = 0.0
# rad: OSQP meets the acceleration box to its tolerance (~1e-4 rad/s^2), which
# at a position bound is ~1e-10 rad per step: closer than this is on the bound
POSITION_TOL = 1e-6
"""Relative tolerance of the limit checks: none (the QP backs its velocity bound
off by the solver's tolerance)."""
CONVERGED_DEFINITION = ("tool point within metrics.GOAL_TOLERANCE_M (5 mm) of the goal at the end "
                        "and for the last metrics.SETTLE_S (0.5 s) of the run")
VIOLATION_KINDS = ("torque", "velocity", "position")


# -- one run -----------------------------------------------------------------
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
        "position": int(np.count_nonzero(np.any(
            (q < lim.q_min - LIMIT_RTOL * span - POSITION_TOL)
            | (q > lim.q_max + LIMIT_RTOL * span + POSITION_TOL), axis=1))),
    }
    nonfinite = int(np.count_nonzero(~np.all(np.isfinite(logs["state"]), axis=1)))
    return {"limit_violation_steps": viol, "nonfinite_state_steps": nonfinite,
            "obstacle_penetration": bool(metrics["obstacle_clearance_min_m"] < 0.0)}


def _reference_diagnosis(metrics: dict) -> str:
    """What the pure S^2 DS from the same start does."""
    ref = metrics["reference"]
    if ref["failed"]:
        return f"the pure S^2 DS cannot be integrated: {ref['failed']}"
    if not ref["converged"]:
        return (f"the pure S^2 DS from the same start is itself "
                f"{ref['goal_distance_final_m'] * 1e3:.1f} mm from the goal at the end "
                "(the DS, not the robot, is too slow or stuck)")
    return (f"the pure S^2 DS converges; the robot ends "
            f"{ref['deviation_final_m'] * 1e3:.1f} mm from it "
            f"(tracking RMSE max {max(metrics['tracking_rmse_m'].values()) * 1e3:.1f} mm)")


def limit_margins_at_end(sim, logs) -> np.ndarray:
    """rad: each joint's distance to its nearer position limit at the end."""
    q, lim = logs["state"][-1, :sim.q0.size], sim.nominal_limits
    return np.minimum(q - lim.q_min, lim.q_max - q)


def _near_limits(sim, logs) -> str | None:
    margin = limit_margins_at_end(sim, logs)
    near = [f"joint {j + 1} {margin[j]:.3f} rad from its limit"
            for j in np.flatnonzero(margin < 0.1)]
    return ", ".join(near) or None


def _diagnosis(sim, logs, metrics) -> str:
    """Why a run did not converge, as far as its logs tell."""
    p, pd = logs["ee_p"], logs["ee_v"]
    dist = np.linalg.norm(p - sim.geometry.goal, axis=1)
    speed = float(np.linalg.norm(pd[-1]))
    parts = [f"final goal distance {dist[-1] * 1e3:.1f} mm (closest {dist.min() * 1e3:.1f} mm)",
             _reference_diagnosis(metrics),
             f"tool speed at the end {speed * 1e3:.1f} mm/s"
             + (" (stalled)" if metrics["stalled"] else " (still moving)")]
    if metrics["chattering"]:
        parts.append(f"chattering ({metrics['acceleration_sign_changes_per_s_max']:.0f} "
                     "acceleration sign changes per second)")
    parts.append(_near_limits(sim, logs))
    geo = sim.geometry
    if len(geo.obstacle_radii):
        gap = geo.obstacle_gaps(p[-1])[0]
        j = int(np.argmin(gap))
        parts.append(f"nearest obstacle {j} {gap[j] * 1e3:.1f} mm away")
    if metrics["sphere_deviation_max_m"] > 0.01:
        parts.append(f"left the sphere by up to {metrics['sphere_deviation_max_m'] * 1e3:.1f} mm")
    if metrics["qp_failures"]:
        parts.append(f"{metrics['qp_failures']} QP fallbacks")
    return "; ".join(p for p in parts if p)


def _simulated(config, seed) -> dict:
    """Build and simulate an accepted draw: its metrics and safety checks."""
    # looked up when called (the tests replace simulate)
    from drake_pbds.analysis.metrics import compute_metrics
    from drake_pbds.scenario.diagram import build, simulate

    sim = build(config, file=f"<run seed {seed}>")
    _, logs = simulate(sim)
    metrics = compute_metrics(sim, logs)
    out = {"metrics": metrics, **safety(sim, logs, metrics), "converged": metrics["converged"]}
    if not out["converged"]:
        out["reason"] = "not converged: " + _diagnosis(sim, logs, metrics)
    return out


def run_one(job: dict) -> dict:
    """Draw, build and simulate one run (in a worker process). Never raises."""
    t0 = time.perf_counter()
    out = {"index": job["index"], "seed": job["seed"], "converged": False, "crashed": False,
           "reason": None}
    if job.get("family", "sphere") != "sphere":
        return _run_family(job, out, t0)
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
        out.update(_simulated(config, job["seed"]))
    except Exception as err:
        out["crashed"] = True
        out["reason"] = f"crash: {type(err).__name__}: {err}"
        out["traceback"] = traceback.format_exc(limit=8)
    out["wall_s"] = time.perf_counter() - t0
    return out


def _run_family(job: dict, out: dict, t0: float) -> dict:
    """A run of the whole-body or cell family
    (:mod:`drake_pbds.analysis.campaign_whole_body_runs`)."""
    from drake_pbds.analysis.campaign_whole_body_runs import run_whole_body

    try:
        run_whole_body(job, out)
    except Exception as err:
        out["crashed"] = "scenario_yaml" in out  # no draw is not the controller's crash
        out["draw_failed"] = not out["crashed"]
        out["reason"] = f"{'crash' if out['crashed'] else 'no scenario'}: {type(err).__name__}: {err}"
        out["traceback"] = traceback.format_exc(limit=8)
    out["wall_s"] = time.perf_counter() - t0
    return out


def _crash(job: dict, reason: str) -> dict:
    return {"index": job["index"], "seed": job["seed"], "converged": False, "crashed": True,
            "reason": reason}


# -- local worker processes -------------------------------------------------------
def _ignore_sigint() -> None:
    # Ctrl-C reaches the whole process group: the parent handles it
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _pool(workers: int) -> ProcessPoolExecutor:
    return ProcessPoolExecutor(max_workers=workers, initializer=_ignore_sigint,
                               mp_context=multiprocessing.get_context("spawn"))


def jobs(n, seed, base, duration, space, family="sphere") -> list[dict]:
    """The jobs of runs 0..n-1 of a campaign with seed ``seed``."""
    return [{"index": i, "seed": run_seed(seed, i), "base": str(base), "duration": duration,
             "space": dict(space or {}), "family": family} for i in range(n)]


def _remaining(n, seed, base, duration, space, family, finished) -> tuple[dict, list[dict]]:
    """(the finished runs among 0..n-1 by index, the jobs of the others)."""
    done = {i: r for i, r in (finished or {}).items() if i < n}
    return done, [j for j in jobs(n, seed, base, duration, space, family)
                  if j["index"] not in done]


def _in_pool(runner, job_list, workers, done) -> list[dict]:
    """Run the jobs in a pool of ``workers``; the jobs of a pool that broke."""
    broken: list[dict] = []
    with _pool(workers) as ex:
        futures = {ex.submit(runner, job): job for job in job_list}
        reported = set()
        try:
            for f in as_completed(futures):
                reported.add(f)
                try:
                    done(f.result())
                except BrokenProcessPool:
                    broken.append(futures[f])
        except KeyboardInterrupt:  # Ctrl-C or SIGTERM: drop what has not started,
            ex.shutdown(wait=True, cancel_futures=True)  # keep what was running
            for f in futures:
                if f not in reported and f.done() and not f.cancelled() and not f.exception():
                    done(f.result())
            raise
    return broken


def run_campaign(n: int, seed: int, base: str | os.PathLike = DEFAULT_SCENARIO,
                 duration: float | None = None, workers: int = 2, space: dict | None = None,
                 on_result=None, runner=None, family: str = "sphere",
                 finished: dict | None = None) -> list[dict]:
    """Results of runs 0..n-1, sorted by index; ``finished`` (by index: a
    log's, :mod:`~drake_pbds.analysis.campaign_log`) are not run again.
    ``workers=0`` runs them in this process. A worker process that dies
    takes its pool with it: the runs it had not finished are run again,
    each alone in a fresh pool, and one that kills that too is reported as
    a crash. ``runner`` (a picklable
    module-level function of a job, default :func:`run_one`) is for tests."""
    runner = run_one if runner is None else runner
    results, job_list = _remaining(n, seed, base, duration, space, family, finished)

    def done(res):
        results[res["index"]] = res
        if on_result is not None:
            on_result(res, len(results), n)

    if workers <= 0:
        for job in job_list:
            done(runner(job))
        return [results[i] for i in range(n)]
    broken = _in_pool(runner, job_list, min(workers, len(job_list)) or 1, done)
    for job in sorted(broken, key=lambda j: j["index"]):  # each alone
        if _in_pool(runner, [job], 1, done):
            done(_crash(job, "crash: the worker process died"))
    return [results[i] for i in range(n)]


# -- a Ray cluster ------------------------------------------------------------------
class EngineError(RuntimeError):
    """The Ray engine cannot start (Ray missing, no cluster at the address)."""


def _ray_init(ray, address: str | None) -> None:
    env = {k: os.environ[k] for k in ("DRAKE_PBDS_MODELS_DIR",) if k in os.environ}
    try:
        ray.init(address=address, runtime_env={"env_vars": env}, log_to_driver=False,
                 **({} if address else {"include_dashboard": False}))
    except (ConnectionError, RuntimeError, ValueError) as err:
        raise EngineError(f"--address {address}: cannot connect to a Ray cluster: "
                          f"{err}") from None


def run_campaign_ray(n: int, seed: int, base: str | os.PathLike = DEFAULT_SCENARIO,
                     duration: float | None = None, space: dict | None = None,
                     address: str | None = None, on_result=None, runner=None,
                     progress: bool = True, family: str = "sphere",
                     finished: dict | None = None) -> list[dict]:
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
        _ray_init(ray, address)
    try:
        done, job_list = _remaining(n, seed, base, duration, space, family, finished)
        return _gather_ray(ray, ray.remote(runner), job_list, on_result, progress, n, done)
    finally:
        if started:
            ray.shutdown()


def _gather_ray(ray, task, job_list, on_result, progress, n, results) -> list[dict]:
    from tqdm import tqdm

    pending_jobs = {task.remote(job): job for job in job_list}
    pending = list(pending_jobs)
    with tqdm(total=n, initial=len(results), desc="campaign (ray)", unit="run",
              file=sys.stderr, disable=not progress, dynamic_ncols=True) as bar:
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            job = pending_jobs[ready[0]]
            try:
                res = ray.get(ready[0])
            except ray.exceptions.RayError as err:  # the task's worker died
                res = _crash(job, f"crash: the Ray task failed: {type(err).__name__}")
            results[res["index"]] = res
            bar.update(1)
            if on_result is not None:
                on_result(res, len(results), n)
    return [results[i] for i in range(n)]


# -- the summary -----------------------------------------------------------------------
def _rejections(results: list[dict]) -> dict:
    rejected: dict[str, int] = {}
    for r in results:
        for why, c in r.get("rejected_draws", {}).items():
            rejected[why] = rejected.get(why, 0) + c
    return dict(sorted(rejected.items(), key=lambda kv: -kv[1]))


def _health(results: list[dict], ran: list[dict], ms: list[dict]) -> dict:
    """The counts of what must not happen."""
    by_kind = {k: sum(1 for r in ran if r["limit_violation_steps"][k] > 0) for k in VIOLATION_KINDS}
    return {
        "obstacle_penetrations": sum(1 for r in ran if r["obstacle_penetration"]),
        "limit_violations": sum(1 for r in ran
                                if any(r["limit_violation_steps"][k] for k in VIOLATION_KINDS)),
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
    }


def _agg(ms: list[dict], key: str, fn):
    vals = [m[key] for m in ms if m.get(key) is not None]
    return float(fn(vals)) if vals else None


def _extremes(ms: list[dict]) -> dict:
    """The worst figures over the runs that ran."""
    rmse = [max(m["tracking_rmse_m"].values()) for m in ms
            if m["tracking_rmse_m"]["x"] is not None]
    goal = np.array([m["goal_distance_final_m"] for m in ms]) if ms else np.zeros(0)
    return {
        "torque_ratio_max": _agg(ms, "torque_ratio_max", max),
        "velocity_ratio_max": _agg(ms, "velocity_ratio_max", max),
        "joint_limit_margin_min_rad": _agg(ms, "joint_limit_margin_min_rad", min),
        "sphere_deviation_max_m": _agg(ms, "sphere_deviation_max_m", max),
        "tracking_rmse_max_m": max(rmse) if rmse else None,
        "tracking_rmse_median_m": float(np.median(rmse)) if rmse else None,
        "goal_distance_final_m": ({"median": float(np.median(goal)),
                                   "p90": float(np.percentile(goal, 90)),
                                   "max": float(goal.max())} if goal.size else None),
    }


def summarize(results: list[dict]) -> dict:
    """The campaign's figures over its runs (see module doc for definitions)."""
    ran = [r for r in results if "metrics" in r]
    ms = [r["metrics"] for r in ran]
    n = len(results)
    conv = [r for r in results if r["converged"]]
    t_conv = [r["metrics"]["time_to_goal_s"] for r in conv]
    return {
        "runs": n,
        "converged": len(conv),
        "converged_fraction": len(conv) / n if n else 0.0,
        "converged_definition": CONVERGED_DEFINITION,
        "obstacle_clearance_min_m": _agg(ms, "obstacle_clearance_min_m", min),
        **_health(results, ran, ms),
        **_extremes(ms),
        "failures_where_ds_itself_does_not_converge": sum(
            1 for r in ran if not r["converged"] and not r["metrics"]["reference"]["converged"]),
        "time_to_goal_s": ({"median": float(np.median(t_conv)), "max": float(max(t_conv))}
                           if t_conv else None),
        "obstacles_per_run": ({str(k): sum(1 for r in ran if len(r["scenario"]["obstacles"]) == k)
                               for k in range(Space.obstacles[0], Space.obstacles[1] + 1)}),
        "rejected_draws": _rejections(results),
        "failures": [{"index": r["index"], "seed": r["seed"], "reason": r["reason"],
                      **({"scenario": r["scenario"]} if "scenario" in r else {})}
                     for r in results if not r["converged"]],
    }


def failed(summary: dict, min_converged: float = 0.0) -> bool:
    """Whether a campaign failed: a run crashed, violated a limit, entered
    an obstacle, output NaN or had no draw, or fewer than ``min_converged``
    of the runs converged."""
    bad = (summary["crashes"] or summary["limit_violations"] or summary["obstacle_penetrations"]
           or summary["nan_outputs"] or summary["nonfinite_state_steps"]
           or summary["draw_failures"])
    return bool(bad) or summary["converged_fraction"] < min_converged
