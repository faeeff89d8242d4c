"""Meshcat scene of the sphere scenario: the robot, the sphere, its obstacles.

:func:`add_meshcat` (called by :func:`drake_pbds.scenario.diagram.build` when a
Meshcat is given) adds Drake's ``MeshcatVisualizer`` for the robot, draws
the static scene (the sphere, transparent; every obstacle as a spherical cap
of its geodesic radius lying on the sphere; the start and the goal) and
points the camera at the task (:func:`camera_pose`). After a run,
:func:`draw_paths` adds the tool point's path and the pure S^2 DS reference
as tubes, and :func:`animate_markers` moves a marker along each in the
recording, so that a saved page (:func:`static_html`) shows the robot, the
tool point and the DS it tracks at the same time.

What a person sees (the README's legend): the tool point's path is a wide
translucent orange tube with a translucent orange ball running along it;
the DS reference is a thin opaque blue tube and a small blue ball, inside
them while the tool tracks it within the orange tube's radius. The start is
a purple ball, the goal a green one, the obstacles red caps.

Everything is drawn under ``/drake_pbds`` in the scene tree; the robot is
under the visualizer's own prefix (``/drake/visualizer``).
"""

from __future__ import annotations

import re

import numpy as np
from pydrake.geometry import (
    Box as BoxShape,
    Meshcat,
    MeshcatVisualizer,
    MeshcatVisualizerParams,
    Rgba,
    Sphere as SphereShape,
)
from pydrake.math import RigidTransform

from drake_pbds.scenario.errors import UserError
from drake_pbds.core import tangent_basis
from drake_pbds.core import Sphere

VISUALIZER_NAME = "meshcat_visualizer"
PREFIX = "/drake_pbds"
BODY_BALLS = f"{PREFIX}/body_balls"  # the whole-body obstacles, moved in the recording

SPHERE_RGBA = Rgba(0.55, 0.7, 0.95, 0.25)
OBSTACLE_RGBA = Rgba(0.85, 0.15, 0.1, 0.85)
GOAL_RGBA = Rgba(0.1, 0.75, 0.2, 1.0)
START_RGBA = Rgba(0.6, 0.2, 0.8, 1.0)  # purple: blue is the DS reference's
EE_RGBA = Rgba(1.0, 0.55, 0.0, 0.5)   # translucent: the DS reference shows through
DS_RGBA = Rgba(0.05, 0.15, 0.85, 1.0)

MARKER_RADIUS = 0.01  # m, start and goal
# the tool's marker and tube enclose the DS reference's while the tool
# tracks it (to within 4 mm): two concentric shapes, not two on top of each
# other (which WebGL would draw as a flicker of both colours)
MARKER_RADII = {"end_effector": 0.012, "ds_reference": 0.006}  # m
TUBE_RADII = {"end_effector": 0.006, "ds_reference": 0.002}    # m
TRACE_RGBA = {"end_effector": EE_RGBA, "ds_reference": DS_RGBA}
TUBE_SPACING = 0.002  # m: the tubes' points are at least this far apart
LIFT = 1.004          # caps are drawn this much outside the sphere

# vertical field of view of Meshcat's default camera (a three.js
# PerspectiveCamera) and the page shape the view is framed for (16:10)
CAMERA_FOV_DEG, CAMERA_ASPECT = 75.0, 1.6
CAMERA_AZIMUTH_DEG, CAMERA_ELEVATION_DEG = 60.0, 65.0
CAMERA_MARGIN = 1.1


def add_meshcat(builder, scene_graph, meshcat: Meshcat, geo,
                publish_period: float = 1.0 / 64.0) -> MeshcatVisualizer:
    """Add the robot's MeshcatVisualizer (named :data:`VISUALIZER_NAME`),
    draw the scenario's static geometry and set the camera on it. Returns
    the visualizer."""
    params = MeshcatVisualizerParams()
    params.publish_period = publish_period
    vis = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat, params)
    vis.set_name(VISUALIZER_NAME)
    draw_scene(meshcat, geo)
    # the world frame's axes would stand in the robot's base
    meshcat.SetProperty("/Axes", "visible", False)
    # Meshcat keeps the camera with the scene: browsers that connect later
    # and the StaticHtml() recording get it too
    meshcat.SetCameraPose(*camera_pose(geo))
    return vis


