"""Reliability of the closed loop (issue #6): infeasible demands, bad states,
singular and edge configurations, pushes and model error.

Every case checks the safety bars on every control step of the run: finite
torques and states, |tau| within the QP's (possibly scaled) effort limits,
|v| within the velocity limits (the QP backs its bound off by OSQP's
tolerance, so no slack is granted here), q
strictly inside the position limits, the tool point outside every obstacle;
and, where the property allows it, that the robot still converges (final
goal distance < 5 mm, the campaign's definition). Durations are as short as
the property allows: the paper's scenario converges in ~2.5 s.

Disturbances come from :mod:`drake_pbds.scenario.disturbances` through the
``state_filter`` and ``applied_force`` hooks of :func:`drake_pbds.scenario.diagram.build`.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from drake_pbds.scenario.config import ObstacleConfig, SpherePoint, load_scenario, validate
from drake_pbds.scenario.diagram import build, simulate
from drake_pbds.scenario.disturbances import EndEffectorPush, Push, StateCorruption
from drake_pbds.analysis.metrics import compute_metrics
from drake_pbds.core import InverseDynamicsQp
from drake_pbds.core.qp_relaxed import LeastBoxSlack
from drake_pbds.core import DIAGNOSTICS

DIAGRAMS = Path(__file__).resolve().parents[2] / "diagrams"
PAPER = DIAGRAMS / "iiwa_sphere_obstacles.yaml"
THREE = DIAGRAMS / "iiwa_sphere_three_obstacles.yaml"
CONVERGED_M = 5e-3
COL = {name: i for i, name in enumerate(DIAGNOSTICS)}


def unit(v) -> np.ndarray:
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def scenario(path=PAPER, **changes):
    config = load_scenario(path)
    for key, value in changes.items():
        obj = config
        *parents, leaf = key.split("__")
        for p in parents:
            obj = getattr(obj, p)
        setattr(obj, leaf, value)
    validate(config)  # build() does not: a bad edit must not go unnoticed
    return config


def run(config, duration, schedule=(), **hooks):
    """Simulate; ``schedule`` is [(t, action(sim, simulator))] run at time t."""
    sim = build(config, **hooks)
    if not schedule:
        _, logs = simulate(sim, duration)
    else:
        simulator = sim.simulator()
        for t, action in schedule:
            simulator.AdvanceTo(t)
            action(sim, simulator)
        simulator.AdvanceTo(duration)
        sim.diagram.ForcedPublish(simulator.get_context())
        logs = sim.logs(simulator)
    # no test here asserts the tracking of the pure DS: its reference (an
    # error-controlled integration, slow next to a stiff barrier) is skipped
    m = compute_metrics(sim, logs, reference_failure="not computed by the reliability tests")
    print(f"\n{config.duration if duration is None else duration:g} s: "
          f"goal {m['goal_distance_final_m'] * 1e3:.2f} mm, "
          f"tau {m['torque_ratio_max']:.4f}, v {m['velocity_ratio_max']:.7f}, "
          f"margin {m['joint_limit_margin_min_rad']:.4f} rad, "
          f"clearance {m['obstacle_clearance_min_m'] * 1e3:.1f} mm, "
          f"sphere dev {m['sphere_deviation_max_m'] * 1e3:.2f} mm, "
          f"fallbacks {m['qp_failures']}, invalid {m['invalid_states']}")
    return sim, logs, m


def assert_safe(sim, logs, m):
    """The bars, checked on every logged control step."""
    n = sim.q0.size
    x, tau, diag = logs["state"], logs["tau"], logs["diagnostics"]
    q, v = x[:, :n], x[:, n:]
    nominal = sim.nominal_limits
    assert np.all(np.isfinite(tau)), "non-finite torque"
    assert np.all(np.isfinite(x)), "non-finite state"
    assert m["nan_outputs"] == 0
    assert np.all(np.abs(tau) <= sim.limits.tau_max), \
        f"torque ratio {np.max(np.abs(tau) / sim.limits.tau_max)} of the QP's limit"
    assert np.all(np.abs(v) <= nominal.v_max), f"velocity ratio {m['velocity_ratio_max']}"
    assert np.all(q > nominal.q_min) and np.all(q < nominal.q_max), \
        f"joint margin {m['joint_limit_margin_min_rad']}"
    assert m["obstacle_clearance_min_m"] > 0.0
    # the reported fallbacks are the steps flagged as fallbacks (one logged
    # sample per control update; the log repeats its last sample)
    _, once = np.unique(logs["t"], return_index=True)
    assert m["qp_failures"] == int(np.count_nonzero(diag[once, COL["fallback"]] > 0.5))


def qp_context(sim, simulator):
    """The QP block's (mutable) Context in the simulator's."""
    return sim.qp.GetMyMutableContextFromRoot(simulator.get_mutable_context())


def gravity_hold(sim, q) -> np.ndarray:
    """-h(q, 0) of the controller's model: the torque holding the arm at q."""
    ws = sim.model.workspace()
    ws.set_state(np.array(q, float), np.zeros(sim.q0.size))
    return ws.gravity_torque()


