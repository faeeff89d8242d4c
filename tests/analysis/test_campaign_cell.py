"""The cell campaign family's draws (drake_pbds.analysis.campaign_cell):
deterministic for a seed; the fixture placed within its ranges by model
directives; the start and goal poses clear of the cell, measured here
directly with SceneGraph's signed distances; goals inside a fixture where
drawn so; each draw a scenario file that loads as it is."""

import re
from types import SimpleNamespace

import numpy as np
import pytest

from drake_pbds.analysis import campaign_cell as cc
from drake_pbds.analysis import campaign_whole_body as cw
from drake_pbds.analysis import campaign_whole_body_runs as runs
from drake_pbds.scenario import tree_schema as ts

# seeds drawing the iiwa14 with a camera and a goal anywhere, the Panda
# with a goal in the bin, the iiwa14 with a goal in the shelves, the Panda
# at the bin with a goal anywhere
SEEDS = (1, 2, 6, 8)


@pytest.fixture(scope="module")
def drawn():
    return {seed: cc.drawn(seed) for seed in SEEDS}


@pytest.fixture(scope="module")
def draws(drawn):
    return {seed: d.text for seed, d in drawn.items()}


def _placement(text: str) -> cc.Placement:
    name = "shelves" if "shelves.sdf" in text else "bin"
    xyz, yaw = re.search(r"translation: \[([^\]]+)\], rotation: !Rpy \{deg: \[0\.0, 0\.0, "
                         r"([-\d.]+)\]", text).groups()
    return cc.Placement(cc.FIXTURES[name], np.array([float(v) for v in xyz.split(",")]),
                        float(np.radians(float(yaw))))


def _world_and_self(config, q) -> tuple[float, float]:
    """The smallest signed distance from the robot's collision geometry to
    the world's, and between its own unfiltered geometries (its base's
    among them), at joints q: every pair SceneGraph reports, sorted here by
    whose geometry it is."""
    from drake_pbds.scenario.robot import controller_model

    task = next(t for t in config.tree.tasks if isinstance(t, ts.WholeBodyObstacles))
    plant, model = controller_model(config, collision=True, whole_body=task)
    context = plant.GetMyMutableContextFromRoot(model.diagram.CreateDefaultContext())
    plant.SetPositions(context, q)
    scene = model.scene_geometry  # the robot's model instances, its anchored base among them
    robot = {g.get_value() for g, mine in zip(scene.ids, scene.robot) if mine}
    query = plant.get_geometry_query_input_port().Eval(context)
    world, own = np.inf, np.inf
    for r in query.ComputeSignedDistancePairwiseClosestPoints(1.0):
        a, b = r.id_A.get_value() in robot, r.id_B.get_value() in robot
        if a and b:
            own = min(own, r.distance)
        elif a or b:
            world = min(world, r.distance)
    return world, own


def _goal(config):
    return np.asarray(next(t.goal for t in config.tree.tasks if getattr(t, "name", "") == "reach"))


def test_a_draw_depends_on_its_seed_only(draws):
    assert cc.draw_cell(SEEDS[0])[0] == draws[SEEDS[0]]
    assert len(set(draws.values())) == len(draws)


def test_draws_place_their_fixture_within_its_ranges_on_both_robots(draws):
    seen = set()
    for text in draws.values():
        config = cw.load_text(text)
        assert len(config.directives) == 4  # the table and the fixture, each added and welded
        robot = "panda" if "panda" in config.robot.model_url else "iiwa14"
        p = _placement(text)
        f = p.fixture
        seen.add((robot, f.name))
        r, bearing = np.hypot(*p.translation[:2]), np.degrees(np.arctan2(*p.translation[1::-1]))
        assert f.distance[robot][0] <= r <= f.distance[robot][1]
        assert f.bearing_deg[0] <= bearing <= f.bearing_deg[1]
        assert p.translation[2] == pytest.approx(f.height)
        turn = (np.degrees(p.yaw) - bearing + 180.0) % 360.0 - 180.0
        lo, hi = ((x + 180.0) % 360.0 - 180.0 for x in f.yaw_deg)
        assert lo - 1e-3 <= turn <= hi + 1e-3 or (lo == hi == -180.0 and abs(turn) > 179.999)
    assert {"iiwa14", "panda"} == {r for r, _ in seen} and {"shelves", "bin"} == {f for _, f in seen}


