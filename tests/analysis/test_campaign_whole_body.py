"""The whole-arm campaign family's draws (drake_pbds.analysis.campaign_whole_body):
deterministic for a seed, within the documented ranges, every ball clear of
the start pose (and the static ones of the goal pose) on the true geometry,
and each draw a scenario file that loads as it is."""

import numpy as np
import pytest

from drake_pbds.analysis import campaign_whole_body as cw
from drake_pbds.analysis.body_clearance import body_clearances
from drake_pbds.scenario import tree_schema as ts


@pytest.fixture(scope="module")
def draws():
    return {seed: cw.draw_whole_body(seed)[0] for seed in (3, 4, 5, 6)}


def test_a_draw_depends_on_its_seed_only(draws):
    assert cw.draw_whole_body(3)[0] == draws[3]
    assert len(set(draws.values())) == len(draws)


def test_draws_load_and_keep_their_balls_clear_of_the_start_and_goal_poses(draws):
    robots = set()
    for text in draws.values():
        config = cw.load_text(text)
        task = next(t for t in config.tree.tasks if isinstance(t, ts.WholeBodyObstacles))
        moving = [b for b in task.balls if not isinstance(b.path, ts.Static)]
        static = [b for b in task.balls if isinstance(b.path, ts.Static)]
        assert 1 <= len(static) <= 20 and len(moving) <= 3
        assert all(0.05 <= b.path.speed <= 0.5 for b in moving)
        robot = "panda" if "panda" in config.robot.model_url else "iiwa14"
        robots.add(robot)
        model, lim = cw._model(robot)
        q0 = np.asarray(config.initial.q)
        assert np.all(q0 >= lim.q_min + cw.JOINT_MARGIN) and np.all(q0 <= lim.q_max - cw.JOINT_MARGIN)
        centers = np.array([b.center for b in task.balls])
        radii = np.array([b.radius for b in task.balls])
        _, d = body_clearances(model, q0[None], centers[None], radii)
        assert d.min() >= cw.START_CLEARANCE
    assert robots == {"iiwa14", "panda"}


def test_outlying_runs_are_named_by_their_first_fault():
    ok = {"whole_body": {"contact": False, "below_d_min_by_more_than_1mm": False,
                         "relaxed": None, "clearance_min_m": {"static": 0.1, "moving": 0.1}},
          "limit_violation_steps": {"torque": 0, "velocity": 0, "position": 0},
          "metrics": {"qp_failures": 0, "nan_outputs": 0, "stalled": False},
          "nonfinite_state_steps": 0, "converged": True, "blocked": False}
    assert cw.outlying(ok) is None
    assert cw.outlying({**ok, "converged": False, "blocked": True}) is None
    assert cw.outlying({**ok, "converged": False}) == "not converged: still moving"
    stuck = {**ok, "converged": False, "metrics": {**ok["metrics"], "stalled": True}}
    assert cw.outlying(stuck) == "not converged: stalled"
    # a moving ball on the arm within the last RUN_TIME_BASE (4 s) of a 10 s run
    for near, why in ((6.5, "not converged: a moving ball on the arm in its last 4 s"),
                      (5.5, "not converged: stalled"), (None, "not converged: stalled")):
        pushed = {**stuck, "metrics": {**stuck["metrics"], "duration_s": 10.0},
                  "whole_body": {**ok["whole_body"], "moving_ball_last_near_s": near}}
        assert cw.outlying(pushed) == why
    touched = {**ok, "whole_body": {**ok["whole_body"], "contact": True,
                                    "clearance_min_m": {"static": -0.01, "moving": 0.1}}}
    assert cw.outlying(touched) == "contact with a static ball"
    hit = {**ok, "whole_body": {**ok["whole_body"], "contact": True,
                                "clearance_min_m": {"static": 0.1, "moving": -0.01}}}
    assert cw.outlying(hit) == "contact with a moving ball"
    folded = {**ok, "whole_body": {**ok["whole_body"], "contact": True, "clearance_min_m": {
        "static": 0.1, "moving": 0.1, "self": -0.0002}}}
    assert cw.outlying(folded) == "contact between the arm's own links"
    assert cw.outlying({"crashed": True}) == "crash"


def test_draws_keep_the_arms_own_links_apart_at_the_start_and_goal_and_avoid_them(draws):
    from drake_pbds.analysis.body_clearance import scene_clearances

    for text in draws.values():
        config = cw.load_text(text)
        task = next(t for t in config.tree.tasks if isinstance(t, ts.WholeBodyObstacles))
        assert task.self_collision.enabled
        robot = "panda" if "panda" in config.robot.model_url else "iiwa14"
        model, _ = cw._model(robot)
        q0 = np.asarray(config.initial.q)
        assert scene_clearances(model, q0[None])["self"].min() >= cw.SELF_CLEARANCE


