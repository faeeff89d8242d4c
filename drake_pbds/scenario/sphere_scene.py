"""The paper's sphere scenario as a PBDS tree (Fig. 3b, Table 1).

    q (R^7) --ToolPosition--> ee (R^3) --SphereRetraction--> s2 (S^2)
      |                         |                             |- attractor P
      |- tool axis alignment    |- hold on the sphere         |- damping D
      |- joint-limit barrier    (surface distance)            |- obstacles O_i
      |- joint posture/damping

The retraction alone leaves the radial direction free; the surface task on
``ee`` holds the tool point on the sphere. The QP tracks node ``ee``.

The scene's keys (``sphere``, ``start``, ``goal``, ``obstacles``, ``tasks``)
are a shorthand: :func:`sphere_tree_config` expands them to the tree a file
would declare (:mod:`drake_pbds.scenario.tree_schema`), which
:mod:`drake_pbds.scenario.declared_tree` builds. :func:`geometry` gives the scene's
points and shapes, of the sphere scene or of a declared tree.

The task names below are the keys of the controller's ``task_parameters``
input (e.g. ``{ATTRACTOR: {"goal": point}}`` moves the goal).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from drake_pbds.scenario import tree_schema as ts
from drake_pbds.scenario.config import ConfigError, ScenarioConfig, sphere_point
from drake_pbds.scenario.declared_tree import build_subtree
from drake_pbds.core import Sphere
from drake_pbds.core import PbdsTree

ROOT, EE, S2 = "q", "ee", "s2"
# task names
ATTRACTOR, SPHERE_DAMPING, OBSTACLES = "attractor", "sphere_damping", "obstacles"
SURFACE, TOOL_AXIS, JOINT_LIMITS, JOINT_DAMPING = (
    "surface", "tool_axis", "joint_limits", "joint_damping")


@dataclass
class Geometry:
    """The scenario's points and shapes in the world frame, for the checks
    before a run, the tool-point figures and the pictures.

    ``sphere``: the sphere the tool point moves on (None if none);
    ``start``, ``goal``: the tool point's (``goal`` None when no task
    attracts the tool point); ``obstacle_*``: caps on the sphere; ``balls_*``:
    balls in R^3 the tool point avoids; ``planes``: (point, normal) of the
    planes of its distance tasks; ``body_ball_*``: the balls the whole arm
    avoids (``!WholeBodyObstacles``), centres at t = 0.
    """

    sphere: Sphere | None
    start: np.ndarray | None
    goal: np.ndarray | None
    obstacle_centers: np.ndarray  # (k, 3)
    obstacle_radii: np.ndarray    # (k,)
    ball_centers: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    ball_radii: np.ndarray = field(default_factory=lambda: np.zeros(0))
    planes: list = field(default_factory=list)
    body_ball_centers: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    body_ball_radii: np.ndarray = field(default_factory=lambda: np.zeros(0))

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
    """The scene's geometry: the sphere scene's, or what a tree declares."""
    if config.tree is not None:
        return declared_geometry(config, file)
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


def _tool_point_nodes(spec: ts.TreeConfig) -> tuple[set, dict]:
    """(names of the nodes that are the tool point, {sphere node: its
    sphere} of the tool point's retractions)."""
    points = {n.name for n in spec.nodes if n.parent == spec.root
              and isinstance(n.map, ts.BodyPoint) and n.map.frame == "" and not any(n.map.offset)}
    spheres = {n.name: Sphere(n.manifold.center, n.manifold.radius) for n in spec.nodes
               if n.parent in points and isinstance(n.map, ts.SphereRetraction)
               and isinstance(n.manifold, ts.Sphere)}
    return points, spheres


def declared_geometry(config: ScenarioConfig, file: str = "<config>") -> Geometry:
    """The tool point's goal, sphere, balls and planes in a declared tree
    (the start is initial.tool_position, or None until the joints are known)."""
    spec = config.tree
    points, spheres = _tool_point_nodes(spec)
    goal, sphere = None, next(iter(spheres.values()), None)
    centers, radii, planes, caps, cap_radii = [], [], [], [], []
    for i, t in enumerate(spec.tasks):
        if isinstance(t, ts.SphereObstacles) and t.node in spheres:
            sp = spheres[t.node]
            caps += [sphere_point(o.center, sp.center, sp.radius, file,
                                  f"tree.tasks[{i}].obstacles[{j}].center")
                     for j, o in enumerate(t.obstacles)]
            cap_radii += [o.radius for o in t.obstacles]
        on_point = t.node in points
        task_map = getattr(t, "map", None)
        if goal is None and isinstance(t, ts.PointAttractor) and on_point \
                and isinstance(task_map, ts.Identity) and len(t.goal) == 3:
            goal = np.asarray(t.goal, float)
        if goal is None and isinstance(t, ts.SphereAttractor) and t.node in spheres:
            sp = spheres[t.node]
            goal = sphere_point(t.goal, sp.center, sp.radius, file, f"tree.tasks[{i}].goal")
        if isinstance(t, ts.BallObstacles) and on_point:
            centers += [b.center for b in t.balls]
            radii += [b.radius for b in t.balls]
        if on_point and isinstance(task_map, ts.BallDistance) and isinstance(t, ts.DistanceBarrier):
            centers.append(task_map.center)
            radii.append(task_map.radius)
        if on_point and isinstance(task_map, ts.PlaneDistance):
            planes.append((np.asarray(task_map.point, float), np.asarray(task_map.normal, float)))
    start = None if config.initial.tool_position is None else \
        np.asarray(config.initial.tool_position, float)
    whole = whole_body_task(config, file)
    balls = [] if whole is None else whole.balls
    return Geometry(sphere, start, goal, np.array(caps, float).reshape(-1, 3),
                    np.array(cap_radii, float), np.array(centers, float).reshape(-1, 3),
                    np.array(radii, float), planes,
                    np.array([b.center for b in balls], float).reshape(-1, 3),
                    np.array([b.radius for b in balls], float))


def whole_body_task(config: ScenarioConfig, file: str = "<config>") \
        -> ts.WholeBodyObstacles | None:
    """The file's ``!WholeBodyObstacles`` task, if it has one (at most one:
    the QP's clearance rows serve one task)."""
    found = [(i, t) for i, t in enumerate(tree_config(config).tasks)
             if isinstance(t, ts.WholeBodyObstacles)]
    if len(found) > 1:
        raise ConfigError(f"{file}: tree.tasks[{found[1][0]}]: a second !WholeBodyObstacles "
                          f"task (merge its balls into {found[0][1].name!r})")
    return found[0][1] if found else None


def sphere_tree_config(config: ScenarioConfig) -> ts.TreeConfig:
    """The tree of the sphere scene (the module's diagram), as a file would
    declare it: the shorthand ``sphere``, ``start``, ``goal``,
    ``obstacles``, ``tasks`` expands to this, and a file that spells it out
    builds the same tree (tasks in the same order, so the same sums)."""
    t = config.tasks
    center = list(config.sphere.center)
    retraction = ts.NodeConfig(S2, EE, ts.Sphere(center, config.sphere.radius),
                               ts.SphereRetraction())
    tasks = [
        ts.SphereAttractor(ATTRACTOR, S2, config.goal, t.attractor.stiffness,
                           t.attractor.damping, t.attractor.weight, t.attractor.potential),
        ts.SphereDamping(SPHERE_DAMPING, S2, t.sphere_damping.damping, t.sphere_damping.weight),
    ]
    if config.obstacles:
        tasks.append(ts.SphereObstacles(OBSTACLES, S2, config.obstacles, t.obstacle.a,
                                        t.obstacle.b, t.obstacle.weight, t.obstacle.length_scale))
    tasks.append(ts.SpringDamper(SURFACE, EE, ts.BallDistance(center, config.sphere.radius),
                                 t.surface.stiffness, t.surface.damping, t.surface.weight))
    if t.tool_axis.weight > 0:
        tasks.append(ts.SpringDamper(TOOL_AXIS, ROOT, ts.ToolAxisAlignment(center),
                                     t.tool_axis.stiffness, t.tool_axis.damping,
                                     t.tool_axis.weight))
    tasks.append(ts.JointLimitBarrier(JOINT_LIMITS, ROOT, t.joint_limits.a, t.joint_limits.b,
                                      t.joint_limits.weight, t.joint_limits.length_scale or 1.0))
    tasks.append(ts.JointPosture(JOINT_DAMPING, ROOT, t.joint_damping.stiffness,
                                 t.joint_damping.damping, t.joint_damping.weight))
    return ts.TreeConfig(ROOT, [ts.NodeConfig(EE, ROOT, ts.Euclidean(3), ts.BodyPoint()),
                                retraction], tasks)


def tree_config(config: ScenarioConfig) -> ts.TreeConfig:
    """The file's own tree, or the sphere scene's."""
    return sphere_tree_config(config) if config.tree is None else config.tree


def sphere_tree(config: ScenarioConfig, file: str = "<config>") -> PbdsTree:
    """The pure DS of the tool point's sphere (no robot): the subtree of the
    file's tree (or the sphere scene's) at that sphere node, on its own."""
    spec = tree_config(config)
    _, spheres = _tool_point_nodes(spec)
    if not spheres:
        raise ConfigError(f"{file}: tree: the tool point moves on no sphere (no "
                          "!SphereRetraction of it): there is no S^2 DS to draw")
    return build_subtree(spec, next(iter(spheres)), file).tree
