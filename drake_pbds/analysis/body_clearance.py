"""Clearance of every robot body to the ball obstacles of a
``!WholeBodyObstacles`` task over a run, recomputed from the logged states
with SceneGraph's queries (not the controller's own pair arithmetic).

For sample i (joints q_i, ball j at c_ij with radius r_j), body B's
clearance to ball j is

    d_iBj = min over B's proximity geometries G of phi_G(c_ij) - r_j

with phi_G(c) SceneGraph's signed distance from the point c to G
(``QueryObject.ComputeSignedDistanceToPoint``): the signed distance between
the ball and the body's collision geometry, negative when they overlap.
"""

from __future__ import annotations

import numpy as np
from pydrake.multibody.tree import BodyIndex

from drake_pbds.core import SceneRobotModel

# metrics.json keys of the summary
FIGURES = ("min_m", "bodies_min_m", "balls_min_m", "hard_constraint", "d_min_m",
           "steps_below_d_min", "clearance_active_steps", "qp_failures", "relaxed",
           "clearance_relaxed_steps", "clearance_slack_max_mps2")


def body_clearances(model: SceneRobotModel, q: np.ndarray, centers: np.ndarray,
                    radii: np.ndarray) -> tuple[list[str], np.ndarray]:
    """(body names, d (T, B, N)): the clearance of each body with collision
    geometry to each ball at each sample, m; ``q`` (T, nq), ``centers``
    (T, N, 3), ``radii`` (N)."""
    plant, geo = model.plant, model.geometry
    root = model.diagram.CreateDefaultContext()
    context = plant.GetMyMutableContextFromRoot(root)
    port = plant.get_geometry_query_input_port()
    bodies = sorted(set(geo.body.tolist()))
    column = {b: k for k, b in enumerate(bodies)}
    by_geometry = {gid: column[int(b)] for gid, b in zip(geo.ids, geo.body)}
    names = [plant.get_body(BodyIndex(b)).name() for b in bodies]
    radii = np.asarray(radii, float)
    out = np.full((len(q), len(bodies), len(radii)), np.inf)
    for i, qi in enumerate(q):
        plant.SetPositions(context, qi)
        query = port.Eval(context)
        for j, c in enumerate(centers[i]):
            for r in query.ComputeSignedDistanceToPoint(c, np.inf):
                k = by_geometry[r.id_G]
                out[i, k, j] = min(out[i, k, j], r.distance - radii[j])
    return names, out


def add_body_clearance(sim, logs: dict) -> dict:
    """``logs`` with ``body_names`` and ``body_clearance`` (see
    :func:`body_clearances`) added when it logged whole-body balls
    (``body_ball_centers``); unchanged otherwise."""
    if "body_ball_centers" in logs and "body_clearance" not in logs:
        n = sim.q0.size
        logs["body_names"], logs["body_clearance"] = body_clearances(
            sim.model, logs["state"][:, :n], logs["body_ball_centers"], logs["body_ball_radii"])
    return logs


def summary(names: list[str], d: np.ndarray, hard: bool, d_min: float,
            diagnostics: np.ndarray, columns: dict) -> dict:
    """The run's figures (:data:`FIGURES`): the smallest clearance overall,
    per body and per ball (m); whether the hard clearance rows were on
    (``hard``), their margin ``d_min`` (m, the file's even when off) and
    the samples below it; the control steps with a
    clearance row in use and the QP fallbacks (``diagnostics``: the logged
    DIAGNOSTICS rows, the first the initialization's); what the QP relaxed
    to stay within the robot's limits (``relaxed``: "clearance rows", or
    None), on how many steps and by how much at most (m/s^2 of d'')."""
    steps = diagnostics[1:]
    slack = steps[:, columns["clearance_slack"]]
    relaxed = int(np.count_nonzero(slack > 0))
    return {
        "min_m": float(d.min()),
        "bodies_min_m": {n: float(d[:, k].min()) for k, n in enumerate(names)},
        "balls_min_m": [float(x) for x in d.min(axis=(0, 1))],
        "hard_constraint": bool(hard),
        "d_min_m": float(d_min),
        "steps_below_d_min": int(np.count_nonzero(d.min(axis=(1, 2)) < d_min)),
        "clearance_active_steps": int(np.count_nonzero(steps[:, columns["clearance_rows"]] > 0)),
        "qp_failures": int(diagnostics[-1, columns["failures"]]),
        "relaxed": "clearance rows" if relaxed else None,
        "clearance_relaxed_steps": relaxed,
        "clearance_slack_max_mps2": float(slack.max(initial=0.0)),
    }
