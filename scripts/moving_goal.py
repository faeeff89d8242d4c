#!/usr/bin/env python3
"""A moving goal: the attractor's goal is moved between Simulator.AdvanceTo
calls while the closed loop of a scenario file runs.

The goal circles the file's goal on the sphere (a geodesic circle of radius
--circle, one turn per --period seconds); the tool point follows it.

``PointAttractor.set_goal`` moves the goal; the obstacle-covers-goal check
of PbdsTree.add_task is not run again, so the circle is checked against the
obstacles here.

    python scripts/moving_goal.py [DIAGRAM.yaml] [--duration S]
"""

import argparse
from pathlib import Path

import numpy as np

from drake_pbds.config import load_scenario
from drake_pbds.diagram import build
from drake_pbds.scenario import S2
from drake_pbds.tasks import PointAttractor

DEFAULT = Path(__file__).resolve().parents[1] / "diagrams" / "iiwa_sphere_obstacles.yaml"
STEP = 0.01  # s between goal updates


def circle_point(sphere, center_point, rho: float, angle: float):
    """Point at geodesic distance ``rho`` from ``center_point``, at ``angle``."""
    return sphere.geodesic_circle(np.asarray(center_point) - sphere.center, rho, [angle])[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("diagram", nargs="?", default=str(DEFAULT), metavar="DIAGRAM.yaml")
    parser.add_argument("--duration", type=float, default=12.0, help="simulated time, s")
    parser.add_argument("--circle", type=float, default=0.05, help="circle radius, m")
    parser.add_argument("--period", type=float, default=6.0, help="time of one turn, s")
    args = parser.parse_args()

    sim = build(load_scenario(args.diagram), file=args.diagram)
    sphere = sim.geometry.sphere
    (attractor,) = [t for t in sim.pbds.tree.node(S2).tasks if isinstance(t, PointAttractor)]
    centre = attractor.goal.copy()
    ring = sphere.geodesic_circle(centre - sphere.center, args.circle,
                                  np.linspace(0, 2 * np.pi, 73))
    if sim.geometry.clearance(ring) <= 0:
        raise SystemExit("the goal's circle crosses an obstacle: choose a smaller --circle")

    simulator = sim.simulator()
    plant_ctx = sim.plant.GetMyContextFromRoot(simulator.get_context())
    t, next_print = 0.0, 0.0
    while t < args.duration - 1e-9:
        goal = circle_point(sphere, centre, args.circle, 2 * np.pi * t / args.period)
        attractor.set_goal(goal)
        t = min(t + STEP, args.duration)
        simulator.AdvanceTo(t)
        if t >= next_print - 1e-9 or t >= args.duration - 1e-9:
            q = sim.plant.GetPositions(plant_ctx, sim.robot)
            v = sim.plant.GetVelocities(plant_ctx, sim.robot)
            p = sim.model.tool_trajectory(q[None], v[None])[0][0]
            print(f"t = {t:5.2f} s  goal {np.round(goal, 3)}  tool point "
                  f"{1e3 * np.linalg.norm(p - goal):7.2f} mm from it")
            next_print += 1.0


if __name__ == "__main__":
    main()
