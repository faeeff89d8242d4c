"""The ``drake-pbds`` command line.

    drake-pbds simulate DIAGRAM.yaml [--duration S] [--out DIR] [--meshcat] [--json FILE]
    drake-pbds simulate DIAGRAM.yaml --interactive [--duration S] [--out DIR]
    drake-pbds ds DIAGRAM.yaml [--samples N] [--speed V] [--duration S] [--out DIR]
    drake-pbds graph DIAGRAM.yaml [--out DIR]
    drake-pbds benchmark ...      (drake_pbds.commands.benchmark)
    drake-pbds campaign ...       (drake_pbds.commands.campaign)
    drake-pbds learn ...          (drake_pbds.commands.learn)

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
import math
import signal
import sys
import threading
import time
from pathlib import Path

from drake_pbds.commands.output_dir import OutputDir, check_output_file, write_file
from drake_pbds.scenario.errors import UserError

EXIT_ERROR = 2

# subcommands implemented in other modules: name -> one-line help
EXTERNAL = {
    "benchmark": "timing benchmark of the controllers (drake_pbds.commands.benchmark)",
    "campaign": "batch of scenario runs (drake_pbds.commands.campaign)",
    "control": "the controller alone, driving an iiwa over LCM (drake_pbds.commands.control)",
    "station": "a simulated iiwa speaking the robot's LCM messages (drake_pbds.commands.station)",
    "learn": "a certified LPV-DS from demonstrations, or the LASA benchmark "
             "(drake_pbds.commands.learn)",
}


# -- loading and building -------------------------------------------------------
def _load(path: str):
    from drake_pbds.scenario.config import load_scenario

    return Path(path), load_scenario(path)


def _build(config, path: Path, meshcat=None, task_parameters=None):
    """diagram.build with every error message naming the scenario file."""
    from drake_pbds.analysis.visualization import meshcat_drawing
    from drake_pbds.core import ModelError
    from drake_pbds.scenario.config import ConfigError
    from drake_pbds.scenario.diagram import build

    try:
        drawing = None if meshcat is None else meshcat_drawing(meshcat)
        return build(config, drawing, file=str(path), task_parameters=task_parameters)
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


# -- simulate --------------------------------------------------------------------
class _Progress:
    """simulate's progress bar on stderr, with the real-time factor; it
    starts with the first 0.1 s (no bar before an early error). ``paced``:
    the run is held to real time (for the live viewer)."""

    def __init__(self, name: str, duration: float, paced: bool):
        self.name, self.duration = name, duration
        from drake_pbds.scenario.diagram import pace_to_real_time

        self.pace = pace_to_real_time if paced else None
        self.bar = None
        self.wall0 = time.perf_counter()

    def __call__(self, t: float) -> None:
        if self.pace is not None:
            self.pace(t, self.wall0)
        elapsed = time.perf_counter() - self.wall0
        if self.bar is None:
            from tqdm import tqdm

            self.bar = tqdm(total=self.duration, unit="s", file=sys.stderr, dynamic_ncols=True,
                            desc=self.name, bar_format="{desc}: {percentage:3.0f}%|{bar}| "
                            "{n:.1f}/{total:.1f} s simulated [{elapsed}<{remaining}{postfix}]")
        self.bar.set_postfix_str(f"{t / max(elapsed, 1e-9):.2f}x real time", refresh=False)
        self.bar.n = t  # absolute, so that the end is exactly 100 %
        self.bar.update(0)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _run(sim, path: Path, duration: float, visualizer, paced: bool):
    """(logs, wall seconds) of the closed loop, recorded by ``visualizer``
    if there is one."""
    from drake_pbds.scenario.diagram import simulate

    if visualizer is not None:
        visualizer.StartRecording(set_transforms_while_recording=True)
    progress = _Progress(path.name, duration, paced)
    try:
        _, logs = simulate(sim, duration, progress)
    finally:
        progress.close()
    wall = time.perf_counter() - progress.wall0
    if visualizer is not None:
        visualizer.StopRecording()
    return logs, wall


def _hold_meshcat(meshcat) -> None:
    """With a terminal, keep the live viewer served until Enter."""
    if sys.stdin is not None and sys.stdin.isatty():
        try:
            input(f"Meshcat is still serving {meshcat.web_url()}; press Enter to quit. ")
        except EOFError:
            pass


def cmd_simulate(args) -> int:
    path, config = _load(args.diagram)
    duration = config.duration = _duration(args, config)
    out = OutputDir(args.out)
    json_file = check_output_file(args.json, "--json") if args.json else None
    if (args.meshcat or args.interactive) and args.no_recording:
        option = "--interactive" if args.interactive else "--meshcat"
        raise UserError(f"{option} and --no-recording: the live viewer needs the Meshcat "
                        "server that --no-recording leaves out")
    if args.interactive:
        if args.json or args.strict:
            raise UserError("--interactive: a live session writes no metrics "
                            "(--json and --strict are for a scripted run)")
        from drake_pbds.commands import interactive

        return interactive.run(args, path, config, _build)
    human = sys.stderr if args.json == "-" else sys.stdout  # --json -: stdout is the JSON only

    # the heavy imports only once the input is known to be good
    from drake_pbds.analysis import run_files
    from drake_pbds.analysis import visualization as vis
    from drake_pbds.analysis.metrics import verdict

    meshcat = None if args.no_recording else vis.start_meshcat(announce=args.meshcat)
    sim = _build(config, path, meshcat)
    for warning in sim.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    visualizer = None if meshcat is None else vis.find_visualizer(sim.diagram)
    if args.meshcat:
        print(f"Meshcat: {meshcat.web_url()}  (live; the run is paced to real time)",
              file=human, flush=True)
    logs, wall = _run(sim, path, duration, visualizer, args.meshcat)
    metrics, ref = run_files.run_metrics(sim, logs, wall)
    text = run_files.metrics_text(metrics, path, config)
    if visualizer is not None:
        run_files.record(visualizer, meshcat, sim, logs, ref)
    written = out.fill(lambda stage: run_files.write_run(stage, sim, logs, ref, metrics, text,
                                                         path.name, meshcat))
    if json_file is not None:
        write_file(json_file, text, "--json")
    elif args.json == "-":
        print(text, end="")
    print(run_files.summary_table(metrics), file=human)
    print(out.wrote(written), file=human)
    print(f"verdict: {verdict(metrics)}", file=human)
    if args.meshcat:
        _hold_meshcat(meshcat)
    return 1 if args.strict and not metrics["converged"] else 0


# -- ds ----------------------------------------------------------------------------
def _check_ds_arguments(args, duration: float) -> None:
    if args.samples < 1:
        raise UserError(f"--samples: must be at least 1, got {args.samples}")
    if not (math.isfinite(args.speed) and args.speed >= 0):
        raise UserError(f"--speed: must be a non-negative speed in m/s, got {args.speed!r}")
    if not (math.isfinite(args.dt) and 0 < args.dt <= duration):
        raise UserError(f"--dt: must be positive and at most the duration, got {args.dt!r}")
    if args.accuracy is not None and not (math.isfinite(args.accuracy) and args.accuracy > 0):
        raise UserError(f"--accuracy: must be a positive number, got {args.accuracy!r}")


def _fan_progress(v0s):
    from tqdm import tqdm

    return tqdm(v0s, desc="S^2 DS fan", unit="traj", file=sys.stderr, dynamic_ncols=True)


def cmd_ds(args) -> int:
    path, config = _load(args.diagram)
    duration = _duration(args, config)
    _check_ds_arguments(args, duration)
    out = OutputDir(args.out)

    from drake_pbds.analysis.ds_fan import fan_report, integrate_fan, write_fan

    accuracy = config.reference_accuracy if args.accuracy is None else args.accuracy
    fan = integrate_fan(config, path, args.samples, args.speed, duration, args.dt, accuracy,
                        progress=_fan_progress)
    title = (f"Pullback DS on S$^2$ (paper Fig. 4a): {path.name}, "
             f"{args.samples} initial velocities of {args.speed:g} m/s")
    written = out.fill(lambda stage: write_fan(stage, fan, title))
    for line in fan_report(fan, duration):
        print(line)
    print(out.wrote(written))
    return 0


# -- graph ---------------------------------------------------------------------------
def cmd_graph(args) -> int:
    path, config = _load(args.diagram)
    out = OutputDir(args.out)
    sim = _build(config, path)

    from drake_pbds.analysis.graph_files import write_graphs

    title = f"PBDS tree of {path.name}" + (" (paper Fig. 3b)" if config.tree is None else "")
    notes = []
    written = out.fill(lambda stage: notes.append(write_graphs(stage, sim, title, out.path)))
    if notes[0]:
        print(f"note: {notes[0]}", file=sys.stderr)
    print(out.wrote(written))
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
def _add_simulate(sub) -> None:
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
    s.add_argument("--interactive", action="store_true",
                   help="a live Meshcat session paced to real time: sliders move the goal "
                        "and the whole-body balls, 'Stop' ends it (--duration: at most S, "
                        "default 600); writes meshcat.html, session.yaml and, if recorded, "
                        "demonstrations.npz to --out")
    s.add_argument("--json", metavar="FILE", help="also write the metrics to FILE ('-': stdout)")
    s.add_argument("--no-recording", action="store_true",
                   help="no Meshcat server and no meshcat.html (faster, nothing served)")
    s.add_argument("--strict", action="store_true",
                   help="exit with status 1 when the run did not converge (the verdict line "
                        "says why); without it the exit status is 0 either way")
    s.set_defaults(handler=cmd_simulate)


def _add_ds(sub) -> None:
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


def _add_graph(sub) -> None:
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


def make_parser() -> argparse.ArgumentParser:
    from drake_pbds import __version__

    p = argparse.ArgumentParser(
        prog="drake-pbds",
        description="Hybrid QP-PBDS control of a KUKA iiwa14 in Drake.",
        epilog="Without internet, set DRAKE_PBDS_MODELS_DIR to a local copy of the "
               "drake_models package.")
    p.add_argument("--version", action="version", version=f"drake-pbds {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for add in (_add_simulate, _add_ds, _add_graph):
        add(sub)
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
        # a signal in the middle of drawing the progress bar leaves its line
        # open: back to the line's start (and clear it on a terminal)
        start = "\r\033[K" if sys.stderr.isatty() else "\r"
        print(f"{start}error: interrupted: nothing written", file=sys.stderr)
        return EXIT_ERROR
    except Exception as err:
        if not _is_user_error(err):
            raise
        print(f"error: {err}", file=sys.stderr)
        return EXIT_ERROR


def _is_user_error(err: Exception) -> bool:
    """UserError (ConfigError among them) or the core's ModelError (looked
    up only if the core is loaded: one of its errors implies it is)."""
    kinds = [UserError]  # ConfigError is one
    core = sys.modules.get("drake_pbds.core")
    if core is not None:
        kinds.append(core.ModelError)
    return isinstance(err, tuple(kinds))


if __name__ == "__main__":
    sys.exit(main())
