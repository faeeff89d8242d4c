"""Integration of a node's own flowing DS on S^2, without the robot.

Used for the paper's Fig. 4a (trajectories from a fan of initial
velocities) and as the reference of Fig. 4c (the end effector against the
pure S^2 DS from the same initial state). Classic RK4 in chart coordinates;
after every step the chart is switched (the transition x' = x / |x|^2 and its
Jacobian) when the point has crossed into the other chart's hemisphere.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drake_pbds.core.manifolds import Sphere
from drake_pbds.core.tree import PbdsTree


@dataclass
class SphereTrajectory:
    t: np.ndarray       # (N,) s
    p: np.ndarray       # (N, 3) embedded points, m
    pd: np.ndarray      # (N, 3) embedded velocities, m/s
    chart: np.ndarray   # (N,) chart used at each sample
    switches: int       # number of chart changes


def tangent_to_chart(sphere: Sphere, x: np.ndarray, chart: int, v: np.ndarray) -> np.ndarray:
    """Chart velocity of the embedded tangent velocity v (least squares)."""
    E = sphere.radius * sphere.state(x, np.zeros(2), chart).E
    return np.linalg.solve(E.T @ E, E.T @ np.asarray(v, float))


def rollout_sphere_ds(tree: PbdsTree, node: str, p0, v0, dt: float, duration: float,
                      switch_charts: bool = True, chart: int | None = None) -> SphereTrajectory:
    """Integrate the DS of sphere node ``node`` from point p0, velocity v0.

    ``chart`` fixes the starting chart (default: the one valid at p0); with
    ``switch_charts=False`` the whole trajectory stays in it.
    """
    sphere = tree.node(node).manifold
    if not isinstance(sphere, Sphere):
        raise ValueError(f"rollout_sphere_ds: node {node!r} is not a sphere")
    if not dt > 0 or not duration > 0:
        raise ValueError(f"rollout_sphere_ds: dt and duration must be positive, got {dt}, {duration}")
    x, chart = sphere.chart_point(p0, chart)
    xd = tangent_to_chart(sphere, x, chart, v0)
    steps = int(round(duration / dt))

    def f(x, xd):
        return tree.node_acceleration(node, x, xd, chart)[0]

    ps, pds, charts = [], [], []
    switches = 0
    for k in range(steps + 1):
        st = sphere.state(x, xd, chart)
        ps.append(st.p)
        pds.append(sphere.radius * st.ud)
        charts.append(chart)
        if k == steps:
            break
        a1 = f(x, xd)
        a2 = f(x + 0.5 * dt * xd, xd + 0.5 * dt * a1)
        a3 = f(x + 0.5 * dt * (xd + 0.5 * dt * a1), xd + 0.5 * dt * a2)
        a4 = f(x + dt * (xd + 0.5 * dt * a2), xd + dt * a3)
        x = x + dt * xd + dt * dt / 6.0 * (a1 + a2 + a3)
        xd = xd + dt / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        if switch_charts and x @ x > 1.0:
            x, xd = Sphere.transition(x, xd)
            chart = 1 - chart
            switches += 1
    return SphereTrajectory(np.arange(len(ps)) * dt, np.array(ps), np.array(pds),
                            np.array(charts), switches)
