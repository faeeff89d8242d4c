"""The paper's sphere scenario as a PBDS tree (Fig. 3b, Table 1).

    q (R^7) --ToolPosition--> ee (R^3) --SphereRetraction--> s2 (S^2)
      |                         |                             |- attractor P
      |- tool axis alignment    |- hold on the sphere         |- damping D
      |- joint-limit barrier    (surface distance)            |- obstacles O_i
      |- joint posture

The retraction alone leaves the radial direction free; the surface task on
``ee`` holds the tool point on the sphere. The QP tracks node ``ee``.

The scene's keys (``sphere``, ``start``, ``goal``, ``obstacles``, ``tasks``)
are a shorthand, and :func:`expand` is the one place that knows it: it gives
the tree a file would declare (``diagrams/iiwa_sphere_obstacles_tree.yaml``
spells it out) and the start (the tool point at ``start``, its z-axis at the
centre). Everything after it (:func:`drake_pbds.scenario.scene.resolve`)
sees a tree and a start, whichever the file gave.

The task names below are the keys of the controller's ``task_parameters``
input (e.g. ``{ATTRACTOR: {"goal": point}}`` moves the goal).
"""

from __future__ import annotations

import numpy as np

from drake_pbds.scenario import tree_schema as ts
from drake_pbds.scenario.config import ScenarioConfig, SphereConfig, TasksConfig
from drake_pbds.scenario.geometry import Geometry, tool_point_nodes  # noqa: F401 (above use them)
from drake_pbds.scenario.robot import Start
from drake_pbds.scenario.validation import sphere_point

ROOT, EE, S2 = "q", "ee", "s2"
# task names
ATTRACTOR, SPHERE_DAMPING, OBSTACLES = "attractor", "sphere_damping", "obstacles"
SURFACE, TOOL_AXIS, JOINT_LIMITS, POSTURE = (
    "surface", "tool_axis", "joint_limits", "posture")


def expand(config: ScenarioConfig, file: str = "<config>") -> tuple[ts.TreeConfig, Start]:
    """(tree, start) of the file: its own ``tree`` and ``initial``, or the
    sphere scene's, the shorthand expanded."""
    initial = config.initial
    if config.tree is not None:
        start = Start(initial.q, initial.tool_position, initial.tool_axis,
                      "initial.q" if initial.q else "initial.tool_position", initial.ik_seed)
        return config.tree, start
    sphere = config.sphere or SphereConfig()
    center = np.asarray(sphere.center, float)
    p = sphere_point(config.start, center, sphere.radius, file, "start")
    start = Start(initial.q, p, center - p,  # the tool z-axis at the centre
                  "initial.q" if initial.q else "start", initial.ik_seed)
    return sphere_tree_config(config), start


def sphere_tree_config(config: ScenarioConfig) -> ts.TreeConfig:
    """The tree of the sphere scene (the module's diagram), as a file would
    declare it, tasks in the same order (so the same sums)."""
    t = config.tasks or TasksConfig()
    sphere = config.sphere or SphereConfig()
    center = list(sphere.center)
    tasks = [
        ts.SphereAttractor(ATTRACTOR, S2, config.goal, t.attractor.stiffness,
                           t.attractor.damping, t.attractor.weight, t.attractor.potential),
        ts.SphereDamping(SPHERE_DAMPING, S2, t.sphere_damping.damping, t.sphere_damping.weight),
    ]
    if config.obstacles:
        tasks.append(ts.SphereObstacles(OBSTACLES, S2, config.obstacles, t.obstacle.a,
                                        t.obstacle.b, t.obstacle.weight, t.obstacle.length_scale))
    tasks.append(ts.SpringDamper(SURFACE, EE, ts.SphereSurfaceDistance(center, sphere.radius),
                                 t.surface.stiffness, t.surface.damping, t.surface.weight))
    if t.tool_axis.weight > 0:
        tasks.append(ts.SpringDamper(TOOL_AXIS, ROOT, ts.ToolAxisAlignment(center),
                                     t.tool_axis.stiffness, t.tool_axis.damping,
                                     t.tool_axis.weight))
    tasks.append(ts.JointLimitBarrier(JOINT_LIMITS, ROOT, t.joint_limits.a, t.joint_limits.b,
                                      t.joint_limits.weight, t.joint_limits.length_scale or 1.0))
    tasks.append(ts.JointPosture(POSTURE, ROOT, t.posture.stiffness, t.posture.damping,
                                 t.posture.weight))
    nodes = [ts.NodeConfig(EE, ROOT, ts.Euclidean(3), ts.BodyPoint()),
             ts.NodeConfig(S2, EE, ts.Sphere(center, sphere.radius), ts.SphereRetraction())]
    return ts.TreeConfig(ROOT, nodes, tasks)


# -- what the layers above call (they may move to drake_pbds.scenario.scene) ------------------
def tree_config(config: ScenarioConfig) -> ts.TreeConfig:
    """The file's own tree, or the sphere scene's."""
    return expand(config)[0]


def geometry(config: ScenarioConfig, file: str = "<config>"):
    """The scene's geometry (:func:`drake_pbds.scenario.scene.scene_geometry`)."""
    from drake_pbds.scenario.scene import scene_geometry

    return scene_geometry(config, file)


def whole_body_task(config: ScenarioConfig, file: str = "<config>"):
    """The file's ``!WholeBodyObstacles`` task, if any."""
    from drake_pbds.scenario.geometry import whole_body_task as of_tree

    return of_tree(expand(config, file)[0])


def sphere_tree(config: ScenarioConfig, file: str = "<config>"):
    """The pure DS of the tool point's sphere (:func:`drake_pbds.scenario.scene.sphere_tree`)."""
    from drake_pbds.scenario.scene import sphere_tree as of_scene

    return of_scene(config, file)
