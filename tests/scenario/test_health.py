"""Honest figures: the reference DS integrated with error control (and an
error, not a figure, when it cannot be), convergence / stall / chattering
flags, checks before a run, the scale-free obstacle barrier and the smooth
attractor."""

import copy
from pathlib import Path

import numpy as np
import pytest

from drake_pbds.scenario.config import ConfigError, load_scenario
from drake_pbds.core import Sphere
from drake_pbds.core import SphereObstacles, SphereAttractor, SphereDamping
from drake_pbds.core import PbdsTree
from drake_pbds.scenario.diagram import build, simulate
from drake_pbds.analysis.ds_rollout import (
    DsIntegrationError,
    integrate_node_ds,
    rollout_sphere_ds,
    tangent_to_chart,
)
from drake_pbds.analysis.metrics import (
    CHATTER_ACCELERATION,
    GOAL_TOLERANCE_M,
    compute_metrics,
    convergence,
    sign_changes_per_second,
)

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "diagrams" / "iiwa_sphere_obstacles.yaml"
# these runs assert the health flags, not the tracking: the pure DS reference is skipped
NO_REFERENCE = "not computed by the health tests"


def unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def on(sphere, direction):
    return sphere.center + sphere.radius * unit(direction)


# -- the reference DS ---------------------------------------------------------------------
def _cluttered_tree():
    """A 0.22 m sphere with five 2-3 cm obstacles along the way and the
    paper's metric in metres (a = 1, b = 3: stiff near the obstacles)."""
    sp = Sphere([0.6, 0.0, 0.45], 0.22)
    start, goal = on(sp, [-1, 0.9, 0.8]), on(sp, [-1, -0.9, 0.6])
    obstacles = [on(sp, d) for d in ([-1, 0.55, 0.78], [-1, 0.2, 0.62], [-1, -0.15, 0.82],
                                     [-1, -0.45, 0.6], [-1, -0.7, 0.78])]
    tree = PbdsTree(sp, "S")
    tree.add_task("S", SphereAttractor(sp, goal, 10.0))
    tree.add_task("S", SphereDamping(sp, 5.0))
    tree.add_task("S", SphereObstacles(sp, obstacles, [0.02, 0.03, 0.025, 0.02, 0.03],
                                         a=1.0, b=3.0, length_scale=1.0))
    return tree, sp, start, goal


@pytest.mark.slow
def test_the_reference_matches_a_fine_fixed_step_where_the_old_10_ms_one_jumps():
    tree, sp, start, goal = _cluttered_tree()
    duration = 3.0
    ref = integrate_node_ds(tree, "S", start, np.zeros(3), duration, 1e-3)
    fine = rollout_sphere_ds(tree, "S", start, np.zeros(3), 1e-4, duration)
    old = rollout_sphere_ds(tree, "S", start, np.zeros(3), 1e-2, duration)
    at = np.searchsorted(fine.t, ref.t - 1e-9)
    assert np.max(np.linalg.norm(ref.p - fine.p[at], axis=1)) < 1e-4
    assert ref.error_estimate < 1e-4
    at_old = np.searchsorted(fine.t, old.t - 1e-9)
    assert np.max(np.linalg.norm(old.p - fine.p[at_old], axis=1)) > 1e-2  # the old one jumps


def test_a_ds_that_blows_up_is_an_error_not_a_figure():
    """An obstacle 3 mm from the start with a stiff metric and a fast start
    towards it: the integrator cannot meet its accuracy and says so."""
    sp = Sphere([0.0, 0.0, 0.0], 0.3)
    start = on(sp, [0, 0, 1])
    obstacle = sp.geodesic_circle([0, 0, 1], 0.013, [0.0])[0]  # boundary 3 mm away
    tree = PbdsTree(sp, "S")
    tree.add_task("S", SphereAttractor(sp, on(sp, [1, 0, 0.2]), 10.0))
    tree.add_task("S", SphereDamping(sp, 5.0))
    tree.add_task("S", SphereObstacles(sp, [obstacle], [0.01], a=1.0, b=3.0,
                                         length_scale=1.0))
    toward = unit(obstacle - start)
    with pytest.raises(DsIntegrationError, match="cannot be integrated|blew up"):
        integrate_node_ds(tree, "S", start, 5.0 * toward, 1.0, 1e-3)


