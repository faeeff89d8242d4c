"""Tests of the drake-pbds command line.

The end-to-end runs are subprocesses (marked slow: one short closed-loop
run, 0.5 s, is shared by the tests of ``simulate``). The rest calls
:func:`drake_pbds.commands.cli.main` in this process, its output captured
at the file descriptors (C++ output included): the bad-input cases, ``ds``
on a short fan, ``graph`` (graphviz replaced by stand-ins) and every
command's help.
"""

from __future__ import annotations

import base64
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import types
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

import drake_pbds
from drake_pbds.analysis.graph_files import render_svg
from drake_pbds.analysis.run_files import SIMULATE_FILES
from drake_pbds.commands import cli

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "diagrams" / "iiwa_sphere_obstacles.yaml"
SHARED_MODELS = ROOT.parent / "shared" / "drake_models"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
METRIC_KEYS = {
    "duration_s", "goal_distance_final_m", "obstacle_clearance_min_m", "sphere_deviation_max_m",
    "tracking_rmse_m", "torque_ratio_max", "velocity_ratio_max", "joint_limit_margin_min_rad",
    "qp_failures", "invalid_states", "nan_outputs", "controller_step_us", "realtime_factor",
}


def cli_env(**extra) -> dict:
    env = dict(os.environ)
    if not env.get("DRAKE_PBDS_MODELS_DIR") and SHARED_MODELS.is_dir():
        env["DRAKE_PBDS_MODELS_DIR"] = str(SHARED_MODELS)
    env.update(extra)
    return env


# a hang detector, not a speed test: one run of the five-figure fixture took over
# 120 s on a 2-core machine with a campaign on both cores
def run_cli(*args, env=None, cwd=None, timeout=300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "drake_pbds.commands.cli", *map(str, args)],
                          capture_output=True, text=True, env=env or cli_env(), cwd=cwd,
                          timeout=timeout)


@pytest.fixture(autouse=True)
def _offline_models(monkeypatch):
    """In-process runs get the shared models as the subprocesses do (cli_env)."""
    if not os.environ.get("DRAKE_PBDS_MODELS_DIR") and SHARED_MODELS.is_dir():
        monkeypatch.setenv("DRAKE_PBDS_MODELS_DIR", str(SHARED_MODELS))


def run_main(capfd, *args) -> subprocess.CompletedProcess:
    """``cli.main(args)`` in this process, as a finished process: its exit
    status and what it wrote to the file descriptors 1 and 2 (C++ output
    included); the SIGTERM handler main() installs is put back."""
    capfd.readouterr()
    handler = signal.getsignal(signal.SIGTERM)
    try:
        code = cli.main([str(a) for a in args])
    except SystemExit as done:  # --help
        code = done.code
    finally:
        signal.signal(signal.SIGTERM, handler)
    out, err = capfd.readouterr()
    return subprocess.CompletedProcess(list(args), code, out, err)


def meshcat_paths(html: str) -> set[str]:
    """Scene-tree paths in the commands a StaticHtml page replays."""
    names = set()
    for blob in re.findall(r'fetch\("data:application/octet-binary;base64,([A-Za-z0-9+/=]+)"\)',
                           html):
        data = base64.b64decode(blob)
        names.update(m.decode() for m in re.findall(rb"/drake(?:_pbds)?/[A-Za-z0-9_/]+", data))
    return names


# -- simulate ------------------------------------------------------------------------
@pytest.fixture(scope="module")
def simulate_run(tmp_path_factory):
    base = tmp_path_factory.mktemp("simulate")
    out = base / "out"
    res = run_cli("simulate", PAPER, "--duration", "0.5", "--out", out,
                  "--json", base / "metrics_copy.json")
    return res, out, base


@pytest.mark.slow
def test_simulate_succeeds_with_summary_and_progress(simulate_run):
    res, out, base = simulate_run
    assert res.returncode == 0, res.stderr
    assert "realtime_factor" in res.stdout and "tracking_rmse_m.y" in res.stdout
    assert "x real time" in res.stderr          # the tqdm bar's real-time factor
    assert "Traceback" not in res.stderr
    assert sorted(p.name for p in out.iterdir()) == sorted(SIMULATE_FILES.values())
    assert not list(base.glob(".drake-pbds-*"))  # no staging folder left behind


