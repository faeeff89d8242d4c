"""Versions of drake_pbds measured against each other (``benchmark --compare``).

Each version is a folder holding ``drake_pbds/`` or a git revision of this
checkout (exported with ``git archive``); rounds of the paper's scene
alternate between them (ABBA order), each in a subprocess running the
version's own worker (:func:`worker_of`) with PYTHONPATH at its tree, and
every figure's median over the rounds is taken per version (:func:`median`).
"""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
import tarfile
from pathlib import Path

import numpy as np

from drake_pbds.scenario.errors import UserError

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_DIAGRAM = Path("diagrams") / "iiwa_sphere_obstacles.yaml"
# where a tree keeps the worker, newest layout first: analysis/ (measurements
# out of the command), commands/ (the layers), the package's top (before them)
WORKERS = (Path("drake_pbds") / "analysis" / "benchmark.py",
           Path("drake_pbds") / "commands" / "benchmark.py",
           Path("drake_pbds") / "benchmark.py")
OWN_WORKER = Path(__file__).resolve().with_name("benchmark.py")

COMPARED = (  # the table's rows: (label, key path in paper_round's figures)
    ("step median, us", "controller_step_us.median"),
    ("step p99, us", "controller_step_us.p99"),
    ("step p99.9, us", "controller_step_us.p99_9"),
    ("step max, us", "controller_step_us.max"),
    ("steps > 1 ms per 10k", "controller_step_us.over_1ms_per_10k"),
    ("PBDS, us", "pbds_us"),
    ("QP update, us", "qp_update_us"),
    ("OSQP solve, us", "qp_solve_us"),
    ("loop per step, us", "loop_step_us"),
    ("loop step max, us", "loop_jitter_us.max"),
    ("loop steps > 1 ms per 10k", "loop_jitter_us.over_1ms_per_10k"),
    ("real-time factor", "realtime_factor"),
    ("ratio to the C++ baseline", "baseline_ratio"),
    ("Python calls per step", "python_calls_per_step"),
)


def version_tree(version: str, dest: Path) -> tuple[Path, str]:
    """The source tree of a --compare version and what it is: a folder
    holding drake_pbds/, else a git revision of this checkout exported
    into ``dest``."""
    folder = Path(version)
    if (folder / "drake_pbds" / "__init__.py").is_file():
        return folder.resolve(), str(folder.resolve())
    git = ["git", "-C", str(ROOT)]
    rev = subprocess.run(git + ["rev-parse", "--verify", "--quiet", f"{version}^{{commit}}"],
                         capture_output=True, text=True)
    if rev.returncode:
        raise UserError(f"--compare {version}: neither a folder holding drake_pbds/ nor a git "
                       f"revision of {ROOT}")
    sha = rev.stdout.strip()
    archive = subprocess.run(git + ["archive", "--format=tar", sha], capture_output=True,
                             check=True)
    dest.mkdir(parents=True)
    with tarfile.open(fileobj=io.BytesIO(archive.stdout)) as tar:
        tar.extractall(dest, filter="data")
    return dest, f"{version} = {sha[:10]}"


def versions(names: list[str], diagram: str | None, tmp: Path) -> list[dict]:
    """The versions to compare: {version, tree, diagram, rounds: []}, the
    diagram ``diagram`` or each tree's own copy of the paper's scenario."""
    out = []
    for i, name in enumerate(names):
        tree, what = version_tree(name, tmp / f"v{i}")
        path = Path(diagram).resolve() if diagram else tree / DEFAULT_DIAGRAM
        out.append({"version": what, "tree": tree, "diagram": path, "rounds": []})
    return out


def worker_of(tree: Path) -> Path:
    """The round worker of a version's tree (:data:`WORKERS`, else this
    version's own)."""
    return next((tree / w for w in WORKERS if (tree / w).is_file()), OWN_WORKER)


def round_in(tree: Path, diagram: Path, steps: int, call_steps: int, whole_body_steps: int,
             out: Path) -> dict:
    """A paper round (and, with ``whole_body_steps`` > 0, the whole-body
    table) in a subprocess importing ``tree``'s drake_pbds."""
    res = subprocess.run([sys.executable, "-P", str(worker_of(tree)), str(diagram), str(steps),
                          str(call_steps), str(whole_body_steps), str(out)],
                         env={**os.environ, "PYTHONPATH": str(tree)},
                         capture_output=True, text=True)
    if res.returncode:
        raise UserError(f"--compare: the round in {tree} failed:\n{res.stderr.strip()[-3000:]}")
    got = json.loads(out.read_text())
    if not Path(got["drake_pbds"]).resolve().is_relative_to(tree):
        raise UserError(f"--compare: the round in {tree} imported {got['drake_pbds']}")
    return got["round"]


def interleaved(versions: list[dict], rounds: int):
    """(round number, version) in ABBA order: forwards, backwards, ..."""
    for r in range(rounds):
        for v in versions if r % 2 == 0 else versions[::-1]:
            yield r, v


def median(rounds: list):
    """The median over rounds of every figure of a (nested) figures dict."""
    if isinstance(rounds[0], dict):
        return {k: median([r[k] for r in rounds]) for k in rounds[0]}
    if isinstance(rounds[0], list):  # e.g. the whole-body table: cell by cell
        return [median([r[i] for r in rounds]) for i in range(len(rounds[0]))]
    return float(np.median(rounds))


def figure(figures: dict, path: str) -> float:
    """The figure at a dotted key path of a figures dict."""
    for part in path.split("."):
        figures = figures[part]
    return figures
