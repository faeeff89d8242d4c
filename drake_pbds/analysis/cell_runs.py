"""A cell scene with one of its kinds of pairs switched off: the "off" run
that shows what avoiding them buys (the same file, the same controller,
but the ``!WholeBodyObstacles`` task no longer pairs the robot with the
world's models, or with its own links). The figures of both runs come from
:func:`~drake_pbds.analysis.metrics.compute_metrics`: the clearance per
kind measured on the true geometry (negative: the simulated bodies touch,
with contact), the goal, the limits, the QP's failures.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np

from drake_pbds.core import DIAGNOSTICS
from drake_pbds.scenario import tree_schema as ts
from drake_pbds.scenario.config import ScenarioConfig

FEATURES = ("world", "self")


def switched_off(config: ScenarioConfig, feature: str) -> ScenarioConfig:
    """``config`` with its whole-body task's ``feature`` ("world": the
    world's models, "self": the robot's own links) not avoided."""
    return _switched(config, feature, False)


def switched_on(config: ScenarioConfig, feature: str) -> ScenarioConfig:
    """``config`` with its whole-body task's ``feature`` avoided."""
    return _switched(config, feature, True)


def _switched(config: ScenarioConfig, feature: str, on: bool) -> ScenarioConfig:
    if feature not in FEATURES:
        raise ValueError(f"switched: feature must be one of {FEATURES}, got {feature!r}")
    tasks = []
    for task in config.tree.tasks:
        if isinstance(task, ts.WholeBodyObstacles):
            task = (dc.replace(task, world=on) if feature == "world" else
                    dc.replace(task, self_collision=dc.replace(task.self_collision,
                                                               enabled=on)))
        tasks.append(task)
    return dc.replace(config, tree=dc.replace(config.tree, tasks=tasks))


def figures(metrics: dict, logs: dict) -> dict:
    """The figures an on/off comparison reports, from a run's metrics and
    logs (the controller's step time: its diagnostics)."""
    whole = metrics.get("whole_body") or {}
    step = logs["diagnostics"][1:, DIAGNOSTICS.index("step_time_us")]
    return {
        "converged": metrics.get("converged"),
        "goal_distance_final_m": metrics.get("goal_distance_final_m"),
        "clearance_min_m": {k: v["min_m"] for k, v in whole.get("kinds", {}).items()},
        "steps_below_d_min": whole.get("steps_below_d_min"),
        "qp_failures": metrics.get("qp_failures"),
        "velocity_ratio_max": metrics.get("velocity_ratio_max"),
        "torque_ratio_max": metrics.get("torque_ratio_max"),
        "joint_limit_margin_min_rad": metrics.get("joint_limit_margin_min_rad"),
        "controller_step_us_median": float(np.median(step)),
    }