@pytest.mark.slow
def test_simulate_metrics_json(simulate_run):
    res, out, base = simulate_run
    m = json.loads((out / "metrics.json").read_text())
    assert set(m) >= METRIC_KEYS
    assert json.loads((base / "metrics_copy.json").read_text()) == m
    assert m["duration_s"] == pytest.approx(0.5, abs=1e-6)
    assert set(m["tracking_rmse_m"]) == {"x", "y", "z"}
    assert all(0 <= v < 1e-3 for v in m["tracking_rmse_m"].values())
    assert m["qp_failures"] == 0 and m["invalid_states"] == 0 and m["nan_outputs"] == 0
    assert 0 < m["torque_ratio_max"] < 1 and 0 < m["velocity_ratio_max"] < 1
    assert m["sphere_deviation_max_m"] < 1e-3
    assert m["obstacle_clearance_min_m"] > 0
    step = m["controller_step_us"]
    assert set(step) == {"median", "p99"} and 0 < step["median"] <= step["p99"]
    assert m["realtime_factor"] > 0


@pytest.mark.slow
def test_simulate_logs_npz(simulate_run):
    _, out, _ = simulate_run
    logs = np.load(out / "logs.npz")
    n = len(logs["t"])
    assert logs["t"][-1] == pytest.approx(0.5)
    for key, width in (("q", 7), ("v", 7), ("tau", 7), ("qdd_desired", 7), ("qdd_qp", 7),
                       ("task_acceleration", 3), ("ee_p", 3), ("ee_v", 3)):
        assert logs[key].shape == (n, width), key
    assert logs["ds_p"].shape == (len(logs["ds_t"]), 3)
    assert "step_time_us" in list(logs["diagnostics_names"])
    assert np.all(np.isfinite(logs["tau"]))


@pytest.mark.slow
def test_simulate_pngs_are_real_images(simulate_run):
    _, out, _ = simulate_run
    for name in (v for v in SIMULATE_FILES.values() if v.endswith(".png")):
        data = (out / name).read_bytes()
        assert data[:8] == PNG_MAGIC, name
        assert len(data) > 10_000, name


@pytest.mark.slow
def test_simulate_meshcat_html_has_the_scene(simulate_run):
    _, out, _ = simulate_run
    html = (out / "meshcat.html").read_text()
    assert "<title>Drake MeshCat</title>" in html and len(html) > 1_000_000
    paths = meshcat_paths(html)
    for p in ("/drake_pbds/sphere", "/drake_pbds/goal", "/drake_pbds/obstacles/0",
              "/drake_pbds/paths/end_effector", "/drake_pbds/paths/ds_reference",
              "/drake_pbds/markers/end_effector"):
        assert p in paths, p
    assert any(p.startswith("/drake/visualizer/iiwa14/iiwa_link_7") for p in paths)
    # no paths of this machine (StaticHtml names each embedded mesh's file)
    for host in filter(None, (str(ROOT), cli_env().get("DRAKE_PBDS_MODELS_DIR"), str(out))):
        assert host not in html, host


def test_pacing_sleeps_until_simulated_time_is_wall_time():
    from drake_pbds.scenario.diagram import pace_to_real_time

    slept = []
    pace_to_real_time(0.5, 10.0, clock=lambda: 10.2, sleep=slept.append)
    assert slept == [pytest.approx(0.3)]  # 0.2 s of wall time passed: wait 0.3 s more
    pace_to_real_time(0.5, 10.0, clock=lambda: 10.7, sleep=slept.append)
    assert len(slept) == 1  # behind real time: no wait


@pytest.mark.slow
def test_simulate_meshcat_prints_url(tmp_path):
    res = subprocess.run([sys.executable, "-m", "drake_pbds.commands.cli", "simulate", str(PAPER),
                          "--duration", "0.3", "--meshcat", "--out", str(tmp_path / "o")],
                         capture_output=True, text=True, env=cli_env(), timeout=120,
                         stdin=subprocess.DEVNULL)
    assert res.returncode == 0, res.stderr
    assert re.search(r"^Meshcat: http://localhost:\d+.*paced to real time", res.stdout,
                     re.M), res.stdout
    assert (tmp_path / "o" / "meshcat.html").stat().st_size > 1_000_000