def test_starts_and_goals_are_clear_of_the_cell_and_of_the_arm_itself(draws, drawn):
    inside = 0
    for seed, text in draws.items():
        config = cw.load_text(text)
        assert next(t for t in config.tree.tasks
                    if isinstance(t, ts.WholeBodyObstacles)).self_collision.enabled
        apart = cc.DENSE_SELF_CLEARANCE if config.camera else cw.SELF_CLEARANCE
        world, own = _world_and_self(config, np.asarray(config.initial.q))
        assert world >= cw.START_CLEARANCE and own >= apart
        d = drawn[seed]
        world, own = _world_and_self(config, d.qg)
        assert world >= cw.GOAL_CLEARANCE and own >= apart
        model = cc.cell_model("panda" if "panda" in text else "iiwa14", d.placement,
                              config.robot.model_url)[0]
        tool = cc._tool(model, d.qg)[0]
        np.testing.assert_allclose(tool, _goal(config), atol=1e-6)  # qg puts the tool on it
        inside += bool(_placement(text).inside(_goal(config)[None])[0])
    assert inside >= 2  # seeds 2 and 6 draw goals inside the bin and the shelves


def test_the_inside_boxes_lie_between_the_boards():
    """A point at the middle of each inside box is inside and more than 5 cm
    from every geometry of the cell (SceneGraph's distance to a point); one
    behind the fixture, or in a board, is not inside."""
    for name, fixture in cc.FIXTURES.items():
        p = cc.Placement(fixture, np.array([0.8, 0.1, fixture.height]), np.radians(170.0))
        model, _ = cc.cell_model("iiwa14", p)
        context = model.plant.GetMyMutableContextFromRoot(model.diagram.CreateDefaultContext())
        query = model.plant.get_geometry_query_input_port().Eval(context)
        robot = {g.get_value() for g in model.geometry.ids}
        c, s = np.cos(p.yaw), np.sin(p.yaw)
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        for lo, hi in fixture.inside:
            mid = p.translation + R @ (0.5 * (np.array(lo) + np.array(hi)))
            assert p.inside(mid[None])[0]
            d = min(r.distance for r in query.ComputeSignedDistanceToPoint(mid)
                    if r.id_G.get_value() not in robot)
            assert d > 0.05, (name, d)
        behind = p.translation + R @ np.array([-0.3, 0.0, fixture.inside[0][1][2]])
        assert not p.inside(behind[None])[0]
    board = cc.Placement(cc.FIXTURES["shelves"], np.array([0.8, 0.0, 0.4075]), np.pi)
    assert not board.inside(np.array([[0.8, 0.0, 0.4075 + 0.1312]]))[0]
    assert board.inside(np.array([[0.78, 0.0, 0.41]]))[0]


def test_camera_draws_see_a_forearm_that_starts_clear_of_the_arm(draws):
    """The iiwa14's camera draws: the dense collision model (the camera's
    robot filter needs it), the sensor looking at its target, and the
    forearm's true capsule (SceneGraph, camera_clearance) clear of the start
    pose; a draw without a camera has none."""
    from drake_pbds.analysis.camera_clearance import true_clearances
    from drake_pbds.scenario.camera import capsule_rotation

    cameras = 0
    for text in draws.values():
        config = cw.load_text(text)
        if config.camera is None:
            assert "dense" not in config.robot.model_url
            continue
        cameras += 1
        assert config.robot.model_url == cc.DENSE_IIWA
        body = config.camera.unknown_bodies[0]
        pose = np.eye(4)
        pose[:3, :3] = capsule_rotation(body.axis).matrix()
        pose[:3, 3] = body.center
        _, d = true_clearances(config, np.asarray(config.initial.q)[None], pose[None, None])
        assert d.min() >= cw.START_CLEARANCE
    assert cameras >= 1


