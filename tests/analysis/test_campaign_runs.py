"""A campaign's draws (drake_pbds.analysis.campaign_draws), its runs, engines
and summary (drake_pbds.analysis.campaign): the rejection rules, the seeds,
the counts, a dying worker, Ray against the local engine."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from drake_pbds.analysis import campaign
from drake_pbds.analysis import campaign_draws as draws
from drake_pbds.scenario.config import validate
from drake_pbds.scenario.sphere_scene import geometry

BASE = str(draws.DEFAULT_SCENARIO)


def _angle(a, b) -> float:
    return float(np.arctan2(np.linalg.norm(np.cross(a, b)), a @ b))


def _comparable(res: dict) -> dict:
    out = {k: v for k, v in res.items() if k not in ("wall_s",)}
    return json.loads(json.dumps(out))


def test_draws_respect_the_rejection_rules():
    space = draws.Space()
    base, plant, limits = draws.base_scenario(BASE)
    ctx = plant.CreateDefaultContext()
    frame = plant.GetFrameByName(base.robot.tool_frame)
    counts = set()
    for i in range(16):
        seed = draws.run_seed(7, i)
        config, rejected = draws.draw_scenario(BASE, seed, space)
        validate(config)
        geo = geometry(config)
        c, r = geo.sphere.center, geo.sphere.radius
        s, g = (geo.start - c) / r, (geo.goal - c) / r
        for d in (s, g):
            assert d[0] <= space.x_max + 1e-12 and d[2] >= space.z_min - 1e-12
        assert r * _angle(s, g) >= space.min_start_goal
        k = len(geo.obstacle_radii)
        counts.add(k)
        assert space.obstacles[0] <= k <= space.obstacles[1]
        dirs = (geo.obstacle_centers - c) / r
        for j in range(k):
            lo, hi = space.obstacle_radius
            assert lo <= geo.obstacle_radii[j] <= hi
            for p in (s, g):
                assert r * _angle(dirs[j], p) - geo.obstacle_radii[j] >= space.point_clearance
            for j2 in range(j):
                gap = r * _angle(dirs[j], dirs[j2]) - geo.obstacle_radii[j] - geo.obstacle_radii[j2]
                assert gap >= space.obstacle_gap
        # the initial joints put the tool point on the start, its z-axis at the centre
        q0 = np.asarray(config.initial.q)
        assert np.min(np.minimum(q0 - limits.q_min, limits.q_max - q0)) >= space.joint_margin
        plant.SetPositions(ctx, q0)
        X = frame.CalcPoseInWorld(ctx)
        tool = X.translation() + X.rotation().matrix() @ np.asarray(base.robot.tool_offset)
        assert np.linalg.norm(tool - geo.start) < 1e-5
        inward = (c - geo.start) / r
        assert X.rotation().matrix()[:, 2] @ inward > np.cos(1e-3)
        if i < 5:  # the same seed, the same draw
            again, _ = draws.draw_scenario(BASE, seed, space)
            assert draws.describe(again) == draws.describe(config)
    assert len(counts) >= 4  # obstacle counts are not biased towards few


def test_run_seeds_are_distinct_and_reproducible():
    seeds = [draws.run_seed(1, i) for i in range(200)]
    assert len(set(seeds)) == 200
    assert seeds == [draws.run_seed(1, i) for i in range(200)]
    assert not set(seeds) & {draws.run_seed(2, i) for i in range(200)}


def test_summary_counts():
    def res(i, converged, clearance, viol=0, fb=0, nan=0, crashed=False):
        if crashed:
            return {"index": i, "seed": i, "converged": False, "crashed": True,
                    "reason": "crash: X"}
        return {"index": i, "seed": i, "converged": converged, "crashed": False,
                "reason": None if converged else "not converged: y",
                "scenario": {"obstacles": [{}] * 2},
                "limit_violation_steps": {"torque": viol, "velocity": 0, "position": 0},
                "nonfinite_state_steps": 0, "obstacle_penetration": clearance < 0,
                "metrics": {"obstacle_clearance_min_m": clearance, "qp_failures": fb,
                            "nan_outputs": nan, "invalid_states": 0, "torque_ratio_max": 0.5,
                            "velocity_ratio_max": 0.5, "joint_limit_margin_min_rad": 0.1,
                            "sphere_deviation_max_m": 0.0, "goal_distance_final_m": 0.001,
                            "tracking_rmse_m": {"x": 0.0, "y": 0.0, "z": 0.0},
                            "time_to_goal_s": 1.0 if converged else None,
                            "reference": {"converged": True}}}
    s = campaign.summarize([res(0, True, 0.02), res(1, False, -0.001, viol=3, fb=2),
                            res(2, True, 0.01, fb=1, nan=4), res(3, False, 0, crashed=True)])
    assert s["runs"] == 4 and s["converged_fraction"] == 0.5
    assert s["obstacle_clearance_min_m"] == -0.001 and s["obstacle_penetrations"] == 1
    assert s["limit_violations"] == 1 and s["qp_fallbacks"] == 3 and s["nan_outputs"] == 4
    assert s["crashes"] == 1
    assert [(f["seed"], f["reason"]) for f in s["failures"]] == [(1, "not converged: y"),
                                                                  (3, "crash: X")]


def die_on_odd(job):
    """A runner whose process dies for odd run indices (in a worker)."""
    if job["index"] % 2:
        os._exit(3)
    return campaign.run_one(job)


@pytest.mark.slow
@pytest.mark.heavy
def test_a_dying_worker_is_a_crash_of_its_run_only():
    results = campaign.run_campaign(3, 2, BASE, 0.05, workers=2, runner=die_on_odd)
    assert [r["crashed"] for r in results] == [False, True, False]
    assert results[1]["reason"] == "crash: the worker process died"
    assert "metrics" in results[0] and "metrics" in results[2]


@pytest.mark.slow
def test_a_base_with_fixed_joints_still_starts_each_run_at_its_drawn_start(tmp_path):
    base, plant, _ = draws.base_scenario(BASE)
    fixed = tmp_path / "fixed_joints.yaml"
    q_base = [0.1, 0.5, 0.0, -1.2, 0.0, 1.0, 0.0]
    fixed.write_text(Path(BASE).read_text() + f"initial: {{q: {q_base}}}\n")
    config, _ = draws.draw_scenario(str(fixed), draws.run_seed(3, 0))
    geo = geometry(config)
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, np.asarray(config.initial.q))
    X = plant.GetFrameByName(base.robot.tool_frame).CalcPoseInWorld(ctx)
    tool = X.translation() + X.rotation().matrix() @ np.asarray(base.robot.tool_offset)
    assert np.linalg.norm(tool - geo.start) < 1e-5


@pytest.mark.slow
@pytest.mark.heavy
def test_the_ray_engine_gives_the_local_engine_s_runs():
    """The same seed on a local Ray instance (2 CPUs, nothing beyond this
    machine) and in this process: identical per-run results."""
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        on_ray = campaign.run_campaign_ray(3, 5, BASE, 0.3, progress=False)
    finally:
        ray.shutdown()
    here = campaign.run_campaign(3, 5, BASE, 0.3, workers=0)
    assert [_comparable(r) for r in on_ray] == [_comparable(r) for r in here]
    assert all(not r["crashed"] for r in on_ray)
