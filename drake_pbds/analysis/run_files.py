"""What ``drake-pbds simulate`` writes about a finished closed-loop run:
its metrics (with the run's provenance), its logs, its plots and its Meshcat
recording, each a function of the run (``sim``, ``logs``) and a folder.

    metrics.json   :func:`run_metrics` + :func:`provenance`, as JSON (:func:`json_ready`)
    logs.npz       :func:`write_logs`
    *.png          :func:`write_plots` (:mod:`drake_pbds.analysis.plots`)
    meshcat.html   :func:`record` and :func:`drake_pbds.analysis.visualization.static_html`
"""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import numpy as np

from drake_pbds.analysis import plots
from drake_pbds.analysis import visualization as vis
from drake_pbds.analysis.ds_rollout import DsIntegrationError
from drake_pbds.analysis.metrics import compute_metrics, ds_reference, reference_node
from drake_pbds.analysis.learned_motions import learned_plots
from drake_pbds.core import DIAGNOSTICS

SIMULATE_FILES = {
    "metrics": "metrics.json",
    "logs": "logs.npz",
    "fig4b": "fig4b_position_velocity.png",
    "fig4c": "fig4c_tracking.png",
    "torques": "torques.png",
    "joints": "joints.png",
    "step_time": "step_time.png",
    "html": "meshcat.html",
}
WHOLE_BODY_FILES = {"body_clearance": "body_clearance.png"}  # with a !WholeBodyObstacles task
LOGGED_EXTRAS = ("body_ball_centers", "body_ball_radii", "body_names", "body_clearance",
                 "scene_clearance_world", "scene_clearance_self", "mover_positions",
                 "camera_t", "camera_centers", "camera_status", "unknown_body_poses",
                 "camera_body_names", "camera_clearance")
CAMERA_FILES = {"camera_clearance": "camera_clearance.png"}  # with a camera: section


def step_times(logs: dict) -> np.ndarray:
    """The controller's wall time per update (us), from the diagnostics."""
    return logs["diagnostics"][:, DIAGNOSTICS.index("step_time_us")]


def run_metrics(sim, logs: dict, wall: float):
    """(metrics, reference): the run's figures
    (:func:`~drake_pbds.analysis.metrics.compute_metrics`) with the
    controller's step time and the real-time factor over ``wall`` seconds,
    JSON-ready; the pure DS reference, or None when it cannot be integrated
    (no tracking figures, said so in the verdict)."""
    try:
        ref, failure = ds_reference(sim, logs), None
    except DsIntegrationError as err:
        ref, failure = None, str(err)
    metrics = compute_metrics(sim, logs, ref, failure)
    step = step_times(logs)
    metrics["controller_step_us"] = {"median": float(np.median(step)),
                                     "p99": float(np.percentile(step, 99))}
    metrics["realtime_factor"] = float(logs["t"][-1]) / wall
    return json_ready(metrics), ref


def json_ready(x):
    """Metrics as JSON: non-finite numbers become null, numpy scalars floats."""
    if isinstance(x, dict):
        return {k: json_ready(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_ready(v) for v in x]
    if isinstance(x, bool) or x is None or isinstance(x, str):
        return x
    if isinstance(x, int):
        return int(x)
    v = float(x)
    return v if math.isfinite(v) else None


def _installed(name: str) -> str | None:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(name)
    except PackageNotFoundError:
        return None


def _git_commit() -> str | None:
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).parent,
                                capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.TimeoutExpired):
        commit = ""
    return commit or None


def provenance(path: Path, config) -> dict:
    """What produced a run: the scenario file, its fully resolved config,
    the versions of drake, numpy and drake_pbds, and drake_pbds's git commit
    when it runs from a checkout."""
    from pydrake.common.yaml import yaml_dump_typed, yaml_load_data

    from drake_pbds import __version__

    return {"scenario_file": str(path.resolve()),
            "config": yaml_load_data(yaml_dump_typed(config)),
            "versions": {"drake": _installed("drake"), "numpy": _installed("numpy"),
                         "drake_pbds": __version__},
            "git_commit": _git_commit()}


def metrics_text(metrics: dict, path: Path, config) -> str:
    """metrics.json: the metrics and the run's provenance."""
    data = {**metrics, "provenance": json_ready(provenance(path, config))}
    return json.dumps(data, indent=2) + "\n"


def _scene_arrays(geo) -> dict:
    return {"start": geo.start, "obstacle_centers": geo.obstacle_centers,
            "obstacle_radii": geo.obstacle_radii, "ball_centers": geo.ball_centers,
            "ball_radii": geo.ball_radii,
            **({} if geo.goal is None else {"goal": geo.goal}),
            **({} if geo.sphere is None else {"sphere_center": geo.sphere.center,
                                              "sphere_radius": geo.sphere.radius})}


def write_logs(file: Path, sim, logs: dict, ref) -> Path:
    """logs.npz: the logged signals (q, v split), the DS reference, the
    scene's geometry and the nominal limits."""
    n = sim.q0.size
    lim = sim.nominal_limits
    np.savez_compressed(
        file, t=logs["t"], q=logs["state"][:, :n], v=logs["state"][:, n:],
        tau=logs["tau"], qdd_desired=logs["qdd_desired"], qdd_qp=logs["qdd_qp"],
        task_acceleration=logs["task_acceleration"], ee_p=logs["ee_p"], ee_v=logs["ee_v"],
        diagnostics=logs["diagnostics"], diagnostics_names=np.array(DIAGNOSTICS),
        **({} if ref is None else {"ds_t": ref.t, "ds_p": ref.p, "ds_v": ref.pd}),
        **_scene_arrays(sim.geometry),
        tau_max=lim.tau_max, v_max=lim.v_max, q_min=lim.q_min, q_max=lim.q_max,
        **{key: logs[key] for key in LOGGED_EXTRAS if key in logs})
    return file


