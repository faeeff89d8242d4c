"""Task trees declared in YAML (drake_pbds.scenario.tree_schema / declared_tree), the
example diagrams built from them, and the second robot (the Franka Panda)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from drake_pbds.scenario.config import ConfigError, load_scenario
from drake_pbds.scenario.diagram import build, simulate
from drake_pbds.analysis.metrics import ORIENTATION_TOLERANCE_RAD, compute_metrics

DIAGRAMS = Path(__file__).resolve().parents[2] / "diagrams"
TABLE = DIAGRAMS / "iiwa_table_plane.yaml"
EXAMPLES = ["panda_sphere_obstacles.yaml", "iiwa_table_plane.yaml",
            "iiwa_reach_orientation.yaml"]


def _flat(d: dict, prefix: str = ""):
    for key, value in d.items():
        if isinstance(value, dict):
            yield from _flat(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}", value


def _run(path: Path, duration: float | None = None) -> dict:
    sim = build(load_scenario(path), file=str(path))
    _, logs = simulate(sim, duration)
    return compute_metrics(sim, logs)


@pytest.mark.slow
def test_the_spelled_out_tree_equals_the_sphere_shorthand():
    """The paper's file and the file that declares its tree in full: the
    same tree (same classes, same task order), so the same run."""
    # 3 s of each (through the obstacle's side): equal to the last bit there
    short = dict(_flat(_run(DIAGRAMS / "iiwa_sphere_obstacles.yaml", 3.0)))
    full = dict(_flat(_run(DIAGRAMS / "iiwa_sphere_obstacles_tree.yaml", 3.0)))
    assert short.keys() == full.keys()
    for key, value in short.items():
        if isinstance(value, float) and value is not None and np.isfinite(value):
            assert full[key] == pytest.approx(value, rel=0, abs=1e-9), key
        else:
            assert full[key] == value, key


@pytest.mark.slow
@pytest.mark.parametrize("name", EXAMPLES)
def test_example_diagrams_reach_their_goals_within_their_constraints(name):
    m = _run(DIAGRAMS / name)
    assert m["converged"], m["tasks"]
    assert m["goal_distance_final_m"] <= 5e-3
    if m["orientation_error_final_rad"] is not None:
        assert m["orientation_error_final_rad"] <= ORIENTATION_TOLERANCE_RAD
    if m["constraint_deviation_max_m"] is not None:
        assert m["constraint_deviation_max_m"] <= 5e-3
    assert m["obstacle_clearance_min_m"] > 0.0
    assert m["torque_ratio_max"] <= 1.0 and m["velocity_ratio_max"] <= 1.0
    assert m["joint_limit_margin_min_rad"] > 0.0
    assert m["qp_failures"] == 0 and m["nan_outputs"] == 0
    # the tool point tracks the task-space DS of its tree
    assert m["reference"]["failed"] is None
    assert max(m["tracking_rmse_m"].values()) <= 5e-3
    kinds = {f["kind"] for f in m["tasks"].values()}
    expected = {"panda_sphere_obstacles.yaml": {"goal", "constraint", "clearance"},
                "iiwa_table_plane.yaml": {"goal", "constraint", "clearance",
                                          "orientation_goal"},
                "iiwa_reach_orientation.yaml": {"goal", "orientation_goal"}}[name]
    assert kinds == expected


def test_the_panda_limits_come_from_its_model():
    """Nothing assumes the iiwa: joint count, effort and acceleration limits
    are the Panda URDF's, and the iiwa without a file value uses its own
    model's acceleration limits."""
    sim = build(load_scenario(DIAGRAMS / "panda_sphere_obstacles.yaml"))
    assert sim.q0.size == 7
    np.testing.assert_array_equal(sim.nominal_limits.tau_max, [87, 87, 87, 87, 12, 12, 12])
    np.testing.assert_array_equal(sim.limits.qdd_max,
                                  sim.plant.GetAccelerationUpperLimits())
    assert sim.plant.HasBodyNamed("panda_link8")


