"""The whole-arm and cell campaigns' runs (:func:`run_whole_body`), their
figures and the table (:func:`summarize_whole_body`); the draws:
:mod:`drake_pbds.analysis.campaign_whole_body` and
:mod:`drake_pbds.analysis.campaign_cell` (:data:`DRAWS`).

A run's figures (:func:`whole_body_figures`): converged and time to goal,
the minimum clearance per pair kind (robot to static balls, robot to moving
balls, link to link) recomputed from the logged states on the true geometry
(:mod:`drake_pbds.analysis.body_clearance`; a cell's world a fourth kind), limit violations, QP
fallbacks, the steps whose box or clearance rows were relaxed, NaN, whether
a ball sits on the goal at the end (blocked) and when a moving ball was
last on the arm. A run a moving ball kept from settling is run again,
longer (:func:`settling_duration`): the goal is open again once the ball
has gone, and the arm is given the time to come back.
"""

from __future__ import annotations

import re

import numpy as np

from drake_pbds.analysis.campaign_whole_body import (D_MIN, EXTENSION_MAX_S, ROBOTS,
                                                     RUN_TIME_BASE, RUN_TIME_FACTOR, TOOL_SPEED,
                                                     draw_whole_body, load_text)
from drake_pbds.analysis.contact_reading import BREACH_M


def _draw_cell():
    from drake_pbds.analysis.campaign_cell import draw_cell

    return draw_cell


# family: () -> its draw(seed) -> (YAML text, rejections)
DRAWS = {"whole_body": lambda: draw_whole_body, "cell": _draw_cell}
FAMILIES = tuple(DRAWS)
# kinds of pair only some scenes have: the cell's world, the camera's bodies
OPTIONAL_KINDS = ("world", "camera")


def _moving_balls(task) -> np.ndarray:
    """Which of a !WholeBodyObstacles task's balls move (bool per ball)."""
    from drake_pbds.scenario import tree_schema as ts

    return np.array([not isinstance(b.path, ts.Static) for b in task.balls], bool)


def whole_body_figures(sim, logs, metrics: dict) -> dict:
    """The run's clearances per pair kind (robot to static balls, to moving
    balls, and its own non-adjacent links to each other), from the logged
    states on the true geometry, and what the QP relaxed."""
    wb = metrics["whole_body"]
    d = logs["body_clearance"]  # (T, bodies, balls), SceneGraph's at the logged states
    moving = _moving_balls(sim.scene.whole_body)
    per_kind = {kind: (float(d[:, :, mask].min()) if mask.any() else None)
                for kind, mask in (("static", ~moving), ("moving", moving))}
    per_kind["self"] = float(logs["scene_clearance_self"].min())
    if sim.config.directives:  # the cell family's world
        per_kind["world"] = float(logs["scene_clearance_world"].min())
    if sim.config.camera is not None:  # and the bodies only its camera sees
        per_kind["camera"] = metrics["camera"]["min_m"]
    worst = min(v for v in per_kind.values() if v is not None)
    return {"clearance_min_m": per_kind, "contact": bool(worst < 0),
            "below_d_min_by_more_than_1mm": bool(worst < D_MIN - BREACH_M),
            "steps_below_d_min": wb["steps_below_d_min"], "relaxed": wb["relaxed"],
            "clearance_relaxed_steps": wb["clearance_relaxed_steps"],
            "clearance_slack_max_mps2": wb["clearance_slack_max_mps2"],
            "box_relaxed_steps": metrics["qp"]["box_relaxed_steps"],
            "box_slack_max_radps2": metrics["qp"]["box_slack_max_radps2"],
            "balls": {"static": int((~moving).sum()), "moving": int(moving.sum())},
            "robot": "panda" if "panda" in sim.config.robot.model_url else "iiwa14"}


BLOCKED_M = 0.1  # m: a goal this close to a ball's surface at the end is blocked


