"""Meshcat scene of the sphere scenario: the robot, the sphere, its obstacles.

:func:`add_meshcat` (called by :func:`drake_pbds.diagram.build` when a
Meshcat is given) adds Drake's ``MeshcatVisualizer`` for the robot and draws
the static scene: the sphere (transparent), every obstacle as a spherical
cap of its geodesic radius lying on the sphere, the start and the goal.
After a run, :func:`draw_paths` adds the end-effector trace and the pure S^2
DS reference as lines, and :func:`animate_markers` moves a marker along
each in the recording, so that a saved ``meshcat.StaticHtml()`` page shows
the robot, the tool point and the DS it tracks at the same time.

Everything is drawn under ``/drake_pbds`` in the scene tree; the robot is
under the visualizer's own prefix (``/drake/visualizer``).
"""

from __future__ import annotations

import numpy as np
from pydrake.geometry import (
    Meshcat,
    MeshcatVisualizer,
    MeshcatVisualizerParams,
    Rgba,
    Sphere as SphereShape,
)
from pydrake.math import RigidTransform

from drake_pbds.core.manifolds import Sphere

VISUALIZER_NAME = "meshcat_visualizer"
PREFIX = "/drake_pbds"

SPHERE_RGBA = Rgba(0.55, 0.7, 0.95, 0.25)
OBSTACLE_RGBA = Rgba(0.85, 0.15, 0.1, 0.85)
GOAL_RGBA = Rgba(0.1, 0.75, 0.2, 1.0)
START_RGBA = Rgba(0.15, 0.35, 0.9, 1.0)
EE_RGBA = Rgba(1.0, 0.55, 0.0, 1.0)
DS_RGBA = Rgba(0.1, 0.2, 0.8, 1.0)

MARKER_RADIUS = 0.01  # m
LIFT = 1.004          # caps and lines are drawn this much outside the sphere


def add_meshcat(builder, scene_graph, meshcat: Meshcat, geo,
                publish_period: float = 1.0 / 64.0) -> MeshcatVisualizer:
    """Add the robot's MeshcatVisualizer (named :data:`VISUALIZER_NAME`) and
    draw the scenario's static geometry. Returns the visualizer."""
    params = MeshcatVisualizerParams()
    params.publish_period = publish_period
    vis = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat, params)
    vis.set_name(VISUALIZER_NAME)
    draw_scene(meshcat, geo)
    return vis


def find_visualizer(diagram) -> MeshcatVisualizer | None:
    """The visualizer :func:`add_meshcat` put into ``diagram``, if any."""
    if diagram.HasSubsystemNamed(VISUALIZER_NAME):
        return diagram.GetSubsystemByName(VISUALIZER_NAME)
    return None


def draw_scene(meshcat: Meshcat, geo) -> None:
    """The sphere, the obstacles (spherical caps), the start and the goal."""
    sphere = geo.sphere
    c = np.asarray(sphere.center, float)
    meshcat.SetObject(f"{PREFIX}/sphere", SphereShape(sphere.radius), SPHERE_RGBA)
    meshcat.SetTransform(f"{PREFIX}/sphere", RigidTransform(c))
    for i, (oc, rho) in enumerate(zip(geo.obstacle_centers, geo.obstacle_radii)):
        V, F = spherical_cap_mesh(c, sphere.radius, oc - c, float(rho))
        meshcat.SetTriangleMesh(f"{PREFIX}/obstacles/{i}", V, F, OBSTACLE_RGBA)
    for name, p, rgba in (("goal", geo.goal, GOAL_RGBA), ("start", geo.start, START_RGBA)):
        meshcat.SetObject(f"{PREFIX}/{name}", SphereShape(MARKER_RADIUS), rgba)
        meshcat.SetTransform(f"{PREFIX}/{name}", RigidTransform(np.asarray(p, float)))


def spherical_cap_mesh(center, radius: float, direction, geodesic_radius: float,
                       lift: float = LIFT, rings: int = 8, segments: int = 48):
    """Triangle mesh (3xN vertices, 3xM faces) of the cap of the sphere
    (``center``, ``radius``) within ``geodesic_radius`` (arc length, m) of
    the point in ``direction``, drawn at ``lift * radius``."""
    sphere = Sphere(center, radius)
    d = np.asarray(direction, float)
    phi = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    verts = [sphere.center + lift * radius * d / np.linalg.norm(d)]
    for i in range(1, rings + 1):
        verts.extend(sphere.geodesic_circle(d, geodesic_radius * i / rings, phi, lift))
    V = np.array(verts)
    faces = []
    for j in range(segments):  # the fan around the centre
        faces.append((0, 1 + j, 1 + (j + 1) % segments))
    for i in range(1, rings):
        inner, outer = 1 + (i - 1) * segments, 1 + i * segments
        for j in range(segments):
            k = (j + 1) % segments
            faces.append((inner + j, outer + j, outer + k))
            faces.append((inner + j, outer + k, inner + k))
    return V.T.copy(), np.array(faces, dtype=np.int32).T.copy()


def lifted(points, center, lift: float = LIFT) -> np.ndarray:
    """Points pushed radially out by ``lift`` (so lines on the sphere show)."""
    c = np.asarray(center, float)
    return c + lift * (np.asarray(points, float) - c)


def draw_paths(meshcat: Meshcat, geo, ee_p, ds_p) -> None:
    """End-effector trace (orange) and the S^2 DS reference (blue), as lines."""
    c = geo.sphere.center
    meshcat.SetLine(f"{PREFIX}/paths/end_effector", lifted(ee_p, c).T, 3.0, EE_RGBA)
    meshcat.SetLine(f"{PREFIX}/paths/ds_reference", lifted(ds_p, c, LIFT * 1.002).T, 3.0, DS_RGBA)


def animate_markers(visualizer: MeshcatVisualizer, meshcat: Meshcat, tracks: dict,
                    frames_per_second: float | None = None) -> None:
    """Move one small sphere per entry ``name: (t, points, rgba)`` along its
    track in the visualizer's recording (call before PublishRecording)."""
    animation = visualizer.get_mutable_recording()
    fps = frames_per_second or animation.frames_per_second()
    for name, (t, points, rgba) in tracks.items():
        path = f"{PREFIX}/markers/{name}"
        meshcat.SetObject(path, SphereShape(MARKER_RADIUS * 0.8), rgba)
        t = np.asarray(t, float)
        points = np.asarray(points, float)
        last = int(np.floor(t[-1] * fps + 1e-9))
        idx = np.minimum(np.searchsorted(t, np.arange(last + 1) / fps - 1e-9), len(t) - 1)
        for frame, k in enumerate(idx):
            animation.SetTransform(frame, path, RigidTransform(points[k]))
