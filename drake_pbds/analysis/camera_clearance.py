"""What the depth camera bought: the clearance of every robot body to the
TRUE geometry of the bodies only the camera saw (``camera.unknown_bodies``,
capsules), recomputed from the logged states, and the camera's own figures.

The recomputation shares nothing with the controller's: a plant of its own
(the robot's collision model and one free body per capsule carrying the
exact ``Capsule``), posed at each logged sample (q_i, the capsules' poses
at t_i), and SceneGraph's ``ComputeSignedDistancePairClosestPoints`` for
each (robot geometry, capsule) pair: the signed distance between the
shapes, negative when they overlap. No ball, voxel or cloud enters it.
"""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.plant import CoulombFriction
from pydrake.multibody.tree import SpatialInertia

from drake_pbds.core import CAMERA_STATUS, DIAGNOSTICS, make_scene_plant
from drake_pbds.scenario.camera import capsule_shape
from drake_pbds.scenario.robot import make_plant


def true_clearances(config, q: np.ndarray, poses: np.ndarray, file: str = "<config>"):
    """(body names, d (T, B, C)): the signed distance of each robot body
    with collision geometry to each unknown capsule at each sample, m;
    ``q`` (T, nq), ``poses`` (T, C, 4, 4) the capsules' world poses."""
    capsules = config.camera.unknown_bodies
    free = []

    def add(plant):
        robot = make_plant(config, plant, payload=False, file=file, finalize=False)
        for b in capsules:
            body = plant.AddRigidBody(f"true_{b.name}", plant.AddModelInstance(f"true_{b.name}"),
                                      SpatialInertia.SolidSphereWithMass(1.0, b.radius))
            plant.RegisterCollisionGeometry(body, RigidTransform(), capsule_shape(b),
                                            f"true_{b.name}", CoulombFriction(0.5, 0.5))
            free.append(body)
        add.robot = robot

    diagram, plant = make_scene_plant(add)
    root = diagram.CreateDefaultContext()
    context = plant.GetMyMutableContextFromRoot(root)
    inspector = plant.get_geometry_query_input_port().Eval(context).inspector()
    capsule_ids = [plant.GetCollisionGeometriesForBody(b)[0] for b in free]
    robot_bodies = [plant.get_body(i) for i in plant.GetBodyIndices(add.robot)]
    robot_ids = {b.name(): [g for g in plant.GetCollisionGeometriesForBody(b)
                            if inspector.GetProximityProperties(g) is not None]
                 for b in robot_bodies}
    names = [n for n, ids in robot_ids.items() if ids]
    out = np.full((len(q), len(names), len(capsules)), np.inf)
    port = plant.get_geometry_query_input_port()
    for i in range(len(q)):
        plant.SetPositions(context, add.robot, q[i])
        for body, X in zip(free, poses[i]):
            plant.SetFreeBodyPose(context, body, RigidTransform(X))
        query = port.Eval(context)
        for k, name in enumerate(names):
            for c, cid in enumerate(capsule_ids):
                out[i, k, c] = min(query.ComputeSignedDistancePairClosestPoints(g, cid).distance
                                   for g in robot_ids[name])
    return names, out


def camera_figures(sim, logs: dict) -> dict | None:
    """metrics.json's ``camera``: the true clearance to the unknown bodies
    (``min_m``, per body and per capsule, samples below the rows' d_min,
    whether the camera was connected) and the camera's frames: count,
    wall time per frame (median, p90, max; render, cloud, downsample,
    balls), balls per frame. None without a camera."""
    section = sim.config.camera
    if section is None:
        return None
    out = {"enabled": bool(section.enabled), "d_min_m": float(section.clearance.d_min)}
    if "unknown_body_poses" in logs:
        n = sim.q0.size
        names, d = true_clearances(sim.config, logs["state"][:, :n], logs["unknown_body_poses"],
                                   sim.scene.file)
        logs["camera_body_names"], logs["camera_clearance"] = names, d
        out.update({
            "min_m": float(d.min()),
            "bodies_min_m": {name: float(d[:, k].min()) for k, name in enumerate(names)},
            "unknown_bodies_min_m": {b.name: float(d[:, :, c].min())
                                     for c, b in enumerate(section.unknown_bodies)},
            "steps_below_d_min": int(np.count_nonzero(d.min(axis=(1, 2))
                                                      < section.clearance.d_min)),
            "steps_in_contact": int(np.count_nonzero(d.min(axis=(1, 2)) < 0.0)),
        })
    if "camera_status" in logs:
        status = logs["camera_status"][1:]  # the first sample repeats the initialization's
        col = {name: i for i, name in enumerate(CAMERA_STATUS)}
        us = status[:, col["update_us"]]
        balls = status[:, col["balls"]]
        rows = logs["diagnostics"][1:, DIAGNOSTICS.index("clearance_rows")]
        out.update({
            "frames": int(logs["camera_status"][-1, col["frames"]]),
            "frame_ms": {"median": float(np.median(us) / 1e3),
                         "p90": float(np.percentile(us, 90) / 1e3),
                         "max": float(np.max(us) / 1e3)},
            "balls": {"median": float(np.median(balls)), "max": float(np.max(balls))},
            "frames_without_points": int(np.count_nonzero(status[:, col["finite_points"]] == 0)),
            "clearance_active_steps": int(np.count_nonzero(rows > 0)),
        })
    return out


def camera_problems(figures: dict | None) -> list[str]:
    """The verdict's words on the unknown bodies: contact, or closer than
    the rows' d_min, on their true geometry."""
    if not figures or "min_m" not in figures:
        return []
    off = "" if figures["enabled"] else ", camera off"
    if figures["steps_in_contact"]:
        return [f"in contact with a body only the camera sees for {figures['steps_in_contact']}"
                f" steps (clearance min {figures['min_m'] * 1e3:.1f} mm{off})"]
    if figures["steps_below_d_min"]:
        return [f"{figures['steps_below_d_min']} steps closer than d_min to a body only the "
                f"camera sees (min {figures['min_m'] * 1e3:.1f} mm{off})"]
    return []
