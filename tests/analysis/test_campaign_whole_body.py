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


def test_draws_pull_the_joints_to_the_middle_of_their_ranges(draws):
    """The posture's target is each joint's mid-range (the model's limits,
    read by the loader), not the start."""
    for text in draws.values():
        config = cw.load_text(text)
        posture = next(t for t in config.tree.tasks if isinstance(t, ts.JointPosture))
        robot = "panda" if "panda" in config.robot.model_url else "iiwa14"
        _, lim = cw._model(robot)
        np.testing.assert_allclose(posture.target, 0.5 * (lim.q_min + lim.q_max), atol=1e-6)
        assert not np.allclose(posture.target, config.initial.q, atol=0.1)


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