# -- ds ----------------------------------------------------------------------------------
def _no_figure(monkeypatch):
    """plots.ds_fan writes a stand-in: the trajectories and the report are
    the point (test_ds_writes_fig4a draws the figure)."""
    from drake_pbds.analysis import plots

    monkeypatch.setattr(plots, "ds_fan", lambda *args, **kwargs: Path(args[8]).write_text("-"))


def _ds(capfd, diagram, out, samples, duration):
    # a looser accuracy than the file's 1e-6: the same files, a quarter of the steps
    return run_main(capfd, "ds", diagram, "--samples", samples, "--duration", duration,
                    "--accuracy", "1e-4", "--out", out)


def test_ds_writes_the_trajectories_and_says_how_they_end(tmp_path, capfd, monkeypatch):
    _no_figure(monkeypatch)
    out = tmp_path / "ds"
    res = _ds(capfd, PAPER, out, 3, 0.5)
    assert res.returncode == 0, res.stderr
    assert re.search(r"^3 trajectories over 0.5 s from initial speed 1 m/s: \d end within 1 mm "
                     r"of the goal \(worst [0-9.]+ mm\); closest approach to an obstacle [0-9.]+ "
                     r"mm$", res.stdout, re.M), res.stdout
    assert re.search(r"^from rest: ends [0-9.e+-]+ mm from the goal; closest approach to an "
                     r"obstacle [0-9.]+ mm$", res.stdout, re.M), res.stdout
    assert res.stdout.splitlines()[-1] == (f"wrote 2 files to {out}/: ds_trajectories.npz, "
                                           "fig4a_ds.png")
    data = np.load(out / "ds_trajectories.npz")
    assert data["p"].shape == (3, 51, 3) and data["v0"].shape == (3, 3)
    assert np.all(data["obstacle_clearance_min_m"] > 0)


@pytest.mark.slow
def test_ds_writes_fig4a(tmp_path, capfd):
    out = tmp_path / "ds"
    res = _ds(capfd, PAPER, out, 3, 0.5)
    assert res.returncode == 0, res.stderr
    png = (out / "fig4a_ds.png").read_bytes()
    assert png[:8] == PNG_MAGIC and len(png) > 10_000


def test_ds_without_obstacles_says_so(tmp_path, capfd, monkeypatch):
    _no_figure(monkeypatch)
    (tmp_path / "free.yaml").write_text(GOOD)
    res = _ds(capfd, tmp_path / "free.yaml", tmp_path / "ds", 2, 1)
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert lines[0].startswith("2 trajectories") and lines[0].endswith("; no obstacles")
    assert lines[1].startswith("from rest: ends") and lines[1].endswith("; no obstacles")
    assert "inf" not in res.stdout


# -- graph --------------------------------------------------------------------------------
def _check_tree_svg(path: Path):
    root = ET.parse(path).getroot()   # well-formed XML
    assert root.tag.endswith("svg")
    text = path.read_text()
    for label in ("q", "ee", "s2", "ToolPosition", "SphereRetraction", "tracked by the QP"):
        assert f">{label}<" in text, label
    for task in ("attractor", "sphere_damping", "obstacles", "surface", "joint_limits",
                 "posture", "tool_axis"):
        assert f">{task} (" in text, task


def _fake_dot(folder: Path, body: str) -> Path:
    folder.mkdir()
    dot = folder / "dot"
    dot.write_text("#!/bin/sh\n" + body)
    dot.chmod(0o755)
    return folder


@pytest.mark.skipif(shutil.which("dot") is None, reason="graphviz 'dot' is not installed")
def test_graph_with_graphviz(tmp_path, capfd):
    res = run_main(capfd, "graph", PAPER, "--out", tmp_path / "g")
    assert res.returncode == 0, res.stderr
    svg = (tmp_path / "g" / "diagram.svg").read_text()
    assert "<svg" in svg and "PbdsController" in svg and "QpInverseDynamicsController" in svg
    assert "note:" not in res.stderr
    _check_tree_svg(tmp_path / "g" / "pbds_tree.svg")


