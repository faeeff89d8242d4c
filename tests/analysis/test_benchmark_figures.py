"""The benchmark's measurements (drake_pbds.analysis.benchmark) and the
--compare machinery (drake_pbds.analysis.benchmark_compare), without
running a closed loop."""

from pathlib import Path

import numpy as np
import pytest

from drake_pbds.analysis import benchmark_compare as bc
from drake_pbds.analysis.benchmark import DEFAULT_DIAGRAM, OBSTACLE_COUNTS, latency, with_obstacles
from drake_pbds.scenario.config import load_scenario, validate
from drake_pbds.scenario.errors import UserError
from drake_pbds.scenario.sphere_scene import geometry


def test_scaling_scenarios_have_the_asked_obstacle_count_and_stay_valid():
    config = load_scenario(DEFAULT_DIAGRAM)
    for count in OBSTACLE_COUNTS:
        c = with_obstacles(config, count)
        validate(c)  # no obstacle covers the start or the goal
        assert len(geometry(c).obstacle_radii) == count
    assert len(config.obstacles) == 1  # the paper's scenario itself is not changed


def test_latency_counts_the_steps_over_1ms_per_10k():
    us = np.full(20000, 300.0)
    us[[5, 500, 7000]] = (1000.0, 1000.5, 25000.0)  # 1000 us itself is not over
    j = latency(us)
    assert j["over_1ms_per_10k"] == 1.0
    assert (j["median"], j["max"]) == (300.0, 25000.0)
    assert j["p99"] == 300.0 and j["p99_9"] == 300.0


def test_the_median_over_rounds_goes_cell_by_cell_through_a_table():
    rounds = [{"a": 1.0, "table": [{"us": 10.0}, {"us": 40.0}]},
              {"a": 3.0, "table": [{"us": 30.0}, {"us": 20.0}]},
              {"a": 2.0, "table": [{"us": 20.0}, {"us": 30.0}]}]
    assert bc.median(rounds) == {"a": 2.0, "table": [{"us": 20.0}, {"us": 30.0}]}


def test_rounds_alternate_abba():
    order = [(r, v["version"]) for r, v in bc.interleaved([{"version": "A"}, {"version": "B"}], 3)]
    assert order == [(0, "A"), (0, "B"), (1, "B"), (1, "A"), (2, "A"), (2, "B")]


def _tree(root: Path, worker: str | None) -> Path:
    """A version tree whose worker (at ``worker``, None: none) writes a
    round naming its own file and the tree's drake_pbds."""
    (root / "drake_pbds").mkdir(parents=True)
    (root / "drake_pbds" / "__init__.py").write_text("")
    if worker is not None:
        path = root / worker
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(
            "import json, sys\nimport drake_pbds\n"
            "out = sys.argv[5]\n"
            "json.dump({'drake_pbds': drake_pbds.__file__, 'round': {'worker': __file__,"
            " 'args': sys.argv[1:5]}}, open(out, 'w'))\n")
    return root


@pytest.mark.parametrize("worker", ["drake_pbds/analysis/benchmark.py",   # this layout
                                    "drake_pbds/commands/benchmark.py",   # the layers'
                                    "drake_pbds/benchmark.py"])           # before them
def test_each_version_runs_its_own_worker(tmp_path, worker):
    tree = _tree(tmp_path / "v", worker)
    assert bc.worker_of(tree) == tree / worker
    got = bc.round_in(tree, tmp_path / "d.yaml", 20, 10, 0, tmp_path / "round.json")
    assert Path(got["worker"]).resolve() == (tree / worker).resolve()
    assert got["args"] == [str(tmp_path / "d.yaml"), "20", "10", "0"]


def test_a_tree_without_a_worker_gets_this_version_s(tmp_path):
    tree = _tree(tmp_path / "v", None)
    assert bc.worker_of(tree) == bc.OWN_WORKER
    assert bc.OWN_WORKER.is_file() and "def _worker" in bc.OWN_WORKER.read_text()


def test_a_round_that_imports_another_drake_pbds_is_refused(tmp_path):
    tree = _tree(tmp_path / "v", "drake_pbds/analysis/benchmark.py")
    other = _tree(tmp_path / "other", None)
    (tree / "drake_pbds" / "analysis" / "benchmark.py").write_text(
        "import json, sys\n"
        f"json.dump({{'drake_pbds': {str(other / 'drake_pbds' / '__init__.py')!r}, 'round': {{}}}},"
        " open(sys.argv[5], 'w'))\n")
    with pytest.raises(UserError, match="imported"):
        bc.round_in(tree, tmp_path / "d.yaml", 20, 10, 0, tmp_path / "round.json")


def test_a_version_is_a_folder_or_a_revision(tmp_path):
    tree = _tree(tmp_path / "v", None)
    assert bc.version_tree(str(tree), tmp_path / "x") == (tree.resolve(), str(tree.resolve()))
    with pytest.raises(UserError, match="neither a folder holding drake_pbds/ nor a git"):
        bc.version_tree(str(tmp_path / "nothing"), tmp_path / "y")
