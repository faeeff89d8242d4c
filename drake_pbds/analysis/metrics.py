"""Figures of merit of a finished closed-loop run, from its logs, and the
health flags that say when a figure may not mean what it seems.

The reference of ``tracking_rmse_m`` is the pure S^2 DS (the ``s2`` node's
subtree, no robot) from the logged initial tool point with zero velocity,
as in the paper's Fig. 4c, integrated with error control
(:func:`drake_pbds.analysis.ds_rollout.integrate_node_ds`) and sampled at the
control period. When it cannot be integrated, the tracking figures are
null and ``reference.failed`` says why: never a figure from a reference that
blew up.

Convergence (``converged``): within :data:`GOAL_TOLERANCE_M` of the goal
at the end and for the last :data:`SETTLE_S` of the run;
``time_to_goal_s`` is the time from which it stayed within it.
``stalled``: not converged, and the tool point at rest at the end.
``chattering``: some joint's acceleration changes sign (beyond
:data:`CHATTER_ACCELERATION` rad/s^2 on both sides) more than
:data:`CHATTER_RATE` times per second on average.
"""

from __future__ import annotations

import numpy as np

from drake_pbds.core import LIMIT_KINDS
from drake_pbds.core import DIAGNOSTICS
from drake_pbds.scenario.diagram import Simulation
from drake_pbds.core import angle_between
from drake_pbds.core import BodyPoint, ToolPosition
from drake_pbds.core import SphereRetraction
from drake_pbds.core import (
    BallObstacles,
    EuclideanAttractor,
    LearnedDs,
    OrientationAttractor,
    SphereAttractor,
    SpringDamper,
    rotation_error_angle,
)
from drake_pbds.analysis.learned_motions import learned_path_figures
from drake_pbds.scenario.declared_tree import (
    BODY_CLEARANCE,
    CLEARANCE,
    CONSTRAINT,
    GOAL,
    ORIENTATION_GOAL,
    REGULARIZER,
)
from drake_pbds.analysis.camera_clearance import camera_figures, camera_problems
from drake_pbds.analysis.ds_rollout import DsIntegrationError, ReferenceTrajectory, integrate_node_ds

GOAL_TOLERANCE_M = 5e-3
ORIENTATION_TOLERANCE_RAD = 0.01  # an orientation goal is reached within this angle
SETTLE_S = 0.5            # s within the tolerance at the end, to count as converged
STALL_SPEED = 1e-3        # m/s: the tool point is at rest below this
CHATTER_ACCELERATION = 0.5  # rad/s^2: sign changes between values beyond +-this count
CHATTER_RATE = 20.0       # sign changes per second (mean over the run) that flag chattering


def reference_node(sim: Simulation) -> str | None:
    """The node whose pure DS the tool point is compared with: the tracked
    node's sphere if the tool point is retracted onto one (the sphere scene:
    the task's DS lives there, and the tracked node's DS from a point on the
    sphere is the same DS), else the tracked node if it is the tool point's
    R^3; None when the tool point tracks no node DS of its own."""
    tree, tracked = sim.pbds.tree, sim.config.qp.tracked_node
    if any(getattr(t, "waypoints", None) for t in sim.scene.tree_spec.tasks):
        return None  # its goal moves: no one DS to compare with
    node = tree.node(tracked)
    for child in node.children:
        if isinstance(child.map, SphereRetraction):
            return child.name
    if isinstance(node.map, ToolPosition) or (
            isinstance(node.map, BodyPoint) and node.map.frame is sim.model.tool):
        return tracked
    return None


def ds_reference(sim: Simulation, logs: dict) -> ReferenceTrajectory:
    """The pure DS of :func:`reference_node` (on S^2 or R^3) from the run's
    initial tool point, at rest, sampled at the control period
    (DsIntegrationError if it cannot be integrated, or there is none)."""
    node = reference_node(sim)
    if node is None:
        raise DsIntegrationError("no reference: the tracked node is not the tool point")
    p0 = logs["ee_p"][0]
    duration = float(logs["t"][-1])
    period = sim.config.control_period
    return integrate_node_ds(sim.pbds.tree, node, p0, np.zeros(3), max(duration, period),
                             period, sim.config.reference_accuracy)


def node_states(tree, workspace, q: np.ndarray, v: np.ndarray):
    """For each sample (q_i, v_i): {node name: its state}, the maps
    evaluated down the tree from the root (each sphere in the chart its map
    picks)."""
    for qi, vi in zip(q, v):
        root = tree.root.manifold.state(qi, vi)
        workspace.set_state(qi, vi)
        root.robot = workspace
        states = {tree.root.name: root}
        stack = [tree.root]
        while stack:
            node = stack.pop()
            for child in node.children:
                y, J, _, chart = child.map.evaluate(states[node.name], child.chart)
                states[child.name] = child.manifold.state(y, J @ states[node.name].xd, chart)
                stack.append(child)
        yield states


