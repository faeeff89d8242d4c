"""Clearance of every robot body to what a ``!WholeBodyObstacles`` task
avoids, per kind of pair (``ball``, ``world``, ``self``), over a run,
recomputed from the logged states with SceneGraph's queries (not the
controller's own pair arithmetic) on a model of its own: the robot, the
file's world models (moved ones placed where the log says) and every
non-adjacent pair of the robot's links (but the file's allowed pairs),
whether the run avoided them or not (an "off" run shows its self-contacts).

For sample i (joints q_i, ball j at c_ij with radius r_j), body B's
clearance to ball j is

    d_iBj = min over B's proximity geometries G of phi_G(c_ij) - r_j

with phi_G(c) SceneGraph's signed distance from the point c to G
(``QueryObject.ComputeSignedDistanceToPoint``): the signed distance between
the ball and the body's collision geometry, negative when they overlap.
Body B's clearance to the world is the smallest signed distance between
one of its geometries and a world geometry, its self clearance the
smallest to another robot link's; every clearance is capped at :data:`FAR`
(m: SceneGraph culls what is farther), the self ones at :data:`SELF_FAR`.
"""

from __future__ import annotations

import numpy as np
from pydrake.multibody.tree import BodyIndex

from drake_pbds.core import SceneRobotModel

# metrics.json keys of the summary
FIGURES = ("min_m", "bodies_min_m", "balls_min_m", "hard_constraint", "d_min_m",
           "steps_below_d_min", "clearance_active_steps", "qp_failures", "kinds",
           "relaxed", "clearance_relaxed_steps", "clearance_slack_max_mps2")
# m: clearances are capped here, above every activation distance in use (what is
# farther is safe), so that SceneGraph culls the far geometry before Python sees it
FAR = 0.3
# m: the self clearances' cap: a link is within FAR of hundreds of its
# neighbours' geometries at every state (SceneGraph's pairs then cost more
# than the run), and a self clearance above this is far from a contact
SELF_FAR = 0.1


def _columns_by_id(model: SceneRobotModel, bodies: list) -> tuple[np.ndarray, np.ndarray]:
    """By SceneGraph's id value of each proximity geometry of the scene: the
    column of its body in ``bodies``, or len(bodies) (a sink: the world's),
    and whether it is the robot's."""
    table = model.scene_geometry
    ids = [g.get_value() for g in table.ids]
    column = {b: k for k, b in enumerate(bodies)}
    col = np.full(max(ids, default=0) + 1, len(bodies), int)
    robot = np.zeros(len(col), bool)
    col[ids] = [column.get(int(b), len(bodies)) for b in table.body]
    robot[ids] = np.asarray(table.robot, bool)
    return col, robot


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
    names = [plant.get_body(BodyIndex(b)).name() for b in bodies]
    col_of_id = _columns_by_id(model, bodies)[0].tolist()  # read per result: a list
    radii = np.asarray(radii, float)
    out = np.full((len(q), len(bodies) + 1, len(radii)), FAR)
    reach = (radii + FAR).tolist()  # SceneGraph culls the geometries farther than these
    r_ball = radii.tolist()
    for i, qi in enumerate(q):
        plant.SetPositions(context, qi)
        query = port.Eval(context)
        found = [(col_of_id[r.id_G.get_value()], j, r.distance - r_ball[j])
                 for j, c in enumerate(centers[i])
                 for r in query.ComputeSignedDistanceToPoint(c, reach[j])]
        if found:
            k, j, d = np.array(found).T
            np.minimum.at(out[i], (k.astype(int), j.astype(int)), d)
    out = out[:, :-1]
    return names, out


def scene_clearances(model: SceneRobotModel, q: np.ndarray, movers=(),
                     mover_positions=None, far: float = FAR) -> dict:
    """{"world": (T, B), "self": (T, B)}: each robot body's (the bodies of
    :func:`body_clearances`, in its order) smallest signed distance to a
    world geometry and to another of the robot's links at each sample
    (``q`` (T, nq)), m, capped at ``far``; ``movers``: the model's moved
    frames (frame, R) with their origins ``mover_positions`` (T, M, 3)."""
    from pydrake.math import RigidTransform

    plant = model.plant
    root = model.diagram.CreateDefaultContext()
    context = plant.GetMyMutableContextFromRoot(root)
    port = plant.get_geometry_query_input_port()
    bodies = sorted(set(model.geometry.body.tolist()))
    col_of_id, robot_of_id = _columns_by_id(model, bodies)
    out = np.full((len(q), 2, len(bodies) + 1), far)  # [:, 0] world, [:, 1] self
    for i, qi in enumerate(q):
        plant.SetPositions(context, qi)
        for m, (frame, R) in enumerate(movers):
            frame.SetPoseInParentFrame(context, RigidTransform(R, mover_positions[i, m]))
        found = port.Eval(context).ComputeSignedDistancePairwiseClosestPoints(far)
        if not found:
            continue
        # one pass over pydrake's pairs; the minima by index arithmetic
        pairs = np.array([(r.id_A.get_value(), r.id_B.get_value(), r.distance) for r in found])
        a, b = pairs[:, 0].astype(int), pairs[:, 1].astype(int)
        kind = (robot_of_id[a] & robot_of_id[b]).astype(int)
        np.minimum.at(out[i], (np.r_[kind, kind], np.r_[col_of_id[a], col_of_id[b]]),
                      np.r_[pairs[:, 2], pairs[:, 2]])
    return {"world": out[:, 0, :-1], "self": out[:, 1, :-1]}