def goal_distance(sim, logs) -> np.ndarray:
    return np.linalg.norm(logs["ee_p"] - sim.geometry.goal, axis=1)


def sphere_deviation(sim, logs) -> np.ndarray:
    s = sim.geometry.sphere
    return np.abs(np.linalg.norm(logs["ee_p"] - s.center, axis=1) - s.radius)


# -- 1. infeasible demands -----------------------------------------------------
@pytest.mark.slow
def test_effort_limits_cut_to_20_percent():
    # the nominal run peaks at 20.6 % of the effort limits: 20 % binds
    sim, logs, m = run(scenario(qp__torque_scale=0.2), 4.0)
    assert_safe(sim, logs, m)
    assert m["torque_ratio_max"] <= 0.2
    assert np.any(logs["diagnostics"][:, COL["torque_active"]] > 0), "the limit never bound"
    assert m["goal_distance_final_m"] < CONVERGED_M


@pytest.mark.slow
def test_effort_limits_barely_above_gravity_widen_the_box_and_recover():
    # gravity alone needs 13.2 % of joint 4's limit at the start: at 14 % the
    # torques cannot meet the acceleration box for a few steps (braking joint
    # 4 needs more torque). The box gives by its least slack, reported, the
    # torques hold, and no step brakes (the fallback)
    sim, logs, m = run(scenario(qp__torque_scale=0.14), 6.0)
    assert_safe(sim, logs, m)
    assert m["torque_ratio_max"] <= 0.14
    diag = logs["diagnostics"]
    widened = diag[:-1, COL["box_slack"]] > 0
    assert np.any(widened), "the limit was meant to make the box infeasible for a while"
    assert m["qp"]["box_relaxed_steps"] == np.count_nonzero(widened[1:])
    assert m["qp"]["box_slack_max_radps2"] > 0
    assert np.all(diag[:-1][widened, COL["success"]] == 1)
    assert m["qp_failures"] == 0 and not np.any(diag[:, COL["fallback"]] > 0.5)
    assert m["goal_distance_final_m"] < CONVERGED_M


@pytest.mark.slow
def test_qp_that_always_fails_brakes_and_holds_the_arm(monkeypatch):
    # OSQP stopped after one iteration, short of a tolerance it cannot meet in
    # one (from a good warm start, one iteration can meet 1e-5), and the
    # relaxed programs failing too: every step is a fallback (a brake)
    monkeypatch.setattr(LeastBoxSlack, "solve", lambda self, *args: None)
    solves = []
    solve = InverseDynamicsQp.solve

    def counted(self, *args, **kwargs):
        sol = solve(self, *args, **kwargs)
        solves.append(sol.success)
        return sol

    monkeypatch.setattr(InverseDynamicsQp, "solve", counted)  # one call per control update
    sim, logs, m = run(scenario(qp__osqp={"max_iter": 1, "eps_abs": 1e-12, "eps_rel": 0.0}),
                       0.5)
    assert_safe(sim, logs, m)
    diag = logs["diagnostics"]
    assert np.all(diag[:, COL["fallback"]] == 1)
    assert np.all(diag[:, COL["success"]] == 0)
    # every control update failed and was counted (one logged sample per update)
    assert len(solves) > 0 and not any(solves)
    # (less simulate's warm-up solve, in a scratch Context, before the loop)
    assert m["qp_failures"] == len(solves) - 1 == np.unique(logs["t"]).size
    n = sim.q0.size
    assert np.max(np.abs(logs["state"][:, n:])) < 1e-2
    assert np.max(np.abs(logs["state"][:, :n] - sim.q0)) < 1e-3


