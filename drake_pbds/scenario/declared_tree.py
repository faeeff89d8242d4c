"""Build the PBDS tree a scenario file declares (:mod:`drake_pbds.scenario.tree_schema`).

:func:`build_declared_tree` turns a :class:`~drake_pbds.scenario.tree_schema.TreeConfig`
into the core's :class:`~drake_pbds.core.tree.PbdsTree` for one robot model:
nodes in the order of their parents (any order in the file), every map's
domain checked against its parent's manifold and its codomain against the
node's, every task's against its node. Each mistake is a
:class:`~drake_pbds.scenario.errors.ConfigError` that names the file, the key path
(``tree.nodes[2].map``) and what is wrong (the values that need no model are
checked before: :mod:`drake_pbds.scenario.validation`). Each schema class
builds the core class of its name, by one method of the builder
(``_MAPS``, ``_TASKS``).

It also says what each task is for (:class:`TaskRole`), so that the
metrics can give the figures that fit the tree: goal distances of the
attractors, deviations of the constraints, clearances of the barriers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.schema import Rotation

from drake_pbds import core
from drake_pbds.core import (
    NORTH,
    SOUTH,
    BodyAxis,
    BodyFrame,
    BodyPoint,
    FrameRotation,
    PbdsTree,
    RobotModel,
    SceneRobotModel,
    ToolAxisAlignment,
    ToolPosition,
    WholeBodyObstacles,
)
from drake_pbds.scenario import tree_schema as ts
from drake_pbds.scenario.errors import ConfigError
from drake_pbds.scenario.validation import learned_model, sphere_point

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
        make = _MAPS.get(type(spec))
        if make is None:  # a schema type not built here
            raise self.error(where, f"unknown map !{ts.tag(spec)}")
        try:
            return make(self, spec, domain, codomain, where)
        except ConfigError:
            raise
        except ValueError as err:
            raise self.error(where, str(err)) from None

    def _body_point(self, spec, domain, codomain, where):
        frame = self._frame(spec.frame, f"{where}.frame", spec.offset)
        return ToolPosition(self.model) if frame is self.model.tool else \
            BodyPoint(self.model, frame)

    def _retraction(self, spec, domain, codomain, where):
        if not isinstance(codomain, core.Sphere):
            raise ValueError(f"a retraction goes to a sphere, but the node is {codomain}")
        return core.SphereRetraction(codomain)

    # -- tasks -----------------------------------------------------------------
    def _task(self, spec, node, where: str):
        """(task, role kind) for ``spec`` on ``node``."""
        make = _TASKS.get(type(spec))
        if make is None:
            raise self.error(where, f"unknown task !{ts.tag(spec)}")
        need = _NEEDS.get(type(spec))
        if need is not None and not need[1](self, node):
            raise self.error(f"{where}.node", f"!{ts.tag(spec)} acts on {need[0]}, but node "
                             f"{node.name!r} is {_named(node.manifold)}")
        try:
            return make(self, spec, node, where)
        except ConfigError:
            raise
        except ValueError as err:
            raise self.error(where, str(err)) from None

    def _spring_damper(self, spec, node, where):
        task_map = self._map(spec.map, node.manifold, None, f"{where}.map")
        kind = CONSTRAINT if isinstance(spec.map, (ts.SphereSurfaceDistance, ts.PlaneDistance)) \
            else REGULARIZER
        return core.SpringDamper(task_map, spec.stiffness, spec.damping, spec.weight,
                                 target=spec.target, name=spec.name), kind

    def _posture(self, spec, node, where):
        target = self.q0 if spec.target is None else spec.target
        return core.JointPosture(node.manifold, target, spec.stiffness, spec.damping,
                                 spec.weight, name=spec.name), REGULARIZER

    def _joint_limits(self, spec, node, where):
        return core.JointLimitBarrier(self.q_lower, self.q_upper, spec.a, spec.b, spec.weight,
                                      name=spec.name, length_scale=spec.length_scale), REGULARIZER

    def _euclidean_attractor(self, spec, node, where):
        task_map = self._map(spec.map, node.manifold, None, f"{where}.map")
        return core.EuclideanAttractor(task_map, spec.goal, spec.stiffness, spec.damping,
                                       spec.weight, potential=spec.potential,
                                       length_scale=spec.length_scale, name=spec.name), GOAL

    def _orientation(self, spec, node, where):
        rotation = FrameRotation(self.model, self._frame(spec.frame, f"{where}.frame"))
        target = Rotation(value=spec.target).GetDeterministicValue()
        return core.OrientationAttractor(rotation, target, spec.stiffness, spec.damping,
                                         spec.weight, name=spec.name), ORIENTATION_GOAL

    def _distance_barrier(self, spec, node, where):
        task_map = self._map(spec.map, node.manifold, None, f"{where}.map")
        return core.DistanceBarrier(task_map, spec.a, spec.b, spec.weight,
                                    length_scale=spec.length_scale, name=spec.name), CLEARANCE

    def _ball_obstacles(self, spec, node, where):
        if not all(len(b.center) == 3 for b in spec.balls):
            raise ValueError("every ball's center must be 3 numbers")
        centers = np.array([b.center for b in spec.balls], float).reshape(-1, 3)
        return core.BallObstacles(centers, [b.radius for b in spec.balls], spec.a, spec.b,
                                  spec.weight, length_scale=spec.length_scale,
                                  name=spec.name), CLEARANCE

    def _whole_body(self, spec, node, where):
        if not isinstance(self.model, SceneRobotModel) or not len(self.model.geometry):
            raise self.error(where, "!WholeBodyObstacles needs the robot's collision geometry, "
                             "but robot.model_url has none on its moving bodies (e.g. use "
                             "iiwa14_spheres_collision.urdf)")
        return WholeBodyObstacles(self.model, [b.center for b in spec.balls],
                                  [b.radius for b in spec.balls], activation=spec.activation,
                                  lookahead=spec.lookahead, a=spec.a, b=spec.b, weight=spec.weight,
                                  length_scale=spec.length_scale, name=spec.name,
                                  geometry_pairs=spec.self_collision.enabled or (
                                      spec.world and not self.model.scene_geometry.robot.all()),
                                  movers=[m.frame for m in spec.moving]), BODY_CLEARANCE

    def _sphere_attractor(self, spec, node, where):
        sphere = node.manifold
        goal = sphere_point(spec.goal, sphere.center, sphere.radius, self.file,
                            f"tree.{where}.goal")
        task = core.SphereAttractor(sphere, goal, spec.stiffness, spec.damping, spec.weight,
                                    name=spec.name, potential=spec.potential)
        # a direction's goal (the node is a frame's axis): its figure is an angle
        return task, ORIENTATION_GOAL if isinstance(node.map, BodyAxis) else GOAL

    def _learned_ds(self, spec, node, where):
        model = learned_model(spec, self.file, f"tree.{where}")
        task_map = self._map(spec.map, node.manifold, None, f"{where}.map")
        axes = None if spec.axes is None else np.array(spec.axes, float).T  # columns
        return core.LearnedDs(task_map, model.ds, spec.origin, axes, spec.size, spec.damping,
                              spec.weight, spec.speed, name=spec.name,
                              demonstrations=[model.to_model(d) for d in model.demonstrations]), \
            GOAL

    def _sphere_damping(self, spec, node, where):
        return core.SphereDamping(node.manifold, spec.damping, spec.weight,
                                  name=spec.name), REGULARIZER

    def _sphere_obstacles(self, spec, node, where):
        sphere = node.manifold
        centers = [sphere_point(o.center, sphere.center, sphere.radius, self.file,
                                f"tree.{where}.obstacles[{i}].center")
                   for i, o in enumerate(spec.obstacles)]
        return core.SphereObstacles(sphere, np.array(centers), [o.radius for o in spec.obstacles],
                                    spec.a, spec.b, spec.weight, name=spec.name,
                                    length_scale=spec.length_scale), CLEARANCE


def _is_root(builder, node) -> bool:
    return node is builder.tree.root


_MAPS = {  # schema class -> builder of the core map of the same name
    ts.Identity: lambda b, spec, domain, codomain, where: core.Identity(domain),
    ts.BodyPoint: _Builder._body_point,
    ts.BodyAxis: lambda b, spec, domain, codomain, where: BodyAxis(
        b.model, b._frame(spec.frame, f"{where}.frame"), spec.axis),
    ts.FrameRotation: lambda b, spec, domain, codomain, where: FrameRotation(
        b.model, b._frame(spec.frame, f"{where}.frame")),
    ts.ToolAxisAlignment: lambda b, spec, domain, codomain, where: ToolAxisAlignment(
        b.model, spec.center),
    ts.SphereRetraction: _Builder._retraction,
    ts.SphereSurfaceDistance: lambda b, spec, domain, codomain, where: core.SphereSurfaceDistance(
        core.Sphere(spec.center, spec.radius)),
    ts.PlaneDistance: lambda b, spec, domain, codomain, where: core.PlaneDistance(
        spec.normal, spec.point),
    ts.SphereLogChart: lambda b, spec, domain, codomain, where: core.SphereLogChart(
        core.Sphere(spec.center, spec.radius), spec.attractor),
}
_TASKS = {  # schema class -> builder of (the core task of the same name, its role kind)
    ts.SpringDamper: _Builder._spring_damper,
    ts.JointPosture: _Builder._posture,
    ts.JointLimitBarrier: _Builder._joint_limits,
    ts.SphereAttractor: _Builder._sphere_attractor,
    ts.SphereDamping: _Builder._sphere_damping,
    ts.SphereObstacles: _Builder._sphere_obstacles,
    ts.EuclideanAttractor: _Builder._euclidean_attractor,
    ts.OrientationAttractor: _Builder._orientation,
    ts.DistanceBarrier: _Builder._distance_barrier,
    ts.BallObstacles: _Builder._ball_obstacles,
    ts.WholeBodyObstacles: _Builder._whole_body,
    ts.LearnedDs: _Builder._learned_ds,
}
_ROOT_ONLY = ("the root (the joints)", _is_root)
_ON_SPHERE = ("a sphere", lambda b, node: isinstance(node.manifold, core.Sphere))
_NEEDS = {  # what node a task acts on: (said as, test)
    ts.JointPosture: _ROOT_ONLY, ts.JointLimitBarrier: _ROOT_ONLY,
    ts.OrientationAttractor: _ROOT_ONLY, ts.WholeBodyObstacles: _ROOT_ONLY,
    ts.SphereAttractor: _ON_SPHERE, ts.SphereDamping: _ON_SPHERE, ts.SphereObstacles: _ON_SPHERE,
    ts.LearnedDs: ("a Euclidean node", lambda b, node: node.manifold.is_euclidean),
    ts.BallObstacles: ("R^3 (a point)", lambda b, node: node.manifold.same_as(core.Euclidean(3))),
}