def task_value(task, kind: str, state, p=None) -> float:
    """The figure of one task (of role ``kind``) at one state: the distance
    to its goal (m, or the angle in rad for an orientation or a direction),
    |y - target| of a held distance, or the smallest of its distances
    (clearance); ``p`` its parameters (default: as declared)."""
    p = task.defaults if p is None else p
    if isinstance(task, SphereAttractor):  # on S^2: the point's distance, or the angle
        if kind == ORIENTATION_GOAL:
            return angle_between(state.u, p.direction)
        return float(np.linalg.norm(state.p - p.goal))
    if isinstance(task, OrientationAttractor):
        y = task.map.evaluate(state)[0]
        # y and the resolved target are vec(R), the columns stacked
        return rotation_error_angle(y.reshape(3, 3, order="F"), p.target.reshape(3, 3, order="F"))
    if isinstance(task, EuclideanAttractor):
        return float(np.linalg.norm(task.map.evaluate(state)[0] - p.goal))
    if isinstance(task, LearnedDs):  # the distance to the learned field's attractor
        return task.goal_distance(state)
    if isinstance(task, SpringDamper):
        return float(np.max(np.abs(task.map.evaluate(state)[0] - p.target)))
    if isinstance(task, BallObstacles):
        return float(np.min(task.map.at(state, p.centers, p.radii)[0]))
    return float(np.min(task.map.evaluate(state)[0]))


def task_figures(sim: Simulation, logs: dict) -> dict:
    """Per task with a figure (:class:`~drake_pbds.scenario.declared_tree.TaskRole`):
    its values over the run, summarised: goals converged / time to goal /
    final distance; constraints their largest deviation; barriers their
    smallest distance. Task parameters as declared (not what a source may
    have sent to the controller's ``task_parameters`` input), but for a
    goal with waypoints: its last."""
    n = sim.q0.size
    tree = sim.pbds.tree
    tasks = tree.tasks
    # the whole-body balls' figures come from the logs (whole_body_figures)
    roles = {name: r for name, r in sim.roles.items()
             if r.kind not in (REGULARIZER, BODY_CLEARANCE)}
    t = logs["t"]
    values = {name: np.empty(len(t)) for name in roles}
    states = node_states(tree, sim.model.workspace(), logs["state"][:, :n], logs["state"][:, n:])
    # a goal with waypoints is judged against its last one
    last = {t.name: tasks[t.name].resolve({"goal": t.waypoints[-1].goal})
            for t in sim.scene.tree_spec.tasks if getattr(t, "waypoints", None)}
    points = {name: [] for name in roles if isinstance(tasks[name], LearnedDs)}
    for i, st in enumerate(states):
        for name, role in roles.items():
            values[name][i] = task_value(tasks[name], role.kind, st[role.node], last.get(name))
        for name, p in points.items():  # the learned leaves' map values
            p.append(tasks[name].map.evaluate(st[roles[name].node])[0])
    out = {}
    for name, role in roles.items():
        x = values[name]
        if role.kind in (GOAL, ORIENTATION_GOAL):
            tol = GOAL_TOLERANCE_M if role.kind == GOAL else ORIENTATION_TOLERANCE_RAD
            converged, time_to_goal = convergence(t, x, tol)
            out[name] = {"kind": role.kind, "final": float(x[-1]), "tolerance": tol,
                         "converged": converged, "time_to_goal_s": time_to_goal}
        elif role.kind == CONSTRAINT:
            out[name] = {"kind": role.kind, "deviation_max": float(np.max(x)),
                         "final": float(x[-1])}
        else:
            out[name] = {"kind": role.kind, "min": float(np.min(x))}
    for name, p in points.items():
        out[name].update(learned_path_figures(tasks[name], t, np.array(p))[0])
    return out


def whole_body_figures(sim: Simulation, logs: dict) -> dict | None:
    """The clearances of the robot's bodies to the ``!WholeBodyObstacles``
    balls (:func:`drake_pbds.analysis.body_clearance.summary`, from the logs'
    ``body_clearance``), or None without such a task."""
    task = sim.scene.whole_body
    if task is None:
        return None
    from drake_pbds.analysis.body_clearance import add_body_clearance, kind_clearances, summary
    add_body_clearance(sim, logs)
    avoided = ["ball"] + ["world"] * bool(task.world or task.moving) + \
        ["self"] * task.self_collision.enabled
    return summary(logs["body_names"], logs["body_clearance"], task.clearance.enabled,
                   task.clearance.d_min, logs["diagnostics"],
                   {name: i for i, name in enumerate(DIAGNOSTICS)}, kind_clearances(logs),
                   avoided)