def blocked_at_end(sim, logs) -> bool:
    """Whether a ball sits on the goal at the end (the goal is then not
    reachable without contact: such runs do not count against convergence)."""
    if "body_ball_centers" not in logs:  # a cell without balls
        return False
    goal = np.asarray(_reach_goal(sim), float)
    c, r = logs["body_ball_centers"][-1], logs["body_ball_radii"]
    return bool(np.any(np.linalg.norm(c - goal, axis=1) - r < BLOCKED_M))


def moving_ball_last_near(sim, logs) -> float | None:
    """s: the last logged time a moving ball was within the task's
    activation distance of the arm (its pull on the arm's policy), or None."""
    task = sim.scene.whole_body
    moving = _moving_balls(task)
    if not moving.any():
        return None
    near = np.flatnonzero((logs["body_clearance"][:, :, moving] < task.activation).any(axis=(1, 2)))
    return float(logs["t"][near[-1]]) if near.size else None


def _reach_goal(sim):
    return next(t.goal for t in sim.config.tree.tasks if getattr(t, "name", "") == "reach")


# rad: a joint this close to a position limit at the end is on it
ON_LIMIT_RAD = 0.01


def settling_duration(sim, logs, metrics: dict) -> float | None:
    """s: how long a run not converged needs when a moving ball was on the
    arm in its last RUN_TIME_BASE (the time it is given to settle): until
    RUN_TIME_BASE after the ball last left, plus the time to cover the
    tool's path back to the goal from where it was then (as
    :func:`run_duration`); None otherwise."""
    near = moving_ball_last_near(sim, logs)
    if metrics["converged"] or not _pushed_late(near, metrics["duration_s"]):
        return None
    tool = logs["ee_p"][min(np.searchsorted(logs["t"], near), len(logs["t"]) - 1)]
    path = float(np.linalg.norm(tool - np.asarray(_reach_goal(sim), float)))
    return near + RUN_TIME_BASE + RUN_TIME_FACTOR * path / TOOL_SPEED


def detour_duration(metrics: dict) -> float | None:
    """s: how long a cell run needs that ended not converged, not stalled
    (still on its way): RUN_TIME_BASE more. A cell's path detours round its
    boards and walls, which the straight path of :func:`run_duration` does
    not count; None otherwise."""
    if metrics["converged"] or metrics["stalled"]:
        return None
    return metrics["duration_s"] + RUN_TIME_BASE


# family: whether a run still on its way at the end is run again longer
EXTENDS_DETOURS = {"whole_body": False, "cell": True}


def _needed(family: str, sim, logs, metrics: dict) -> float | None:
    """s: the longest a run needs (:func:`settling_duration`, and for a cell
    :func:`detour_duration`), or None."""
    need = [settling_duration(sim, logs, metrics)]
    if EXTENDS_DETOURS[family]:
        need.append(detour_duration(metrics))
    need = [n for n in need if n is not None]
    return max(need) if need else None


def next_duration(duration: float, first: float, need: float | None) -> float | None:
    """s: the next duration of a run that lasted ``duration`` (first
    ``first``) and needs ``need`` (:func:`settling_duration`), at most
    EXTENSION_MAX_S more than its first, in tenths of a second; None: done."""
    longest = first + EXTENSION_MAX_S
    if need is None or duration >= longest - 0.05:
        return None
    return float(min(longest, max(np.ceil(need * 10) / 10, duration + 0.1)))


def _with_duration(text: str, duration: float) -> str:
    return re.sub(r"^duration: .*$", f"duration: {float(duration)}", text, count=1,
                  flags=re.MULTILINE)


def _simulated(text: str, seed: int):
    """(sim, logs, metrics) of one run of a scenario text."""
    from drake_pbds.analysis.metrics import compute_metrics
    from drake_pbds.scenario.diagram import build, simulate

    sim = build(load_text(text), file=f"<run seed {seed}>")
    _, logs = simulate(sim)
    return sim, logs, compute_metrics(sim, logs,
                                      reference_failure="not computed in whole-body campaigns")


