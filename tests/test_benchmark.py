"""The benchmark command runs end to end and reports every figure issue 5
asks for (values are machine-dependent: only their sanity is checked)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from drake_pbds.benchmark import DEFAULT_DIAGRAM, OBSTACLE_COUNTS, _with_obstacles
from drake_pbds.config import load_scenario, validate
from drake_pbds.scenario import geometry

ROOT = Path(__file__).resolve().parents[1]


def test_benchmark_writes_all_figures(tmp_path):
    out = tmp_path / "bench.json"
    res = subprocess.run([sys.executable, "-m", "drake_pbds.cli", "benchmark", "--steps", "200",
                          "--scaling-steps", "50", "--json", str(out)],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    r = json.loads(out.read_text())
    step = r["controller_step_us"]
    assert 0 < step["median"] <= step["p99"] <= step["max"]
    parts = r["pbds_us"] + r["qp_update_us"] + r["qp_solve_us"]
    assert 0 < parts <= step["max"]
    assert r["steps"] == 200
    assert r["realtime_factor"] > 0 and r["baseline_step_us"] > 0
    assert r["baseline_ratio"] == r["loop_step_us"] / r["baseline_step_us"]
    assert set(r["obstacle_scaling"]) == {"1", "5", "20", "50"}
    assert all(v > 0 for v in r["obstacle_scaling"].values())
    # the growth per obstacle is the least-squares slope of the reported medians
    counts = [int(k) for k in r["obstacle_scaling"]]
    slope = np.polyfit(counts, list(r["obstacle_scaling"].values()), 1)[0]
    assert r["per_obstacle_us"] == pytest.approx(slope, rel=1e-9, abs=1e-9)
    for line in ("controller step", "baseline", "obstacle scaling"):
        assert line in res.stdout


def test_scaling_scenarios_have_the_asked_obstacle_count_and_stay_valid():
    config = load_scenario(DEFAULT_DIAGRAM)
    for count in OBSTACLE_COUNTS:
        c = _with_obstacles(config, count)
        validate(c)  # no obstacle covers the start or the goal
        assert len(geometry(c).obstacle_radii) == count
    assert len(config.obstacles) == 1  # the paper's scenario itself is not changed