def meshcat_drawing(meshcat: Meshcat):
    """The ``visualize`` hook of :func:`drake_pbds.scenario.diagram.build`
    that draws the run in ``meshcat`` (:func:`add_meshcat`)."""
    return lambda builder, scene_graph, geo: add_meshcat(builder, scene_graph, meshcat, geo)


def find_visualizer(diagram) -> MeshcatVisualizer | None:
    """The visualizer :func:`add_meshcat` put into ``diagram``, if any."""
    if diagram.HasSubsystemNamed(VISUALIZER_NAME):
        return diagram.GetSubsystemByName(VISUALIZER_NAME)
    return None


def _unit(v) -> np.ndarray:
    return np.asarray(v, float) / np.linalg.norm(v)


def camera_pose(geo, base=(0.0, 0.0, 0.0), fov_deg: float = CAMERA_FOV_DEG,
                aspect: float = CAMERA_ASPECT):
    """Camera position and target (world frame) that show the task and the
    robot whose base is at ``base`` (the world origin: the scenario welds it
    there).

    The target is on the side of the sphere where start and goal lie. The
    camera looks at it from CAMERA_ELEVATION_DEG above the horizon and
    CAMERA_AZIMUTH_DEG round from that side's horizontal direction, towards
    the start: the path between start and goal is seen across rather than
    along the line of sight, and past the arm, which reaches that side from
    above. It stands back just far enough for the robot's base and the
    whole sphere to fit into the field of view of a page ``aspect`` times
    wider than high, with CAMERA_MARGIN to spare."""
    c, r = task_region(geo)
    base = np.asarray(base, float)
    goal = geo.start if geo.goal is None else geo.goal
    mid = (geo.start - c) + (goal - c)
    if geo.sphere is None:  # a region around the task: look at it from beyond, at the robot
        away = c - base
        face = _unit(away) if np.linalg.norm(away) > 1e-6 else np.array([1.0, 0.0, 0.0])
    elif np.linalg.norm(mid) > 1e-6 * r:
        face = _unit(mid)
    else:  # start and goal antipodal: any side of the sphere shows the path
        face = _unit(geo.start - c)
    target = c + 0.5 * r * face
    z = np.array([0.0, 0.0, 1.0])
    level = face - face[2] * z
    if np.linalg.norm(level) < 1e-6:  # the task is at the top or bottom: look from the robot
        level = base - target
        level[2] = 0.0
    level = _unit(level) if np.linalg.norm(level) > 1e-6 else np.array([-1.0, 0.0, 0.0])
    # round towards the start: the arm, which ends at the goal, then stands
    # beyond the path's far end in the last frame, which the recording
    # holds (at t = 0 it hides the path's first centimetres instead)
    side = np.cross(z, level)
    side = -side if side @ (geo.start - goal) < 0 else side
    az, el = np.radians(CAMERA_AZIMUTH_DEG), np.radians(CAMERA_ELEVATION_DEG)
    view = np.cos(el) * (np.cos(az) * level + np.sin(az) * side) + np.sin(el) * z
    up = _unit(z - view[2] * view)
    right = np.cross(view, up)
    tan_v = np.tan(np.radians(fov_deg) / 2.0)
    # the sphere, the base and, above the base, the height of the sphere's
    # top (the arm rises about so high on its way to the sphere)
    framed = [base, base + (c[2] + r - base[2]) * z,
              *(c + r * s * e for e in (up, right, view) for s in (-1.0, 1.0))]
    # each point's distance from the target across the view, over the tangent
    # of the half field of view, plus how far it stands towards the camera
    distance = max(max(abs(q @ up) / tan_v, abs(q @ right) / (aspect * tan_v)) + q @ view
                   for q in (p - target for p in framed))
    return target + CAMERA_MARGIN * distance * view, target