def run_whole_body(job: dict, out: dict) -> None:
    """Draw, build and simulate one whole-body or cell run into ``out`` (the
    campaign's run_one catches what this raises). A run not converged that
    a moving ball kept from settling, or a cell run still on its way, is
    run again, longer (:func:`settling_duration`, :func:`detour_duration`,
    at most EXTENSION_MAX_S more in all), unless the job fixes its
    duration."""
    from drake_pbds.analysis.campaign import limit_margins_at_end, safety

    text, rejected = DRAWS[job.get("family", "whole_body")]()(job["seed"])
    if job.get("duration") is not None:  # in the text: the saved file reruns what ran
        text = _with_duration(text, float(job["duration"]))
    out.update(rejected_draws=rejected)
    first = longer = None
    while first is None or longer is not None:
        if longer is not None:
            text = _with_duration(text, longer)
        out["scenario_yaml"] = text
        sim, logs, metrics = _simulated(text, job["seed"])
        first = metrics["duration_s"] if first is None else first
        if job.get("duration") is None:  # the job's own duration is not changed
            longer = next_duration(metrics["duration_s"], first,
                                   _needed(job.get("family", "whole_body"), sim, logs, metrics))
    out.update(metrics=metrics, **safety(sim, logs, metrics), converged=metrics["converged"],
               whole_body=whole_body_figures(sim, logs, metrics),
               blocked=blocked_at_end(sim, logs))
    near = out["whole_body"]["moving_ball_last_near_s"] = moving_ball_last_near(sim, logs)
    out["whole_body"]["extended_s"] = round(metrics["duration_s"] - first, 6)
    on_limits = out["whole_body"]["joints_on_limits_at_end"] = [
        int(j) + 1 for j in np.flatnonzero(limit_margins_at_end(sim, logs) < ON_LIMIT_RAD)]
    if not out["converged"]:
        m, late = metrics, _late_push(out)
        out["reason"] = (f"not converged: goal {m['goal_distance_final_m'] * 1e3:.1f} mm at the "
                         f"end{' (blocked by a ball)' if out['blocked'] else ''}"
                         f"{', stalled' if m['stalled'] else ''}"
                         f"{', chattering' if m['chattering'] else ''}"
                         f"{f', a moving ball on the arm at {near:.2f} s' if late else ''}"
                         f"{f', joints {on_limits} on their limits' if on_limits else ''}")


def summarize_whole_body(results: list[dict]) -> dict:
    """The whole-body campaign's table (see the issue's targets)."""
    ran = [r for r in results if "whole_body" in r]
    wb = [r["whole_body"] for r in ran]
    # a goal reached is open, whatever lies near it; one not reached is
    # blocked when a ball sits on it at the end
    open_goal = [r for r in ran if r["converged"] or not r["blocked"]]

    def worst(kind):
        vals = [w["clearance_min_m"].get(kind) for w in wb]
        vals = [v for v in vals if v is not None]
        return min(vals) if vals else None

    return {
        "runs": len(results), "ran": len(ran),
        "robots": {k: sum(1 for w in wb if w["robot"] == k) for k in ROBOTS},
        "converged": sum(1 for r in ran if r["converged"]),
        "goals_blocked_at_end": len(ran) - len(open_goal),
        "converged_fraction_open_goals": (sum(1 for r in open_goal if r["converged"])
                                          / len(open_goal) if open_goal else None),
        # run again longer: a moving ball kept them from settling (settling_duration)
        "runs_extended": sum(1 for w in wb if w.get("extended_s")),
        # of the open goals not converged: a moving ball on the arm while it settled
        "not_converged_moving_ball_late": sum(1 for r in open_goal if not r["converged"]
                                              and _late_push(r)),
        "time_to_goal_s_median": (float(np.median([r["metrics"]["time_to_goal_s"] for r in ran
                                                   if r["converged"]]))
                                  if any(r["converged"] for r in ran) else None),
        "clearance_min_m": {kind: worst(kind) for kind in ("static", "moving", "self")
                            + tuple(k for k in OPTIONAL_KINDS
                                    if any(k in w["clearance_min_m"] for w in wb))},
        "runs_with_contact": sum(1 for w in wb if w["contact"]),
        # the names campaign.failed reads
        "obstacle_penetrations": sum(1 for w in wb if w["contact"]),
        "converged_fraction": (sum(1 for r in open_goal if r["converged"]) / len(open_goal)
                               if open_goal else 0.0),
        "runs_below_d_min_minus_1mm": sum(1 for w in wb if w["below_d_min_by_more_than_1mm"]),
        "runs_relaxing_clearance": sum(1 for w in wb if w["clearance_relaxed_steps"]),
        "runs_widening_the_box": sum(1 for w in wb if w.get("box_relaxed_steps")),
        "limit_violations": sum(1 for r in ran if any(r["limit_violation_steps"].values())),
        "qp_fallbacks": int(sum(r["metrics"]["qp_failures"] for r in ran)),
        "nan_outputs": int(sum(r["metrics"]["nan_outputs"] for r in ran)),
        "nonfinite_state_steps": int(sum(r["nonfinite_state_steps"] for r in ran)),
        "crashes": sum(1 for r in results if r.get("crashed")),
        "draw_failures": sum(1 for r in results if r.get("draw_failed")),
        "outliers_by_kind": _count(outlying(r) for r in results),
    }