def test_graph_without_graphviz_writes_dot(tmp_path, capfd, monkeypatch):
    empty = tmp_path / "empty"
    empty.mkdir()
    monkeypatch.setenv("PATH", str(empty))
    res = run_main(capfd, "graph", PAPER, "--out", tmp_path / "g")
    assert res.returncode == 0, res.stderr
    assert res.stderr.startswith("note: graphviz 'dot' is not on PATH")
    assert f"{tmp_path / 'g' / 'diagram.dot'}" in res.stderr
    assert not (tmp_path / "g" / "diagram.svg").exists()
    assert sorted(p.name for p in (tmp_path / "g").iterdir()) == ["diagram.dot", "pbds_tree.svg"]
    dot = (tmp_path / "g" / "diagram.dot").read_text()
    assert dot.startswith("digraph") and "PbdsController" in dot
    _check_tree_svg(tmp_path / "g" / "pbds_tree.svg")
    assert res.stdout.startswith("wrote 2 files to ")


def _render(tmp_path, monkeypatch, dot_body: str | None):
    """render_svg of a one-node graph with a stand-in for graphviz (None:
    no dot on PATH): (note, the SVG file)."""
    if dot_body is None:
        (tmp_path / "bin").mkdir()
        monkeypatch.setenv("PATH", str(tmp_path / "bin"))
    else:  # the system's tools stay (the stand-ins are shell scripts)
        folder = _fake_dot(tmp_path / "bin", dot_body)
        monkeypatch.setenv("PATH", f"{folder}{os.pathsep}/usr/bin{os.pathsep}/bin")
    (tmp_path / "stage").mkdir()
    dot_file = tmp_path / "stage" / "diagram.dot"
    dot_file.write_text("digraph { a }\n")
    svg = tmp_path / "stage" / "diagram.svg"
    return render_svg(dot_file, svg, tmp_path / "out"), svg


def test_graph_without_dot_says_how_to_render_it(tmp_path, monkeypatch):
    note, svg = _render(tmp_path, monkeypatch, None)
    out = tmp_path / "out"
    assert note == (f"graphviz 'dot' is not on PATH: wrote the diagram as {out / 'diagram.dot'} "
                    f"instead of an SVG (render it with: dot -Tsvg {out / 'diagram.dot'} -o "
                    f"{out / 'diagram.svg'})")
    assert not svg.exists()


def test_graph_when_dot_fails(tmp_path, monkeypatch):
    note, svg = _render(tmp_path, monkeypatch,
                        'echo "dot: out of memory" >&2\necho partial > "$4"\nexit 3\n')
    assert "failed: dot: out of memory" in note
    assert not svg.exists()  # no half-written SVG


def test_graph_calls_dot_tsvg(tmp_path, monkeypatch):
    # a stand-in for graphviz that records its arguments and writes a tiny SVG
    note, svg = _render(tmp_path, monkeypatch,
                        'echo "$@" > "$(dirname "$0")/args"\n'
                        'while [ $# -gt 0 ]; do [ "$1" = -o ] && out="$2"; shift; done\n'
                        'echo "<svg/>" > "$out"\n')
    assert note == ""
    args = (tmp_path / "bin" / "args").read_text().split()
    assert args[0] == "-Tsvg" and args[1].endswith("diagram.dot")
    assert svg.read_text().strip() == "<svg/>"


