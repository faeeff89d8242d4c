"""Build the PBDS tree a scenario file declares (:mod:`drake_pbds.scenario.tree_schema`).

:func:`build_declared_tree` turns a :class:`~drake_pbds.scenario.tree_schema.TreeConfig`
into the core's :class:`~drake_pbds.core.tree.PbdsTree` for one robot model:
nodes in the order of their parents (any order in the file), every map's
domain checked against its parent's manifold and its codomain against the
node's, every task's against its node. Each mistake is a
:class:`~drake_pbds.scenario.config.ConfigError` that names the file, the key path
(``tree.nodes[2].map``) and what is wrong.

It also says what each task is for (:class:`TaskRole`), so that the
metrics can give the figures that fit the tree: goal distances of the
attractors, deviations of the constraints, clearances of the barriers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.schema import Rotation

from drake_pbds.scenario import tree_schema as ts
from drake_pbds.scenario.config import ConfigError, sphere_point
from drake_pbds import core
from drake_pbds.core import SceneRobotModel, WholeBodyObstacles
from drake_pbds.core import NORTH, SOUTH
from drake_pbds.core import (
    BodyAxis,
    BodyFrame,
    BodyPoint,
    FrameRotation,
    RobotModel,
    ToolAxisAlignment,
    ToolPosition,
)
from drake_pbds.core import PbdsTree
from drake_pbds.scenario.obstacle_paths import check_path

CHARTS = {"north": NORTH, "south": SOUTH}

# what a task is for, by the figure the metrics give of it
GOAL, ORIENTATION_GOAL, CONSTRAINT, CLEARANCE, BODY_CLEARANCE, REGULARIZER = (
    "goal", "orientation_goal", "constraint", "clearance", "body_clearance", "regularizer")


@dataclass
class TaskRole:
    """What the metrics report of a task: ``kind`` (GOAL: the distance to
    its goal, m; ORIENTATION_GOAL: the angle to its target, rad;
    CONSTRAINT: |y - target| of a distance held at a value, m; CLEARANCE:
    its smallest distance, m; BODY_CLEARANCE: the signed distance of each
    robot body to each ball, m (:mod:`drake_pbds.analysis.body_clearance`);
    REGULARIZER: nothing) and its node."""

    kind: str
    node: str


@dataclass
class DeclaredTree:
    tree: PbdsTree
    roles: dict  # task name -> TaskRole, in the file's order


def build_declared_tree(spec: ts.TreeConfig, model: RobotModel, q_lower, q_upper, q0,
                        file: str = "<config>") -> DeclaredTree:
    """The tree ``spec`` declares, for ``model`` (its configuration space at
    the root), joint limits ``q_lower``, ``q_upper`` and initial joints
    ``q0`` (the posture's default target); ConfigError for any mistake."""
    return _Builder(spec, model, q_lower, q_upper, q0, file).build()


def _named(manifold) -> str:
    """A manifold as errors name it: the root's Q as Q (R^n)."""
    name = repr(manifold)
    if manifold.is_euclidean and name != f"R^{manifold.dim}":
        return f"{name} (R^{manifold.dim})"
    return name


def build_subtree(spec: ts.TreeConfig, node: str, file: str = "<config>") -> DeclaredTree:
    """The declared tree's subtree at ``node`` as a tree of its own, rooted
    there, without the robot: the node's own flowing DS (e.g. the sphere
    scene's pure S^2 DS of Fig. 4a). ConfigError if the node is the root or
    not declared."""
    names = [n.name for n in spec.nodes]
    if node not in names:
        raise ConfigError(f"{file}: tree: no node named {node!r} below the root "
                          f"(nodes: {', '.join(names) or 'none'})")
    below = {node}
    for _ in spec.nodes:  # descendants, whatever the order of the file
        below |= {n.name for n in spec.nodes if n.parent in below}
    here = spec.nodes[names.index(node)]
    sub = ts.TreeConfig(node, [n for n in spec.nodes if n.parent in below],
                        [t for t in spec.tasks if t.node in below])
    builder = _Builder(sub, None, None, None, (), file)
    builder.tree = PbdsTree(builder._manifold(here.manifold, f"nodes[{names.index(node)}]"
                                              ".manifold", node), node)
    return builder.build()


class _Builder:
    def __init__(self, spec, model, q_lower, q_upper, q0, file):
        self.spec, self.model, self.file = spec, model, file
        self.q_lower, self.q_upper, self.q0 = q_lower, q_upper, np.asarray(q0, float)
        self.tree = None if model is None else \
            PbdsTree(core.Euclidean(model.nq, "Q"), spec.root)
        self.frames: dict = {}

    def error(self, where: str, what: str) -> ConfigError:
        return ConfigError(f"{self.file}: tree.{where}: {what}")

    # -- nodes -----------------------------------------------------------------
    def build(self) -> DeclaredTree:
        self._add_nodes()
        roles = {}
        for i, task_spec in enumerate(self.spec.tasks):
            where = f"tasks[{i}]"
            if task_spec.name in roles:
                raise self.error(f"{where}.name", f"task name {task_spec.name!r} is used twice")
            if task_spec.name in (None, ""):
                raise self.error(f"{where}.name", "must be a non-empty name")
            node = self._node(task_spec.node, f"{where}.node")
            task, kind = self._task(task_spec, node, where)
            self._check_domain(task.map, node, f"{where}.map" if hasattr(task_spec, "map")
                               else where, f"task {task_spec.name!r}")
            try:
                self.tree.add_task(node.name, task)
            except ValueError as err:
                raise self.error(where, str(err)) from None
            roles[task_spec.name] = TaskRole(kind, node.name)
        if not roles:
            raise self.error("tasks", "the tree has no tasks")
        return DeclaredTree(self.tree, roles)

    def _add_nodes(self) -> None:
        specs = self.spec.nodes
        names = [n.name for n in specs]
        for i, n in enumerate(specs):
            if not n.name:
                raise self.error(f"nodes[{i}].name", "must be a non-empty name")
            if n.name == self.spec.root or names.index(n.name) != i:
                raise self.error(f"nodes[{i}].name", f"node name {n.name!r} is used twice")
            if n.parent != self.spec.root and n.parent not in names:
                raise self.error(f"nodes[{i}].parent", f"no node named {n.parent!r} (the "
                                 f"root is {self.spec.root!r}; nodes: {', '.join(names)})")
        pending = list(range(len(specs)))
        while pending:  # parents first, whatever the file's order
            ready = [i for i in pending if specs[i].parent in self.tree.nodes]
            if not ready:
                cycle = ", ".join(f"{specs[i].name} <- {specs[i].parent}" for i in pending)
                raise self.error(f"nodes[{pending[0]}].parent",
                                 f"nodes not reachable from the root {self.spec.root!r}: "
                                 f"their parents form a cycle ({cycle})")
            for i in ready:
                self._add_node(specs[i], f"nodes[{i}]")
                pending.remove(i)

    def _add_node(self, spec: ts.NodeConfig, where: str) -> None:
        parent = self.tree.node(spec.parent)
        manifold = self._manifold(spec.manifold, f"{where}.manifold", spec.name)
        task_map = self._map(spec.map, parent.manifold, manifold, f"{where}.map")
        self._check_domain(task_map, parent, f"{where}.map", f"node {spec.name!r}")
        if not task_map.codomain.same_as(manifold):
            raise self.error(f"{where}.manifold",
                             f"node {spec.name!r} is declared {manifold}, but its map "
                             f"!{ts.tag(spec.map)} goes to {_named(task_map.codomain)}")
        chart = None
        if spec.chart is not None:
            if spec.chart not in CHARTS:
                raise self.error(f"{where}.chart", f"must be one of {', '.join(CHARTS)}, "
                                 f"got {spec.chart!r}")
            chart = CHARTS[spec.chart]
        try:
            self.tree.add_node(spec.name, spec.parent, task_map, chart)
        except ValueError as err:
            raise self.error(where, str(err)) from None

    def _node(self, name: str, where: str):
        if name not in self.tree.nodes:
            raise self.error(where, f"no node named {name!r} (have "
                             f"{', '.join(self.tree.nodes)})")
        return self.tree.node(name)

    def _check_domain(self, task_map, node, where: str, who: str) -> None:
        if not task_map.domain.same_as(node.manifold):
            raise self.error(where, f"the map of {who} starts at {_named(task_map.domain)}, but "
                             f"node {node.name!r} is {_named(node.manifold)}")

    def _manifold(self, spec, where: str, name: str):
        try:
            if isinstance(spec, ts.Euclidean):
                return core.Euclidean(spec.dim, None)
            return core.Sphere(np.asarray(spec.center, float), spec.radius, "S^2")
        except ValueError as err:
            raise self.error(where, str(err)) from None

    # -- maps ------------------------------------------------------------------
    def _frame(self, name: str, where: str, offset=(0.0, 0.0, 0.0)) -> BodyFrame:
        """The tool frame T for "" (the model's), else a frame of the plant;
        moved by ``offset`` (m, in that frame). One object per frame, so
        that every map of the frame shares its kinematics at each step."""
        offset = np.asarray(offset, float)
        key = (name, offset.tobytes())
        if name == "" and not np.any(offset):
            return self.model.tool
        if key not in self.frames:
            tool = self.model.tool
            try:
                self.frames[key] = (
                    BodyFrame(self.model.plant, tool.name, tool.offset + tool.rotation @ offset,
                              tool.rotation, tool.model_instance) if name == ""
                    else BodyFrame(self.model.plant, name, offset))
            except ValueError as err:
                raise self.error(where, f"{err}") from None
        return self.frames[key]

    def _map(self, spec, domain, codomain, where: str):
        """The map ``spec`` declares, from ``domain`` (codomain: the node's
        manifold, which a retraction needs)."""
        model = self.model
        try:
            if isinstance(spec, ts.Identity):
                return core.Identity(domain)
            if isinstance(spec, ts.BodyPoint):
                frame = self._frame(spec.frame, f"{where}.frame", spec.offset)
                return ToolPosition(model) if frame is model.tool else BodyPoint(model, frame)
            if isinstance(spec, ts.BodyAxis):
                return BodyAxis(model, self._frame(spec.frame, f"{where}.frame"), spec.axis)
            if isinstance(spec, ts.FrameRotation):
                return FrameRotation(model, self._frame(spec.frame, f"{where}.frame"))
            if isinstance(spec, ts.ToolAxisAlignment):
                return ToolAxisAlignment(model, spec.center)
            if isinstance(spec, ts.SphereRetraction):
                if not isinstance(codomain, core.Sphere):
                    raise ValueError(f"a retraction goes to a sphere, but the node is {codomain}")
                return core.SphereRetraction(codomain)
            if isinstance(spec, ts.BallDistance):
                return core.SphereSurfaceDistance(core.Sphere(spec.center, spec.radius))
            if isinstance(spec, ts.PlaneDistance):
                return core.PlaneDistance(spec.normal, spec.point)
        except ConfigError:
            raise
        except ValueError as err:
            raise self.error(where, str(err)) from None
        raise self.error(where, f"unknown map !{ts.tag(spec)}")  # a schema type not built here

    # -- tasks -----------------------------------------------------------------
    def _task(self, spec, node, where: str):
        """(task, role kind) for ``spec`` on ``node``."""
        def need(kind_of_node: str, ok: bool):
            if not ok:
                raise self.error(f"{where}.node", f"!{ts.tag(spec)} acts on {kind_of_node}, "
                                 f"but node {node.name!r} is {_named(node.manifold)}")

        root = node is self.tree.root
        m = node.manifold
        try:
            if isinstance(spec, ts.SpringDamper):
                task_map = self._map(spec.map, m, None, f"{where}.map")
                kind = CONSTRAINT if isinstance(spec.map, (ts.BallDistance, ts.PlaneDistance)) \
                    else REGULARIZER
                return core.SpringDamper(task_map, spec.stiffness, spec.damping, spec.weight,
                                          target=spec.target, name=spec.name), kind
            if isinstance(spec, ts.JointPosture):
                need("the root (the joints)", root)
                target = self.q0 if spec.target is None else spec.target
                return core.JointPosture(m, target, spec.stiffness, spec.damping, spec.weight,
                                         name=spec.name), REGULARIZER
            if isinstance(spec, ts.JointLimitBarrier):
                need("the root (the joints)", root)
                return core.JointLimitBarrier(self.q_lower, self.q_upper, spec.a, spec.b,
                                               spec.weight, name=spec.name,
                                               length_scale=spec.length_scale), REGULARIZER
            if isinstance(spec, (ts.SphereAttractor, ts.SphereDamping, ts.SphereObstacles)):
                need("a sphere", isinstance(m, core.Sphere))
                task, kind = self._sphere_task(spec, m, where)
                # a direction's goal (the node is a frame's axis): its figure is an angle
                if kind == GOAL and isinstance(node.map, BodyAxis):
                    kind = ORIENTATION_GOAL
                return task, kind
            if isinstance(spec, ts.PointAttractor):
                task_map = self._map(spec.map, m, None, f"{where}.map")
                return core.EuclideanAttractor(task_map, spec.goal, spec.stiffness, spec.damping,
                                                spec.weight, potential=spec.potential,
                                                length_scale=spec.length_scale,
                                                name=spec.name), GOAL
            if isinstance(spec, ts.OrientationAttractor):
                need("the root (the joints)", root)
                rotation = FrameRotation(self.model, self._frame(spec.frame, f"{where}.frame"))
                target = Rotation(value=spec.target).GetDeterministicValue()
                return core.OrientationAttractor(rotation, target, spec.stiffness, spec.damping,
                                                  spec.weight, name=spec.name), ORIENTATION_GOAL
            if isinstance(spec, ts.DistanceBarrier):
                task_map = self._map(spec.map, m, None, f"{where}.map")
                return core.DistanceBarrier(task_map, spec.a, spec.b, spec.weight,
                                             length_scale=spec.length_scale,
                                             name=spec.name), CLEARANCE
            if isinstance(spec, ts.BallObstacles):
                need("R^3 (a point)", m.same_as(core.Euclidean(3)))
                centers = np.array([b.center for b in spec.balls], float).reshape(-1, 3) \
                    if all(len(b.center) == 3 for b in spec.balls) else None
                if centers is None:
                    raise ValueError("every ball's center must be 3 numbers")
                return core.BallObstacles(centers, [b.radius for b in spec.balls], spec.a,
                                           spec.b, spec.weight, length_scale=spec.length_scale,
                                           name=spec.name), CLEARANCE
            if isinstance(spec, ts.WholeBodyObstacles):
                need("the root (the joints)", root)
                return self._whole_body(spec, where), BODY_CLEARANCE
        except ConfigError:
            raise
        except ValueError as err:
            raise self.error(where, str(err)) from None
        raise self.error(where, f"unknown task !{ts.tag(spec)}")

    def _whole_body(self, spec: ts.WholeBodyObstacles, where: str) -> WholeBodyObstacles:
        if not isinstance(self.model, SceneRobotModel) or not len(self.model.geometry):
            raise self.error(where, "!WholeBodyObstacles needs the robot's collision geometry, "
                             "but robot.model_url has none on its moving bodies (e.g. use "
                             "iiwa14_spheres_collision.urdf)")
        if not spec.balls:
            raise self.error(f"{where}.balls", "needs at least one ball")
        for i, ball in enumerate(spec.balls):
            at = f"{where}.balls[{i}]"
            if len(ball.center) != 3 or not np.all(np.isfinite(ball.center)):
                raise self.error(f"{at}.center", f"must be 3 finite numbers, got {ball.center}")
            if not (np.isfinite(ball.radius) and ball.radius > 0):
                raise self.error(f"{at}.radius", f"must be positive (m), got {ball.radius!r}")
            problem = check_path(ball)
            if problem is not None:
                key, what = problem.split(": ", 1)
                raise self.error(f"{at}.path.{key}", f"!{ts.tag(ball.path)}: {what}")
        c = spec.clearance
        for key in ("k1", "k2", "max_pairs"):
            if not (np.isfinite(getattr(c, key)) and getattr(c, key) > 0):
                raise self.error(f"{where}.clearance.{key}",
                                 f"must be positive, got {getattr(c, key)!r}")
        if not (np.isfinite(c.d_min) and c.d_min >= 0):
            raise self.error(f"{where}.clearance.d_min", f"must be a non-negative margin (m), "
                             f"got {c.d_min!r}")
        return WholeBodyObstacles(self.model, [b.center for b in spec.balls],
                                  [b.radius for b in spec.balls], activation=spec.activation,
                                  a=spec.a, b=spec.b, weight=spec.weight,
                                  length_scale=spec.length_scale, name=spec.name)

    def _sphere_task(self, spec, sphere, where: str):
        c, r = sphere.center, sphere.radius
        if isinstance(spec, ts.SphereAttractor):
            goal = sphere_point(spec.goal, c, r, self.file, f"tree.{where}.goal")
            return core.SphereAttractor(sphere, goal, spec.stiffness, spec.damping, spec.weight,
                                        name=spec.name, potential=spec.potential), GOAL
        if isinstance(spec, ts.SphereDamping):
            return core.SphereDamping(sphere, spec.damping, spec.weight, name=spec.name), \
                REGULARIZER
        centers = [sphere_point(o.center, c, r, self.file, f"tree.{where}.obstacles[{i}].center")
                   for i, o in enumerate(spec.obstacles)]
        if not centers:
            raise ValueError("needs at least one obstacle")
        return core.SphereObstacles(sphere, np.array(centers), [o.radius for o in spec.obstacles],
                                       spec.a, spec.b, spec.weight, name=spec.name,
                                       length_scale=spec.length_scale), CLEARANCE