@pytest.mark.slow
def test_tight_acceleration_limit_then_restored():
    tight, t_restore = 0.2, 1.5
    saved = {}

    def tighten(sim, simulator):
        ctx = qp_context(sim, simulator)
        L = sim.qp.limits(ctx)
        saved["limits"] = L
        n = L.qdd_max.size  # braking must stay within the limit
        sim.qp.set_limits(ctx, dataclasses.replace(L, qdd_max=np.full(n, tight),
                                                   a_brake=np.full(n, 0.5 * tight)))

    def restore(sim, simulator):
        sim.qp.set_limits(qp_context(sim, simulator), saved["limits"])

    sim, logs, m = run(scenario(), 5.0, schedule=[(0.0, tighten), (t_restore, restore)])
    assert_safe(sim, logs, m)
    t, qdd = logs["t"], logs["qdd_qp"]
    during = (t > 0.002) & (t <= t_restore)
    assert np.max(np.abs(qdd[during])) <= tight * (1 + 1e-3)  # OSQP's tolerance
    assert np.max(np.abs(qdd[t > t_restore + 0.01])) > 2 * tight  # restored
    dist = goal_distance(sim, logs)
    assert dist[np.searchsorted(t, t_restore)] > 0.2  # it was held back
    assert m["goal_distance_final_m"] < CONVERGED_M


@pytest.mark.slow
def test_effort_limits_cut_mid_run_then_restored():
    # 14 % of the effort limits (gravity needs 13.2 %) for 1.5 s, then 100 %
    frac, t_restore = 0.14, 1.5
    saved = {}

    def cut(sim, simulator):
        ctx = qp_context(sim, simulator)
        saved["limits"] = L = sim.qp.limits(ctx)
        sim.qp.set_limits(ctx, dataclasses.replace(L, tau_max=frac * L.tau_max))

    def restore(sim, simulator):
        sim.qp.set_limits(qp_context(sim, simulator), saved["limits"])

    sim, logs, m = run(scenario(), 5.0, schedule=[(0.0, cut), (t_restore, restore)])
    assert_safe(sim, logs, m)
    t = logs["t"]
    ratio = np.max(np.abs(logs["tau"]) / sim.nominal_limits.tau_max, axis=1)
    # (the sample at t = 0 is the initialization update, before the cut)
    assert np.max(ratio[(t > 1.5e-3) & (t <= t_restore)]) <= frac
    assert np.max(ratio[t > t_restore + 2e-3]) > frac  # the restored limits are used
    assert m["goal_distance_final_m"] < CONVERGED_M


@pytest.fixture(scope="module")
def stiff_attractor():
    # attractor stiffness 1000 (100x): accelerations far above the limits (the
    # model's own, 8.6-15.7 rad/s^2: it settles within 5 mm after ~2.2 s)
    return run(scenario(tasks__attractor__stiffness=1000.0), 2.5)


@pytest.mark.slow
def test_huge_attractor_stiffness_is_safe_and_converges(stiff_attractor):
    sim, logs, m = stiff_attractor
    assert_safe(sim, logs, m)
    assert np.any(logs["diagnostics"][:, COL["acceleration_active"]] > 0)
    assert m["goal_distance_final_m"] < CONVERGED_M


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="an infeasible attractor demand (100x stiffness) takes "
                   "the tool ~18 mm off the sphere: the slack is now weighed in the ee node's "
                   "metric (surface weight 100; was ~240 mm with an isotropic slack), but with "
                   "accelerations and velocities saturated the radial acceleration is not there")
def test_huge_attractor_stiffness_stays_near_the_sphere(stiff_attractor):
    sim, logs, m = stiff_attractor
    assert m["sphere_deviation_max_m"] < 0.01


def test_qp_honours_a_tightened_torque_limit():
    sim = build(scenario())
    qp = sim.qp.qp
    q, v = sim.q0, np.zeros_like(sim.q0)
    ws = sim.model.workspace()
    ws.set_state(q, v)
    M, h = ws.dynamics()
    J, jdv = np.zeros((qp.m, qp.n)), np.zeros(qp.m)
    qdd_d = np.full(qp.n, 5.0)
    sol = qp.solve(M, h, J, jdv, qdd_d, np.zeros(qp.m), q, v)
    assert sol.success and np.allclose(M @ sol.qdd + h, sol.tau, atol=1e-4)
    tight = 0.5 * np.abs(sol.tau) + 1e-3
    limits = dataclasses.replace(qp.limits, tau_max=np.minimum(qp.limits.tau_max, tight))
    sol = qp.solve(M, h, J, jdv, qdd_d, np.zeros(qp.m), q, v, guess=sol.z,
                   bounds=qp.prepare(limits))
    # solved by the QP (the fallback would meet both checks below by construction),
    # with the new limit binding
    assert sol.success and not sol.fallback and sol.active[0].any()
    assert np.all(np.abs(sol.tau) <= limits.tau_max)
    assert np.allclose(M @ sol.qdd + h, sol.tau, atol=1e-4)


