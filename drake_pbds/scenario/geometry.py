"""The world's shapes a tree declares for its tool point: its sphere, goal,
caps on the sphere, balls and planes, and the whole-body balls; for the
checks before a run, the tool-point figures and the pictures."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from drake_pbds.core import Sphere
from drake_pbds.scenario import tree_schema as ts
from drake_pbds.scenario.validation import sphere_point


@dataclass
class Geometry:
    """The scenario's points and shapes in the world frame.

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


def tool_point_nodes(spec: ts.TreeConfig) -> tuple[set, dict]:
    """(names of the nodes that are the tool point, {sphere node: its
    sphere} of the tool point's retractions)."""
    points = {n.name for n in spec.nodes if n.parent == spec.root
              and isinstance(n.map, ts.BodyPoint) and n.map.frame == "" and not any(n.map.offset)}
    spheres = {n.name: Sphere(n.manifold.center, n.manifold.radius) for n in spec.nodes
               if n.parent in points and isinstance(n.map, ts.SphereRetraction)
               and isinstance(n.manifold, ts.Sphere)}
    return points, spheres


def whole_body_task(spec: ts.TreeConfig) -> ts.WholeBodyObstacles | None:
    """The tree's ``!WholeBodyObstacles`` task, if it has one (validation
    allows one: the QP's clearance rows serve one task)."""
    return next((t for t in spec.tasks if isinstance(t, ts.WholeBodyObstacles)), None)


class _Shapes:
    """What the tasks on the tool point and its sphere declare, gathered."""

    def __init__(self, spec: ts.TreeConfig, file: str):
        self.points, self.spheres = tool_point_nodes(spec)
        self.file, self.goal = file, None
        self.caps, self.cap_radii, self.balls, self.ball_radii, self.planes = [], [], [], [], []
        for i, task in enumerate(spec.tasks):
            self.add(task, f"tree.tasks[{i}]")

    def add(self, t, where: str) -> None:
        sphere = self.spheres.get(t.node)
        if isinstance(t, ts.SphereObstacles) and sphere is not None:
            self.caps += [sphere_point(o.center, sphere.center, sphere.radius, self.file,
                                       f"{where}.obstacles[{j}].center")
                          for j, o in enumerate(t.obstacles)]
            self.cap_radii += [o.radius for o in t.obstacles]
        if self.goal is None and isinstance(t, ts.SphereAttractor) and sphere is not None:
            self.goal = sphere_point(t.goal, sphere.center, sphere.radius, self.file,
                                     f"{where}.goal")
        if t.node not in self.points:
            return
        task_map = getattr(t, "map", None)
        if self.goal is None and isinstance(t, ts.EuclideanAttractor) \
                and isinstance(task_map, ts.Identity) and len(t.goal) == 3:
            # the last goal of its waypoints: where the run must end
            self.goal = np.asarray(t.waypoints[-1].goal if t.waypoints else t.goal, float)
        if isinstance(t, ts.BallObstacles):
            self.balls += [b.center for b in t.balls]
            self.ball_radii += [b.radius for b in t.balls]
        if isinstance(task_map, ts.SphereSurfaceDistance) and isinstance(t, ts.DistanceBarrier):
            self.balls.append(task_map.center)
            self.ball_radii.append(task_map.radius)
        if isinstance(task_map, ts.PlaneDistance):
            self.planes.append((np.asarray(task_map.point, float),
                                np.asarray(task_map.normal, float)))


def tree_geometry(spec: ts.TreeConfig, start, file: str = "<config>") -> Geometry:
    """The tool point's shapes in ``spec``; ``start`` its start point (None
    until the joints are known)."""
    s = _Shapes(spec, file)
    whole = whole_body_task(spec)
    body = [] if whole is None else whole.balls
    return Geometry(next(iter(s.spheres.values()), None),
                    None if start is None else np.asarray(start, float), s.goal,
                    np.array(s.caps, float).reshape(-1, 3), np.array(s.cap_radii, float),
                    np.array(s.balls, float).reshape(-1, 3), np.array(s.ball_radii, float),
                    s.planes, np.array([b.center for b in body], float).reshape(-1, 3),
                    np.array([b.radius for b in body], float))