# -- bad input ------------------------------------------------------------------------------
GOOD = "start: {direction: [-1, 1, 1]}\ngoal: {direction: [-1, -1, 1]}\n"
BAD_FILES = {
    # case: (yaml text, substrings the message must contain)
    "unknown_key": (GOOD + "tasks:\n  attractor: {stifness: 10.0}\n",
                    ["tasks.attractor.stifness", "unknown key"]),
    "wrong_type": (GOOD + "sphere: {radius: big}\n", ["sphere.radius", "expected a number"]),
    "missing_required": ("start: {direction: [-1, 1, 1]}\n", ["goal", "missing required"]),
    "sphere_radius": (GOOD + "sphere: {radius: 0}\n", ["sphere.radius", "must be positive"]),
    "sphere_center_nan": (GOOD + "sphere: {center: [.nan, 0.0, 0.5]}\n",
                          ["sphere.center", "must be finite"]),
    "obstacle_radius": (GOOD + "obstacles:\n  - center: {direction: [-1, 0, 1.1]}\n"
                        "    radius: -0.05\n", ["obstacles[0].radius", "must be positive"]),
    "gain": (GOOD + "tasks:\n  attractor: {stiffness: 0}\n",
             ["tasks.attractor.stiffness", "must be positive"]),
    "period": ("control_period: -0.001\n" + GOOD, ["control_period", "must be positive"]),
    "covers_goal": (GOOD + "obstacles:\n  - center: {direction: [-1, -1, 1.05]}\n"
                    "    radius: 0.05\n", ["obstacles[0]", "covers the goal"]),
    "covers_start": (GOOD + "obstacles:\n  - center: {direction: [-1, 1, 1]}\n"
                     "    radius: 0.05\n", ["obstacles[0]", "covers the start"]),
    "goal_off_sphere": ("start: {direction: [-1, 1, 1]}\ngoal: {point: [0.5, -0.2, 0.7]}\n",
                        ["goal.point", "off the sphere"]),
    "ik_unreachable": ("sphere: {center: [2.5, 0.0, 0.5], radius: 0.3}\n" + GOOD,
                       ["start", "inverse kinematics cannot reach"]),
    "yaml_syntax": ("start: [1, 2\n", ["not valid YAML"]),
    "tool_frame": (GOOD + "robot: {tool_frame: nope}\n", ["robot.tool_frame", "'nope'"]),
    "base_frame": (GOOD + "robot: {base_frame: nope}\n", ["robot.base_frame", "'nope'"]),
    "osqp_option": (GOOD + "qp: {osqp: {bogus_option: 1}}\n", ["qp.osqp", "bogus_option"]),
    "osqp_value": (GOOD + "qp: {osqp: {adaptive_rho_tolerance: 0.5}}\n",
                   ["qp.osqp", "OSQP cannot solve"]),
    "osqp_integer": (GOOD + "qp: {osqp: {max_iter: 2.5}}\n",
                     ["qp.osqp.max_iter", "must be an integer", "2.5"]),
    "osqp_integer_inf": (GOOD + "qp: {osqp: {scaling: .inf}}\n",
                         ["qp.osqp.scaling", "must be an integer", "inf"]),
    "torque_too_low": (GOOD + "qp: {torque_scale: 0.1}\n", ["qp.torque_scale", "gravity"]),
    "tracked_node": (GOOD + "qp: {tracked_node: s2}\n", ["qp.tracked_node", "'s2'"]),
    "tracked_node_unknown": (GOOD + "qp: {tracked_node: nowhere}\n",
                             ["qp.tracked_node", "'nowhere'"]),
}