def test_a_missing_acceleration_limit_is_named():
    """A model without acceleration limits: the run says which default it
    used, for which joints; a file that gives them says nothing."""
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.multibody.tree import RevoluteJoint, SpatialInertia

    from drake_pbds.scenario.diagram import acceleration_limit, acceleration_notes

    plant = MultibodyPlant(0.0)
    body = plant.AddRigidBody("link", SpatialInertia.SolidSphereWithMass(1.0, 0.1))
    plant.AddJoint(RevoluteJoint("joint", plant.world_frame(), body.body_frame(), [0, 0, 1]))
    plant.Finalize()
    config = load_scenario(DIAGRAMS / "iiwa_sphere_obstacles.yaml")
    (note,) = acceleration_notes(plant, config, "f.yaml")
    assert note == ("f.yaml: qp.acceleration_limit: not given, and the model has none for "
                    "joints [1]: they use the default 10 rad/s^2")
    np.testing.assert_array_equal(acceleration_limit(plant, config), [10.0])
    config.qp.acceleration_limit = [3.0]
    assert acceleration_notes(plant, config, "f.yaml") == []
    np.testing.assert_array_equal(acceleration_limit(plant, config), [3.0])


BAD_TREES = {
    "unknown map": (("map: !BodyPoint {}}", "map: !BodyPosition {}}"),
                    "tree.nodes[0].map: unknown map (!BodyPosition); expected one of !Identity, "
                    "!BodyPoint"),
    "unknown task": (("!JointPosture {name: posture", "!JointSpring {name: posture"),
                     "tree.tasks[5]: unknown task (!JointSpring); expected one of "
                     "!SpringDamper"),
    "domain": (("      name: table\n      node: ee", "      name: table\n      node: q"),
               "tree.tasks[1].map: the map of task 'table' starts at R^3, but node 'q' is Q "
               "(R^7)"),
    "codomain": (("manifold: !Euclidean {dim: 3}", "manifold: !Euclidean {dim: 2}"),
                 "tree.nodes[0].manifold: node 'ee' is declared R^2, but its map !BodyPoint "
                 "goes to R^3"),
    "missing": (("goal: [0.55, 0.25, 0.3], ", ""), "tree.tasks[0].goal: missing required value"),
    "tracked": (("  tracked_node: ee", "  tracked_node: axis"),
                "qp.tracked_node: node 'axis' is S^2(c=(0, 0, 0), r=1), not Euclidean"),
    "orphan": (("- {name: ee, parent: q,", "- {name: ee, parent: base,"),
               "tree.nodes[0].parent: no node named 'base' (the root is 'q'; nodes: ee, axis)"),
    "cycle": (("- {name: ee, parent: q,", "- {name: ee, parent: axis,"),
              "tree.nodes[0].parent: nodes not reachable from the root 'q': their parents "
              "form a cycle (ee <- axis, axis <- ee)"),
    "frame": (("!BodyAxis {axis", "!BodyAxis {frame: iiwa_link_9, axis"),
              "tree.nodes[1].map.frame: BodyFrame 'iiwa_link_9': no frame of that name"),
    "sphere task on R^3": (("node: axis, goal", "node: ee, goal"),
                           "tree.tasks[3].node: !SphereAttractor acts on a sphere, but node "
                           "'ee' is R^3"),
    "bad value": (("radius: 0.06}]", "radius: -0.06}]"), "tree.tasks[2]: disc: radii"),
}