def write_plots(folder: Path, sim, logs: dict, ref, metrics: dict, name: str) -> None:
    """The run's PNG figures (:data:`SIMULATE_FILES`, and
    :data:`WHOLE_BODY_FILES` with a whole-body task) into ``folder``;
    ``name`` (the scenario file's) in their titles."""
    f, t, n, lim = SIMULATE_FILES, logs["t"], sim.q0.size, sim.nominal_limits
    plots.position_velocity(t, logs["ee_p"], logs["ee_v"], sim.geometry.goal, folder / f["fig4b"],
                            f"End-effector position and velocity (paper Fig. 4b): {name}")
    if ref is not None:
        on_sphere = sim.pbds.tree.node(reference_node(sim)).manifold.has_charts
        label = "S$^2$ DS" if on_sphere else "task-space DS"
        plots.tracking(t, logs["ee_p"], ref.t, ref.p, metrics["tracking_rmse_m"],
                       folder / f["fig4c"],
                       f"End-effector tracking of the {label} (paper Fig. 4c): {name}",
                       ds_label=label)
    plots.torques(t, logs["tau"], lim.tau_max, folder / f["torques"],
                  f"Joint torques against their limits: {name}")
    plots.joints(t, logs["state"][:, :n], lim.q_min, lim.q_max, folder / f["joints"],
                 f"Joint positions against their limits: {name}")
    plots.step_time(step_times(logs), folder / f["step_time"],
                    f"Controller step time, PBDS + QP (wall clock): {name}")
    learned_plots(folder, sim, logs, name)
    whole = metrics.get("whole_body")
    if whole is not None:
        from drake_pbds.analysis.body_clearance import kind_clearances

        kinds = whole.get("kinds", {})
        plots.body_clearance(t, kind_clearances(logs), logs["body_names"], whole["d_min_m"],
                             folder / WHOLE_BODY_FILES["body_clearance"],
                             f"Clearance of each body, per kind of pair: {name}",
                             whole["hard_constraint"],
                             [k for k, v in kinds.items() if v["avoided"]] or ["ball"])
    camera = metrics.get("camera")
    if camera is not None and "camera_clearance" in logs:
        plots.body_clearance(t, {"camera": logs["camera_clearance"].min(axis=2)},
                             logs["camera_body_names"],
                             camera["d_min_m"], folder / CAMERA_FILES["camera_clearance"],
                             f"Clearance of each body to the bodies only the camera sees "
                             f"(true geometry; camera {'on' if camera['enabled'] else 'OFF'}): "
                             f"{name}", camera["enabled"], avoided=("camera",))


def record(visualizer, meshcat, sim, logs: dict, ref) -> None:
    """Complete the visualizer's (stopped) recording of the run: the tool
    point's path and the DS reference's (if there is one) as tubes with a
    marker along each, the whole-body balls moving; then publish it."""
    markers = {"end_effector": (logs["t"], logs["ee_p"], vis.EE_RGBA)}
    if ref is not None:  # no reference drawn that is not one
        vis.draw_paths(meshcat, sim.geometry, logs["ee_p"], ref.p)
        markers["ds_reference"] = (ref.t, ref.p, vis.DS_RGBA)
    vis.animate_markers(visualizer, meshcat, markers)
    if "body_ball_centers" in logs:
        vis.animate_body_balls(visualizer, meshcat, logs["t"], logs["body_ball_centers"])
    if "camera_centers" in logs:  # what the controller took from the camera, frame by frame
        from drake_pbds.scenario.camera_rig import camera_settings
        section = sim.config.camera
        vis.animate_camera_cloud(visualizer, meshcat, logs["camera_t"], logs["camera_centers"],
                                 camera_settings(section).radius,
                                 section.sensor.X_PB.GetDeterministicValue())
    visualizer.PublishRecording()


def _flatten(d: dict, prefix: str = "") -> list[tuple[str, object]]:
    rows = []
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            rows.extend(_flatten(v, key + "."))
        else:
            rows.append((key, v))
    return rows


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool) or isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def summary_table(metrics: dict) -> str:
    """The metrics as a two-column table, nested keys dotted."""
    rows = _flatten(metrics)
    w = max(len(k) for k, _ in rows)
    lines = [f"{'metric':<{w}}  value", f"{'-' * w}  {'-' * 10}"]
    lines += [f"{k:<{w}}  {_fmt(v)}" for k, v in rows]
    return "\n".join(lines)


def write_run(folder: Path, sim, logs: dict, ref, metrics: dict, text: str, name: str,
              meshcat=None) -> None:
    """Every file of a run into ``folder``: metrics.json (``text``), logs.npz,
    the plots and, with a ``meshcat``, its recording as meshcat.html."""
    (folder / SIMULATE_FILES["metrics"]).write_text(text)
    write_logs(folder / SIMULATE_FILES["logs"], sim, logs, ref)
    write_plots(folder, sim, logs, ref, metrics, name)
    if meshcat is not None:
        (folder / SIMULATE_FILES["html"]).write_text(vis.static_html(meshcat))