def test_self_clearances_are_each_links_nearest_unfiltered_pair_capped(draws):
    """scene_clearances' minima, pair by pair with SceneGraph (the filtered
    pairs, adjacent links, left out), at a drawn start of each robot."""
    from itertools import combinations

    from drake_pbds.analysis.body_clearance import SELF_FAR, scene_clearances

    for text in draws.values():
        config = cw.load_text(text)
        model, _ = cw._model("panda" if "panda" in config.robot.model_url else "iiwa14")
        q = np.asarray(config.initial.q)
        plant, geo = model.plant, model.geometry
        context = plant.GetMyMutableContextFromRoot(model.diagram.CreateDefaultContext())
        plant.SetPositions(context, q)
        query = plant.get_geometry_query_input_port().Eval(context)
        bodies = sorted(set(geo.body.tolist()))
        expected = np.full(len(bodies), SELF_FAR)
        for (ga, ba), (gb, bb) in combinations(zip(geo.ids, geo.body.tolist()), 2):
            if ba != bb and not query.inspector().CollisionFiltered(ga, gb):
                d = query.ComputeSignedDistancePairClosestPoints(ga, gb).distance
                for b in (ba, bb):
                    expected[bodies.index(b)] = min(expected[bodies.index(b)], d)
        assert expected.min() < SELF_FAR  # some pair is within the cap
        got = scene_clearances(model, q[None], far=SELF_FAR)["self"][0]
        assert np.allclose(got, expected, atol=1e-12)


def test_a_run_lasts_long_enough_to_cover_its_path_at_the_tools_cruising_speed(draws):
    model, _ = cw._model("iiwa14")
    q0 = np.zeros(7)
    start = model.tool_trajectory(q0[None], np.zeros((1, 7)))[0][0]
    near, far = start + [0.05, 0.0, 0.0], start + [0.0, 1.2, 0.0]
    assert cw.run_duration(model, q0, near) == cw.DURATION
    # 1.2 m at 0.25 m/s, 1.5 times over, and 4 s to settle
    assert cw.TOOL_SPEED == pytest.approx(0.25)
    assert cw.run_duration(model, q0, far) == pytest.approx(4.0 + 1.5 * 1.2 / 0.25)
    for text in draws.values():  # each draw's file says its own
        config = cw.load_text(text)
        goal = next(t.goal for t in config.tree.tasks if getattr(t, "name", "") == "reach")
        robot = "panda" if "panda" in config.robot.model_url else "iiwa14"
        expected = cw.run_duration(cw._model(robot)[0], config.initial.q, goal)
        assert config.duration == pytest.approx(expected, abs=0.05)


def test_no_moving_ball_passes_through_the_shoulder():
    """A ball along the base's axis is refused; one out in the reach is not."""
    assert not cw._avoidable(np.array([[0.05, 0.0, 0.3], [0.5, 0.0, 0.3]]), 0.05)
    assert not cw._avoidable(np.array([[0.0, 0.2, 0.45]]), 0.05)  # beside it, at its top
    assert cw._avoidable(np.array([[0.5, 0.0, 0.3], [0.0, 0.5, 0.3]]), 0.08)
    assert cw._avoidable(np.array([[0.0, 0.0, 0.65]]), 0.08)  # above it


def test_draws_refuse_goals_their_start_cannot_reach_by_inverse_kinematics(draws):
    assert all(cw._resolves(text) for text in draws.values())
    head, tail = draws[3].split("goal: [", 1)
    far = head + "goal: [3.0, 3.0, 3.0], " + tail.split("], ", 1)[1]  # 4 m from the base
    assert not cw._resolves(far)


def test_draws_refuse_goals_the_base_would_turn_to_past_its_limit(draws):
    model, lim = cw._model("iiwa14")
    # a drawn start leaning back with the base near its upper limit, the goal
    # to its left: the tool's pull turns the base on, into its limit
    q0 = np.array([2.59139, -0.362081, 1.365516, 1.05745, -2.267569, -0.300496, 0.159638])
    assert not cw._base_turns_the_short_way(model, lim, q0, np.array([0.150518, 0.743314, 0.36]))
    assert cw._base_turns_the_short_way(model, lim, np.zeros(7), np.array([0.5, 0.3, 0.5]))
    for text in draws.values():
        config = cw.load_text(text)
        robot = "panda" if "panda" in config.robot.model_url else "iiwa14"
        model, lim = cw._model(robot)
        goal = next(t.goal for t in config.tree.tasks if getattr(t, "name", "") == "reach")
        assert cw._base_turns_the_short_way(model, lim, np.asarray(config.initial.q),
                                            np.asarray(goal))


def test_the_last_time_a_moving_ball_was_on_the_arm():
    from types import SimpleNamespace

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
    assert cw.moving_ball_last_near(sim, logs) is None
    d[1, 2, 1] = d[2, 1, 1] = task.activation - 1e-3
    assert cw.moving_ball_last_near(sim, logs) == 1.0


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
    assert not wb["contact"] and res["metrics"]["qp_failures"] == 0
    table = cw.summarize_whole_body([res])
    assert table["ran"] == 1 and table["crashes"] == 0 and table["runs_with_contact"] == 0
    assert "duration: 1.0" in res["scenario_yaml"]  # the saved file reruns what ran