def _count(kinds) -> dict:
    out: dict = {}
    for k in kinds:
        if k is not None:
            out[k] = out.get(k, 0) + 1
    return out


def _pushed_late(near: float | None, duration: float) -> bool:
    """Whether a moving ball last on the arm at ``near`` (s) was on it in
    the last RUN_TIME_BASE of a run of ``duration``, the time it is given
    to settle."""
    return near is not None and near > duration - RUN_TIME_BASE


def _late_push(r: dict) -> bool:
    near = r["whole_body"].get("moving_ball_last_near_s")
    return near is not None and _pushed_late(near, r["metrics"]["duration_s"])


def outlying(r: dict) -> str | None:
    """Why a run is worth a file of its own (a failure or an outlier), or None."""
    if r.get("crashed"):
        return "crash"
    if "whole_body" not in r:
        return None
    w = r["whole_body"]
    kinds = w["clearance_min_m"]
    moving_contact = (kinds["moving"] or 0.0) < 0.0
    self_contact = (kinds.get("self") or 0.0) < 0.0
    world_contact = (kinds.get("world") or 0.0) < 0.0
    camera_contact = (kinds.get("camera") or 0.0) < 0.0
    for why, bad in (("contact with a moving ball", w["contact"] and moving_contact),
                     ("contact between the arm's own links", w["contact"] and self_contact),
                     ("contact with the cell", w["contact"] and world_contact),
                     ("contact with a body only the camera saw", w["contact"] and camera_contact),
                     ("contact with a static ball", w["contact"]), ("below d_min - 1 mm", w["below_d_min_by_more_than_1mm"]),
                     ("limit violation", any(r["limit_violation_steps"].values())),
                     ("QP fallback", r["metrics"]["qp_failures"] > 0),
                     ("NaN", r["metrics"]["nan_outputs"] or r["nonfinite_state_steps"]),
                     ("not converged: a moving ball on the arm in its last "
                      f"{RUN_TIME_BASE:g} s", not r["converged"] and not r["blocked"]
                      and _late_push(r)),
                     ("not converged: joints on their limits", not r["converged"]
                      and not r["blocked"] and bool(w.get("joints_on_limits_at_end"))),
                     ("not converged: stalled", not r["converged"] and not r["blocked"]
                      and r["metrics"]["stalled"]),
                     ("not converged: still moving", not r["converged"] and not r["blocked"]),
                     ("box or clearance rows relaxed", bool(w["relaxed"]))):
        if bad:
            return why
    return None
