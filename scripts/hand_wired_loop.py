#!/usr/bin/env python3
"""The library without a scenario file: your own plant, your own tree, the
public builder (only the names of ``drake_pbds``).

A bent tool (its frame rotated 30 degrees about link 7's x-axis, 0.1 m out)
whose point moves on a sphere around an obstacle, its own z-axis pulled
towards the centre (a soft task: it lags by up to ~65 degrees while the
point moves fastest, and settles within ~6 degrees at the goal):

    q (R^7) --ToolPosition--> ee (R^3) --SphereRetraction--> s2 (S^2)
      |- tool axis at centre    |- hold on the sphere         |- attractor
      |- joint-limit barrier                                  |- damping
      |- joint damping                                        |- obstacle

    python scripts/hand_wired_loop.py [--duration S]
"""

import argparse

import numpy as np
from pydrake.math import RotationMatrix
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from drake_pbds import (
    Euclidean,
    JointLimitBarrier,
    JointPosture,
    PbdsTree,
    RobotModel,
    Sphere,
    SphereAttractor,
    SphereDamping,
    SphereObstacles,
    SphereRetraction,
    SphereSurfaceDistance,
    SpringDamper,
    ToolAxisAlignment,
    ToolPosition,
    add_pbds_qp_controller,
    add_robot,
    plant_limits,
    tool_pose_joints,
)

URL = "package://drake_models/iiwa_description/sdf/iiwa14_no_collision.sdf"
BASE, LINK, OFFSET = "iiwa_link_0", "iiwa_link_7", np.array([0.0, 0.0, 0.1])
R_LT = RotationMatrix.MakeXRotation(np.pi / 6)  # the tool frame, bent 30 degrees
DT = 1e-3


def unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def make_tree(model, sphere, goal, obstacle, limits, q0) -> PbdsTree:
    """The tree of the module's docstring; ``limits`` (the controller's)
    bound the joint-limit barrier too."""
    tree = PbdsTree(Euclidean(7, "Q"), "q")
    tree.add_node("ee", "q", ToolPosition(model))
    tree.add_node("s2", "ee", SphereRetraction(sphere))
    tree.add_task("s2", SphereAttractor(sphere, goal, stiffness=10.0))
    tree.add_task("s2", SphereDamping(sphere, damping=5.0))
    tree.add_task("s2", SphereObstacles(sphere, [obstacle], [0.05]))  # a = 0.04, b = 3
    tree.add_task("ee", SpringDamper(SphereSurfaceDistance(sphere), 400.0, 40.0, name="surface"))
    tree.add_task("q", SpringDamper(ToolAxisAlignment(model, sphere.center), 100.0, 20.0,
                                    weight=10.0, name="tool_axis"))
    tree.add_task("q", JointLimitBarrier(limits.q_min, limits.q_max, a=0.01, b=2.0))
    tree.add_task("q", JointPosture(tree.root.manifold, q0, stiffness=1.0, damping=5.0,
                                    name="posture"))
    return tree


def report(simulator, plant, robot, model, sphere, goal, duration) -> None:
    """Every 0.5 s: the tool point's distance to the goal and to the sphere,
    the tool axis's angle to the centre."""
    ctx = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    ws = model.workspace()
    t = 0.0
    while t < duration - 1e-9:
        t = min(t + 0.5, duration)
        simulator.AdvanceTo(t)
        ws.set_state(plant.GetPositions(ctx, robot), plant.GetVelocities(ctx, robot))
        k = ws.tool()
        p, z = k.p, k.R[:, 2]
        axis = np.degrees(np.arccos(np.clip(z @ unit(sphere.center - p), -1.0, 1.0)))
        print(f"t = {t:5.2f} s  distance to goal {1e3 * np.linalg.norm(p - goal):7.2f} mm  "
              f"off the sphere {1e3 * (np.linalg.norm(p - sphere.center) - sphere.radius):+.3f} mm"
              f"  tool axis {axis:5.2f} deg from the centre")


def main() -> None:
    parser = argparse.ArgumentParser(
        description="The library without a scenario file: your own plant and tree, wired "
                    "by add_pbds_qp_controller.")
    parser.add_argument("--duration", type=float, default=8.0, help="simulated time, s")
    args = parser.parse_args()

    sphere = Sphere([0.7, 0.0, 0.5], 0.3)
    on_sphere = lambda d: sphere.center + sphere.radius * unit(d)  # noqa: E731
    start, goal, obstacle = on_sphere([-1, 1, 1]), on_sphere([-1, -1, 1]), on_sphere([-1, 0, 1.1])

    # the simulated robot and the controller's own plant of it (the MODEL block)
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, time_step=DT)
    robot = add_robot(plant, URL, BASE)
    plant.Finalize()
    controller_plant = MultibodyPlant(0.0)
    add_robot(controller_plant, URL, BASE)
    controller_plant.Finalize()
    model = RobotModel(controller_plant, LINK, OFFSET, tool_rotation=R_LT)
    # the start: the tool point on it, the tool's z-axis at the centre
    q0 = tool_pose_joints(model.tool, start, axis=sphere.center - start)
    if q0 is None:
        raise SystemExit("inverse kinematics found no start pose")
    limits = plant_limits(controller_plant, acceleration_limit=10.0)  # the iiwa's model has none

    # PBDS block + QP block, connected to the plant's state and actuation
    tree = make_tree(model, sphere, goal, obstacle, limits, q0)
    add_pbds_qp_controller(builder, model, tree, limits, DT, tracked_node="ee", r_weight=1e-8,
                           initial_q=q0, plant=plant, model_instance=robot)
    simulator = Simulator(builder.Build())
    plant.SetPositions(plant.GetMyMutableContextFromRoot(simulator.get_mutable_context()),
                       robot, q0)
    simulator.Initialize()
    report(simulator, plant, robot, model, sphere, goal, args.duration)


if __name__ == "__main__":
    main()
