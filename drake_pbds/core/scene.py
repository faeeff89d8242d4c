"""The controller's scene: its plant registered with a SceneGraph, so that
SceneGraph answers signed-distance queries at the controller's state (the
whole-body obstacles of :mod:`drake_pbds.core.whole_body` ask it).

:func:`make_scene_plant` builds the Diagram of the two;
:class:`SceneRobotModel` is a :class:`~drake_pbds.core.robot.RobotModel`
of that plant whose workspaces (:class:`SceneWorkspace`, one per system
Context) hold a Context of that Diagram; :class:`RobotGeometry` is the
table of the robot's proximity geometries.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from pydrake.geometry import CollisionFilterDeclaration, GeometrySet, Role, Sphere as SphereShape
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.multibody.tree import BodyIndex
from pydrake.systems.framework import Diagram, DiagramBuilder

from drake_pbds.core.robot import ModelWorkspace, RobotModel


def make_scene_plant(add_models: Callable[[MultibodyPlant], object],
                     keep: Callable[[object, str], bool] | None = None,
                     self_collision: bool = False, allowed_pairs=()):
    """A continuous controller plant registered with a SceneGraph, in a
    Diagram of the two: ``(diagram, plant)``.

    ``add_models(plant)`` adds and welds the robot, and any world models
    (e.g. by Drake's model directives); the plant is finalized here.
    Proximity geometry for which ``keep(body, geometry_name)`` is false is
    dropped (e.g. to keep a few spheres). Geometry on bodies welded to the
    world stays: it is the world the robot's links meet
    (:mod:`drake_pbds.core.geometry_pairs`), but not robot geometry
    (:class:`RobotGeometry` lists the moving bodies' only).

    Collision filters (SceneGraph's, on top of the plant's own: adjacent
    bodies and bodies welded together never pair): without
    ``self_collision`` no pair of two geometries of the robot's model
    instances (those with a moving body) is reported; with it, none of the
    ``allowed_pairs`` (body names, (a, b) each: ValueError for an unknown
    body).
    """
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    add_models(plant)
    plant.Finalize()
    inspector = scene_graph.model_inspector()
    source = plant.get_source_id()
    for gid in inspector.GetGeometryIds(GeometrySet(inspector.GetAllGeometryIds()),
                                        Role.kProximity):
        body = plant.GetBodyFromFrameId(inspector.GetFrameId(gid))
        if keep is not None and not keep(body, inspector.GetName(gid)):
            scene_graph.RemoveRole(source, gid, Role.kProximity)
    _filter_robot_pairs(plant, scene_graph, self_collision, allowed_pairs)
    return builder.Build(), plant


def robot_instances(plant: MultibodyPlant) -> set:
    """The model instances with a moving body: the robot's."""
    return {plant.get_body(BodyIndex(i)).model_instance() for i in range(plant.num_bodies())
            if not plant.IsAnchored(plant.get_body(BodyIndex(i)))}


def _filter_robot_pairs(plant, scene_graph, self_collision: bool, allowed_pairs) -> None:
    """SceneGraph's filters of the robot's own pairs (see make_scene_plant)."""
    manager = scene_graph.collision_filter_manager()
    robot = plant.CollectRegisteredGeometries(
        [plant.get_body(b) for i in robot_instances(plant) for b in plant.GetBodyIndices(i)])
    if not self_collision:
        manager.Apply(CollisionFilterDeclaration().ExcludeWithin(robot))
        return
    for a, b in allowed_pairs:
        sets = []
        for name in (a, b):
            if not plant.HasBodyNamed(name):
                raise ValueError(f"allowed pair ({a}, {b}): the plant has no body named "
                                 f"{name!r}")
            sets.append(plant.CollectRegisteredGeometries([plant.GetBodyByName(name)]))
        manager.Apply(CollisionFilterDeclaration().ExcludeBetween(*sets))


class SceneRobotModel(RobotModel):
    """A :class:`RobotModel` of a plant registered with a SceneGraph in
    ``diagram`` (from :func:`make_scene_plant`); the other arguments are
    RobotModel's. Its workspaces answer geometry queries, and ``geometry``
    describes the robot's proximity geometries (:class:`RobotGeometry`),
    ``scene_geometry`` every proximity geometry of the scene."""

    def __init__(self, diagram: Diagram, plant: MultibodyPlant, tool_frame: str, **kwargs):
        super().__init__(plant, tool_frame, **kwargs)
        self.diagram = diagram
        inspector = plant.get_geometry_query_input_port().Eval(
            plant.GetMyContextFromRoot(diagram.CreateDefaultContext())).inspector()
        self.geometry = RobotGeometry(plant, inspector)
        # every proximity geometry, the world's included (geometry pairs)
        self.scene_geometry = RobotGeometry(plant, inspector, moving_only=False)

    def workspace(self) -> "SceneWorkspace":
        return SceneWorkspace(self)


class SceneWorkspace(ModelWorkspace):
    """A :class:`ModelWorkspace` whose plant Context lives in a Context of
    the model's Diagram, so that ``query()`` gives SceneGraph's QueryObject
    at the workspace's state. Pair sets computed at a state are kept until
    the state changes (``memo``): the PBDS leaf and the clearance port share
    one computation."""

    def __init__(self, model: SceneRobotModel):
        super().__init__(model)
        self._root = model.diagram.CreateDefaultContext()
        context = model.plant.GetMyMutableContextFromRoot(self._root)
        context.SetStateAndParametersFrom(self.context)  # the mass scale's parameters
        self.context = context
        self._port = model.plant.get_geometry_query_input_port()
        self._state = None
        self.memo: dict = {}

    def __deepcopy__(self, memo) -> "SceneWorkspace":
        return SceneWorkspace(self.model)

    def set_state_vector(self, x: np.ndarray) -> None:
        key = x.tobytes()
        if key != self._state:
            self._state = key
            self.memo.clear()
        super().set_state_vector(x)

    def query(self):
        return self._port.Eval(self.context)


class RobotGeometry:
    """The robot's proximity geometries (those on its moving bodies; with
    ``moving_only=False`` every proximity geometry of the scene), in
    SceneGraph's order by body: ``body`` (body index per geometry),
    ``moving`` (whether its body moves), ``robot`` (whether it belongs to
    the robot's model instances), ``sphere`` (whether it is a sphere),
    ``radius`` (its radius, 0 for other shapes), ``p_BS`` (the sphere's
    centre in the body frame), ``X_BG`` (the geometry's pose in the body;
    also as arrays ``R_BG`` (G, 3, 3) and ``p_BS``), ``names``;
    ``body_spheres`` per moving body index (positions of its spheres here,
    its frame, their centres 3 x k); ``index`` maps a GeometryId to its
    position."""

    def __init__(self, plant: MultibodyPlant, inspector, moving_only: bool = True):
        ids = [g for g in inspector.GetGeometryIds(GeometrySet(inspector.GetAllGeometryIds()),
                                                   Role.kProximity)
               if not (moving_only and plant.IsAnchored(
                   plant.GetBodyFromFrameId(inspector.GetFrameId(g))))]
        ids.sort(key=lambda g: (int(plant.GetBodyFromFrameId(inspector.GetFrameId(g)).index()),
                                g.get_value()))
        self.ids = ids
        self.index = {g: i for i, g in enumerate(ids)}
        bodies = [plant.GetBodyFromFrameId(inspector.GetFrameId(g)) for g in ids]
        self.body = np.array([int(b.index()) for b in bodies], int)
        self.moving = np.array([not plant.IsAnchored(b) for b in bodies], bool)
        instances = robot_instances(plant)
        self.robot = np.array([b.model_instance() in instances for b in bodies], bool)
        self.frames = {int(b.index()): b.body_frame() for b in bodies}
        shapes = [inspector.GetShape(g) for g in ids]
        self.shapes = shapes
        self.sphere = np.array([isinstance(s, SphereShape) for s in shapes], bool)
        self.radius = np.array([s.radius() if isinstance(s, SphereShape) else 0.0
                                for s in shapes])
        self.X_BG = [inspector.GetPoseInFrame(g) for g in ids]
        self.R_BG = np.array([X.rotation().matrix() for X in self.X_BG]).reshape(-1, 3, 3)
        self.p_BS = np.array([X.translation() for X in self.X_BG]).reshape(-1, 3)
        self.names = [f"{b.name()}:{inspector.GetName(g)}" for b, g in zip(bodies, ids)]
        self.body_names = {int(b.index()): b.name() for b in bodies}
        # per moving body: its spheres' positions in this list, frame, centres (3 x k)
        self.body_spheres = {}
        for b in set(self.body[self.moving].tolist()):
            rows = np.flatnonzero((self.body == b) & self.sphere)
            self.body_spheres[b] = (rows, self.frames[b], np.asfortranarray(self.p_BS[rows].T))

    def __len__(self) -> int:
        return len(self.ids)
