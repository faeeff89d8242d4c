"""The scenario read once (Drake's loader, its errors said in the file's
keys), the sphere scene expanded in one place, and the Scene that
resolve() makes for every diagram."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from drake_pbds.scenario.config import ConfigError, load_scenario
from drake_pbds.scenario.reading import read
from drake_pbds.scenario.scene import resolve
from drake_pbds.scenario.sphere_scene import POSTURE, expand

DIAGRAMS = Path(__file__).resolve().parents[2] / "diagrams"
PAPER = DIAGRAMS / "iiwa_sphere_obstacles.yaml"
PAPER_TREE = DIAGRAMS / "iiwa_sphere_obstacles_tree.yaml"
TABLE = DIAGRAMS / "iiwa_table_plane.yaml"
GOOD = "start: {direction: [-1, 1, 1]}\ngoal: {direction: [-1, -1, 1]}\n"


def _error(tmp_path, text: str) -> str:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        read(path)
    message = str(err.value)
    assert "\n" not in message and message.startswith(f"{path}: "), message
    return message.removeprefix(f"{path}: ")


@pytest.mark.parametrize("text, expected", [
    (TABLE.read_text().replace("!EuclideanAttractor", "!PointAttractor"),
     "tree.tasks[0]: !PointAttractor: renamed to !EuclideanAttractor"),
    (PAPER_TREE.read_text().replace("!SphereSurfaceDistance", "!BallDistance"),
     "tree.tasks[3].map: !BallDistance: renamed to !SphereSurfaceDistance"),
    (GOOD + "tasks:\n  joint_damping: {stiffness: 1.0}\n",
     "tasks.joint_damping: renamed to tasks.posture"),
])
def test_an_old_name_says_the_new_one(tmp_path, text, expected):
    assert _error(tmp_path, text) == expected


@pytest.mark.parametrize("text, expected", [
    (GOOD + "sphere: {center: [a, 0, 0]}\n", "sphere.center[0]: expected a number, got 'a'"),
    (GOOD + "sphere: {center: 3}\n", "sphere.center: expected a list, got 3"),
    (GOOD + "obstacles:\n  - 3\n", "obstacles[0]: expected a mapping, got 3"),
    (GOOD + "obstacles:\n  - center: {direction: [-1, 0, 1.1]}\n",
     "obstacles[0].radius: missing required value"),
    (GOOD + "qp: {osqp: {max_iter: x}}\n", "qp.osqp.max_iter: expected a number, got 'x'"),
    (TABLE.read_text().replace("!Euclidean {dim: 3}", "!Euclidean {}"),
     "tree.nodes[0].manifold.dim: missing required value"),
    (TABLE.read_text().replace("!EuclideanAttractor {", "{"),
     "tree.tasks[0].goal: unknown key (expected one of name, node, map, stiffness, damping, "
     "weight, target); no tag, so read as !SpringDamper"),
    ("- 1\n", "the top level must be a mapping of keys"),
])
def test_drakes_loader_errors_name_the_key(tmp_path, text, expected):
    assert _error(tmp_path, text) == expected


def test_an_old_tag_exits_2_from_the_command_line(tmp_path, capsys):
    from drake_pbds.commands.cli import main

    path = tmp_path / "old.yaml"
    path.write_text(TABLE.read_text().replace("!EuclideanAttractor", "!PointAttractor"))
    assert main(["graph", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.strip().splitlines() == [
        f"error: {path}: tree.tasks[0]: !PointAttractor: renamed to !EuclideanAttractor"]


def test_the_sphere_shorthand_expands_to_the_spelled_out_tree():
    """The paper's file and the one that spells its tree out: the same tree
    spec (classes, values, task order) and the same start pose."""
    short_tree, short_start = expand(load_scenario(PAPER))
    full = load_scenario(PAPER_TREE)
    full_tree, full_start = expand(full)
    assert short_tree == full_tree
    np.testing.assert_allclose(short_start.point, full_start.point, rtol=0, atol=1e-12)
    axis = np.asarray(full_start.axis, float)
    np.testing.assert_allclose(short_start.axis / np.linalg.norm(short_start.axis),
                               axis / np.linalg.norm(axis), rtol=0, atol=1e-12)
    assert short_tree.tasks[-1].name == POSTURE == "posture"


def test_resolve_gives_one_scene_for_either_file():
    short, full = resolve(load_scenario(PAPER)), resolve(load_scenario(PAPER_TREE))
    assert short.tree_spec == full.tree_spec
    assert list(short.tree.tree.tasks) == list(full.tree.tree.tasks)
    assert short.roles.keys() == full.roles.keys()
    np.testing.assert_allclose(short.q0, full.q0, rtol=0, atol=1e-9)
    for key in ("start", "goal", "obstacle_centers", "obstacle_radii"):
        np.testing.assert_allclose(getattr(short.geometry, key), getattr(full.geometry, key),
                                   rtol=0, atol=1e-12)
    assert short.start.where == "start" and full.start.where == "initial.tool_position"


def test_a_start_off_the_held_sphere_is_refused_for_a_declared_tree_too(tmp_path):
    path = tmp_path / "off.yaml"
    path.write_text(PAPER_TREE.read_text().replace(
        "tool_position: [0.5267949192431123,", "tool_position: [0.5,"))
    with pytest.raises(ConfigError, match=r"initial.tool_position: puts the tool point "
                                          r"0\.0\d+ m off the sphere"):
        resolve(load_scenario(path), str(path))