def test_the_camera_looks_at_its_target():
    # diagrams/iiwa_camera_obstacle.yaml's pose, from its position and target
    rpy = cc.camera_rpy_deg(np.array([1.5, -1.0, 1.3]), [0.4, 0.05, 0.5])
    np.testing.assert_allclose(rpy, [-117.75, 0.0, 46.33], atol=0.01)
    from pydrake.math import RollPitchYaw

    position, target = np.array([-0.3, 1.7, 1.2]), np.array([0.2, 0.1, 0.45])
    R = RollPitchYaw(np.radians(cc.camera_rpy_deg(position, target))).ToRotationMatrix().matrix()
    forward = (target - position) / np.linalg.norm(target - position)
    np.testing.assert_allclose(R[:, 2], forward, atol=1e-9)  # z forward
    assert R[2, 1] < 0.0 and abs(R[2, 0]) < 1e-9  # y down, x level


def test_a_contact_with_the_cell_is_its_own_kind_of_outlier():
    ok = {"index": 0, "seed": 0, "converged": True, "blocked": False, "crashed": False,
          "whole_body": {"contact": True, "below_d_min_by_more_than_1mm": True, "relaxed": None,
                         "clearance_min_m": {"static": 0.1, "moving": None, "self": 0.05,
                                             "world": -0.002}},
          "limit_violation_steps": {"torque": 0, "velocity": 0, "position": 0},
          "metrics": {"qp_failures": 0, "nan_outputs": 0}, "nonfinite_state_steps": 0}
    assert runs.outlying(ok) == "contact with the cell"
    seen = {**ok, "whole_body": {**ok["whole_body"], "clearance_min_m": {
        "static": 0.1, "moving": None, "self": 0.05, "world": 0.03, "camera": -0.01}}}
    assert runs.outlying(seen) == "contact with a body only the camera saw"


@pytest.mark.slow
def test_one_short_cell_run_measures_the_world_as_a_kind_of_pair():
    from drake_pbds.analysis.campaign import run_one

    res = run_one({"index": 0, "seed": SEEDS[0], "family": "cell", "duration": 1.0, "base": ""})
    assert not res["crashed"], res.get("traceback")
    wb = res["whole_body"]
    # seed 1 draws a camera: its forearm is a fifth kind
    assert set(wb["clearance_min_m"]) == {"static", "moving", "self", "world", "camera"}
    assert wb["clearance_min_m"]["world"] >= cw.D_MIN  # within 1 s of a start 5 cm clear
    assert res["metrics"]["camera"]["frames"] >= 25  # 30 fps
    assert "directives:" in res["scenario_yaml"] and "duration: 1.0" in res["scenario_yaml"]
    table = runs.summarize_whole_body([res])
    assert table["clearance_min_m"]["world"] == wb["clearance_min_m"]["world"]


def test_a_cell_without_balls_has_no_goal_blocked_by_one():
    """A draw may have 0 static and 0 moving balls: its logs have none."""
    assert runs.blocked_at_end(None, {"t": np.zeros(3)}) is False


def test_a_cell_run_still_on_its_way_is_run_again_longer_a_whole_arm_one_is_not():
    """A cell's path detours round its boards: a run neither converged nor
    stalled at its end gets RUN_TIME_BASE more (within EXTENSION_MAX_S);
    the whole-arm family keeps its own rule (a moving ball late only)."""
    on_its_way = {"converged": False, "stalled": False, "duration_s": 8.0}
    assert runs.detour_duration(on_its_way) == 8.0 + cw.RUN_TIME_BASE
    assert runs.detour_duration({**on_its_way, "stalled": True}) is None
    assert runs.detour_duration({**on_its_way, "converged": True}) is None
    no_ball = SimpleNamespace(scene=SimpleNamespace(whole_body=SimpleNamespace(balls=[])))
    assert runs._needed("cell", no_ball, {}, on_its_way) == 12.0
    assert runs._needed("whole_body", no_ball, {}, on_its_way) is None
    assert runs.next_duration(8.0, 8.0, 12.0) == 12.0
