"""The depth camera of a scenario (drake_pbds.scenario.camera, camera_rig):
bad camera keys and a camera that sees nothing are one line naming the
file and the key; in the closed loop, the forearm seen only through the
camera is avoided on its true geometry, and run into without the camera.
Rendering (VTK) tests skip when it is unavailable."""

from pathlib import Path

import numpy as np
import pytest

from drake_pbds.scenario.errors import ConfigError
from drake_pbds.scenario.reading import read

DIAGRAM = Path(__file__).resolve().parents[2] / "diagrams" / "iiwa_camera_obstacle.yaml"


@pytest.fixture(scope="module")
def vtk():
    """Skip unless Drake's VTK engine renders here (headless)."""
    from pydrake.geometry import (Box, ClippingRange, DepthRange, DepthRenderCamera,
                                  MakeRenderEngineVtk, RenderCameraCore,
                                  RenderEngineVtkParams, SceneGraph)
    from pydrake.math import RigidTransform
    from pydrake.systems.sensors import CameraInfo

    try:
        scene_graph = SceneGraph()
        scene_graph.AddRenderer("vtk", MakeRenderEngineVtk(RenderEngineVtkParams()))
        context = scene_graph.CreateDefaultContext()
        camera = DepthRenderCamera(RenderCameraCore("vtk", CameraInfo(8, 6, 1.0),
                                                    ClippingRange(0.1, 2.0), RigidTransform()),
                                   DepthRange(0.1, 1.9))
        scene_graph.get_query_output_port().Eval(context).RenderDepthImage(
            camera, scene_graph.world_frame_id(), RigidTransform())
    except Exception as err:  # noqa: BLE001 (no GL, no VTK: say why)
        pytest.skip(f"Drake's VTK render engine does not render here: {err}")
    del Box


def _file(tmp_path, old=None, new=None) -> Path:
    text = DIAGRAM.read_text()
    if old is not None:
        assert old in text
        text = text.replace(old, new)
    path = tmp_path / "camera.yaml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("old, new, key", [
    ("voxel_size: 0.05", "voxel_sise: 0.05", "camera.voxel_sise: unknown key"),
    ("width: 320", "widht: 320", "camera.sensor.widht: unknown key"),
    ("voxel_size: 0.05", "voxel_size: -0.05", "camera.voxel_size: must be positive"),
    ("robot_margin: 0.03", "robot_margin: 0.06", "camera.robot_margin: 0.06 m: the clearance"),
    ("radius: 0.045", "radius: 0.0", "camera.unknown_bodies[0].radius: must be positive"),
    ("speed: 0.3, start_time: 0.5", "speed: -0.3", "camera.unknown_bodies[0].path.speed"),
])
def test_bad_camera_keys_are_one_line_naming_the_key(tmp_path, old, new, key):
    path = _file(tmp_path, old, new)
    with pytest.raises(ConfigError) as err:
        read(path)
    message = str(err.value)
    assert message.startswith(f"{path}: {key}") and "\n" not in message


@pytest.mark.parametrize("old, new", [
    ("rotation: !Rpy {deg: [-117.75, 0.0, 46.33]}", "rotation: !Rpy {deg: [62.25, 0.0, 46.33]}"),
    ("    fps: 30.0", "    fps: 30.0\n    z_far: 0.5\n    clipping_far: 0.6"),
])
def test_a_camera_that_sees_nothing_is_one_line(tmp_path, vtk, old, new):
    """Pointed away from the cell, or with everything beyond its depth range."""
    from drake_pbds.scenario.diagram import build

    path = _file(tmp_path, old, new)
    with pytest.raises(ConfigError) as err:
        build(read(path), file=str(path))
    assert str(err.value).startswith(f"{path}: camera.sensor: the camera sees nothing")


HORIZON = 1.8  # s: without the camera the forearm is 3-6 cm into the arm by then


@pytest.fixture(scope="module")
def runs(vtk):
    """The forearm scene's first 1.8 s with the camera and without it."""
    from drake_pbds.analysis.camera_clearance import camera_figures
    from drake_pbds.scenario.diagram import build, simulate

    out = {}
    for enabled in (True, False):
        config = read(DIAGRAM)
        config.duration, config.camera.enabled = HORIZON, enabled
        sim = build(config, file=str(DIAGRAM))
        _, logs = simulate(sim)
        out[enabled] = (sim, logs, camera_figures(sim, logs))
    return out


@pytest.mark.slow
def test_the_forearm_is_avoided_through_the_camera_alone(runs):
    """With the camera: every body stays >= d_min from the capsule's TRUE
    geometry (recomputed from the logged states), no QP failure, and the
    camera ran at 30 Hz; without it, the arm runs into the forearm."""
    sim, logs, on = runs[True]
    from drake_pbds.core import DIAGNOSTICS

    assert on["steps_in_contact"] == 0
    assert on["min_m"] >= on["d_min_m"], on
    assert logs["diagnostics"][-1, DIAGNOSTICS.index("failures")] == 0
    # initialization, then every 1/30 s from 0 (the one at the end time may not be due)
    assert on["frames"] - 1 in (round(HORIZON * 30.0), round(HORIZON * 30.0) + 1)
    assert on["balls"]["max"] >= 1 and on["clearance_active_steps"] > 0
    _, _, off = runs[False]
    assert not off["enabled"] and off["steps_in_contact"] > 0 and off["min_m"] < 0.0


def test_a_robot_without_collision_geometry_is_one_line(tmp_path):
    """The camera tells the robot's points by its collision model: none, no camera."""
    from drake_pbds.scenario.scene import resolve

    text = DIAGRAM.read_text().replace(
        "urdf/iiwa14_spheres_dense_collision.urdf", "sdf/iiwa14_no_collision.sdf").replace(
        "base_frame: base", "base_frame: iiwa_link_0")
    path = tmp_path / "no_collision.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        resolve(read(path), str(path))
    assert str(err.value).startswith(f"{path}: robot.model_url: the camera needs a robot model")