def task_region(geo) -> tuple[np.ndarray, float]:
    """(centre, radius) of the region the task happens in: the sphere, or
    the smallest-centred ball around start, goal and the obstacles (at
    least 0.15 m)."""
    if geo.sphere is not None:
        return np.asarray(geo.sphere.center, float), geo.sphere.radius
    points = [geo.start] + ([] if geo.goal is None else [geo.goal])
    c = np.mean(points, axis=0)
    extent = [np.linalg.norm(p - c) for p in points]
    extent += [np.linalg.norm(b - c) + r for b, r in zip(geo.ball_centers, geo.ball_radii)]
    return c, max(max(extent), 0.15)


def draw_scene(meshcat: Meshcat, geo) -> None:
    """The sphere, the obstacles (spherical caps on it, balls in space), the
    planes (a square patch around the task), the start and the goal."""
    sphere = geo.sphere
    if sphere is not None:
        c = np.asarray(sphere.center, float)
        meshcat.SetObject(f"{PREFIX}/sphere", SphereShape(sphere.radius), SPHERE_RGBA)
        meshcat.SetTransform(f"{PREFIX}/sphere", RigidTransform(c))
        for i, (oc, rho) in enumerate(zip(geo.obstacle_centers, geo.obstacle_radii)):
            V, F = spherical_cap_mesh(c, sphere.radius, oc - c, float(rho))
            meshcat.SetTriangleMesh(f"{PREFIX}/obstacles/{i}", V, F, OBSTACLE_RGBA)
    for i, (bc, rho) in enumerate(zip(geo.ball_centers, geo.ball_radii)):
        meshcat.SetObject(f"{PREFIX}/balls/{i}", SphereShape(float(rho)), OBSTACLE_RGBA)
        meshcat.SetTransform(f"{PREFIX}/balls/{i}", RigidTransform(np.asarray(bc, float)))
    for i, (bc, rho) in enumerate(zip(geo.body_ball_centers, geo.body_ball_radii)):
        meshcat.SetObject(f"{BODY_BALLS}/{i}", SphereShape(float(rho)), OBSTACLE_RGBA)
        meshcat.SetTransform(f"{BODY_BALLS}/{i}", RigidTransform(np.asarray(bc, float)))
    center, size = task_region(geo)
    for i, (point, normal) in enumerate(geo.planes):
        V, F = plane_patch_mesh(point, normal, center, 2.0 * size)
        meshcat.SetTriangleMesh(f"{PREFIX}/planes/{i}", V, F, SPHERE_RGBA)
    markers = [("start", geo.start, START_RGBA)]
    if geo.goal is not None:
        markers.insert(0, ("goal", geo.goal, GOAL_RGBA))
    for name, p, rgba in markers:
        meshcat.SetObject(f"{PREFIX}/{name}", SphereShape(MARKER_RADIUS), rgba)
        meshcat.SetTransform(f"{PREFIX}/{name}", RigidTransform(np.asarray(p, float)))


