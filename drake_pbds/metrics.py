"""Figures of merit of a finished closed-loop run, from its logs, and the
health flags that say when a figure may not mean what it seems.

The reference of ``tracking_rmse_m`` is the pure S^2 DS (the ``s2`` node's
subtree, no robot) from the logged initial tool point with zero velocity,
as in the paper's Fig. 4c, integrated with error control
(:func:`drake_pbds.ds_rollout.integrate_sphere_ds`) and sampled at the
control period. When it cannot be integrated, the tracking figures are
null and ``reference.failed`` says why: never a figure from a reference that
blew up.

Convergence (``converged``): within :data:`GOAL_TOLERANCE_M` of the goal
at the end and for the last :data:`SETTLE_S` of the run;
``time_to_goal_s`` is the time from which it stayed within it.
``stalled``: not converged, and the tool point at rest at the end.
``chattering``: some joint's acceleration changes sign (beyond
:data:`CHATTER_ACCELERATION` rad/s^2 on both sides) more than
:data:`CHATTER_RATE` times per second on average.
"""

from __future__ import annotations

import numpy as np

from drake_pbds.core.qp import LIMIT_KINDS
from drake_pbds.core.systems import DIAGNOSTICS
from drake_pbds.diagram import Simulation
from drake_pbds.ds_rollout import DsIntegrationError, ReferenceTrajectory, integrate_sphere_ds
from drake_pbds.scenario import S2, sphere_tree

GOAL_TOLERANCE_M = 5e-3
SETTLE_S = 0.5            # s within the tolerance at the end, to count as converged
STALL_SPEED = 1e-3        # m/s: the tool point is at rest below this
CHATTER_ACCELERATION = 0.5  # rad/s^2: sign changes between values beyond +-this count
CHATTER_RATE = 20.0       # sign changes per second (mean over the run) that flag chattering


def ds_reference(sim: Simulation, logs: dict) -> ReferenceTrajectory:
    """The pure S^2 DS from the run's initial tool point, at rest, sampled at
    the control period (DsIntegrationError if it cannot be integrated)."""
    p0 = logs["ee_p"][0]
    duration = float(logs["t"][-1])
    tree = sphere_tree(sim.config, sim.geometry)
    period = sim.config.control_period
    return integrate_sphere_ds(tree, S2, p0, np.zeros(3), max(duration, period), period,
                               sim.config.reference_accuracy)


def sign_changes_per_second(a: np.ndarray, t: np.ndarray, threshold: float) -> np.ndarray:
    """Per column of ``a`` (N, n): sign changes between values beyond
    +-threshold (values in between are skipped), per second of ``t``."""
    out = np.zeros(a.shape[1])
    span = max(float(t[-1] - t[0]), 1e-9)
    for j in range(a.shape[1]):
        s = np.sign(a[:, j])[np.abs(a[:, j]) > threshold]
        out[j] = np.count_nonzero(np.diff(s)) / span
    return out


def convergence(t: np.ndarray, distance: np.ndarray) -> tuple[bool, float | None]:
    """(converged, time_to_goal_s) of a distance-to-goal signal."""
    outside = np.flatnonzero(distance > GOAL_TOLERANCE_M)
    if outside.size and outside[-1] == len(t) - 1:
        return False, None
    k = 0 if outside.size == 0 else outside[-1] + 1
    return bool(t[-1] - t[k] >= SETTLE_S - 1e-9), float(t[k])


