"""The ``drake-pbds`` command line.

    drake-pbds simulate DIAGRAM.yaml [--duration S] [--out DIR] [--meshcat] [--json FILE]
    drake-pbds ds DIAGRAM.yaml [--samples N] [--speed V] [--duration S] [--out DIR]
    drake-pbds graph DIAGRAM.yaml [--out DIR]
    drake-pbds benchmark ...      (drake_pbds.commands.benchmark)
    drake-pbds campaign ...       (drake_pbds.commands.campaign)

Bad input (a wrong scenario file, an unreachable start pose, a missing
robot model, an output folder that cannot be written) prints one line
``error: <file>: <key path>: <what is wrong>`` on stderr and exits with
status 2, before anything is written: every command checks its output
folder first, writes its files into a temporary folder beside it and moves
them in only once all of them exist.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from drake_pbds.scenario.errors import UserError

EXIT_ERROR = 2

# subcommands implemented in other modules: name -> one-line help
EXTERNAL = {
    "benchmark": "timing benchmark of the controllers (drake_pbds.commands.benchmark)",
    "campaign": "batch of scenario runs (drake_pbds.commands.campaign)",
    "control": "the controller alone, driving an iiwa over LCM (drake_pbds.commands.control)",
    "station": "a simulated iiwa speaking the robot's LCM messages (drake_pbds.commands.station)",
}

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
DS_FILES = {"fig4a": "fig4a_ds.png", "trajectories": "ds_trajectories.npz"}
GRAPH_FILES = {"dot": "diagram.dot", "svg": "diagram.svg", "tree": "pbds_tree.svg"}


# -- output folders --------------------------------------------------------------
def _probe_writable(folder: Path, what: str) -> None:
    try:
        probe = tempfile.mkdtemp(prefix=".drake-pbds-probe-", dir=folder)
    except OSError as err:
        raise UserError(f"{what}: cannot write in {folder}: {err.strerror or err}") from None
    os.rmdir(probe)


def _existing_ancestor(path: Path) -> Path:
    p = path.absolute()
    while not p.exists():
        p = p.parent
    return p


class OutputDir:
    """An output folder that is checked up front and filled atomically.

    ``OutputDir(path)`` raises UserError unless the folder exists and is
    writable, or can be created. ``stage()`` gives a temporary folder on the
    same file system; ``commit()`` creates the folder and moves the staged
    files into it (replacing files of the same names); ``discard()`` drops
    them.
    """

    def __init__(self, path, option: str = "--out"):
        self.path = Path(path)
        self.option = option
        what = f"{option} {path}"
        if self.path.exists():
            if not self.path.is_dir():
                raise UserError(f"{what}: exists and is not a folder")
            self._base = self.path
        else:
            base = _existing_ancestor(self.path)
            if not base.is_dir():
                raise UserError(f"{what}: cannot create the folder: {base} is not a folder")
            self._base = base
        _probe_writable(self._base, what)
        self._stage: Path | None = None

    def stage(self) -> Path:
        if self._stage is None:
            self._stage = Path(tempfile.mkdtemp(prefix=".drake-pbds-", dir=self._base))
        return self._stage

    def commit(self) -> list[Path]:
        stage = self.stage()
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            moved = []
            for f in sorted(stage.iterdir()):
                target = self.path / f.name
                os.replace(f, target)
                moved.append(target)
        except OSError as err:
            self.discard()
            raise UserError(f"{self.option} {self.path}: cannot write: {err}") from None
        shutil.rmtree(stage, ignore_errors=True)
        self._stage = None
        return moved

    def discard(self) -> None:
        if self._stage is not None:
            shutil.rmtree(self._stage, ignore_errors=True)
            self._stage = None


def _check_output_file(path: str, option: str) -> Path | None:
    """An output file given on the command line ('-' is stdout); its folder
    is created when the file is written (:func:`_write_file`)."""
    if path == "-":
        return None
    p = Path(path)
    if p.is_dir():
        raise UserError(f"{option} {path}: is a folder")
    base = _existing_ancestor(p.absolute().parent)
    if not base.is_dir():
        raise UserError(f"{option} {path}: cannot create its folder: {base} is not a folder")
    _probe_writable(base, f"{option} {path}")
    return p


def _write_file(p: Path, text: str, option: str) -> None:
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    except OSError as err:
        raise UserError(f"{option} {p}: cannot write: {err}") from None


# -- loading and building -------------------------------------------------------
def _load(path: str):
    from drake_pbds.scenario.config import load_scenario

    return Path(path), load_scenario(path)


def _build(config, path: Path, meshcat=None):
    """diagram.build with every error message naming the scenario file."""
    from drake_pbds.scenario.config import ConfigError
    from drake_pbds.scenario.diagram import build
    from drake_pbds.core import ModelError

    try:
        from drake_pbds.analysis.visualization import meshcat_drawing

        drawing = None if meshcat is None else meshcat_drawing(meshcat)
        return build(config, drawing, file=str(path))
    except (ConfigError, ModelError, ValueError, RuntimeError) as err:
        # building is a function of the file alone: Drake's RuntimeErrors
        # here come from values in it that Drake rejects
        msg = str(err)
        if not msg.startswith(str(path)):
            msg = f"{path}: {msg}"
        raise UserError(msg) from None


def _duration(args, config) -> float:
    d = config.duration if args.duration is None else args.duration
    if not (math.isfinite(d) and d > 0):
        raise UserError(f"--duration: must be a positive number of seconds, got {d!r}")
    return float(d)


def provenance(path: Path, config) -> dict:
    """What produced a run: the scenario file, its fully resolved config,
    the versions of drake, numpy and drake_pbds, and drake_pbds's git commit
    when it runs from a checkout."""
    from importlib.metadata import PackageNotFoundError, version

    from pydrake.common.yaml import yaml_dump_typed, yaml_load_data

    from drake_pbds import __version__

    def installed(name):
        try:
            return version(name)
        except PackageNotFoundError:
            return None

    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).parent,
                                capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.TimeoutExpired):
        commit = ""
    return {"scenario_file": str(path.resolve()),
            "config": yaml_load_data(yaml_dump_typed(config)),
            "versions": {"drake": installed("drake"), "numpy": installed("numpy"),
                         "drake_pbds": __version__},
            "git_commit": commit or None}


def _json_ready(x):
    """Metrics as JSON: non-finite numbers become null, numpy scalars floats."""
    if isinstance(x, dict):
        return {k: _json_ready(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_ready(v) for v in x]
    if isinstance(x, bool) or x is None or isinstance(x, str):
        return x
    if isinstance(x, int):
        return int(x)
    v = float(x)
    return v if math.isfinite(v) else None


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
    rows = _flatten(metrics)
    w = max(len(k) for k, _ in rows)
    lines = [f"{'metric':<{w}}  value", f"{'-' * w}  {'-' * 10}"]
    lines += [f"{k:<{w}}  {_fmt(v)}" for k, v in rows]
    return "\n".join(lines)


# -- simulate --------------------------------------------------------------------
def cmd_simulate(args) -> int:
    path, config = _load(args.diagram)
    duration = _duration(args, config)
    config.duration = duration
    out = OutputDir(args.out)
    json_file = _check_output_file(args.json, "--json") if args.json else None
    if args.meshcat and args.no_recording:
        raise UserError("--meshcat and --no-recording: the live viewer needs the Meshcat server "
                       "that --no-recording leaves out")
    # with --json -, stdout carries the JSON only
    human = sys.stderr if args.json == "-" else sys.stdout

    # the heavy imports only once the input is known to be good
    import numpy as np
    from tqdm import tqdm

    from drake_pbds.analysis import plots
    from drake_pbds.analysis import visualization as vis_mod
    from drake_pbds.scenario.diagram import pace_to_real_time, simulate
    from drake_pbds.analysis.ds_rollout import DsIntegrationError
    from drake_pbds.analysis.metrics import compute_metrics, ds_reference, reference_node, verdict
    from drake_pbds.core import DIAGNOSTICS

    meshcat = None if args.no_recording else vis_mod.start_meshcat(announce=args.meshcat)
    sim = _build(config, path, meshcat)
    for warning in sim.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    visualizer = None if meshcat is None else vis_mod.find_visualizer(sim.diagram)
    if args.meshcat:
        print(f"Meshcat: {meshcat.web_url()}  (live; the run is paced to real time)",
              file=human, flush=True)
    if visualizer is not None:
        visualizer.StartRecording(set_transforms_while_recording=True)

    bars = []  # the bar starts with the first 0.1 s: no bar before an early error
    wall0 = time.perf_counter()

    def on_progress(t):
        if args.meshcat:  # pace the run to real time for the live viewer
            pace_to_real_time(t, wall0)
        elapsed = time.perf_counter() - wall0
        if not bars:
            bars.append(tqdm(total=duration, unit="s", file=sys.stderr, dynamic_ncols=True,
                             desc=path.name, bar_format="{desc}: {percentage:3.0f}%|{bar}| "
                             "{n:.1f}/{total:.1f} s simulated [{elapsed}<{remaining}{postfix}]"))
        bars[0].set_postfix_str(f"{t / max(elapsed, 1e-9):.2f}x real time", refresh=False)
        bars[0].n = t  # absolute, so that the end is exactly 100 %
        bars[0].update(0)

    try:
        simulator, logs = simulate(sim, duration, on_progress)
    finally:
        for bar in bars:
            bar.close()
    wall = time.perf_counter() - wall0
    if visualizer is not None:
        visualizer.StopRecording()

    try:
        ref, failure = ds_reference(sim, logs), None
    except DsIntegrationError as err:  # no tracking figures, said so in the verdict
        ref, failure = None, str(err)
    metrics = compute_metrics(sim, logs, ref, failure)
    step = logs["diagnostics"][:, DIAGNOSTICS.index("step_time_us")]
    metrics["controller_step_us"] = {"median": float(np.median(step)),
                                     "p99": float(np.percentile(step, 99))}
    metrics["realtime_factor"] = float(logs["t"][-1]) / wall
    metrics = _json_ready(metrics)
    metrics_file = {**metrics, "provenance": _json_ready(provenance(path, config))}

    if visualizer is not None:
        markers = {"end_effector": (logs["t"], logs["ee_p"], vis_mod.EE_RGBA)}
        if ref is not None:  # no reference drawn that is not one
            vis_mod.draw_paths(meshcat, sim.geometry, logs["ee_p"], ref.p)
            markers["ds_reference"] = (ref.t, ref.p, vis_mod.DS_RGBA)
        vis_mod.animate_markers(visualizer, meshcat, markers)
        if "body_ball_centers" in logs:
            vis_mod.animate_body_balls(visualizer, meshcat, logs["t"], logs["body_ball_centers"])
        visualizer.PublishRecording()

    n = sim.q0.size
    t = logs["t"]
    lim = sim.nominal_limits
    geo = sim.geometry
    stage = out.stage()
    try:
        f = SIMULATE_FILES
        (stage / f["metrics"]).write_text(json.dumps(metrics_file, indent=2) + "\n")
        np.savez_compressed(
            stage / f["logs"], t=t, q=logs["state"][:, :n], v=logs["state"][:, n:],
            tau=logs["tau"], qdd_desired=logs["qdd_desired"], qdd_qp=logs["qdd_qp"],
            task_acceleration=logs["task_acceleration"], ee_p=logs["ee_p"], ee_v=logs["ee_v"],
            diagnostics=logs["diagnostics"], diagnostics_names=np.array(DIAGNOSTICS),
            **({} if ref is None else {"ds_t": ref.t, "ds_p": ref.p, "ds_v": ref.pd}),
            start=geo.start, obstacle_centers=geo.obstacle_centers,
            obstacle_radii=geo.obstacle_radii, ball_centers=geo.ball_centers,
            ball_radii=geo.ball_radii,
            **({} if geo.goal is None else {"goal": geo.goal}),
            **({} if geo.sphere is None else {"sphere_center": geo.sphere.center,
                                              "sphere_radius": geo.sphere.radius}),
            tau_max=lim.tau_max, v_max=lim.v_max, q_min=lim.q_min, q_max=lim.q_max,
            **{key: logs[key] for key in ("body_ball_centers", "body_ball_radii", "body_names",
                                          "body_clearance") if key in logs})
        name = path.name
        plots.position_velocity(t, logs["ee_p"], logs["ee_v"], geo.goal, stage / f["fig4b"],
                                f"End-effector position and velocity (paper Fig. 4b): {name}")
        if ref is not None:
            on_sphere = sim.pbds.tree.node(reference_node(sim)).manifold.has_charts
            label = "S$^2$ DS" if on_sphere else "task-space DS"
            plots.tracking(t, logs["ee_p"], ref.t, ref.p, metrics["tracking_rmse_m"],
                           stage / f["fig4c"],
                           f"End-effector tracking of the {label} (paper Fig. 4c): {name}",
                           ds_label=label)
        plots.torques(t, logs["tau"], lim.tau_max, stage / f["torques"],
                      f"Joint torques against their limits: {name}")
        plots.joints(t, logs["state"][:, :n], lim.q_min, lim.q_max, stage / f["joints"],
                     f"Joint positions against their limits: {name}")
        plots.step_time(step, stage / f["step_time"],
                        f"Controller step time, PBDS + QP (wall clock): {name}")
        whole = metrics.get("whole_body")
        if whole is not None:
            plots.body_clearance(t, logs["body_clearance"], logs["body_names"], whole["d_min_m"],
                                 stage / WHOLE_BODY_FILES["body_clearance"],
                                 f"Clearance of each body to the nearest ball: {name}",
                                 whole["hard_constraint"])
        if meshcat is not None:
            (stage / f["html"]).write_text(vis_mod.static_html(meshcat))
    except BaseException:
        out.discard()
        raise
    written = out.commit()
    if json_file is not None:
        _write_file(json_file, json.dumps(metrics_file, indent=2) + "\n", "--json")
    elif args.json == "-":
        print(json.dumps(metrics_file, indent=2))

    print(summary_table(metrics), file=human)
    print(f"wrote {len(written)} files to {out.path}/: " + ", ".join(p.name for p in written),
          file=human)
    print(f"verdict: {verdict(metrics)}", file=human)
    if args.meshcat and sys.stdin is not None and sys.stdin.isatty():
        try:
            input(f"Meshcat is still serving {meshcat.web_url()}; press Enter to quit. ")
        except EOFError:
            pass
    return 1 if args.strict and not metrics["converged"] else 0


# -- ds ----------------------------------------------------------------------------
def fan_velocities(start, center, n: int, speed: float):
    """n tangent velocities of magnitude ``speed`` at ``start``, evenly fanned."""
    import numpy as np

    from drake_pbds.core import tangent_basis

    u = np.asarray(start, float) - np.asarray(center, float)
    e1, e2 = tangent_basis(u / np.linalg.norm(u))
    angles = 2.0 * np.pi * np.arange(n) / n
    return [speed * (np.cos(a) * e1 + np.sin(a) * e2) for a in angles]


def cmd_ds(args) -> int:
    path, config = _load(args.diagram)
    duration = _duration(args, config)
    if args.samples < 1:
        raise UserError(f"--samples: must be at least 1, got {args.samples}")
    if not (math.isfinite(args.speed) and args.speed >= 0):
        raise UserError(f"--speed: must be a non-negative speed in m/s, got {args.speed!r}")
    if not (math.isfinite(args.dt) and 0 < args.dt <= duration):
        raise UserError(f"--dt: must be positive and at most the duration, got {args.dt!r}")
    if args.accuracy is not None and not (math.isfinite(args.accuracy) and args.accuracy > 0):
        raise UserError(f"--accuracy: must be a positive number, got {args.accuracy!r}")
    out = OutputDir(args.out)

    import numpy as np
    from tqdm import tqdm

    from drake_pbds.analysis import plots
    from drake_pbds.analysis.ds_rollout import DsIntegrationError, integrate_node_ds
    from drake_pbds.core import SphereAttractor
    from drake_pbds.scenario.sphere_scene import geometry, sphere_tree

    try:
        geo = geometry(config, str(path))
        tree = sphere_tree(config, str(path))
    except ValueError as err:
        msg = str(err)
        raise UserError(msg if msg.startswith(str(path)) else f"{path}: {msg}") from None
    attractor = next((t for t in tree.root.tasks if isinstance(t, SphereAttractor)), None)
    if attractor is None or geo.start is None:
        raise UserError(f"{path}: tree: the S^2 DS fan needs a !SphereAttractor on the tool "
                       "point's sphere and initial.tool_position on it (the start)")

    v0s = fan_velocities(geo.start, geo.sphere.center, args.samples, args.speed)
    accuracy = config.reference_accuracy if args.accuracy is None else args.accuracy

    def integrate(v0):
        try:
            return integrate_node_ds(tree, tree.root.name, geo.start, v0, duration, args.dt,
                                     accuracy)
        except DsIntegrationError as err:  # an error, not a figure
            raise UserError(f"{path}: from the start with velocity "
                           f"{np.round(v0, 4).tolist()} m/s: {err}") from None

    trajs = [integrate(v0) for v0 in tqdm(v0s, desc="S^2 DS fan", unit="traj",
                                           file=sys.stderr, dynamic_ncols=True)]
    nominal = integrate(np.zeros(3))

    finals = [float(np.linalg.norm(tr.p[-1] - geo.goal)) for tr in trajs]
    clear = [geo.clearance(tr.p) for tr in trajs]
    stage = out.stage()
    try:
        plots.ds_fan(geo.sphere.center, geo.sphere.radius, geo.goal, geo.start,
                     attractor.defaults.stiffness, geo.obstacle_centers, geo.obstacle_radii,
                     [tr.p for tr in trajs], stage / DS_FILES["fig4a"], nominal=nominal.p,
                     title=f"Pullback DS on S$^2$ (paper Fig. 4a): {path.name}, "
                           f"{args.samples} initial velocities of {args.speed:g} m/s",
                     potential=attractor.potential)
        np.savez_compressed(stage / DS_FILES["trajectories"], t=nominal.t,
                            p=np.array([tr.p for tr in trajs]), v0=np.array(v0s),
                            nominal=nominal.p, goal=geo.goal, start=geo.start,
                            final_goal_distance_m=np.array(finals),
                            obstacle_clearance_min_m=np.array(clear))
    except BaseException:
        out.discard()
        raise
    written = out.commit()
    tol = 1e-3
    reached = sum(d < tol for d in finals)

    def approach(clearance: float) -> str:
        if not len(geo.obstacle_radii):
            return "no obstacles"
        return (f"closest approach to an obstacle {clearance * 1e3:.3g} mm"
                + (" (inside an obstacle!)" if clearance < 0 else ""))

    print(f"{args.samples} trajectories over {duration:g} s from initial speed {args.speed:g} m/s: "
          f"{reached} end within {tol * 1e3:g} mm of the goal (worst {max(finals) * 1e3:.3g} mm); "
          f"{approach(min(clear))}")
    print(f"from rest: ends {np.linalg.norm(nominal.p[-1] - geo.goal) * 1e3:.3g} mm from the "
          f"goal; {approach(geo.clearance(nominal.p))}")
    print(f"wrote {len(written)} files to {out.path}/: " + ", ".join(p.name for p in written))
    return 0


# -- graph ---------------------------------------------------------------------------
def cmd_graph(args) -> int:
    from drake_pbds.analysis.tree_graph import write_tree_svg

    path, config = _load(args.diagram)
    out = OutputDir(args.out)
    sim = _build(config, path)
    stage = out.stage()
    note = ""
    try:
        dot_file = stage / GRAPH_FILES["dot"]
        dot_file.write_text(sim.diagram.GetGraphvizString())
        write_tree_svg(sim.pbds.tree, stage / GRAPH_FILES["tree"],
                       f"PBDS tree of {path.name}" + (" (paper Fig. 3b)" if config.tree is None
                                                       else ""), tracked=sim.pbds.tracked)
        dot = shutil.which("dot")
        final_dot = out.path / GRAPH_FILES["dot"]
        if dot is None:
            note = (f"graphviz 'dot' is not on PATH: wrote the diagram as {final_dot} instead of "
                    f"an SVG (render it with: dot -Tsvg {final_dot} -o "
                    f"{out.path / GRAPH_FILES['svg']})")
        else:
            try:
                run = subprocess.run([dot, "-Tsvg", str(dot_file), "-o",
                                      str(stage / GRAPH_FILES["svg"])],
                                     capture_output=True, text=True, timeout=120)
                failed = run.returncode != 0 or not (stage / GRAPH_FILES["svg"]).is_file()
                why = (run.stderr.strip().splitlines() or [f"exit status {run.returncode}"])[-1]
            except (OSError, subprocess.TimeoutExpired) as err:
                failed, why = True, str(err)
            if failed:
                (stage / GRAPH_FILES["svg"]).unlink(missing_ok=True)
                note = (f"graphviz 'dot' ({dot}) failed: {why}: wrote the diagram as {final_dot} "
                        f"instead of an SVG")
    except BaseException:
        out.discard()
        raise
    written = out.commit()
    if note:
        print(f"note: {note}", file=sys.stderr)
    print(f"wrote {len(written)} files to {out.path}/: " + ", ".join(p.name for p in written))
    return 0


# -- benchmark / campaign (other modules, imported lazily) ----------------------------
def run_external(name: str, argv: list[str]) -> int:
    # imported only when called: they pull in Drake, which the other
    # commands' argument errors need not wait for
    module = importlib.import_module(f"drake_pbds.commands.{name}")
    doc = (module.__doc__ or "").strip().splitlines()
    parser = argparse.ArgumentParser(prog=f"drake-pbds {name}",  # plain text, not reST
                                     description=doc[0].replace("``", "") if doc
                                     else EXTERNAL[name])
    module.add_arguments(parser)
    args = parser.parse_args(argv)
    rc = module.run(args)
    return 0 if rc is None else int(rc)


# -- parser / main -----------------------------------------------------------------------
def make_parser() -> argparse.ArgumentParser:
    from drake_pbds import __version__

    p = argparse.ArgumentParser(
        prog="drake-pbds",
        description="Hybrid QP-PBDS control of a KUKA iiwa14 in Drake.",
        epilog="Without internet, set DRAKE_PBDS_MODELS_DIR to a local copy of the "
               "drake_models package.")
    p.add_argument("--version", action="version", version=f"drake-pbds {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", required=True)

    s = sub.add_parser("simulate", help="run a scenario's closed loop; metrics, logs, plots, "
                                        "Meshcat recording",
                       description="Run the closed loop of DIAGRAM.yaml and write metrics.json, "
                                   "logs.npz, the PNG plots and meshcat.html to --out.")
    s.add_argument("diagram", metavar="DIAGRAM.yaml")
    s.add_argument("--duration", type=float, metavar="S",
                   help="simulated time, s (default: the file's duration)")
    s.add_argument("--out", default="out", metavar="DIR", help="output folder (default: out)")
    s.add_argument("--meshcat", action="store_true",
                   help="print the live Meshcat URL and pace the run to real time")
    s.add_argument("--json", metavar="FILE", help="also write the metrics to FILE ('-': stdout)")
    s.add_argument("--no-recording", action="store_true",
                   help="no Meshcat server and no meshcat.html (faster, nothing served)")
    s.add_argument("--strict", action="store_true",
                   help="exit with status 1 when the run did not converge (the verdict line "
                        "says why); without it the exit status is 0 either way")
    s.set_defaults(handler=cmd_simulate)

    s = sub.add_parser("ds", help="the pure S^2 DS from a fan of initial velocities (Fig. 4a)",
                       description="Integrate the scenario's S^2 DS (no robot) from the start "
                                   "with N initial velocities and plot them (paper Fig. 4a).")
    s.add_argument("diagram", metavar="DIAGRAM.yaml")
    s.add_argument("--samples", type=int, default=8, metavar="N",
                   help="number of initial velocities (default: 8)")
    s.add_argument("--speed", type=float, default=1.0, metavar="V",
                   help="initial speed, m/s (default: 1.0)")
    s.add_argument("--duration", type=float, metavar="S",
                   help="integration time, s (default: the file's duration)")
    s.add_argument("--dt", type=float, default=0.01, metavar="S",
                   help="sample period of the trajectories, s (default: 0.01; the integrator "
                        "chooses its own steps)")
    s.add_argument("--accuracy", type=float, metavar="A",
                   help="target accuracy of the error-controlled integration (default: the "
                        "file's reference_accuracy, 1e-6)")
    s.add_argument("--out", default="out", metavar="DIR", help="output folder (default: out)")
    s.set_defaults(handler=cmd_ds)

    s = sub.add_parser("graph", help="the Drake diagram (SVG, or .dot without graphviz) and "
                                     "the PBDS tree (SVG)",
                       description="Build DIAGRAM.yaml's closed loop without running it and "
                                   "write diagram.dot (Diagram.GetGraphvizString), diagram.svg "
                                   "(rendered by graphviz's dot when it is on PATH) and "
                                   "pbds_tree.svg (the PBDS tree, drawn without graphviz) "
                                   "to --out.")
    s.add_argument("diagram", metavar="DIAGRAM.yaml")
    s.add_argument("--out", default="out", metavar="DIR", help="output folder (default: out)")
    s.set_defaults(handler=cmd_graph)

    for name, text in EXTERNAL.items():  # listed for --help; dispatched in main()
        sub.add_parser(name, help=text, add_help=False)
    return p


def _terminate_as_interrupt(signum, frame):
    # SIGTERM unwinds like Ctrl-C: output folders discard their staged files
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _terminate_as_interrupt)
    try:
        if argv and argv[0] in EXTERNAL:
            return run_external(argv[0], argv[1:])
        args = make_parser().parse_args(argv)
        return args.handler(args)
    except KeyboardInterrupt:  # Ctrl-C, or SIGTERM (see _terminate_as_interrupt)
        print("error: interrupted: nothing written", file=sys.stderr)
        return EXIT_ERROR
    except Exception as err:
        if not _is_user_error(err):
            raise
        print(f"error: {err}", file=sys.stderr)
        return EXIT_ERROR


def _is_user_error(err: Exception) -> bool:
    """UserError (ConfigError among them) or models.ModelError (looked up
    only if loaded: an error of theirs implies they are)."""
    kinds = [UserError]  # ConfigError is one
    for module, name in (("drake_pbds.core.models", "ModelError"),):
        if module in sys.modules:
            kinds.append(getattr(sys.modules[module], name))
    return isinstance(err, tuple(kinds))


if __name__ == "__main__":
    sys.exit(main())
