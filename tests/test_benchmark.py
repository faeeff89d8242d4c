"""The benchmark command runs end to end and reports every figure issue 5
asks for (values are machine-dependent: only their sanity is checked)."""

import json
import subprocess
import sys
from pathlib import Path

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
    assert r["realtime_factor"] > 0 and r["baseline_step_us"] > 0
    assert r["baseline_ratio"] == r["loop_step_us"] / r["baseline_step_us"]
    assert set(r["obstacle_scaling"]) == {"1", "5", "20", "50"}
    assert all(v > 0 for v in r["obstacle_scaling"].values())
    assert "per_obstacle_us" in r
    for line in ("controller step", "baseline", "obstacle scaling"):
        assert line in res.stdout
