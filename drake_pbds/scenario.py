"""The paper's sphere scenario as a PBDS tree (Fig. 3b, Table 1).

    q (R^7) --ToolPosition--> ee (R^3) --SphereRetraction--> s2 (S^2)
      |                         |                             |- attractor P
      |- tool axis alignment    |- hold on the sphere         |- damping D
      |- joint-limit barrier    (surface distance)            |- obstacles O_i
      |- joint posture/damping

The retraction alone leaves the radial direction free; the surface task on
``ee`` holds the tool point on the sphere. The QP tracks node ``ee``.

The task names below are the keys of the controller's ``task_parameters``
input (e.g. ``{ATTRACTOR: {"goal": point}}`` moves the goal).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drake_pbds.config import ScenarioConfig, sphere_point
from drake_pbds.core.robot import RobotModel, ToolAxisAlignment, ToolPosition
from drake_pbds.core.manifolds import Euclidean, Sphere
from drake_pbds.core.task_maps import Identity, SphereRetraction, SphereSurfaceDistance
from drake_pbds.core.tasks import (
    JointLimitBarrier,
    ObstacleAvoidance,
    PointAttractor,
    SphereDamping,
    SpringDamper,
)
from drake_pbds.core.tree import PbdsTree

ROOT, EE, S2 = "q", "ee", "s2"
# task names
ATTRACTOR, SPHERE_DAMPING, OBSTACLES = "attractor", "sphere_damping", "obstacles"
SURFACE, TOOL_AXIS, JOINT_LIMITS, JOINT_DAMPING = (
    "surface", "tool_axis", "joint_limits", "joint_damping")


@dataclass
class Geometry:
    """The scenario's points in the world frame."""

    sphere: Sphere
    start: np.ndarray
    goal: np.ndarray
    obstacle_centers: np.ndarray  # (k, 3)
    obstacle_radii: np.ndarray    # (k,)

    def obstacle_gaps(self, points) -> np.ndarray:
        """(N, k) geodesic distances from points (N, 3), radially projected
        onto the sphere, to each obstacle's boundary (< 0: inside)."""
        w = np.atleast_2d(np.asarray(points, float)) - self.sphere.center
        u = w / np.linalg.norm(w, axis=1)[:, None]
        dirs = (self.obstacle_centers - self.sphere.center) / self.sphere.radius
        angle = np.arccos(np.clip(u @ dirs.T, -1.0, 1.0))
        return self.sphere.radius * angle - self.obstacle_radii

    def clearance(self, points) -> float:
        """Smallest obstacle gap over the points (inf without obstacles)."""
        if not len(self.obstacle_radii):
            return float("inf")
        return float(np.min(self.obstacle_gaps(points)))


def geometry(config: ScenarioConfig, file: str = "<config>") -> Geometry:
    c = np.asarray(config.sphere.center, float)
    r = config.sphere.radius
    centers = [sphere_point(o.center, c, r, file, f"obstacles[{i}].center")
               for i, o in enumerate(config.obstacles)]
    return Geometry(
        Sphere(c, r),
        sphere_point(config.start, c, r, file, "start"),
        sphere_point(config.goal, c, r, file, "goal"),
        np.array(centers).reshape(-1, 3),
        np.array([o.radius for o in config.obstacles], float),
    )


def add_sphere_tasks(tree: PbdsTree, node: str, geo: Geometry, config: ScenarioConfig) -> None:
    """Attractor, damping and obstacles on the S^2 node (Table 1)."""
    t = config.tasks
    tree.add_task(node, PointAttractor(geo.sphere, geo.goal, t.attractor.stiffness,
                                       t.attractor.damping, t.attractor.weight,
                                       name=ATTRACTOR, potential=t.attractor.potential))
    tree.add_task(node, SphereDamping(geo.sphere, t.sphere_damping.damping,
                                      t.sphere_damping.weight, name=SPHERE_DAMPING))
    if len(geo.obstacle_radii):
        tree.add_task(node, ObstacleAvoidance(geo.sphere, geo.obstacle_centers,
                                              geo.obstacle_radii, t.obstacle.a, t.obstacle.b,
                                              t.obstacle.weight, name=OBSTACLES,
                                              length_scale=t.obstacle.length_scale))


def build_tree(config: ScenarioConfig, model: RobotModel, geo: Geometry,
               q_lower, q_upper, posture) -> PbdsTree:
    """The robot's PBDS tree for the sphere scenario."""
    t = config.tasks
    n = model.nq
    tree = PbdsTree(Euclidean(n, "Q"), ROOT)
    tree.add_node(EE, ROOT, ToolPosition(model))
    tree.add_node(S2, EE, SphereRetraction(geo.sphere))
    add_sphere_tasks(tree, S2, geo, config)
    tree.add_task(EE, SpringDamper(SphereSurfaceDistance(geo.sphere), t.surface.stiffness,
                                   t.surface.damping, t.surface.weight, name=SURFACE))
    if t.tool_axis.weight > 0:
        tree.add_task(ROOT, SpringDamper(ToolAxisAlignment(model, geo.sphere.center),
                                         t.tool_axis.stiffness, t.tool_axis.damping,
                                         t.tool_axis.weight, name=TOOL_AXIS))
    tree.add_task(ROOT, JointLimitBarrier(q_lower, q_upper, t.joint_limits.a, t.joint_limits.b,
                                          t.joint_limits.weight, name=JOINT_LIMITS,
                                          length_scale=t.joint_limits.length_scale or 1.0))
    tree.add_task(ROOT, SpringDamper(Identity(tree.root.manifold), t.joint_damping.stiffness,
                                     t.joint_damping.damping, t.joint_damping.weight,
                                     target=posture, name=JOINT_DAMPING))
    return tree


def sphere_tree(config: ScenarioConfig, geo: Geometry) -> PbdsTree:
    """The pure S^2 DS (no robot): the ``s2`` node's subtree on its own."""
    tree = PbdsTree(geo.sphere, S2)
    add_sphere_tasks(tree, S2, geo, config)
    return tree