# -- 2. bad state --------------------------------------------------------------
CORRUPTIONS = {
    # name: (windows, value, indices, duration, must converge)
    "nan_all_5_steps": ([(1.0, 1.005)], np.nan, None, 4.0, True),
    "nan_all_50_ms": ([(1.0, 1.05)], np.nan, None, 4.0, True),
    "inf_one_velocity": ([(1.0, 1.003)], np.inf, [9], 1.5, False),
    "nan_one_position_twice": ([(0.5, 0.503), (1.2, 1.202)], np.nan, [2], 1.5, False),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", list(CORRUPTIONS))
def test_invalid_state_gives_safe_torque_is_flagged_and_resumes(name):
    windows, value, indices, duration, converge = CORRUPTIONS[name]
    def corrupt(plant):
        return StateCorruption(plant.num_multibody_states(), windows, value, indices)

    sim, logs, m = run(scenario(), duration, state_filter=corrupt)
    assert_safe(sim, logs, m)
    t, tau, diag = logs["t"], logs["tau"], logs["diagnostics"]
    flagged = np.flatnonzero(diag[:-1, COL["invalid_state"]] > 0.5)
    steps = sum(int(round((b - a) / sim.config.control_period)) for a, b in windows)
    assert len(flagged) == steps
    assert m["invalid_states"] == steps
    dt = sim.config.control_period
    assert all(any(a <= t[i] <= b + 2 * dt for a, b in windows) for i in flagged)
    assert m["qp_failures"] == 0  # an invalid state is not a QP failure
    n = sim.q0.size
    ref = np.hstack([logs["qdd_desired"], logs["task_acceleration"]])
    assert np.all(np.isfinite(ref))  # the PBDS's NaN outputs never reach the log
    for block in np.split(flagged, np.flatnonzero(np.diff(flagged) > 1) + 1):
        safe = tau[block]
        assert np.all(safe == safe[0])  # held for the whole window
        # the last valid gravity compensation: -h(q, 0) at a state just before
        g = [np.linalg.norm(gravity_hold(sim, logs["state"][i, :n]) - safe[0])
             for i in range(block[0] - 3, block[0] + 1)]
        assert min(g) < 1e-9 * np.linalg.norm(safe[0])
        # the QP's reference is the last valid one (the PBDS outputs NaN meanwhile)
        assert np.all(ref[block] == ref[block[0] - 1])
        after = block[-1] + 1
        assert diag[after, COL["success"]] == 1 and diag[after, COL["invalid_state"]] == 0
        assert not np.array_equal(tau[after + 1], safe[0])  # the QP is back
    if converge:
        assert m["goal_distance_final_m"] < CONVERGED_M


@pytest.mark.slow
def test_invalid_first_states_do_not_crash_and_the_loop_starts_when_valid():
    # no valid state yet: the torque holds the arm at its initial joints
    # against gravity (systems.QpInverseDynamicsController) until then
    def corrupt(plant):
        return StateCorruption(plant.num_multibody_states(), [(0.0, 0.01)])

    sim, logs, m = run(scenario(), 1.0, state_filter=corrupt)
    assert_safe(sim, logs, m)
    diag, tau = logs["diagnostics"], logs["tau"]
    flagged = np.flatnonzero(diag[:-1, COL["invalid_state"]] > 0.5)
    # every update in [0, 10 ms): the initialization one and the periodic ones
    assert m["invalid_states"] == 1 + int(round(0.01 / sim.config.control_period))
    hold = gravity_hold(sim, sim.q0)
    assert np.linalg.norm(hold) > 1.0
    assert np.allclose(tau[flagged], hold, rtol=1e-12, atol=1e-12)
    after = flagged[-1] + 1
    assert diag[after, COL["success"]] == 1
    assert np.all(diag[after:, COL["invalid_state"]] == 0)
    assert m["sphere_deviation_max_m"] < 1e-3  # held, not dropped


# -- 3. singular and edge configurations ----------------------------------------
@pytest.mark.slow
def test_start_at_the_goal_stays_there():
    sim, logs, m = run(scenario(goal=SpherePoint(direction=[-1.0, 1.0, 1.0])), 1.0)
    assert_safe(sim, logs, m)
    assert np.max(goal_distance(sim, logs)) < 1e-4
    assert np.max(np.abs(logs["state"][:, sim.q0.size:])) < 1e-3


@pytest.mark.slow
def test_start_next_to_an_obstacle():
    # an obstacle between start and goal, its boundary 3 mm from the start
    s, g, r, radius = unit([-1, 1, 1]), unit([-1, -1, 1]), 0.3, 0.05
    tangent = np.cross(unit(np.cross(s, g)), s)
    ang = (radius + 0.003) / r
    ob = ObstacleConfig(SpherePoint(direction=list(np.cos(ang) * s + np.sin(ang) * tangent)),
                        radius)
    sim, logs, m = run(scenario(obstacles=[ob]), 3.0)
    assert_safe(sim, logs, m)
    assert m["obstacle_clearance_min_m"] > 0.002
    assert m["goal_distance_final_m"] < CONVERGED_M


@pytest.mark.slow
@pytest.mark.parametrize("offset", [0.0, 0.01])
def test_goal_at_the_antipode_of_the_start(offset):
    # the far side of the sphere (x > centre): the arm gets there round the sphere
    s = unit([-1, 1, 1])
    goal = -np.cos(offset) * s + np.sin(offset) * unit(np.cross(s, [0, 0, 1.0]))
    sim, logs, m = run(scenario(goal=SpherePoint(direction=list(goal)), obstacles=[]), 3.0)
    assert_safe(sim, logs, m)
    assert m["goal_distance_final_m"] < CONVERGED_M
    assert m["sphere_deviation_max_m"] < 0.01


@pytest.mark.slow
@pytest.mark.parametrize("q0", [
    # wrist singular (joint 6 = 0, the 6-D Jacobian's smallest singular value
    # 0.01), tool axis not at the centre; start = where it puts the tool point
    [0.156, -0.04, 0.159, -1.795, 0.0, 0.0, 0.0],
    # joints 1 and 3 aligned (joint 2 = 0), no obstacle near the start
    [0.0, 0.0, 0.0, -1.357, 0.0, 1.219, 0.0],
], ids=["wrist_singular", "shoulder_aligned"])
def test_start_at_a_singular_configuration(q0):
    config = scenario(initial__q=q0)
    probe = build(config)
    ws = probe.model.workspace()
    ws.set_state(np.asarray(q0, float), np.zeros(7))
    p = ws.tool().p.copy()
    c, r = np.asarray(config.sphere.center), config.sphere.radius
    config.start = SpherePoint(direction=list(p - c))
    config.obstacles = [ob for ob in config.obstacles
                        if probe.geometry.sphere.geodesic_distance(
                            p, c + r * unit(ob.center.direction)) > ob.radius + 0.05]
    validate(config)
    sim, logs, m = run(config, 3.5)
    assert_safe(sim, logs, m)
    assert abs(np.linalg.norm(p - c) - r) < 1e-3  # it did start on the sphere
    assert m["goal_distance_final_m"] < CONVERGED_M


# -- 4. pushes -------------------------------------------------------------------
PUSH_DIRECTIONS = {"+x": [1, 0, 0], "-x": [-1, 0, 0], "+y": [0, 1, 0], "-y": [0, -1, 0],
                   "+z": [0, 0, 1], "-z": [0, 0, -1]}


# The push cases test the DS's own reaction: the disturbance observer (which
# would compensate most of a push within ~20 ms) is off; see
# test_observer_rejects_a_push for what it adds.
@pytest.mark.slow
@pytest.mark.parametrize("direction", [  # two in make test, all six in make test-heavy
    d if d in ("+x", "-z") else pytest.param(d, marks=pytest.mark.heavy) for d in PUSH_DIRECTIONS])
def test_push_mid_run(direction):
    t0, width, force = 0.5, 0.2, 40.0
    config = scenario(qp__disturbance_time_constant=0.0)
    f = force * np.asarray(PUSH_DIRECTIONS[direction], float)
    sim, logs, m = run(config, 4.5, applied_force=lambda plant: EndEffectorPush.on_tool(
        plant, config, [Push(t0, width, f)]))
    assert_safe(sim, logs, m)
    t, dev = logs["t"], sphere_deviation(sim, logs)
    assert np.max(dev[(t >= t0) & (t < t0 + width + 0.1)]) > 5e-4  # the push was felt
    assert np.max(dev[t > t0 + width + 1.0]) < 1e-3  # back on the sphere within 1 s
    assert m["goal_distance_final_m"] < CONVERGED_M


@pytest.mark.slow
def test_push_towards_an_obstacle():
    # three-obstacle scene (the path passes ~17 mm from obstacle 0 at 1.14 s):
    # 100 N for 0.2 s from 0.89 s, towards obstacle 0's centre
    config = scenario(THREE, qp__disturbance_time_constant=0.0)
    holder = {}

    def make(plant):
        holder["push"] = EndEffectorPush.on_tool(plant, config, [])
        return holder["push"]

    def aim(sim, simulator):
        ctx = sim.plant.GetMyContextFromRoot(simulator.get_context())
        n = sim.q0.size
        ws = sim.model.workspace()
        ws.set_state(sim.plant.GetPositions(ctx, sim.robot).copy(), np.zeros(n))
        p = ws.tool().p.copy()
        c = sim.geometry.sphere.center
        normal = unit(p - c)
        d = sim.geometry.obstacle_centers[0] - p
        d = unit(d - (d @ normal) * normal)
        holder["push"].pushes.append(Push(simulator.get_context().get_time(), 0.2, 100.0 * d))

    sim, logs, m = run(config, 5.0, schedule=[(0.89, aim)], applied_force=make)
    assert_safe(sim, logs, m)
    assert np.max(sphere_deviation(sim, logs)) > 2e-3  # the push was felt
    assert m["obstacle_clearance_min_m"] > 0.0
    assert m["goal_distance_final_m"] < CONVERGED_M


@pytest.mark.slow
def test_push_at_rest_at_the_goal_returns_to_it():
    # (a tangential push of this size takes the tool ~0.15 m away, and the
    # S^2 DS itself takes ~5 s to bring it back: too slow for this suite)
    config = scenario(goal=SpherePoint(direction=[-1.0, 1.0, 1.0]),
                      qp__disturbance_time_constant=0.0)
    sim, logs, m = run(config, 3.0, applied_force=lambda plant: EndEffectorPush.on_tool(
        plant, config, [Push(0.2, 0.2, [40.0, 0.0, 0.0])]))
    assert_safe(sim, logs, m)
    dist = goal_distance(sim, logs)
    assert np.max(dist) > 0.01  # it was pushed away
    assert dist[-1] < CONVERGED_M


@pytest.mark.slow
def test_observer_rejects_a_push():
    """The same 40 N push, with and without the disturbance observer."""
    peak = {}
    for tc in (0.0, 0.02):
        config = scenario(qp__disturbance_time_constant=tc)
        sim, logs, m = run(config, 1.2, applied_force=lambda plant: EndEffectorPush.on_tool(
            plant, config, [Push(0.5, 0.2, [40.0, 0.0, 0.0])]))
        assert_safe(sim, logs, m)
        peak[tc] = np.max(sphere_deviation(sim, logs))
    assert peak[0.02] < 0.5 * peak[0.0], peak


# -- 5. model error ---------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("mass_scale", [pytest.param(0.8, marks=pytest.mark.heavy), 1.2])
def test_controller_mass_error(mass_scale):
    # with the disturbance observer the goal is reached (without it the
    # steady-state error was ~70-90 mm)
    sim, logs, m = run(scenario(robot__controller_mass_scale=mass_scale), 4.0)
    assert_safe(sim, logs, m)
    assert m["sphere_deviation_max_m"] < 5e-3
    assert m["goal_distance_final_m"] < CONVERGED_M
    # the mass error is real: without the observer it holds the tool off the goal
    _, _, m0 = run(scenario(robot__controller_mass_scale=mass_scale,
                            qp__disturbance_time_constant=0.0), 4.0)
    assert m0["goal_distance_final_m"] > 10 * CONVERGED_M


@pytest.mark.slow
def test_unmodelled_payload():
    sim, logs, m = run(scenario(robot__payload_kg=2.0), 4.0)
    assert_safe(sim, logs, m)
    assert m["sphere_deviation_max_m"] < 5e-3
    assert m["goal_distance_final_m"] < CONVERGED_M
    # without the observer the payload's weight holds the tool far off
    _, _, m0 = run(scenario(robot__payload_kg=2.0, qp__disturbance_time_constant=0.0), 4.0)
    assert m0["goal_distance_final_m"] > 10 * CONVERGED_M
