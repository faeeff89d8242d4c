"""The cell (drake_pbds.scenario.world): model directives in the simulated
plant (with contact) and the controller's scene, the whole-body task's
world, self and moved pairs, waypoints, the clearances per kind measured
from a run, and bad input (one line naming the file and the key, exit 2)."""

from pathlib import Path

import numpy as np
import pytest
from pydrake.multibody.tree import BodyIndex

from drake_pbds.analysis.body_clearance import FAR, scene_clearances
from drake_pbds.analysis.cell_runs import switched_off
from drake_pbds.commands import cli
from drake_pbds.scenario.config import load_scenario
from drake_pbds.scenario.diagram import build, simulate
from drake_pbds.scenario.errors import ConfigError
from drake_pbds.scenario.reading import read
from drake_pbds.scenario.scene import resolve

DIAGRAMS = Path(__file__).resolve().parents[2] / "diagrams"
SHELF = DIAGRAMS / "iiwa_shelf.yaml"
BOX = DIAGRAMS / "iiwa_moving_box.yaml"


def _variant(tmp_path, source: Path, old: str, new: str) -> Path:
    text = source.read_text()
    assert old in text
    path = tmp_path / source.name
    path.write_text(text.replace(old, new))
    return path


@pytest.fixture(scope="module")
def shelf():
    return build(load_scenario(SHELF), file=str(SHELF))


def test_directives_place_the_world_in_both_plants(shelf):
    """The table and the shelves are in the simulated plant with collision
    geometry (contact), and in the controller's scene as world geometry."""
    plant = shelf.plant
    for name in ("table", "shelves"):
        instance = plant.GetModelInstanceByName(name)
        bodies = [plant.get_body(b) for b in plant.GetBodyIndices(instance)]
        assert any(plant.GetCollisionGeometriesForBody(b) for b in bodies)
    table = shelf.model.scene_geometry
    world = [n for n, r in zip(table.names, table.robot) if not r]
    assert any(n.startswith("shelves_body:") for n in world)
    assert any(n.startswith("table_body:") for n in world)
    assert not set(world) & set(shelf.model.geometry.names)


def test_waypoints_switch_the_goal(shelf):
    """The attractor's goal is the file's until the first waypoint, then
    each waypoint's in turn (the waypoints system on the parameter path)."""
    timed = shelf.diagram.GetSubsystemByName("waypoints")
    context = timed.CreateDefaultContext()
    goals = []
    for t in (0.0, 3.9, 4.0, 5.9, 6.0, 9.0):
        context.SetTime(t)
        goals.append(timed.get_output_port().Eval(context).get("reach", {}).get("goal"))
    assert goals[0] is None and goals[1] is None
    assert np.allclose(goals[2], [0.5, 0.0, 0.6]) and np.allclose(goals[3], goals[2])
    assert np.allclose(goals[4], [0.8, 0.0, 0.67]) and np.allclose(goals[5], goals[4])
    assert np.allclose(shelf.geometry.goal, [0.8, 0.0, 0.67])


def test_scene_clearances_against_a_hand_computation(shelf):
    """The measured world clearance of the tool's link against a hand
    computation: its sphere centres' distances to the shelves' boards."""
    model = shelf.model
    q = np.array([[0.0, 0.9, 0.0, -1.1, 0.0, 1.2, 0.0]])
    d = scene_clearances(model, q)["world"][0]
    plant, ctx = model.plant, model.plant.CreateDefaultContext()
    plant.SetPositions(ctx, q[0])
    geo = model.geometry
    names = sorted(set(geo.body.tolist()))
    k = names.index(int(plant.GetBodyByName("iiwa_link_7").index()))
    X = plant.EvalBodyPoseInWorld(ctx, plant.GetBodyByName("iiwa_link_7"))
    table = model.scene_geometry
    best = FAR
    for g in np.flatnonzero(geo.body == int(plant.GetBodyByName("iiwa_link_7").index())):
        c = X.multiply(geo.p_BS[g])
        for w in np.flatnonzero(~table.robot):
            shape = table.shapes[w]
            body = plant.get_body(_index(table.body[w]))
            X_WG = plant.EvalBodyPoseInWorld(ctx, body).multiply(table.X_BG[w])
            local = X_WG.inverse().multiply(c)
            half = np.array([shape.width(), shape.depth(), shape.height()]) / 2
            outside = np.maximum(np.abs(local) - half, 0.0)
            if outside.any():
                best = min(best, np.linalg.norm(outside) - geo.radius[g])
    assert d[k] == pytest.approx(min(best, FAR), abs=1e-9)


