"""The whole-arm campaign's runs (drake_pbds.analysis.campaign_whole_body_runs):
the failure kinds, when a moving ball was last on the arm, a run a moving
ball kept from settling run again longer, and one run end to end."""

from types import SimpleNamespace

import numpy as np
import pytest

from drake_pbds.analysis import campaign_whole_body as cw
from drake_pbds.analysis import campaign_whole_body_runs as runs
from drake_pbds.scenario import tree_schema as ts


def test_outlying_runs_are_named_by_their_first_fault():
    ok = {"whole_body": {"contact": False, "below_d_min_by_more_than_1mm": False,
                         "relaxed": None, "clearance_min_m": {"static": 0.1, "moving": 0.1}},
          "limit_violation_steps": {"torque": 0, "velocity": 0, "position": 0},
          "metrics": {"qp_failures": 0, "nan_outputs": 0, "stalled": False},
          "nonfinite_state_steps": 0, "converged": True, "blocked": False}
    assert runs.outlying(ok) is None
    assert runs.outlying({**ok, "converged": False, "blocked": True}) is None
    assert runs.outlying({**ok, "converged": False}) == "not converged: still moving"
    stuck = {**ok, "converged": False, "metrics": {**ok["metrics"], "stalled": True}}
    assert runs.outlying(stuck) == "not converged: stalled"
    # a moving ball on the arm within the last RUN_TIME_BASE (4 s) of a 10 s run
    for near, why in ((6.5, "not converged: a moving ball on the arm in its last 4 s"),
                      (5.5, "not converged: stalled"), (None, "not converged: stalled")):
        pushed = {**stuck, "metrics": {**stuck["metrics"], "duration_s": 10.0},
                  "whole_body": {**ok["whole_body"], "moving_ball_last_near_s": near}}
        assert runs.outlying(pushed) == why
    cornered = {**stuck, "whole_body": {**ok["whole_body"], "joints_on_limits_at_end": [1, 4]}}
    assert runs.outlying(cornered) == "not converged: joints on their limits"
    touched = {**ok, "whole_body": {**ok["whole_body"], "contact": True,
                                    "clearance_min_m": {"static": -0.01, "moving": 0.1}}}
    assert runs.outlying(touched) == "contact with a static ball"
    hit = {**ok, "whole_body": {**ok["whole_body"], "contact": True,
                                "clearance_min_m": {"static": 0.1, "moving": -0.01}}}
    assert runs.outlying(hit) == "contact with a moving ball"
    folded = {**ok, "whole_body": {**ok["whole_body"], "contact": True, "clearance_min_m": {
        "static": 0.1, "moving": 0.1, "self": -0.0002}}}
    assert runs.outlying(folded) == "contact between the arm's own links"
    assert runs.outlying({"crashed": True}) == "crash"


def test_the_last_time_a_moving_ball_was_on_the_arm():
    text = cw.scenario_text("iiwa14", [0.0] * 7, [0.5, 0.0, 0.5], [((0.5, 0.5, 0.5), 0.05)],
                            [((0.0, 0.6, 0.5), 0.05, "!Circle {center: [0.0, 0.5, 0.5], "
                              "axis: [0, 0, 1], speed: 0.2}")])
    task = next(t for t in cw.load_text(text).tree.tasks
                if isinstance(t, ts.WholeBodyObstacles))
    sim = SimpleNamespace(scene=SimpleNamespace(whole_body=task))
    t = np.arange(5) * 0.5
    d = np.full((5, 3, 2), 1.0)  # (samples, bodies, balls): ball 0 static, ball 1 moving
    d[4, 0, 0] = 0.0  # the static ball near at the end: not a moving one
    logs = {"t": t, "body_clearance": d}
    assert runs.moving_ball_last_near(sim, logs) is None
    d[1, 2, 1] = d[2, 1, 1] = task.activation - 1e-3
    assert runs.moving_ball_last_near(sim, logs) == 1.0


