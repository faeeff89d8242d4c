"""The pure S^2 DS of a scenario from a fan of initial velocities (what
``drake-pbds ds`` computes and writes: the paper's Fig. 4a).

:func:`integrate_fan` integrates the DS of the tool point's sphere node of
the scenario's tree (no robot) from the start with ``samples`` tangent
velocities of one speed, evenly fanned (:func:`fan_velocities`), and from
rest; :func:`write_fan` writes the figure and the trajectories,
:func:`fan_report` says how they end.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drake_pbds.analysis import plots
from drake_pbds.analysis.ds_rollout import (DsIntegrationError, ReferenceTrajectory,
                                            integrate_node_ds)
from drake_pbds.core import SphereAttractor, tangent_basis
from drake_pbds.scenario.errors import UserError

DS_FILES = {"fig4a": "fig4a_ds.png", "trajectories": "ds_trajectories.npz"}
REACHED_M = 1e-3  # a trajectory within this of the goal at the end reached it


@dataclass
class Fan:
    geo: object                     # the scenario's Geometry
    attractor: SphereAttractor
    v0s: list                       # the initial velocities, m/s
    trajectories: list[ReferenceTrajectory]
    nominal: ReferenceTrajectory    # from rest
    speed: float

    @property
    def finals(self) -> list[float]:
        """Each trajectory's distance to the goal at the end, m."""
        return [float(np.linalg.norm(tr.p[-1] - self.geo.goal)) for tr in self.trajectories]

    @property
    def clearances(self) -> list[float]:
        """Each trajectory's smallest clearance to an obstacle, m."""
        return [self.geo.clearance(tr.p) for tr in self.trajectories]


def fan_velocities(start, center, n: int, speed: float):
    """n tangent velocities of magnitude ``speed`` at ``start``, evenly fanned."""
    u = np.asarray(start, float) - np.asarray(center, float)
    e1, e2 = tangent_basis(u / np.linalg.norm(u))
    angles = 2.0 * np.pi * np.arange(n) / n
    return [speed * (np.cos(a) * e1 + np.sin(a) * e2) for a in angles]


def fan_scene(config, path: Path):
    """(geometry, the tool point's sphere tree, its attractor) of a
    scenario; UserError, naming the file, when it has no S^2 DS to fan."""
    from drake_pbds.scenario.scene import scene_geometry, sphere_tree

    try:
        geo = scene_geometry(config, str(path))
        tree = sphere_tree(config, str(path))
    except ValueError as err:
        msg = str(err)
        raise UserError(msg if msg.startswith(str(path)) else f"{path}: {msg}") from None
    attractor = next((t for t in tree.root.tasks if isinstance(t, SphereAttractor)), None)
    if attractor is None or geo.start is None:
        raise UserError(f"{path}: tree: the S^2 DS fan needs a !SphereAttractor on the tool "
                        "point's sphere and initial.tool_position on it (the start)")
    return geo, tree, attractor


def integrate_fan(config, path: Path, samples: int, speed: float, duration: float,
                  dt: float, accuracy: float, progress=iter) -> Fan:
    """The fan of ``samples`` trajectories of initial speed ``speed`` and
    the one from rest, sampled every ``dt`` over ``duration``;
    ``progress`` wraps the iteration over the initial velocities (a
    progress bar). UserError for a trajectory that cannot be integrated."""
    geo, tree, attractor = fan_scene(config, path)

    def integrate(v0):
        try:
            return integrate_node_ds(tree, tree.root.name, geo.start, v0, duration, dt, accuracy)
        except DsIntegrationError as err:  # an error, not a figure
            raise UserError(f"{path}: from the start with velocity "
                            f"{np.round(v0, 4).tolist()} m/s: {err}") from None

    v0s = fan_velocities(geo.start, geo.sphere.center, samples, speed)
    trajectories = [integrate(v0) for v0 in progress(v0s)]
    return Fan(geo, attractor, v0s, trajectories, integrate(np.zeros(3)), speed)


def write_fan(folder: Path, fan: Fan, title: str) -> None:
    """fig4a_ds.png and ds_trajectories.npz into ``folder``."""
    geo = fan.geo
    plots.ds_fan(geo.sphere.center, geo.sphere.radius, geo.goal, geo.start,
                 fan.attractor.defaults.stiffness, geo.obstacle_centers, geo.obstacle_radii,
                 [tr.p for tr in fan.trajectories], folder / DS_FILES["fig4a"],
                 nominal=fan.nominal.p, title=title, potential=fan.attractor.potential)
    np.savez_compressed(folder / DS_FILES["trajectories"], t=fan.nominal.t,
                        p=np.array([tr.p for tr in fan.trajectories]), v0=np.array(fan.v0s),
                        nominal=fan.nominal.p, goal=geo.goal, start=geo.start,
                        final_goal_distance_m=np.array(fan.finals),
                        obstacle_clearance_min_m=np.array(fan.clearances))


def _approach(geo, clearance: float) -> str:
    if not len(geo.obstacle_radii):
        return "no obstacles"
    return (f"closest approach to an obstacle {clearance * 1e3:.3g} mm"
            + (" (inside an obstacle!)" if clearance < 0 else ""))


def fan_report(fan: Fan, duration: float) -> list[str]:
    """Two lines: how the fan's trajectories end and their closest
    approach to an obstacle, and the same from rest."""
    finals, geo = fan.finals, fan.geo
    reached = sum(d < REACHED_M for d in finals)
    rest = float(np.linalg.norm(fan.nominal.p[-1] - geo.goal))
    return [f"{len(finals)} trajectories over {duration:g} s from initial speed {fan.speed:g} "
            f"m/s: {reached} end within {REACHED_M * 1e3:g} mm of the goal (worst "
            f"{max(finals) * 1e3:.3g} mm); {_approach(geo, min(fan.clearances))}",
            f"from rest: ends {rest * 1e3:.3g} mm from the goal; "
            f"{_approach(geo, geo.clearance(fan.nominal.p))}"]
