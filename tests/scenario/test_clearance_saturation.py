"""A fast ball meets an arm already at its velocity limit
(diagrams/iiwa_fast_ball_saturated.yaml): the clearance rows hold with the
velocity bounds binding and no fallback brake, and when the arm cannot
outrun the ball the run says that the clearance rows were relaxed (never
the limits). A fast ball through a resting arm (tests/data/
ball_through_link3.yaml) is met in time only when it is paired early, by
its speed (the lookahead)."""

from pathlib import Path

import numpy as np
import pytest

from drake_pbds.analysis.contact_reading import BEFORE_S, format_reading, read_contact
from drake_pbds.analysis.metrics import compute_metrics
from drake_pbds.core import DIAGNOSTICS
from drake_pbds.scenario.config import load_scenario
from drake_pbds.scenario.diagram import build, simulate

ROOT = Path(__file__).resolve().parents[2]
SCENE = ROOT / "diagrams/iiwa_fast_ball_saturated.yaml"
THROUGH_LINK3 = ROOT / "tests/data/ball_through_link3.yaml"


def _run(velocity_scale=None, scene=SCENE, lookahead=None):
    config = load_scenario(scene)
    if velocity_scale is not None:
        config.qp.velocity_scale = velocity_scale
    if lookahead is not None:
        next(t for t in config.tree.tasks if hasattr(t, "lookahead")).lookahead = lookahead
    sim = build(config, file=str(scene))
    _, logs = simulate(sim)
    return sim, logs, compute_metrics(sim, logs, reference_failure="not needed here")


def _reads_as_saturated(sim, logs, wb):
    """The reading of why the clearance fell below d_min
    (drake_pbds.analysis.contact_reading): the controller's own pairs agree
    with the true geometry, and the arm was at its velocity bounds, off its
    position limits (saturated, not cornered)."""
    reading = read_contact(sim, logs, wb["d_min_m"])
    print(format_reading(reading, wb["d_min_m"]))
    assert reading.samples_below == wb["steps_below_d_min"]
    assert reading.min_m == pytest.approx(wb["min_m"])
    first_below = reading.moments[len(BEFORE_S)]
    assert first_below.t == reading.t_first_below and first_below.d < wb["d_min_m"]
    for moment in reading.moments:
        assert abs(moment.pairs[0][1] - moment.d) < 1e-3  # m
    assert np.abs(first_below.velocity_ratio).max() > 0.99
    assert min(first_below.margin_lower.min(), first_below.margin_upper.min()) > 0.1
    # the ball closes faster than the arm may give way: no velocity within
    # the bounds escapes it
    assert first_below.kind == "outrun" and first_below.escape < 0


def _velocities_within_limits(sim, logs):
    v = logs["state"][:, sim.q0.size:]
    assert np.all(np.abs(v) <= sim.limits.v_max)


@pytest.mark.slow
def test_a_fast_ball_meets_an_arm_at_its_velocity_limit_and_the_clearance_holds():
    sim, logs, m = _run()
    wb = m["whole_body"]
    print(wb)
    diag = logs["diagnostics"][1:]
    rows = diag[:, DIAGNOSTICS.index("clearance_rows")] > 0
    at_velocity_limit = diag[:, DIAGNOSTICS.index("velocity_active")] > 0
    # the arm is at its velocity bound on many of the steps its rows are in the QP
    assert np.count_nonzero(rows & at_velocity_limit) > 100
    assert m["velocity_ratio_max"] > 0.99 * sim.config.qp.velocity_scale
    _velocities_within_limits(sim, logs)
    assert wb["min_m"] >= wb["d_min_m"] and wb["steps_below_d_min"] == 0
    # never the brake; what gave, if anything, is reported (here, for a few
    # steps, the rows by < 0.1 m/s^2 of d'': they were relaxed, the clearance kept)
    assert m["qp_failures"] == 0
    assert (wb["relaxed"] is None) == (wb["clearance_relaxed_steps"] == 0)
    assert wb["relaxed"] in (None, "clearance rows")


@pytest.mark.slow
def test_an_arm_that_cannot_outrun_the_ball_relaxes_the_clearance_not_the_limits():
    sim, logs, m = _run(velocity_scale=0.12)
    wb = m["whole_body"]
    print(wb)
    assert wb["relaxed"] == "clearance rows" and wb["clearance_relaxed_steps"] > 0
    assert wb["clearance_slack_max_mps2"] > 0
    # no brake (the fallback): the arm keeps giving way at its limits, no contact
    assert m["qp_failures"] == 0 and wb["min_m"] > 0
    _velocities_within_limits(sim, logs)


@pytest.mark.slow
def test_a_fast_ball_through_a_resting_arm_is_met_in_time_only_with_the_lookahead():
    """0.4 m/s through link 3: within the activation distance alone the arm,
    at its velocity bounds, gives way too late (below d_min, the rows
    relaxed); paired 0.3 s earlier at the ball's speed, the clearance holds."""
    sim, logs, m = _run(scene=THROUGH_LINK3, lookahead=0.0)
    late = m["whole_body"]
    print(late)
    assert late["steps_below_d_min"] > 0 and late["relaxed"] == "clearance rows"
    _reads_as_saturated(sim, logs, late)
    sim, logs, m = _run(scene=THROUGH_LINK3)
    wb = m["whole_body"]
    print(wb)
    assert sim.config.tree.tasks[1].lookahead == 0.3
    assert m["velocity_ratio_max"] > 0.99  # the arm at its velocity bounds
    assert wb["min_m"] >= wb["d_min_m"] and wb["steps_below_d_min"] == 0
    assert m["qp_failures"] == 0
    _velocities_within_limits(sim, logs)