def sign_changes_per_second(a: np.ndarray, t: np.ndarray, threshold: float) -> np.ndarray:
    """Per column of ``a`` (N, n): sign changes between values beyond
    +-threshold (values in between are skipped), per second of ``t``."""
    out = np.zeros(a.shape[1])
    span = max(float(t[-1] - t[0]), 1e-9)
    for j in range(a.shape[1]):
        s = np.sign(a[:, j])[np.abs(a[:, j]) > threshold]
        out[j] = np.count_nonzero(np.diff(s)) / span
    return out


def convergence(t: np.ndarray, distance: np.ndarray,
                tolerance: float = GOAL_TOLERANCE_M) -> tuple[bool, float | None]:
    """(converged, time_to_goal_s) of a distance-to-goal signal."""
    outside = np.flatnonzero(distance > tolerance)
    if outside.size and outside[-1] == len(t) - 1:
        return False, None
    k = 0 if outside.size == 0 else outside[-1] + 1
    return bool(t[-1] - t[k] >= SETTLE_S - 1e-9), float(t[k])


def _goal_figures(sim: Simulation, logs: dict, figures: dict) -> dict:
    """Convergence to the goals: the tool point's, if a task has one (else
    every position goal's), and every orientation goal's."""
    t, p, goal = logs["t"], logs["ee_p"], sim.geometry.goal
    goals = [f for f in figures.values() if f["kind"] == GOAL]
    orientations = [f for f in figures.values() if f["kind"] == ORIENTATION_GOAL]
    if goal is not None:
        distance = np.linalg.norm(p - goal, axis=1)
        reached = [convergence(t, distance)]
        goal_final = float(distance[-1])
    else:
        reached = [(f["converged"], f["time_to_goal_s"]) for f in goals]
        goal_final = max((f["final"] for f in goals), default=None)
    reached += [(f["converged"], f["time_to_goal_s"]) for f in orientations]
    converged = bool(reached) and all(c for c, _ in reached)
    times = [ttg for _, ttg in reached]
    changes = sign_changes_per_second(logs["qdd_qp"], t, CHATTER_ACCELERATION)
    return {
        "converged": converged,
        "time_to_goal_s": None if not times or None in times else max(times),
        "stalled": not converged and float(np.linalg.norm(logs["ee_v"][-1])) < STALL_SPEED,
        "chattering": bool(np.max(changes) > CHATTER_RATE),
        "acceleration_sign_changes_per_s_max": float(np.max(changes)),
        "goal_distance_final_m": goal_final,
        "orientation_error_final_rad": max((f["final"] for f in orientations), default=None),
    }


def _clearance(sim: Simulation, logs: dict, figures: dict, whole_body: dict | None) -> float:
    """The smallest clearance of the run: the tool point's to the sphere's
    obstacles, else the smallest of the clearance tasks' and the bodies'."""
    geo = sim.geometry
    if len(geo.obstacle_radii):
        return geo.clearance(logs["ee_p"])
    clearances = [f["min"] for f in figures.values() if f["kind"] == CLEARANCE]
    if whole_body is not None:
        clearances.append(whole_body["min_m"])
    return min(clearances, default=float("inf"))


def _tracking_figures(sim: Simulation, logs: dict, reference: ReferenceTrajectory | None,
                      failed: str | None) -> tuple[dict, dict]:
    """(tracking_rmse_m, reference): the tool point against the pure DS,
    and what the DS itself does; null figures when it failed."""
    if reference is None:
        return ({"x": None, "y": None, "z": None},
                {"failed": failed, "error_estimate_m": None, "steps": None,
                 "goal_distance_final_m": None, "deviation_final_m": None, "converged": None})
    t, p, goal = logs["t"], logs["ee_p"], sim.geometry.goal
    idx = np.minimum(np.searchsorted(t, reference.t - 1e-9), len(t) - 1)
    rmse = np.sqrt(np.mean((p[idx] - reference.p) ** 2, axis=0))
    target = reference.p[-1] if goal is None else goal
    return ({"x": float(rmse[0]), "y": float(rmse[1]), "z": float(rmse[2])},
            {"failed": None, "error_estimate_m": reference.error_estimate,
             "steps": reference.steps,
             "goal_distance_final_m": None if goal is None else
             float(np.linalg.norm(reference.p[-1] - target)),
             "deviation_final_m": float(np.linalg.norm(reference.p[-1] - p[-1])),
             "converged": None if goal is None else
             convergence(reference.t, np.linalg.norm(reference.p - target, axis=1))[0]})