def test_a_run_a_moving_ball_kept_from_settling_is_given_the_time_to_come_back():
    text = cw.scenario_text("iiwa14", [0.0] * 7, [0.5, 0.0, 0.5], [],
                            [((0.0, 0.6, 0.5), 0.05, "!Circle {center: [0.0, 0.5, 0.5], "
                              "axis: [0, 0, 1], speed: 0.2}")])
    config = cw.load_text(text)
    task = next(t for t in config.tree.tasks if isinstance(t, ts.WholeBodyObstacles))
    sim = SimpleNamespace(scene=SimpleNamespace(whole_body=task), config=config)
    t = np.arange(101) * 0.1  # a 10 s run
    d = np.full((101, 3, 1), 1.0)
    ee = np.tile([0.5, 0.0, 0.5], (101, 1))
    ee[70] = [0.5, 0.25, 0.5]  # 0.25 m off the goal when the ball leaves at 7 s
    d[60:71, 1, 0] = 0.0
    logs = {"t": t, "body_clearance": d, "ee_p": ee}
    missed = {"converged": False, "duration_s": 10.0}
    # 4 s to settle after the ball left, plus the path back at 1.5x its time
    expected = 7.0 + cw.RUN_TIME_BASE + cw.RUN_TIME_FACTOR * 0.25 / cw.TOOL_SPEED
    assert runs.settling_duration(sim, logs, missed) == pytest.approx(expected)
    assert runs.settling_duration(sim, logs, {**missed, "converged": True}) is None
    d[:] = 1.0
    d[50, 1, 0] = 0.0  # left at 5 s: it had its 4 s
    assert runs.settling_duration(sim, logs, missed) is None
    # the next duration: in tenths, at most EXTENSION_MAX_S past the first
    assert runs.next_duration(10.0, 10.0, 12.5) == 12.5
    assert runs.next_duration(10.0, 10.0, 12.51) == 12.6
    assert runs.next_duration(20.0, 10.0, 40.0) == 10.0 + cw.EXTENSION_MAX_S
    assert runs.next_duration(10.0 + cw.EXTENSION_MAX_S, 10.0, 40.0) is None
    assert runs.next_duration(10.0, 10.0, None) is None


@pytest.mark.slow
def test_one_short_whole_arm_run_is_measured_and_summarized():
    from drake_pbds.analysis.campaign import run_one

    res = run_one({"index": 0, "seed": 2989689681, "family": "whole_body", "duration": 1.0,
                   "base": ""})
    assert not res["crashed"], res.get("traceback")
    wb = res["whole_body"]
    assert wb["balls"]["moving"] >= 1 and set(wb["clearance_min_m"]) == {"static", "moving",
                                                                         "self"}
    assert wb["moving_ball_last_near_s"] is None or 0.0 <= wb["moving_ball_last_near_s"] <= 1.0
    assert wb["extended_s"] == 0.0 and wb["joints_on_limits_at_end"] == []  # 1 s: far from them
    assert not wb["contact"] and res["metrics"]["qp_failures"] == 0
    table = runs.summarize_whole_body([res])
    assert table["ran"] == 1 and table["crashes"] == 0 and table["runs_with_contact"] == 0
    assert "duration: 1.0" in res["scenario_yaml"]  # the saved file reruns what ran


def test_a_goal_reached_counts_as_open_even_with_a_ball_near_it():
    def run(converged, blocked):
        return {"index": 0, "seed": 0, "converged": converged, "blocked": blocked,
                "whole_body": {"contact": False, "below_d_min_by_more_than_1mm": False,
                               "relaxed": None, "robot": "iiwa14", "clearance_relaxed_steps": 0,
                               "clearance_min_m": {"static": 0.1, "moving": None,
                                                   "self": 0.05}},
                "limit_violation_steps": {"torque": 0, "velocity": 0, "position": 0},
                "metrics": {"qp_failures": 0, "nan_outputs": 0, "stalled": False,
                            "time_to_goal_s": 1.0, "duration_s": 8.0},
                "nonfinite_state_steps": 0}

    table = runs.summarize_whole_body([run(True, True), run(True, False), run(False, True),
                                       run(False, False)])
    assert table["goals_blocked_at_end"] == 1  # only the one not reached
    assert table["converged_fraction_open_goals"] == pytest.approx(2 / 3)