def _index(i):
    return BodyIndex(int(i))


def test_switched_off_leaves_the_rest():
    config = load_scenario(SHELF)
    off = switched_off(config, "world")
    task = next(t for t in off.tree.tasks if type(t).__name__ == "WholeBodyObstacles")
    assert task.world is False and config.tree.tasks[1].world is True
    scene = resolve(off, str(SHELF))
    assert scene.model.scene_geometry.robot.all()  # no world in the controller's scene


@pytest.mark.parametrize("old, new, key", [
    ("package://drake_models/manipulation_station/shelves.sdf",
     "package://drake_models/manipulation_station/nope.sdf", "directives[2].add_model.file"),
    ("package://drake_models/manipulation_station/shelves.sdf",
     "package://no_such_package/shelves.sdf", "directives[2].add_model.file"),
    ("{parent: world, child: table::table_body", "{parent: nowhere, child: table::table_body",
     "directives[1].add_weld"),
    ("package://drake_models/manipulation_station/table_wide.sdf",
     "package://drake_pbds/visual_only_box.sdf", "directives[0].add_model"),
    ("      activation: 0.15\n",
     "      activation: 0.15\n      self_collision: {enabled: true, allowed: "
     "[[iiwa_link_1, no_link]]}\n", "tree.tasks[1].self_collision.allowed[0]"),
    ("      activation: 0.15\n",
     "      activation: 0.15\n      moving: [{frame: nowhere}]\n",
     "tree.tasks[1].moving[0].frame"),
    ("{time: 6.0,", "{time: 3.0,", "tree.tasks[0].waypoints[1].time"),
])
def test_bad_input_names_file_and_key(tmp_path, old, new, key):
    if "visual_only_box" in new:  # its weld names the model's own link
        new_path = _variant(tmp_path, SHELF, old, new)
        text = new_path.read_text().replace("child: table::table_body", "child: table::box")
        new_path.write_text(text.replace("name: table,", "name: table,"))
        path = new_path
    else:
        path = _variant(tmp_path, SHELF, old, new)
    with pytest.raises(ConfigError) as err:
        resolve(read(path), str(path))
    message = str(err.value)
    assert message.startswith(f"{path}: {key}") and "\n" not in message


def test_bad_directive_exits_2_with_one_line(tmp_path, capfd):
    path = _variant(tmp_path, SHELF, "shelves.sdf", "missing.sdf")
    code = cli.main(["simulate", str(path), "--out", str(tmp_path / "out"), "--no-recording"])
    err = capfd.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "directives[2].add_model.file" in err[0]


@pytest.mark.slow
def test_moving_box_is_avoided_and_moves_in_both_plants():
    """A short run of the sliding box: the simulated box is where its path
    says, the arm keeps every pair >= d_min from it, no QP failure."""
    config = load_scenario(BOX)
    config.duration = 2.0
    task = config.tree.tasks[1]
    task.moving[0].path.speed = 0.6  # past the tool by t = 1.7 s
    sim = build(config, file=str(BOX))
    simulator, logs = simulate(sim, 2.0)
    box = sim.plant.GetBodyByName("box")
    X = sim.plant.EvalBodyPoseInWorld(sim.plant.GetMyContextFromRoot(simulator.get_context()),
                                      box)
    expected = sim.obstacle_source.mover_motion(2.0 - config.control_period)[0][0]
    assert np.allclose(X.translation(), expected, atol=1e-9)
    from drake_pbds.analysis.metrics import whole_body_figures

    figures = whole_body_figures(sim, logs)
    assert figures["kinds"]["world"]["min_m"] >= 0.02 - 1e-3
    assert figures["qp_failures"] == 0
    assert figures["clearance_active_steps"] > 0