# -- convergence, stall, chattering --------------------------------------------------------
def test_convergence_needs_the_goal_at_the_end_and_staying_there():
    t = np.linspace(0.0, 3.0, 3001)
    arrive = np.maximum(0.1 * (1.0 - t), 0.0)  # at the goal from t = 1
    assert convergence(t, arrive) == (True, pytest.approx(0.95, abs=1e-3))
    late = np.maximum(0.1 * (2.8 - t), 0.0)  # arrives 0.25 s before the end: not settled
    ok, t_goal = convergence(t, late)
    assert not ok and t_goal == pytest.approx(2.75, abs=1e-3)
    short = np.full_like(t, 2 * GOAL_TOLERANCE_M)
    assert convergence(t, short) == (False, None)
    leaves = arrive.copy()
    leaves[2000:2100] = 0.01  # passes the goal and comes back: time counts from the return
    assert convergence(t, leaves)[1] == pytest.approx(t[2100])


def test_sign_changes_count_only_swings_beyond_the_threshold():
    t = np.linspace(0.0, 2.0, 2001)
    chatter = 3.0 * np.sign(np.sin(2 * np.pi * 25 * t))  # 50 sign changes per second
    noise = 0.1 * CHATTER_ACCELERATION * np.sign(np.sin(2 * np.pi * 200 * t))
    smooth = 2.0 * np.sin(2 * np.pi * 0.5 * t)  # 1 per second
    rates = sign_changes_per_second(np.stack([chatter, noise, smooth], axis=1), t,
                                    CHATTER_ACCELERATION)
    assert rates[0] == pytest.approx(50.0, rel=0.05)
    assert rates[1] == 0.0
    assert rates[2] == pytest.approx(1.0, abs=0.6)


@pytest.mark.slow
def test_an_unfinished_run_is_reported_not_converged_and_a_bang_bang_one_chattering():
    """Half a second of the paper's scene: not converged, still moving. With
    an attractor 100x too stiff for acceleration limits cut 10x, the QP
    saturates on alternate sides and the joints chatter: flagged, and the QP
    statistics show the limits active and OSQP working hard."""
    config = load_scenario(PAPER)
    sim = build(config)
    _, logs = simulate(sim, 0.5)
    m = compute_metrics(sim, logs, reference_failure=NO_REFERENCE)
    assert not m["converged"] and m["time_to_goal_s"] is None and not m["stalled"]
    assert not m["chattering"]
    tight = copy.deepcopy(config)
    tight.qp.acceleration_limit = [1.0] * 7
    tight.tasks.attractor.stiffness = 1000.0
    sim = build(tight)
    _, logs = simulate(sim, 1.5)
    m = compute_metrics(sim, logs, reference_failure=NO_REFERENCE)
    assert not m["converged"]
    assert m["chattering"], m["acceleration_sign_changes_per_s_max"]
    assert m["qp"]["limit_active_fraction"]["acceleration"] > 0.5
    assert m["qp"]["iterations"]["median"] > 100


# -- checks before a run ----------------------------------------------------------------------
@pytest.mark.parametrize("change, key", [
    (lambda c: setattr(c.sphere, "center", [1.0, 0.0, 0.5]), "start: inverse kinematics"),
    (lambda c: (setattr(c.sphere, "radius", 0.6), setattr(c, "goal", type(c.goal)(
        direction=[1.0, 0.0, 0.0]))), "goal: inverse kinematics cannot put the tool point"),
    (lambda c: setattr(c.initial, "q", [0.0, 0.5, 0.0, -1.0, 0.0, 1.0, 0.0]),
     "initial.q: puts the tool point"),
    (lambda c: setattr(c.qp, "torque_scale", 5.0), "qp.torque_scale: must be at most 1"),
    (lambda c: setattr(c.qp, "velocity_scale", 1.5), "qp.velocity_scale: must be at most 1"),
])
def test_what_cannot_work_is_refused_before_the_run(change, key):
    config = load_scenario(PAPER)
    change(config)
    with pytest.raises(ConfigError, match=key):
        build(config, file="f.yaml")