def _bad_cases(tmp: Path) -> dict:
    """case -> (argv, env or None, substrings, multi-line message allowed)."""
    cases = {}
    for name, (text, words) in BAD_FILES.items():
        f = tmp / f"{name}.yaml"
        f.write_text(text)
        cases[name] = (["simulate", f, "--duration", "0.1", "--out", tmp / f"out_{name}"],
                       None, [f.name, *words], name == "yaml_syntax")
    (tmp / "a_file").write_text("x")
    models = tmp / "no_models"
    models.mkdir()
    cases.update({
        "missing_file": (["simulate", tmp / "nope.yaml", "--out", tmp / "out_missing_file"],
                         None, ["nope.yaml", "no such file"], False),
        "out_under_a_file": (["simulate", PAPER, "--out", tmp / "a_file" / "out"], None,
                             ["--out", "is not a folder"], False),
        "out_is_a_file": (["simulate", PAPER, "--out", tmp / "a_file"], None,
                          ["--out", "not a folder"], False),
        "out_unwritable": (["simulate", PAPER, "--out", "/proc/drake_pbds_out"], None,
                           ["--out /proc/drake_pbds_out", "cannot write"], False),
        "json_unwritable": (["simulate", PAPER, "--json", "/proc/m.json",
                             "--out", tmp / "out_json"], None, ["--json", "cannot write"], False),
        "models_dir": (["simulate", PAPER, "--out", tmp / "out_models"],
                       {"DRAKE_PBDS_MODELS_DIR": str(models)},
                       [PAPER.name, "DRAKE_PBDS_MODELS_DIR", "no package.xml"], False),
        "bad_duration": (["simulate", PAPER, "--duration", "-1", "--out", tmp / "out_dur"],
                         None, ["--duration", "positive"], False),
        "ds_unknown_key": (["ds", tmp / "unknown_key.yaml", "--out", tmp / "out_ds"], None,
                           ["unknown_key.yaml", "tasks.attractor.stifness"], False),
        "graph_ik": (["graph", tmp / "ik_unreachable.yaml", "--out", tmp / "out_graph"], None,
                     ["ik_unreachable.yaml", "inverse kinematics"], False),
    })
    return cases


BAD_CASES = [*BAD_FILES, "missing_file", "out_under_a_file", "out_is_a_file", "out_unwritable",
             "json_unwritable", "models_dir", "bad_duration", "ds_unknown_key", "graph_ik"]


def test_bad_cases_are_all_checked(tmp_path):
    assert sorted(_bad_cases(tmp_path)) == sorted(BAD_CASES)


def _check_one_clear_error(res, tmp: Path, argv, words, multiline) -> None:
    assert res.returncode == 2, (res.stdout, res.stderr)
    assert res.stderr.startswith("error: "), res.stderr
    assert "Traceback" not in res.stderr
    if not multiline:
        assert len(res.stderr.strip().splitlines()) == 1, res.stderr
    for w in words:
        assert w in res.stderr, (w, res.stderr)
    assert res.stdout == ""
    # nothing written: the output folder was never created, no staging left
    out = Path(argv[argv.index("--out") + 1]) if "--out" in argv else None
    if out is not None and out.parent == tmp and out.name.startswith("out_"):
        assert not out.exists(), f"{out} was created"
    assert not list(tmp.glob(".drake-pbds-*"))


@pytest.mark.parametrize("case", BAD_CASES)
def test_bad_input_is_one_clear_error(tmp_path, capfd, monkeypatch, case):
    argv, env, words, multiline = _bad_cases(tmp_path)[case]
    for name, value in (env or {}).items():
        monkeypatch.setenv(name, value)
    _check_one_clear_error(run_main(capfd, *argv), tmp_path, argv, words, multiline)


@pytest.mark.slow
def test_bad_input_is_one_clear_error_from_a_fresh_process(tmp_path):
    """The same contract through ``python -m drake_pbds.commands.cli``."""
    argv, _, words, multiline = _bad_cases(tmp_path)["unknown_key"]
    _check_one_clear_error(run_cli(*argv), tmp_path, argv, words, multiline)


# -- benchmark / campaign dispatch -----------------------------------------------------------
def test_help_lists_every_command():
    res = run_cli("--help")
    assert res.returncode == 0
    for cmd in ("simulate", "ds", "graph", "benchmark", "campaign"):
        assert cmd in res.stdout


@pytest.mark.parametrize("name", ["benchmark", "campaign"])
def test_external_command_gets_its_own_arguments(monkeypatch, name):
    seen = {}
    mod = types.ModuleType(f"drake_pbds.commands.{name}")
    mod.add_arguments = lambda p: (p.add_argument("diagram"), p.add_argument("--runs", type=int))
    mod.run = lambda args: seen.update(vars(args)) or 7
    monkeypatch.setitem(sys.modules, f"drake_pbds.commands.{name}", mod)
    assert cli.main([name, "x.yaml", "--runs", "3"]) == 7
    assert seen == {"diagram": "x.yaml", "runs": 3}


@pytest.mark.slow
@pytest.mark.parametrize("name", ["benchmark", "campaign"])
def test_external_command_help_through_the_real_entry_point(name):
    res = run_cli(name, "--help")
    assert res.returncode == 0, res.stderr
    assert f"drake-pbds {name}" in res.stdout


