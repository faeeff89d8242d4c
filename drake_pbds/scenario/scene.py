"""A scenario resolved into the one description every diagram is built
from: :func:`resolve` turns a read :class:`ScenarioConfig` into a
:class:`Scene`, the robot (the controller's plant and model of it), the
tree (its spec and the built PBDS tree), the world's geometry and the
initial state, every check passed on the way.

``build`` and ``simulate`` (:mod:`drake_pbds.scenario.diagram`), the LCM
controller and the station (:mod:`drake_pbds.hardware`) take a Scene; none
of them knows whether the file declared its tree or used the sphere
scene's shorthand (:func:`drake_pbds.scenario.sphere_scene.expand`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.multibody.plant import MultibodyPlant

from drake_pbds.core import PbdsTree, QpLimits, RobotModel
from drake_pbds.scenario import tree_schema as ts
from drake_pbds.scenario.config import ScenarioConfig
from drake_pbds.scenario.declared_tree import DeclaredTree, build_declared_tree, build_subtree
from drake_pbds.scenario.errors import ConfigError
from drake_pbds.scenario.geometry import Geometry, tool_point_nodes, tree_geometry, whole_body_task
from drake_pbds.scenario.robot import (
    Start,
    acceleration_notes,
    controller_model,
    scenario_limits,
    start_joints,
)
from drake_pbds.scenario.model_checks import check_start, check_tracked_node
from drake_pbds.scenario.sphere_scene import expand
from drake_pbds.scenario.validation import validate
from drake_pbds.scenario.world import moving_models


@dataclass
class Scene:
    """What a scenario file describes, resolved.

    ``config``: the file as read (timing, robot, QP, driver settings);
    ``tree_spec``: the tree it declares (or the sphere scene's); ``start``:
    where it starts, and ``q0`` its joints; ``geometry``: the world's shapes
    (``start`` the tool point at ``q0``); ``whole_body``: its
    ``!WholeBodyObstacles`` task, if any; ``plant``, ``model``: the
    controller's own plant and model of the robot; ``limits`` (scaled by
    ``qp``), ``nominal_limits`` (the model's); ``tree``: the built PBDS tree
    and what each task is for; ``warnings``: marginal but runnable;
    ``movers``: the world models the whole-body task moves (their paths).
    """

    file: str
    config: ScenarioConfig
    tree_spec: ts.TreeConfig
    start: Start
    geometry: Geometry
    whole_body: ts.WholeBodyObstacles | None
    plant: MultibodyPlant
    model: RobotModel
    q0: np.ndarray
    limits: QpLimits
    nominal_limits: QpLimits
    tree: DeclaredTree | None = None
    warnings: list | None = None
    movers: list | None = None  # the moving world models' origins and paths (MovingBall)

    @property
    def roles(self) -> dict:
        return self.tree.roles


def scene_geometry(config: ScenarioConfig, file: str = "<config>") -> Geometry:
    """The scene's geometry before any model: the start is the tool point's
    start pose, None when the file gives joints of a tree."""
    spec, start = expand(config, file)
    return tree_geometry(spec, start.point, file)


def resolve(config: ScenarioConfig, file: str = "<config>") -> Scene:
    """The Scene of a scenario, every value and pose checked (ConfigError)."""
    validate(config, file)
    spec, start = expand(config, file)
    geo = tree_geometry(spec, start.point, file)
    whole_body = whole_body_task(spec)
    where = "tree.tasks" if whole_body is None else f"tree.tasks[{spec.tasks.index(whole_body)}]"
    collision = whole_body is not None or config.camera is not None
    plant, model = controller_model(config, collision=collision, file=file,
                                    whole_body=whole_body, where=where)
    movers = moving_models(plant, whole_body, file, where)
    q0 = start_joints(plant, config.robot, start)
    if geo.start is None:  # a tree started from initial.q: the tool point is where it is
        ws = model.workspace()
        ws.set_state(q0, np.zeros_like(q0))
        geo.start = ws.tool().p.copy()
    scene = Scene(file, config, spec, start, geo, whole_body, plant, model, q0,
                  scenario_limits(plant, config, scaled=True, file=file),
                  scenario_limits(plant, config, scaled=False, file=file), movers=movers)
    notes = acceleration_notes(plant, config, file)
    scene.warnings = check_start(scene, file) + notes
    scene.tree = build_declared_tree(spec, model, scene.limits.q_min, scene.limits.q_max, q0,
                                     file)
    if config.camera is not None:  # the camera's balls: a task of their own
        from drake_pbds.scenario.camera_rig import add_camera_task
        add_camera_task(scene.tree.tree, model, config.camera, file)
    check_tracked_node(config, scene.tree.tree, file)
    return scene


def sphere_tree(config: ScenarioConfig, file: str = "<config>") -> PbdsTree:
    """The pure DS of the tool point's sphere (no robot): the subtree of the
    file's tree (or the sphere scene's) at that sphere node, on its own."""
    spec, _ = expand(config, file)
    _, spheres = tool_point_nodes(spec)
    if not spheres:
        raise ConfigError(f"{file}: tree: the tool point moves on no sphere (no "
                          "!SphereRetraction of it): there is no S^2 DS to draw")
    return build_subtree(spec, next(iter(spheres)), file).tree