def compute_metrics(sim: Simulation, logs: dict, reference: ReferenceTrajectory | None = None,
                    reference_failure: str | None = None) -> dict:
    """The run's figures and health flags. ``reference`` is the pure DS to
    track; without it (and without ``reference_failure``, the message of
    a failed one), it is computed here."""
    geo = sim.geometry
    sphere = geo.sphere
    n = sim.q0.size
    t = logs["t"]
    p, pd = logs["ee_p"], logs["ee_v"]
    q, v = logs["state"][:, :n], logs["state"][:, n:]
    tau = logs["tau"]
    diag = logs["diagnostics"][1:]  # the initialization update is not a control step
    col = {name: i for i, name in enumerate(DIAGNOSTICS)}
    nominal = sim.nominal_limits

    radial = np.linalg.norm(p - sphere.center, axis=1)
    distance = np.linalg.norm(p - geo.goal, axis=1)
    converged, time_to_goal = convergence(t, distance)
    stalled = not converged and float(np.linalg.norm(pd[-1])) < STALL_SPEED
    changes = sign_changes_per_second(logs["qdd_qp"], t, CHATTER_ACCELERATION)

    failed = reference_failure
    if reference is None and failed is None:
        try:
            reference = ds_reference(sim, logs)
        except DsIntegrationError as err:
            failed = str(err)
    if reference is not None:
        idx = np.minimum(np.searchsorted(t, reference.t - 1e-9), len(t) - 1)
        err = p[idx] - reference.p
        rmse = np.sqrt(np.mean(err**2, axis=0))
        tracking = {"x": float(rmse[0]), "y": float(rmse[1]), "z": float(rmse[2])}
        ds_goal = float(np.linalg.norm(reference.p[-1] - geo.goal))
        ref_info = {"failed": None, "error_estimate_m": reference.error_estimate,
                    "steps": reference.steps,
                    "goal_distance_final_m": ds_goal,
                    "deviation_final_m": float(np.linalg.norm(reference.p[-1] - p[-1])),
                    "converged": convergence(reference.t,
                                             np.linalg.norm(reference.p - geo.goal, axis=1))[0]}
    else:
        tracking = {"x": None, "y": None, "z": None}
        ref_info = {"failed": failed, "error_estimate_m": None, "steps": None,
                    "goal_distance_final_m": None, "deviation_final_m": None,
                    "converged": None}

    margin = np.minimum(q - nominal.q_min, nominal.q_max - q)
    iterations = diag[:, col["iterations"]]
    active = {kind: float(np.mean(diag[:, col[f"{kind}_active"]] != 0)) for kind in LIMIT_KINDS}
    return {
        "duration_s": float(t[-1]),
        "goal_tolerance_m": GOAL_TOLERANCE_M,
        "converged": converged,
        "time_to_goal_s": time_to_goal,
        "stalled": stalled,
        "chattering": bool(np.max(changes) > CHATTER_RATE),
        "acceleration_sign_changes_per_s_max": float(np.max(changes)),
        "goal_distance_final_m": float(distance[-1]),
        "obstacle_clearance_min_m": geo.clearance(p),
        "sphere_deviation_max_m": float(np.max(np.abs(radial - sphere.radius))),
        "tracking_rmse_m": tracking,
        "reference": ref_info,
        "torque_ratio_max": float(np.max(np.abs(tau) / nominal.tau_max)),
        "velocity_ratio_max": float(np.max(np.abs(v) / nominal.v_max)),
        "joint_limit_margin_min_rad": float(np.min(margin)),
        "qp": {
            "iterations": {"median": float(np.median(iterations)),
                           "p99": float(np.percentile(iterations, 99)),
                           "max": float(np.max(iterations))},
            "limit_active_fraction": active,
            "slack_max": float(np.max(diag[:, col["slack_norm"]])),
        },
        "qp_failures": int(logs["diagnostics"][-1, col["failures"]]),
        "invalid_states": int(logs["diagnostics"][-1, col["invalid_states"]]),
        "nan_outputs": int(np.count_nonzero(~np.isfinite(tau).all(axis=1))),
    }


def verdict(metrics: dict) -> str:
    """One line a person reads first: did the run do what it should?"""
    problems = []
    if metrics["reference"]["failed"]:
        problems.append(f"no tracking figures: {metrics['reference']['failed']}")
    if metrics["chattering"]:
        problems.append(f"chattering ({metrics['acceleration_sign_changes_per_s_max']:.0f} "
                        "acceleration sign changes per second)")
    if metrics["qp_failures"]:
        problems.append(f"{metrics['qp_failures']} QP failures")
    if metrics["invalid_states"]:
        problems.append(f"{metrics['invalid_states']} invalid states")
    d = metrics["goal_distance_final_m"] * 1e3
    if metrics["converged"]:
        head = f"converged: within {GOAL_TOLERANCE_M * 1e3:g} mm of the goal from " \
               f"t = {metrics['time_to_goal_s']:.2f} s (final {d:.2f} mm)"
    else:
        how = "stalled" if metrics["stalled"] else "still moving" \
            if metrics["time_to_goal_s"] is None else "not settled"
        head = f"NOT converged: {d:.1f} mm from the goal at the end ({how})"
    return "; ".join([head] + problems)