@pytest.mark.parametrize("case", sorted(BAD_TREES))
def test_a_bad_tree_gets_one_line_naming_file_key_and_fault(tmp_path, case):
    (old, new), expected = BAD_TREES[case]
    text = TABLE.read_text()
    assert old in text, case
    text = text.replace(old, new)
    if case == "cycle":  # and the other way round
        text = text.replace("      parent: q\n      manifold: !Sphere",
                            "      parent: ee\n      manifold: !Sphere")
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        build(load_scenario(path), file=str(path))
    message = str(err.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: {expected}"), message


def test_a_bad_tree_exits_2_from_the_command_line(tmp_path, capsys):
    from drake_pbds.commands.cli import main

    path = tmp_path / "bad.yaml"
    path.write_text(TABLE.read_text().replace("map: !BodyPoint {}}", "map: !BodyPosition {}}"))
    assert main(["graph", str(path), "--out", str(tmp_path / "out")]) == 2
    assert "tree.nodes[0].map: unknown map (!BodyPosition)" in capsys.readouterr().err


def test_a_tree_with_sphere_keys_is_refused(tmp_path):
    path = tmp_path / "both.yaml"
    path.write_text(TABLE.read_text() + "goal: {direction: [1, 0, 0]}\n")
    with pytest.raises(ConfigError, match=r"both.yaml: goal: belongs to the sphere scene"):
        load_scenario(path)


def test_graph_draws_the_declared_tree(tmp_path):
    from drake_pbds.commands.cli import main

    assert main(["graph", str(TABLE), "--out", str(tmp_path)]) == 0
    svg = (tmp_path / "pbds_tree.svg").read_text()
    for label in ("ee", "axis", "ToolPosition", "BodyAxis", "reach (EuclideanAttractor)",
                  "table (SpringDamper)", "disc (BallObstacles)", "PlaneDistance"):
        assert label in svg, label


def test_a_tree_file_builds_the_tree_it_declares():
    """Nodes, maps and tasks as declared, in the file's order, and the
    posture's target defaulting to the initial joints."""
    sim = build(load_scenario(TABLE))
    tree = sim.pbds.tree
    assert list(tree.nodes) == ["q", "ee", "axis"]
    assert [t.name for t in tree.node("ee").tasks] == ["reach", "table", "disc"]
    assert type(tree.node("axis").map).__name__ == "BodyAxis"
    posture = tree.tasks["posture"]
    np.testing.assert_array_equal(posture.defaults.target, sim.q0)
    assert json.dumps({k: r.kind for k, r in sim.roles.items()}) == json.dumps(
        {"reach": "goal", "table": "constraint", "disc": "clearance",
         "tool_down": "orientation_goal", "joint_limits": "regularizer",
         "posture": "regularizer"})


@pytest.mark.slow  # integrates a closed loop or a DS fan
def test_the_ds_fan_uses_the_declared_tree(tmp_path, capsys):
    """`drake-pbds ds` integrates the tool point's sphere subtree of the
    file's own tree: the spelled-out file and the shorthand give the same
    trajectories; a tree without a sphere is a one-line error."""
    from drake_pbds.commands.cli import main

    runs = {}
    for name in ("iiwa_sphere_obstacles.yaml", "iiwa_sphere_obstacles_tree.yaml"):
        out = tmp_path / name
        assert main(["ds", str(DIAGRAMS / name), "--samples", "3", "--duration", "2",
                     "--out", str(out)]) == 0
        runs[name] = np.load(out / "ds_trajectories.npz")["p"]
    np.testing.assert_allclose(*runs.values(), rtol=0, atol=1e-9)
    capsys.readouterr()
    assert main(["ds", str(TABLE), "--out", str(tmp_path / "no")]) == 2
    assert "tree: the tool point moves on no sphere" in capsys.readouterr().err


@pytest.mark.parametrize("path", sorted(DIAGRAMS.glob("*.yaml")), ids=lambda p: p.name)
def test_graph_draws_every_shipped_diagram(path, tmp_path):
    """Every file in diagrams/ builds, and its tree is drawn."""
    from drake_pbds.analysis.tree_graph import tree_svg

    sim = build(load_scenario(path), file=str(path))
    svg = tree_svg(sim.pbds.tree, path.name, tracked=sim.pbds.tracked)
    assert all(name in svg for name in sim.pbds.tree.nodes)