def test_console_script_entry_point():
    exe = Path(sys.executable).parent / "drake-pbds"
    if not exe.exists():
        pytest.skip("drake-pbds console script not installed in this environment")
    res = subprocess.run([exe, "--version"], capture_output=True, text=True, env=cli_env())
    assert res.returncode == 0 and res.stdout.startswith("drake-pbds ")


# -- output folder handling (in process) ---------------------------------------------------
def test_output_dir_commit_replaces_and_discard_leaves_nothing(tmp_path):
    out = tmp_path / "a" / "b"
    d = cli.OutputDir(out)
    assert not out.exists()                     # checking creates nothing
    (d.stage() / "x.txt").write_text("new")
    d.commit()
    assert (out / "x.txt").read_text() == "new"
    d2 = cli.OutputDir(out)
    (d2.stage() / "x.txt").write_text("newer")
    d2.discard()
    assert (out / "x.txt").read_text() == "new"
    assert [p.name for p in out.iterdir()] == ["x.txt"]
    assert not list(tmp_path.rglob(".drake-pbds-*"))


# -- command-line conventions -------------------------------------------------------------------
@pytest.mark.slow
def test_json_dash_is_pure_json_with_provenance_and_no_recording(tmp_path):
    out = tmp_path / "o"
    res = run_cli("simulate", PAPER, "--duration", "0.2", "--out", out, "--json", "-",
                  "--no-recording")
    assert res.returncode == 0, res.stderr
    metrics = json.loads(res.stdout)  # nothing else on stdout
    assert "verdict:" in res.stderr and "tracking_rmse_m.y" in res.stderr
    p = metrics["provenance"]
    assert p["scenario_file"] == str(PAPER.resolve())
    assert p["config"]["sphere"]["radius"] == 0.3 and p["config"]["duration"] == 0.2
    assert p["versions"]["drake"].startswith("1.") and p["versions"]["numpy"]
    assert p["versions"]["drake_pbds"] == drake_pbds.__version__
    if (ROOT / ".git").exists():
        assert re.fullmatch(r"[0-9a-f]{40}", p["git_commit"])
    assert not (out / "meshcat.html").exists() and (out / "metrics.json").is_file()
    assert json.loads((out / "metrics.json").read_text()) == metrics


@pytest.mark.slow
def test_json_file_creates_its_folder(tmp_path):
    target = tmp_path / "new" / "deeper" / "m.json"
    res = run_cli("simulate", PAPER, "--duration", "0.1", "--out", tmp_path / "o", "--json",
                  target, "--no-recording")
    assert res.returncode == 0, res.stderr
    assert json.loads(target.read_text())["duration_s"] == pytest.approx(0.1)


@pytest.mark.slow
def test_sigterm_leaves_no_partial_files_and_exits_2(tmp_path):
    out = tmp_path / "o"
    proc = subprocess.Popen([sys.executable, "-m", "drake_pbds.commands.cli", "simulate", str(PAPER),
                             "--duration", "30", "--out", str(out), "--no-recording"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=cli_env())
    # wait until the run is under way (its progress bar is on stderr)
    buffer = ""
    while "simulated" not in buffer and proc.poll() is None:
        buffer += proc.stderr.read(1)
    proc.send_signal(15)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 2, err[-3000:]  # a signal that escapes the handler: its traceback
    assert (buffer + err).strip().splitlines()[-1].split("\r")[-1].startswith(
        "error: interrupted")
    assert not out.exists()
    assert not list(tmp_path.glob(".drake-pbds-*"))


@pytest.mark.parametrize("command", ["simulate", "ds", "graph", "benchmark", "campaign",
                                     "control", "station"])
def test_every_help_is_complete_plain_text(command, capfd):
    res = run_main(capfd, command, "--help")
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith(f"usage: drake-pbds {command}")
    assert "``" not in res.stdout and ":func:" not in res.stdout
    description = res.stdout.split("\n\n")[1]
    assert len(description) > 40 and description.rstrip().endswith((".", ")")), description
