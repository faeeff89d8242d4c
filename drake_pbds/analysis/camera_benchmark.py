"""The camera update's cost per frame (``drake-pbds benchmark --camera``):
render, cloud, and the controller's obstacle extraction (robot points,
voxels, balls), each timed apart, in wall and CPU time, on the forearm
scene (``diagrams/iiwa_camera_obstacle.yaml``) along a moving arm and
forearm. Interleaved frame by frame with the same frames seen through the
robot's own visual meshes (``perception_vertices: 0``), the baseline the
low-polygon perception hulls replace.
"""

from __future__ import annotations

import copy
import os
import time
from pathlib import Path

import numpy as np

from drake_pbds.scenario.config import load_scenario
from drake_pbds.scenario.diagram import build

CAMERA_DIAGRAM = Path(__file__).resolve().parents[2] / "diagrams" / "iiwa_camera_obstacle.yaml"
FRAME_BUDGET_MS = 10.0
PARTS = ("render", "cloud", "obstacles", "frame")


class _Rig:
    """One built scene and the Contexts its frames are timed in."""

    def __init__(self, config):
        self.sim = sim = build(config)
        self.root = sim.diagram.CreateDefaultContext()
        self.plant_context = sim.plant.GetMyMutableContextFromRoot(self.root)
        self.camera = sim.controller.system.GetSubsystemByName("point_cloud_obstacles")
        self.workspace = self.camera.model.workspace()
        self.times = {part: [] for part in PARTS}
        self.cpu = {part: [] for part in PARTS}

    def frame(self, t: float, q: np.ndarray) -> None:
        sim, rig = self.sim, self.sim.camera
        self.root.SetTime(t)
        sim.plant.SetPositions(self.plant_context, sim.robot, q)
        x = np.concatenate([q, np.zeros_like(q)])
        stamps = [(time.perf_counter(), time.process_time())]
        rig.sensor.GetOutputPort("depth_image_32f").Eval(
            sim.diagram.GetSubsystemContext(rig.sensor, self.root))
        stamps.append((time.perf_counter(), time.process_time()))
        cloud = rig.to_cloud.point_cloud_output_port().Eval(
            sim.diagram.GetSubsystemContext(rig.to_cloud, self.root))
        stamps.append((time.perf_counter(), time.process_time()))
        self.camera.process(cloud, x, self.workspace)
        stamps.append((time.perf_counter(), time.process_time()))
        for k, part in enumerate(PARTS[:3]):
            self.times[part].append(stamps[k + 1][0] - stamps[k][0])
            self.cpu[part].append(stamps[k + 1][1] - stamps[k][1])
        self.times["frame"].append(stamps[-1][0] - stamps[0][0])
        self.cpu["frame"].append(stamps[-1][1] - stamps[0][1])

    def figures(self, skip: int) -> dict:
        def stats(values):
            ms = np.asarray(values[skip:]) * 1e3
            return {"median": float(np.median(ms)), "p90": float(np.percentile(ms, 90)),
                    "max": float(np.max(ms))}
        return {"wall_ms": {p: stats(v) for p, v in self.times.items()},
                "cpu_ms": {p: stats(v) for p, v in self.cpu.items()}}


def camera_frames(frames: int = 60, diagram=CAMERA_DIAGRAM, warmup: int = 3) -> dict:
    """Time ``frames`` camera frames (after ``warmup`` untimed ones, the
    first render's start-up) along the scene's first seconds: the arm's
    joints swept about the start, the forearm on its path; each frame in
    the scene as configured and, interleaved, with the visual meshes."""
    config = load_scenario(diagram)
    meshes = copy.deepcopy(config)
    meshes.camera.perception_vertices = 0
    rigs = {"hulls": _Rig(config), "visual_meshes": _Rig(meshes)}
    q0 = rigs["hulls"].sim.q0
    period = 1.0 / config.camera.sensor.fps
    load0 = os.getloadavg()[0]
    for i in range(frames + warmup):
        t = i * period
        q = q0 + 0.3 * np.sin(2.0 * np.pi * t / 4.0 + np.arange(q0.size))
        for rig in rigs.values():
            rig.frame(t, q)
    out = {name: rig.figures(warmup) for name, rig in rigs.items()}
    out.update({"frames": frames, "budget_ms": FRAME_BUDGET_MS,
                "load_average": [load0, os.getloadavg()[0]], "cpus": os.cpu_count()})
    return out
