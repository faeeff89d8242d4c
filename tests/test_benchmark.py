"""The benchmark command runs end to end and reports every figure (the
values are the machine's: nothing is asserted about them)."""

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


@pytest.mark.slow
def test_benchmark_writes_all_figures(tmp_path):
    out = tmp_path / "bench.json"
    res = subprocess.run([sys.executable, "-m", "drake_pbds.cli", "benchmark", "--steps", "200",
                          "--scaling-steps", "50", "--json", str(out)],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    r = json.loads(out.read_text())
    figures = ["pbds_us", "qp_update_us", "qp_solve_us", "system_overhead_us", "loop_step_us",
               "realtime_factor", "baseline_step_us", "baseline_ratio", "per_obstacle_us"]
    for key in figures + [f"controller_step_us.{k}" for k in ("median", "p99", "max")] + [
            f"obstacle_scaling.{n}" for n in OBSTACLE_COUNTS]:
        value = r
        for part in key.split("."):
            value = value[part]
        assert np.isfinite(value), key
    assert r["steps"] == 200
    for line in ("controller step", "baseline", "obstacle scaling"):
        assert line in res.stdout


def test_scaling_scenarios_have_the_asked_obstacle_count_and_stay_valid():
    config = load_scenario(DEFAULT_DIAGRAM)
    for count in OBSTACLE_COUNTS:
        c = _with_obstacles(config, count)
        validate(c)  # no obstacle covers the start or the goal
        assert len(geometry(c).obstacle_radii) == count
    assert len(config.obstacles) == 1  # the paper's scenario itself is not changed
