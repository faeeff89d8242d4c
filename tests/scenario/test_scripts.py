"""The example programs in scripts/ run (on a short duration), and the README
and the Makefile's demo target stay in step with the code."""

from __future__ import annotations

import dataclasses as dc
import os
import re
import subprocess
import sys
import typing
from pathlib import Path

import pytest

from drake_pbds.scenario import config as C

ROOT = Path(__file__).resolve().parents[2]
SHARED_MODELS = ROOT.parent / "shared" / "drake_models"


def env() -> dict:
    e = dict(os.environ)
    if not e.get("DRAKE_PBDS_MODELS_DIR") and SHARED_MODELS.is_dir():
        e["DRAKE_PBDS_MODELS_DIR"] = str(SHARED_MODELS)
    return e


# the arguments a script cannot run without
REQUIRED = {"cell_off_runs.py": (str(ROOT / "diagrams" / "iiwa_moving_box.yaml"), "--off", "world",
                                 "--only-off")}


def run_script(name: str, *args) -> subprocess.CompletedProcess:
    res = subprocess.run([sys.executable, str(ROOT / "scripts" / name), *args],
                         capture_output=True, text=True, env=env(), timeout=120)
    assert res.returncode == 0, res.stderr
    return res


# the scripts with a test of their own below run here in make test-heavy only
OWN_TEST = ("paper_in_python.py", "hand_wired_loop.py", "moving_goal.py")


@pytest.mark.slow
@pytest.mark.parametrize("script", [
    pytest.param(n, marks=pytest.mark.heavy) if n in OWN_TEST else n
    for n in sorted(p.name for p in (ROOT / "scripts").glob("*.py"))])
def test_every_script_runs_and_documents_itself(script):
    """Every example takes --duration and runs (with its required arguments)."""
    run_script(script, *REQUIRED.get(script, ()), "--duration", "0.2")
    assert "--duration" in run_script(script, "--help").stdout


@pytest.mark.slow
def test_paper_in_python():
    out = run_script("paper_in_python.py", "--duration", "0.3").stdout
    assert re.search(r"^duration_s\s+0\.3", out, re.M)
    assert re.search(r"^qp_failures\s+0$", out, re.M)


@pytest.mark.slow
def test_hand_wired_loop():
    out = run_script("hand_wired_loop.py", "--duration", "0.5").stdout
    line = out.strip().splitlines()[-1]
    assert line.startswith("t =  0.50 s")
    off = float(re.search(r"off the sphere ([+-][0-9.]+) mm", line).group(1))
    assert abs(off) < 1.0


@pytest.mark.slow
def test_moving_goal_moves_the_goal():
    out = run_script("moving_goal.py", "--duration", "2", "--period", "3").stdout
    goals = re.findall(r"goal \[([^\]]+)\]", out)
    assert len(goals) == 2 and goals[0] != goals[-1]


# -- README and Makefile ----------------------------------------------------------------
LEAVES = (C.GainConfig, C.AttractorConfig, C.BarrierConfig, C.SpherePoint)


def config_keys(cls=C.ScenarioConfig, prefix: str = "") -> list[str]:
    """Every key path of the YAML schema (gain/barrier/point groups as one key)."""
    keys = []
    hints = typing.get_type_hints(cls)
    for f in dc.fields(cls):
        t = hints[f.name]
        options = [a for a in typing.get_args(t) if a is not type(None)]
        if f.name in C.SPHERE_KEYS and len(options) == 1:
            t = options[0]  # the sphere scene's keys: None when the file leaves them out
        if dc.is_dataclass(t) and t not in LEAVES:
            keys += config_keys(t, f"{prefix}{f.name}.")
        else:
            keys.append(prefix + f.name)
        if typing.get_origin(t) is list and dc.is_dataclass(typing.get_args(t)[0]):
            keys += config_keys(typing.get_args(t)[0], f"{prefix}{f.name}[i].")
    return keys


def test_readme_documents_every_config_key():
    readme = (ROOT / "README.md").read_text()
    missing = [k for k in config_keys() if f"`{k}`" not in readme]
    for cls in LEAVES:
        missing += [f"{cls.__name__}.{f.name}" for f in dc.fields(cls)
                    if f"`{f.name}`" not in readme]
    assert not missing, f"README.md lacks these ScenarioConfig keys: {missing}"


def test_readme_documents_every_tree_map_and_task():
    """Each manifold, map and task of a declared tree has its row in the
    README's tables, which names every one of its parameters."""
    from drake_pbds.scenario import tree_schema as ts

    lines = (ROOT / "README.md").read_text().splitlines()
    missing = []
    for union in (ts.ManifoldConfig, ts.MapConfig, ts.TaskConfig):
        for cls in typing.get_args(union):
            rows = [line for line in lines if line.startswith(f"| `!{cls.__name__}` |")]
            if not rows:
                missing.append(f"!{cls.__name__}")
                continue
            missing += [f"!{cls.__name__}.{f.name}" for f in dc.fields(cls)
                        if f.name not in ("name", "node") and f"`{f.name}`" not in rows[0]]
    assert not missing, f"README.md's task-tree tables lack: {missing}"


@pytest.mark.slow  # runs make, which probes the Pythons on PATH
def test_readme_quickstart_and_makefile_demo():
    readme = (ROOT / "README.md").read_text()
    assert "make demo" in readme and "make test" in readme
    assert "DRAKE_PBDS_MODELS_DIR" in readme
    env = {k: v for k, v in os.environ.items() if k not in ("DRAKE_PBDS_MODELS_DIR", "MPLBACKEND")}
    dry = subprocess.run(["make", "-n", "-p", "demo"], cwd=ROOT, env=env, capture_output=True,
                         text=True, check=True).stdout
    assert "drake-pbds simulate diagrams/iiwa_sphere_obstacles.yaml --out out" in dry
    assert "drake-pbds ds " in dry and "drake-pbds graph " in dry
    assert "MPLBACKEND ?= Agg" in dry or "MPLBACKEND = Agg" in dry
    shared = ROOT.parent / "shared" / "drake_models"
    if shared.is_dir():  # offline by default, as .ci/run
        assert f"DRAKE_PBDS_MODELS_DIR := {shared}" in dry


def test_readme_pictures_exist():
    """Every picture the README links to is in the repository."""
    readme = (ROOT / "README.md").read_text()
    pictures = [link.split("#")[0] for link in re.findall(r"\]\((docs/[^)]+)\)", readme)]
    assert pictures
    for picture in pictures:
        assert (ROOT / picture).is_file(), picture