# -- the scale-free barrier ----------------------------------------------------------------------
def test_the_barrier_reads_distances_in_units_of_the_radius():
    """The obstacle task on two spheres, at the same relative state (chart
    coordinates and velocities equal, obstacle and radius scaled): its
    weights are equal and its J and b scale with the radius, so the barrier
    acts at the same relative distance on any sphere. In metres
    (length_scale 1) it does not."""
    rng = np.random.default_rng(7)
    for _ in range(20):
        x, xd = rng.uniform(-0.6, 0.6, 2), rng.normal(size=2)
        direction = rng.normal(size=3)
        terms = {}
        for r, scale in ((0.05, None), (1.0, None), (0.05, 1.0), (1.0, 1.0)):
            sp = Sphere(np.zeros(3), r)
            state = sp.state(x, xd, 0)
            obstacle = SphereObstacles(sp, [on(sp, direction)], [0.02 * r],
                                         length_scale=scale)
            terms[r, scale] = obstacle.terms(state)
        (J1, W1, b1), (J2, W2, b2) = terms[0.05, None], terms[1.0, None]
        assert np.array_equal(W1, W2)
        assert np.allclose(J2, J1 / 0.05, rtol=1e-9) and np.allclose(b2, b1 / 0.05, rtol=1e-9)
        (_, W1m, b1m), (_, W2m, b2m) = terms[0.05, 1.0], terms[1.0, 1.0]
        if W1m[0] and W2m[0]:
            assert not np.allclose(b2m, b1m / 0.05, rtol=1e-3)


@pytest.mark.slow  # closed loops of the pure S^2 DS
@pytest.mark.parametrize("radius", [0.05, 0.3, 1.0])
def test_the_defaults_reach_the_goal_around_the_obstacle_on_any_sphere(radius):
    sp = Sphere(np.zeros(3), radius)
    tree = PbdsTree(sp, "S")
    goal = on(sp, [-1, -1, 1])
    tree.add_task("S", SphereAttractor(sp, goal, 10.0, potential="chordal"))
    tree.add_task("S", SphereDamping(sp, 5.0))
    obstacle = SphereObstacles(sp, [on(sp, [-1, 0, 1.1])], [radius / 6])
    tree.add_task("S", obstacle)
    tr = integrate_node_ds(tree, "S", on(sp, [-1, 1, 1]), np.zeros(3), 6.0, 1e-2)
    gaps = [sp.geodesic_distance(p, obstacle.centers[0]) - obstacle.radii[0] for p in tr.p]
    assert min(gaps) > 0.05 * radius
    assert np.linalg.norm(tr.p[-1] - goal) < 1e-3 * radius


# -- the smooth attractor ------------------------------------------------------------------------
def _energies(tree, sphere, tr):
    out = []
    for p, pd in zip(tr.p, tr.pd):
        x, c = sphere.chart_point(p)
        out.append(tree.energy("S", x, tangent_to_chart(sphere, x, c, pd), c))
    return np.array(out)


@pytest.mark.slow  # closed loops of the pure S^2 DS
@pytest.mark.parametrize("offset, speed", [(0.0, 0.3), (0.02, 0.3), (1e-6, 0.0)])
def test_from_the_antipode_the_chordal_energy_never_increases(offset, speed):
    """Started at or next to the goal's antipode (the potential's maximum),
    moving across it or at rest: with the chordal potential the tree's energy
    never increases; moving, the tool reaches the goal (at rest 1e-6 rad off,
    it leaves the maximum, an unstable equilibrium, at ~1.5 /s: slowly)."""
    sp = Sphere([0.7, 0.0, 0.5], 0.3)
    g = unit([-1, -1, 1])
    side = unit(np.cross(g, [0.0, 0.0, 1.0]))
    tree = PbdsTree(sp, "S")
    tree.add_task("S", SphereAttractor(sp, on(sp, g), 10.0, potential="chordal"))
    tree.add_task("S", SphereDamping(sp, 5.0))
    tr = integrate_node_ds(tree, "S", on(sp, -g + offset * side), -speed * side, 8.0,
                             1e-3, accuracy=1e-8)
    E = _energies(tree, sp, tr)
    assert np.max(np.diff(E)) <= 1e-9 * E[0]
    if speed:
        assert np.linalg.norm(tr.p[-1] - on(sp, g)) < 1e-3
