#!/usr/bin/env python3
"""The closed loop wired by hand: PbdsTree + PbdsController +
QpInverseDynamicsController in a DiagramBuilder, without ScenarioConfig.

A smaller tree than the paper's (no tool-axis task):

    q (R^7) --ToolPosition--> ee (R^3) --SphereRetraction--> s2 (S^2)
      |- joint-limit barrier    |- hold on the sphere         |- attractor
      |- joint damping                                        |- damping
                                                              |- obstacle

    python scripts/hand_wired_loop.py [--duration S]
"""

import argparse

import numpy as np
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.solvers import Solve
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from drake_pbds.kinematics import RobotModel, ToolPosition, add_robot
from drake_pbds.manifolds import Euclidean, Sphere
from drake_pbds.qp import InverseDynamicsQp, QpLimits
from drake_pbds.systems import PbdsController, QpInverseDynamicsController
from drake_pbds.task_maps import Identity, SphereRetraction, SphereSurfaceDistance
from drake_pbds.tasks import (
    JointLimitBarrier,
    ObstacleAvoidance,
    PointAttractor,
    SphereDamping,
    SpringDamper,
)
from drake_pbds.tree import PbdsTree

URL = "package://drake_models/iiwa_description/sdf/iiwa14_no_collision.sdf"
TOOL_FRAME, TOOL_OFFSET = "iiwa_link_7", np.array([0.0, 0.0, 0.1])
DT = 1e-3


def unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def start_joints(plant, sphere, start):
    """IK: tool point at ``start``, tool z-axis pointing at the centre."""
    frame = plant.GetFrameByName(TOOL_FRAME)
    ik = InverseKinematics(plant)
    ik.AddPositionConstraint(frame, TOOL_OFFSET, plant.world_frame(), start - 1e-6, start + 1e-6)
    ik.AddAngleBetweenVectorsConstraint(plant.world_frame(), unit(sphere.center - start),
                                        frame, [0.0, 0.0, 1.0], 0.0, 1e-4)
    seed = np.array([0.0, 0.0, 0.0, -np.pi / 4, 0.0, np.pi / 4, 0.0])
    ik.get_mutable_prog().AddQuadraticErrorCost(np.eye(7), seed, ik.q())
    ik.get_mutable_prog().SetInitialGuess(ik.q(), seed)
    result = Solve(ik.prog())
    assert result.is_success(), "IK failed"
    return result.GetSolution(ik.q())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=8.0, help="simulated time, s")
    args = parser.parse_args()

    sphere = Sphere([0.7, 0.0, 0.5], 0.3)
    on_sphere = lambda d: sphere.center + sphere.radius * unit(d)  # noqa: E731
    start, goal, obstacle = on_sphere([-1, 1, 1]), on_sphere([-1, -1, 1]), on_sphere([-1, 0, 1.1])

    # the simulated robot (with SceneGraph) and the controllers' own model of it
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, time_step=DT)
    robot = add_robot(plant, URL, "iiwa_link_0")
    plant.Finalize()
    controller_plant = MultibodyPlant(0.0)
    add_robot(controller_plant, URL, "iiwa_link_0")
    controller_plant.Finalize()
    model = RobotModel(controller_plant, TOOL_FRAME, TOOL_OFFSET)
    q0 = start_joints(controller_plant, sphere, start)
    q_min = controller_plant.GetPositionLowerLimits()
    q_max = controller_plant.GetPositionUpperLimits()

    # the PBDS tree: maps on the edges, leaf DS tasks on the nodes
    tree = PbdsTree(Euclidean(7, "Q"), "q")
    tree.add_node("ee", "q", ToolPosition(model))
    tree.add_node("s2", "ee", SphereRetraction(sphere))
    tree.add_task("s2", PointAttractor(sphere, goal, stiffness=10.0))
    tree.add_task("s2", SphereDamping(sphere, damping=5.0))
    tree.add_task("s2", ObstacleAvoidance(sphere, [obstacle], [0.05], a=1.0, b=3.0))
    tree.add_task("ee", SpringDamper(SphereSurfaceDistance(sphere), 400.0, 40.0, name="surface"))
    tree.add_task("q", JointLimitBarrier(q_min, q_max, a=0.01, b=2.0))
    tree.add_task("q", SpringDamper(Identity(tree.root.manifold), 1.0, 5.0, target=q0,
                                    name="joint_damping"))

    # the two LeafSystems
    pbds = builder.AddSystem(PbdsController(model, tree, tracked_node="ee"))
    acc = np.full(7, 10.0)
    limits = QpLimits(controller_plant.GetEffortUpperLimits(), acc,
                      controller_plant.GetVelocityUpperLimits(), q_min, q_max, 0.5 * acc)
    qp = InverseDynamicsQp(7, pbds.m, limits, DT, q_weight=1.0, r_weight=1e-8,
                           slack_weight=1e4)
    qpc = builder.AddSystem(QpInverseDynamicsController(model, qp, DT))

    state = plant.get_state_output_port(robot)
    builder.Connect(state, pbds.GetInputPort("estimated_state"))
    builder.Connect(state, qpc.GetInputPort("estimated_state"))
    for port in ("desired_acceleration", "task_acceleration", "task_jacobian", "task_bias"):
        builder.Connect(pbds.GetOutputPort(port), qpc.GetInputPort(port))
    builder.Connect(qpc.GetOutputPort("actuation"), plant.get_actuation_input_port(robot))
    diagram = builder.Build()

    simulator = Simulator(diagram)
    ctx = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    plant.SetPositions(ctx, robot, q0)
    simulator.Initialize()
    t = 0.0
    while t < args.duration - 1e-9:
        t = min(t + 0.5, args.duration)
        simulator.AdvanceTo(t)
        q = plant.GetPositions(ctx, robot)
        v = plant.GetVelocities(ctx, robot)
        p = model.tool_trajectory(q[None], v[None])[0][0]
        print(f"t = {t:5.2f} s  distance to goal {1e3 * np.linalg.norm(p - goal):7.2f} mm  "
              f"off the sphere {1e3 * (np.linalg.norm(p - sphere.center) - sphere.radius):+.3f} mm")


if __name__ == "__main__":
    main()
