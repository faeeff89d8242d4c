"""The learned leaf in a scenario (diagrams/iiwa_lasa_board.yaml): the
``!LearnedDs`` tag builds the core class of its name from the model file,
bad values are one line naming the key, and a short closed loop on the iiwa
draws on the board: no QP failure, on the plane, tracking the tree's own
DS, the pen nearing the attractor along the learned field."""

import dataclasses as dc
import re
from pathlib import Path

import numpy as np
import pytest

from drake_pbds.analysis.metrics import compute_metrics
from drake_pbds.core import LearnedDs
from drake_pbds.scenario.config import ConfigError, load_scenario, validate
from drake_pbds.scenario.diagram import build, simulate
from drake_pbds.scenario.tree_schema import tag

BOARD = Path(__file__).resolve().parents[2] / "diagrams" / "iiwa_lasa_board.yaml"


def _learned(config):
    return next(t for t in config.tree.tasks if tag(t) == "LearnedDs")


def test_bad_learned_ds_values_are_one_line_naming_the_key(tmp_path):
    config = load_scenario(BOARD)
    spec = _learned(config)
    for change, expected in [({"model": "nowhere.json"}, "tasks[0].model: "),
                             ({"axes": [[1, 0, 0], [1, 0, 0]]}, "orthonormal"),
                             ({"damping": -1.0}, "damping must be positive")]:
        bad = dc.replace(config, tree=dc.replace(config.tree, tasks=[dc.replace(spec, **change)]
                                                 + config.tree.tasks[1:]))
        with pytest.raises(ConfigError, match=re.escape(expected)) as err:
            validate(bad, str(BOARD))
            build(bad, file=str(BOARD))
        assert "\n" not in str(err.value) and str(err.value).startswith(str(BOARD))


@pytest.mark.slow
def test_the_iiwa_draws_the_learned_shape_on_the_board():
    config = load_scenario(BOARD)
    config.duration = 1.5
    sim = build(config, file=str(BOARD))
    task = sim.pbds.tree.tasks["draw"]
    assert isinstance(task, LearnedDs) and task.ds.dim == 2
    _, logs = simulate(sim)
    m = compute_metrics(sim, logs)
    assert m["qp_failures"] == 0 and m["torque_ratio_max"] <= 1.0
    assert m["tasks"]["board"]["deviation_max"] < 1e-3
    assert max(m["tracking_rmse_m"].values()) < 1e-3  # the tool follows the tree's DS
    draw = m["tasks"]["draw"]
    assert draw["learned_path_distance_max_m"] < 0.02  # along the learned field's path
    u = task.leaf_point(logs["ee_p"])
    assert np.linalg.norm(u[-1]) < 0.6 * np.linalg.norm(u[0])
