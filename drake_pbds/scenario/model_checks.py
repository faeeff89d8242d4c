"""The checks of a scenario that need the robot's model, called by
:func:`drake_pbds.scenario.scene.resolve` before a run; each failure is one
ConfigError ``<file>: <key path>: <what is wrong>``, as in
:mod:`drake_pbds.scenario.validation` (the file's own values).

- :func:`check_start`: the start on the distances its tree holds and clear
  of the joint limits, the arm held there against gravity, the goal
  reachable;
- :func:`check_tracked_node`: the QP's tracked node a Euclidean node of the
  built tree.
"""

from __future__ import annotations

import numpy as np

from drake_pbds.scenario import tree_schema as ts
from drake_pbds.scenario.config import ScenarioConfig
from drake_pbds.scenario.errors import ConfigError
from drake_pbds.scenario.validation import Checks

# a start or goal pose whose joints are closer than this to a limit is refused
# (the joint-limit barrier would start saturated); closer than MARGIN_WARN warned of
MARGIN_MIN, MARGIN_WARN = 1e-3, 0.05  # rad
CONSTRAINT_TOLERANCE = 1e-3  # m: a start this far off a held distance is refused


def _margin(q, limits) -> tuple[int, float]:
    m = np.minimum(q - limits.q_min, limits.q_max - q)
    return int(np.argmin(m)), float(np.min(m))


def check_start(scene, file: str) -> list[str]:
    """Before a run: the start on the distances its tree holds and clear of
    the joint limits, the arm held there against gravity, the goal reachable
    by the tool point (IK seeded at the start, the tool axis as near the
    sphere's centre as it gets). ConfigError for what cannot work; the
    returned warnings name what is marginal."""
    check, where, q0 = Checks(file), scene.start.where, scene.q0
    ws = scene.model.workspace()
    ws.set_state(q0, np.zeros_like(q0))
    _check_held_distances(scene.tree_spec, ws.tool().p, where, check)
    j, m = _margin(q0, scene.limits)
    if m < MARGIN_MIN:
        raise check.fail(where, f"joint {j + 1} is {m:.3g} rad from its limit at the start (at "
                                f"least {MARGIN_MIN:g} rad needed)")
    warnings = [f"{file}: {where}: joint {j + 1} starts {m:.3g} rad from its limit"] \
        if m < MARGIN_WARN else []
    warnings += _check_goal(scene, check)
    _check_gravity(scene, ws, check)
    return warnings


def _check_held_distances(spec: ts.TreeConfig, p, where: str, check: Checks) -> None:
    """The tool point ``p`` on each sphere surface a spring holds it to."""
    from drake_pbds.scenario.geometry import tool_point_nodes

    points, _ = tool_point_nodes(spec)
    for task in spec.tasks:
        m = getattr(task, "map", None)
        if not (isinstance(task, ts.SpringDamper) and task.node in points
                and isinstance(m, ts.SphereSurfaceDistance)):
            continue
        center = np.asarray(m.center, float)
        off = abs(float(np.linalg.norm(p - center)) - m.radius - (task.target or [0.0])[0])
        if off > CONSTRAINT_TOLERANCE:
            raise check.fail(where, f"puts the tool point {off:.4g} m off the sphere (centre "
                                    f"{center.tolist()}, radius {m.radius:g})")


def _check_gravity(scene, ws, check: Checks) -> None:
    limits = scene.limits
    need = np.abs(ws.gravity_torque())
    if np.any(need > limits.tau_max):
        j = int(np.argmax(need / limits.tau_max))
        nominal = scene.plant.GetEffortUpperLimits()[j]
        raise check.fail("qp.torque_scale", f"{scene.config.qp.torque_scale:g} leaves joint "
                         f"{j + 1} {limits.tau_max[j]:.3g} N m, but holding the arm at its "
                         f"start against gravity takes {need[j]:.3g} N m "
                         f"({need[j] / nominal:.1%} of its limit)")


def _check_goal(scene, check: Checks) -> list[str]:
    from drake_pbds.scenario.robot import pose_joints

    geo = scene.geometry
    if geo.goal is None:  # no tool-point goal to check (e.g. an orientation alone)
        return []
    axis = None if geo.sphere is None else geo.sphere.center - geo.goal
    qg = pose_joints(scene.plant, scene.config.robot, geo.goal, axis, scene.q0,
                     axis_exact=False)
    if qg is None:
        raise check.fail("goal", f"inverse kinematics cannot put the tool point at the goal "
                                 f"{np.round(geo.goal, 4).tolist()} (seeded at the start's "
                                 "joints): the arm cannot get there")
    j, m = _margin(qg, scene.limits)
    if m < MARGIN_WARN:
        return [f"{check.file}: goal: reachable, but only with joint {j + 1} {m:.3g} rad from "
                "its limit: expect the limits to bind near the goal"]
    return []


def check_tracked_node(c: ScenarioConfig, tree, file: str) -> None:
    """``qp.tracked_node``: a Euclidean node of the built tree."""
    name = c.qp.tracked_node
    if name not in tree.nodes:
        raise ConfigError(f"{file}: qp.tracked_node: no node named {name!r} (the tree has "
                          f"{', '.join(tree.nodes)})")
    tracked = tree.node(name).manifold
    if not tracked.is_euclidean:
        raise ConfigError(f"{file}: qp.tracked_node: node {name!r} is {tracked}, not "
                          "Euclidean: the QP tracks a Euclidean node's acceleration (e.g. the "
                          "tool point's R^3)")
