"""The escape rate of drake_pbds.analysis.contact_reading: the LP's answer
against cases whose answer is known by hand."""

import numpy as np
import pytest

from drake_pbds.analysis.contact_reading import (ContactReading, Moment, breach_kind, escape_rate,
                                                summary_line, viable_velocities)
from drake_pbds.core.qp import QpLimits

BOX = -np.ones(2), np.ones(2)


def test_two_pairs_pulled_opposite_ways_by_one_joint_have_no_way_out():
    # both rows need joint 1 (opposite signs), joint 2 does nothing: the
    # best common rate is the obstacles' approach, -0.1 m/s
    J = np.array([[1.0, 0.0], [-1.0, 0.0]])
    t, u = escape_rate(J, np.array([-0.1, -0.1]), *BOX)
    assert t == pytest.approx(-0.1, abs=1e-6)
    assert u[0] == pytest.approx(0.0, abs=1e-6)


def test_a_second_joint_opens_the_way_out():
    J = np.array([[1.0, 0.0], [-1.0, 2.0]])
    t, u = escape_rate(J, np.array([-0.1, -0.1]), *BOX)
    # u = (a, 1): min(a, 2 - a) - 0.1 is largest at a = 1: t = 0.9
    assert t == pytest.approx(0.9, abs=1e-6)
    np.testing.assert_allclose(u, [1.0, 1.0], atol=1e-6)


def test_a_joint_on_its_limit_may_not_escape_past_it():
    J = np.array([[1.0, 0.5]])
    limits = QpLimits(tau_max=np.ones(2), qdd_max=np.full(2, 10.0), v_max=np.ones(2),
                      q_min=-np.ones(2), q_max=np.ones(2), a_brake=np.full(2, 2.0))
    q = np.array([1.0, 0.0])  # joint 1 on its upper limit
    lo, hi = viable_velocities(q, limits)
    assert hi[0] == 0.0 and lo[0] == -1.0 and hi[1] == 1.0
    t, _ = escape_rate(J, np.array([-0.2]), lo, hi)
    assert t == pytest.approx(0.5 - 0.2, abs=1e-6)
    # near the limit: no faster than braking at a_brake stops it there
    lo, hi = viable_velocities(np.array([0.99, 0.0]), limits)
    assert hi[0] == pytest.approx(np.sqrt(2 * 2.0 * 0.01))


def test_no_pair_is_no_constraint():
    t, u = escape_rate(np.zeros((0, 2)), np.zeros(0), *BOX)
    assert t == np.inf and u.shape == (2,)


@pytest.mark.parametrize("J, drift, viable, kind", [
    # a way out within every bound
    ([[1.0, 0.0]], [-0.1], BOX, "late"),
    # the one escaping joint on its limit; free, it would escape
    ([[1.0, 0.0]], [-0.1], (-np.ones(2), np.array([0.0, 1.0])), "cornered"),
    # each pair alone can be escaped by joint 1, not both at once
    ([[1.0, 0.0], [-1.0, 0.0]], [-0.1, -0.1], BOX, "squeezed"),
    # the obstacle closes at 2 m/s, the arm gives way at 1 m/s at most
    ([[1.0, 0.0]], [-2.0], BOX, "outrun"),
])
def test_breach_kinds(J, drift, viable, kind):
    escape, found = breach_kind(np.array(J), np.array(drift), viable, BOX)
    assert found == kind
    assert (escape >= 0) == (kind == "late")


def test_no_pair_near_is_named():
    escape, kind = breach_kind(np.zeros((0, 2)), np.zeros(0), BOX, BOX)
    assert escape == np.inf and kind == "no pair near"


def test_the_summary_line_names_each_moment_s_kind():
    m = Moment(1.5, 0.0185, "link", np.zeros(2), np.zeros(2), np.zeros(2), [], -0.04, "cornered")
    line = summary_line(ContactReading(3, 0.0185, 1.5, 1.4, 10, [m]))
    assert line == "ball 3 18.5 mm at 1.50 s; 1.50 s 18.5 mm cornered -0.04"
    assert summary_line(None) == "no ball came within d_min"
