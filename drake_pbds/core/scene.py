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
from pydrake.geometry import GeometrySet, Role, Sphere as SphereShape
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.framework import Diagram, DiagramBuilder

from drake_pbds.core.robot import ModelWorkspace, RobotModel


def make_scene_plant(add_models: Callable[[MultibodyPlant], object],
                     keep: Callable[[object, str], bool] | None = None,
                     keep_anchored: bool = False):
    """A continuous controller plant registered with a SceneGraph, in a
    Diagram of the two: ``(diagram, plant)``.

    ``add_models(plant)`` adds and welds the robot; the plant is finalized
    here. Proximity geometry on bodies welded to the world is dropped (it
    cannot move away from an obstacle: its rows would be zero), and so is
    any for which ``keep(body, geometry_name)`` is false (e.g. to keep a
    few spheres). ``keep_anchored`` keeps the anchored geometry (a model of
    everything known, e.g. to tell a camera's points on the robot's base).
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
        if (plant.IsAnchored(body) and not keep_anchored) or (
                keep is not None and not keep(body, inspector.GetName(gid))):
            scene_graph.RemoveRole(source, gid, Role.kProximity)
    return builder.Build(), plant


class SceneRobotModel(RobotModel):
    """A :class:`RobotModel` of a plant registered with a SceneGraph in
    ``diagram`` (from :func:`make_scene_plant`); the other arguments are
    RobotModel's. Its workspaces answer geometry queries, and ``geometry``
    describes the robot's proximity geometries (:class:`RobotGeometry`)."""

    def __init__(self, diagram: Diagram, plant: MultibodyPlant, tool_frame: str, **kwargs):
        super().__init__(plant, tool_frame, **kwargs)
        self.diagram = diagram
        self.geometry = RobotGeometry(plant, plant.get_geometry_query_input_port().Eval(
            plant.GetMyContextFromRoot(diagram.CreateDefaultContext())).inspector())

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
    """The robot's proximity geometries, in SceneGraph's order: ``body``
    (body index per geometry), ``sphere`` (whether it is a sphere),
    ``radius`` (its radius, 0 for other shapes), ``p_BS`` (the sphere's
    centre in the body frame), ``X_BG`` (the geometry's pose in the body),
    ``names``; ``body_spheres`` per body index (positions of its spheres
    here, its frame, their centres 3 x k); ``index`` maps a GeometryId to its position."""

    def __init__(self, plant: MultibodyPlant, inspector):
        ids = sorted(inspector.GetGeometryIds(GeometrySet(inspector.GetAllGeometryIds()),
                                              Role.kProximity),
                     key=lambda g: (int(plant.GetBodyFromFrameId(inspector.GetFrameId(g))
                                        .index()), g.get_value()))
        self.ids = ids
        self.index = {g: i for i, g in enumerate(ids)}
        bodies = [plant.GetBodyFromFrameId(inspector.GetFrameId(g)) for g in ids]
        self.body = np.array([int(b.index()) for b in bodies], int)
        self.frames = {int(b.index()): b.body_frame() for b in bodies}
        shapes = [inspector.GetShape(g) for g in ids]
        self.sphere = np.array([isinstance(s, SphereShape) for s in shapes], bool)
        self.radius = np.array([s.radius() if isinstance(s, SphereShape) else 0.0
                                for s in shapes])
        self.X_BG = [inspector.GetPoseInFrame(g) for g in ids]
        self.p_BS = np.array([X.translation() for X in self.X_BG]).reshape(-1, 3)
        self.names = [f"{b.name()}:{inspector.GetName(g)}" for b, g in zip(bodies, ids)]
        # per body: its spheres' positions in this list, frame, centres (3 x k)
        self.body_spheres = {}
        for b in set(self.body.tolist()):
            rows = np.flatnonzero((self.body == b) & self.sphere)
            self.body_spheres[b] = (rows, self.frames[b], np.asfortranarray(self.p_BS[rows].T))

    def __len__(self) -> int:
        return len(self.ids)