def plane_patch_mesh(point, normal, around, size: float):
    """Triangle mesh (3x4 vertices, 3x2 faces) of the square of side
    ``size`` on the plane (``point``, ``normal``) centred at ``around``'s
    projection onto it, drawn both ways round (seen from either side)."""
    n = _unit(normal)
    e1, e2 = tangent_basis(n)
    c = np.asarray(around, float) - ((np.asarray(around, float) - point) @ n) * n
    h = 0.5 * size
    V = np.array([c + h * (a * e1 + b * e2) for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
    F = np.array([[0, 1, 2], [0, 2, 3], [0, 2, 1], [0, 3, 2]], np.int32)
    return V.T.copy(), F.T.copy()


def _ring_faces(first: int, rings: int, segments: int) -> np.ndarray:
    """(M, 3) triangles joining ``rings`` consecutive rings of ``segments``
    vertices each, numbered from ``first``."""
    j = np.arange(segments)
    k = (j + 1) % segments
    inner = first + segments * np.arange(rings - 1)[:, None]
    outer = inner + segments
    return np.concatenate([np.stack([inner + j, outer + j, outer + k], axis=-1),
                           np.stack([inner + j, outer + k, inner + k], axis=-1)],
                          axis=1).reshape(-1, 3)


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
    j = np.arange(segments)
    fan = np.stack([np.zeros(segments, int), 1 + j, 1 + (j + 1) % segments], axis=-1)
    faces = np.concatenate([fan, _ring_faces(1, rings, segments)])
    return np.array(verts).T.copy(), faces.astype(np.int32).T.copy()


def spaced(points, spacing: float) -> np.ndarray:
    """The points (N, 3) thinned to one about every ``spacing`` of arc
    length (the first and the last kept; repeated points dropped)."""
    p = np.asarray(points, float)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    marks = np.append(np.arange(0.0, s[-1], spacing), s[-1])
    return p[np.unique(np.searchsorted(s, marks))]


def tube_mesh(points, normals, radius: float, segments: int = 10):
    """Triangle mesh (3xN vertices, 3xM faces) of a tube of ``radius``
    around the polyline ``points`` (K >= 2 distinct points, (K, 3)); each
    ring is oriented by the point's entry of ``normals`` (K, 3), a
    direction not along the path (on the sphere: the radial one)."""
    p = np.asarray(points, float)
    tangent = np.gradient(p, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1)[:, None]
    u = np.asarray(normals, float)
    u = u - np.sum(u * tangent, axis=1)[:, None] * tangent
    u /= np.linalg.norm(u, axis=1)[:, None]
    w = np.cross(tangent, u)
    phi = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    rings = p[:, None, :] + radius * (np.cos(phi)[None, :, None] * u[:, None, :]
                                      + np.sin(phi)[None, :, None] * w[:, None, :])
    faces = _ring_faces(0, len(p), segments)
    return rings.reshape(-1, 3).T.copy(), faces.astype(np.int32).T.copy()


def draw_paths(meshcat: Meshcat, geo, ee_p, ds_p) -> None:
    """The tool point's path and the DS reference as tubes (WebGL draws
    Meshcat's lines 1 pixel wide whatever their width); on a sphere, lifted
    off it by the wider tube's radius so that both show above it."""
    sphere = geo.sphere
    for name, points in (("end_effector", ee_p), ("ds_reference", ds_p)):
        p = spaced(points, TUBE_SPACING)
        if len(p) < 2:  # the point never moved: no path to draw
            continue
        if sphere is not None:
            lift = 1.0 + max(TUBE_RADII.values()) / sphere.radius
            radial = p - sphere.center
            p, normals = sphere.center + lift * radial, radial
        else:  # ring orientation: any direction off the path
            tangent = np.gradient(p, axis=0)
            normals = np.cross(tangent, [0.0, 0.0, 1.0])
            flat = np.linalg.norm(normals, axis=1) < 1e-9 * np.linalg.norm(tangent, axis=1)
            normals[flat] = np.cross(tangent[flat], [1.0, 0.0, 0.0])
        V, F = tube_mesh(p, normals, TUBE_RADII[name])
        meshcat.SetTriangleMesh(f"{PREFIX}/paths/{name}", V, F, TRACE_RGBA[name])


def animate_markers(visualizer: MeshcatVisualizer, meshcat: Meshcat, tracks: dict,
                    frames_per_second: float | None = None) -> None:
    """Move one small sphere per entry ``name: (t, points, rgba)`` along its
    track in the visualizer's recording (call before PublishRecording).
    Outside the animation (a viewer that has not played it) each marker
    stands at its track's end, where the recording leaves the robot."""
    for name, (t, points, rgba) in tracks.items():
        path = f"{PREFIX}/markers/{name}"
        meshcat.SetObject(path, SphereShape(MARKER_RADII.get(name, MARKER_RADIUS)), rgba)
        _animate(visualizer, meshcat, path, t, points, frames_per_second)


def animate_body_balls(visualizer: MeshcatVisualizer, meshcat: Meshcat, t, centers,
                       frames_per_second: float | None = None) -> None:
    """Move the whole-body balls that :func:`draw_scene` drew along their
    logged centres ``centers`` (T, N, 3) at times ``t`` in the recording."""
    centers = np.asarray(centers, float)
    for i in range(centers.shape[1]):
        _animate(visualizer, meshcat, f"{BODY_BALLS}/{i}", t, centers[:, i], frames_per_second)


def animate_goal(visualizer: MeshcatVisualizer, meshcat: Meshcat, t, points) -> None:
    """Move the goal marker that :func:`draw_scene` drew along ``points``
    (T, 3) at times ``t`` in the recording (a goal moved by hand)."""
    _animate(visualizer, meshcat, f"{PREFIX}/goal", t, points, None)


def _animate(visualizer, meshcat, path: str, t, points, frames_per_second) -> None:
    """Key frames of the object at ``path`` at ``points`` (T, 3), times
    ``t``; it stands at the last point outside the animation."""
    animation = visualizer.get_mutable_recording()
    fps = frames_per_second or animation.frames_per_second()
    t = np.asarray(t, float)
    points = np.asarray(points, float)
    meshcat.SetTransform(path, RigidTransform(points[-1]))
    last = int(np.floor(t[-1] * fps + 1e-9))
    idx = np.minimum(np.searchsorted(t, np.arange(last + 1) / fps - 1e-9), len(t) - 1)
    for frame, k in enumerate(idx):
        animation.SetTransform(frame, path, RigidTransform(points[k]))


# StaticHtml() puts a comment with each embedded mesh's file name on this
# machine before its data: the page needs only the data
_ASSET_COMMENT = re.compile(r"^//[^\n]*\n(?=casAssets\[)", re.M)


def static_html(meshcat: Meshcat) -> str:
    """``meshcat.StaticHtml()`` (the self-contained recording) without the
    comments that name the embedded meshes' files on this machine."""
    return _ASSET_COMMENT.sub("", meshcat.StaticHtml())


def start_meshcat(announce: bool):
    import logging

    from pydrake.geometry import StartMeshcat

    log = logging.getLogger("drake")
    level = log.level
    if not announce:
        log.setLevel(logging.WARNING)  # no "Meshcat listening ..." line
    try:
        return StartMeshcat()
    except Exception as err:  # no free port, no sockets, ...
        raise UserError(f"cannot start Meshcat (needed for the meshcat.html recording): "
                       f"{err}") from None
    finally:
        log.setLevel(level)


CAMERA_CLOUD = f"{PREFIX}/camera_cloud"
CAMERA_CLOUD_RGBA = Rgba(0.2, 0.75, 0.95, 0.45)


def animate_camera_cloud(visualizer: MeshcatVisualizer, meshcat: Meshcat, t, centers,
                         radius: float, X_WC=None) -> None:
    """The camera's obstacle balls frame by frame in the recording: one
    translucent sphere of ``radius`` per slot of ``centers`` (F, K, 3, NaN
    where a frame has fewer balls), at camera frame times ``t``, hidden when
    its slot is empty; ``X_WC`` (the camera's pose) draws the camera."""
    animation = visualizer.get_mutable_recording()
    fps = animation.frames_per_second()
    t = np.asarray(t, float)
    centers = np.asarray(centers, float)
    if X_WC is not None:
        meshcat.SetObject(f"{CAMERA_CLOUD}/camera", BoxShape(0.06, 0.04, 0.08),
                          Rgba(0.2, 0.2, 0.2, 1.0))
        meshcat.SetTransform(f"{CAMERA_CLOUD}/camera", X_WC)
    last = int(np.floor(t[-1] * fps + 1e-9))
    idx = np.maximum(np.searchsorted(t, np.arange(last + 1) / fps + 1e-9) - 1, 0)
    for k in range(centers.shape[1]):
        path = f"{CAMERA_CLOUD}/{k}"
        meshcat.SetObject(path, SphereShape(radius), CAMERA_CLOUD_RGBA)
        seen = np.isfinite(centers[:, k, 0])
        meshcat.SetProperty(path, "visible", bool(seen[-1]))
        for frame, i in enumerate(idx):
            animation.SetProperty(frame, path, "visible", bool(seen[i]))
            if seen[i]:
                animation.SetTransform(frame, path, RigidTransform(centers[i, k]))