def _qp_figures(logs: dict) -> dict:
    """The QP's iterations, how often each limit was active, its largest
    slack and the steps whose acceleration box the torque limits could not
    meet (widened by the least slack: :mod:`drake_pbds.core.qp_relaxed`),
    over the control steps."""
    diag = logs["diagnostics"][1:]  # the initialization update is not a control step
    col = {name: i for i, name in enumerate(DIAGNOSTICS)}
    iterations = diag[:, col["iterations"]]
    widened = diag[:, col["box_slack"]]
    return {"iterations": {"median": float(np.median(iterations)),
                           "p99": float(np.percentile(iterations, 99)),
                           "max": float(np.max(iterations))},
            "limit_active_fraction": {kind: float(np.mean(diag[:, col[f"{kind}_active"]] != 0))
                                      for kind in LIMIT_KINDS},
            "slack_max": float(np.max(diag[:, col["slack_norm"]])),
            "box_relaxed_steps": int(np.count_nonzero(widened > 0)),
            "box_slack_max_radps2": float(widened.max(initial=0.0))}


def compute_metrics(sim: Simulation, logs: dict, reference: ReferenceTrajectory | None = None,
                    reference_failure: str | None = None) -> dict:
    """The run's figures and health flags. ``reference`` is the pure DS to
    track; without it (and without ``reference_failure``, the message of
    a failed one), it is computed here."""
    sphere = sim.geometry.sphere
    n = sim.q0.size
    p, q, v, tau = logs["ee_p"], logs["state"][:, :n], logs["state"][:, n:], logs["tau"]
    nominal = sim.nominal_limits
    figures = task_figures(sim, logs)
    whole_body = whole_body_figures(sim, logs)
    deviations = [f["deviation_max"] for f in figures.values() if f["kind"] == CONSTRAINT]
    failed = reference_failure
    if reference is None and failed is None:
        try:
            reference = ds_reference(sim, logs)
        except DsIntegrationError as err:
            failed = str(err)
    tracking, ref_info = _tracking_figures(sim, logs, reference, failed)
    last = logs["diagnostics"][-1]
    return {
        "duration_s": float(logs["t"][-1]),
        "goal_tolerance_m": GOAL_TOLERANCE_M,
        **_goal_figures(sim, logs, figures),
        "obstacle_clearance_min_m": _clearance(sim, logs, figures, whole_body),
        "sphere_deviation_max_m": None if sphere is None else
        float(np.max(np.abs(np.linalg.norm(p - sphere.center, axis=1) - sphere.radius))),
        "constraint_deviation_max_m": max(deviations, default=None),
        "tracking_rmse_m": tracking,
        "reference": ref_info,
        "torque_ratio_max": float(np.max(np.abs(tau) / nominal.tau_max)),
        "velocity_ratio_max": float(np.max(np.abs(v) / nominal.v_max)),
        "joint_limit_margin_min_rad": float(np.min(np.minimum(q - nominal.q_min,
                                                              nominal.q_max - q))),
        "qp": _qp_figures(logs),
        "qp_failures": int(last[DIAGNOSTICS.index("failures")]),
        "invalid_states": int(last[DIAGNOSTICS.index("invalid_states")]),
        "nan_outputs": int(np.count_nonzero(~np.isfinite(tau).all(axis=1))),
        "tasks": figures,
        "whole_body": whole_body,
        "camera": camera_figures(sim, logs),
    }


def verdict(metrics: dict) -> str:
    """One line a person reads first: did the run do what it should?"""
    problems = []
    if metrics["reference"]["failed"]:
        problems.append(f"no tracking figures: {metrics['reference']['failed']}")
    if metrics["chattering"]:
        problems.append(f"chattering ({metrics['acceleration_sign_changes_per_s_max']:.0f} "
                        "acceleration sign changes per second)")
    if metrics["qp_failures"]:
        problems.append(f"{metrics['qp_failures']} QP failures")
    if metrics["invalid_states"]:
        problems.append(f"{metrics['invalid_states']} invalid states")
    problems += camera_problems(metrics.get("camera"))
    d = metrics["goal_distance_final_m"]
    angle = metrics["orientation_error_final_rad"]
    final = ", ".join(([] if d is None else [f"{d * 1e3:.2f} mm"])
                      + ([] if angle is None else [f"{angle:.4f} rad"])) or "no goal"
    if metrics["converged"]:
        head = f"converged: within {GOAL_TOLERANCE_M * 1e3:g} mm of the goal" \
               f"{'' if angle is None else f' and {ORIENTATION_TOLERANCE_RAD:g} rad'} from " \
               f"t = {metrics['time_to_goal_s']:.2f} s (final {final})"
    else:
        how = "stalled" if metrics["stalled"] else "still moving" \
            if metrics["time_to_goal_s"] is None else "not settled"
        head = f"NOT converged: {final} from the goal at the end ({how})"
    return "; ".join([head] + problems)
