#!/usr/bin/env python3
"""A moving goal: a Drake source system drives the attractor's goal through
the controller's task_parameters input while the closed loop of a scenario
file runs.

The goal circles the file's goal on the sphere (a geodesic circle of radius
--circle, one turn per --period seconds); the tool point follows it. The
circle is a small LeafSystem (its output, the goal, is a function of time),
turned into TaskParameters by TaskParameterMux; nothing is changed between
AdvanceTo calls. Goals that move are not checked against the obstacles by
the controller, so the circle is checked here.

    python scripts/moving_goal.py [DIAGRAM.yaml] [--duration S] [--circle M] [--period S]
"""

import argparse
from pathlib import Path

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_pbds.scenario.config import load_scenario
from drake_pbds.core import Sphere
from drake_pbds.core import TaskParameterMux
from drake_pbds.scenario.diagram import build
from drake_pbds.scenario.scene import scene_geometry
from drake_pbds.scenario.sphere_scene import ATTRACTOR

DEFAULT = Path(__file__).resolve().parents[1] / "diagrams" / "iiwa_sphere_obstacles.yaml"


class CirclingGoal(LeafSystem):
    """Output ``goal``: the point at geodesic distance ``rho`` from
    ``center_point`` on ``sphere``, at angle 2 pi t / period around it."""

    def __init__(self, sphere: Sphere, center_point, rho: float, period: float):
        super().__init__()
        self.sphere, self.rho, self.period = sphere, rho, period
        self.direction = np.asarray(center_point, float) - sphere.center
        self.DeclareVectorOutputPort("goal", 3, self._calc)

    def at(self, t: float) -> np.ndarray:
        angle = 2 * np.pi * t / self.period
        return self.sphere.geodesic_circle(self.direction, self.rho, [angle])[0]

    def _calc(self, context, output: BasicVector):
        output.SetFromVector(self.at(context.get_time()))


def main() -> None:
    parser = argparse.ArgumentParser(
        description="A moving goal: a Drake source system drives the attractor's goal "
                    "through the controller's task_parameters input.")
    parser.add_argument("diagram", nargs="?", default=str(DEFAULT), metavar="DIAGRAM.yaml")
    parser.add_argument("--duration", type=float, default=12.0, help="simulated time, s")
    parser.add_argument("--circle", type=float, default=0.05,
                        help="geodesic radius of the goal's circle, m")
    parser.add_argument("--period", type=float, default=6.0, help="time of one turn, s")
    args = parser.parse_args()

    config = load_scenario(args.diagram)
    geo = scene_geometry(config, args.diagram)
    circle = CirclingGoal(geo.sphere, geo.goal, args.circle, args.period)
    ring = np.array([circle.at(t) for t in np.linspace(0, args.period, 73)])
    if geo.clearance(ring) <= 0:
        raise SystemExit("the goal's circle crosses an obstacle: choose a smaller --circle")

    def goal_source(builder):
        source = builder.AddSystem(circle)
        mux = builder.AddSystem(TaskParameterMux([(ATTRACTOR, "goal", 3)]))
        builder.Connect(source.get_output_port(), mux.GetInputPort(f"{ATTRACTOR}.goal"))
        return mux.get_output_port()

    sim = build(config, file=args.diagram, task_parameters=goal_source)
    simulator = sim.simulator()
    plant_ctx = sim.plant.GetMyContextFromRoot(simulator.get_context())
    t = 0.0
    while t < args.duration - 1e-9:
        t = min(t + 1.0, args.duration)
        simulator.AdvanceTo(t)
        q = sim.plant.GetPositions(plant_ctx, sim.robot)
        v = sim.plant.GetVelocities(plant_ctx, sim.robot)
        p = sim.model.tool_trajectory(q[None], v[None])[0][0]
        goal = circle.at(t)
        print(f"t = {t:5.2f} s  goal {np.round(goal, 3)}  tool point "
              f"{1e3 * np.linalg.norm(p - goal):7.2f} mm from it")


if __name__ == "__main__":
    main()