def measuring_model(sim, self_pairs: bool = True) -> SceneRobotModel:
    """The model the clearances are measured on: the scenario's robot and
    world, and (``self_pairs``) every non-adjacent link pair but the file's
    allowed ones."""
    import dataclasses as dc

    from drake_pbds.scenario.robot import controller_model
    from drake_pbds.scenario.tree_schema import SelfCollision

    task = sim.scene.whole_body
    every = dc.replace(task, world=True, self_collision=SelfCollision(
        self_pairs, task.self_collision.allowed))
    return controller_model(sim.config, True, sim.scene.file, every)[1]


def _moved_frames(sim, model, logs) -> list:
    """The model's frames that the logged ``mover_positions`` move, (frame, R)."""
    if "mover_positions" not in logs:
        return []
    context = model.plant.CreateDefaultContext()
    frames = [model.plant.GetFrameByName(m.frame) for m in sim.scene.whole_body.moving]
    return [(f, f.GetPoseInParentFrame(context).rotation()) for f in frames]


def add_body_clearance(sim, logs: dict) -> dict:
    """``logs`` with ``body_names``, ``body_clearance`` (the balls: see
    :func:`body_clearances`) and ``scene_clearance_world``,
    ``scene_clearance_self`` (:func:`scene_clearances`; the self ones
    capped at :data:`SELF_FAR`) added for a run with a
    ``!WholeBodyObstacles`` task; unchanged otherwise."""
    if sim.scene is None or sim.scene.whole_body is None or "body_clearance" in logs:
        return logs
    n = sim.q0.size
    q = logs["state"][:, :n]
    centers = logs.get("body_ball_centers", np.zeros((len(q), 0, 3)))
    radii = logs.get("body_ball_radii", np.zeros(0))
    logs["body_names"], logs["body_clearance"] = body_clearances(sim.model, q, centers, radii)
    positions = logs.get("mover_positions")
    # two queries: the world's pairs to FAR, the links' own (hundreds within
    # FAR of each other at every state) to SELF_FAR
    world = measuring_model(sim, self_pairs=False)
    if np.asarray(world.scene_geometry.robot, bool).all():  # no world geometry
        d = np.full((len(q), len(set(world.geometry.body.tolist()))), FAR)
    else:
        d = scene_clearances(world, q, _moved_frames(sim, world, logs), positions)["world"]
    logs["scene_clearance_world"] = d
    every = measuring_model(sim)
    logs["scene_clearance_self"] = scene_clearances(
        every, q, _moved_frames(sim, every, logs), positions, SELF_FAR)["self"]
    return logs


def kind_clearances(logs: dict) -> dict:
    """{kind: (T, B)}: each body's clearance per kind of pair: ``ball``
    (to the nearest ball, when there are balls), ``world`` (when the scene
    has world geometry), ``self``."""
    out = {}
    if logs["body_clearance"].shape[2]:
        out["ball"] = logs["body_clearance"].min(axis=2)
    for kind in ("world", "self"):
        d = logs.get(f"scene_clearance_{kind}")
        if d is not None and (kind == "self" or np.any(d < FAR)):
            out[kind] = d
    return out


def summary(names: list[str], d: np.ndarray, hard: bool, d_min: float,
            diagnostics: np.ndarray, columns: dict, kinds: dict | None = None,
            avoided=("ball",)) -> dict:
    """The run's figures (:data:`FIGURES`): the smallest clearance overall
    (over the ``avoided`` kinds), per body and per ball (m); whether the
    hard clearance rows were on (``hard``), their margin ``d_min`` (m, the
    file's even when off) and the samples below it (avoided kinds); the
    control steps with a clearance row in use and the QP fallbacks
    (``diagnostics``: the logged DIAGNOSTICS rows, the first the
    initialization's); ``kinds``: per kind of :func:`kind_clearances`, its
    minimum, each body's and whether the run avoided it; what the QP
    relaxed, in priority order (``relaxed``: "acceleration box" where the
    torques could not meet it, "clearance rows" within the limits, both
    (", "-joined), or None), and the rows on how many steps and by how
    much at most (m/s^2 of d'')."""
    steps = diagnostics[1:]
    slack = steps[:, columns["clearance_slack"]]
    relaxed = int(np.count_nonzero(slack > 0))
    widened = int(np.count_nonzero(steps[:, columns["box_slack"]] > 0))
    gave = [what for what, n in (("acceleration box", widened), ("clearance rows", relaxed)) if n]
    kinds = {"ball": d.min(axis=2)} if kinds is None else kinds
    guarded = [kinds[k] for k in avoided if k in kinds] or [np.full((len(d), len(names)), FAR)]
    nearest = np.minimum.reduce(guarded)
    return {
        "min_m": float(nearest.min()),
        "bodies_min_m": {n: float(nearest[:, k].min()) for k, n in enumerate(names)},
        "balls_min_m": [float(x) for x in d.min(axis=(0, 1))] if d.size else [],
        "hard_constraint": bool(hard),
        "d_min_m": float(d_min),
        "steps_below_d_min": int(np.count_nonzero(nearest.min(axis=1) < d_min)),
        "clearance_active_steps": int(np.count_nonzero(steps[:, columns["clearance_rows"]] > 0)),
        "qp_failures": int(diagnostics[-1, columns["failures"]]),
        "kinds": {kind: {"min_m": float(x.min()), "avoided": kind in avoided,
                         "bodies_min_m": {n: float(x[:, k].min()) for k, n in enumerate(names)}}
                  for kind, x in kinds.items()},
        "relaxed": ", ".join(gave) or None,
        "clearance_relaxed_steps": relaxed,
        "clearance_slack_max_mps2": float(slack.max(initial=0.0)),
    }
