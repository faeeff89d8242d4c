"""Figures of merit of a finished closed-loop run, from its logs.

The reference of ``tracking_rmse_m`` is the pure S^2 DS (the ``s2`` node's
subtree, no robot) integrated from the logged initial tool point with zero
velocity, as in the paper's Fig. 4c.
"""

from __future__ import annotations

import numpy as np

from drake_pbds.diagram import Simulation
from drake_pbds.ds_rollout import SphereTrajectory, rollout_sphere_ds
from drake_pbds.scenario import S2, sphere_tree
from drake_pbds.core.systems import DIAGNOSTICS

REFERENCE_DT = 0.01  # s; RK4 error at this step is ~1e-9 m on this DS


def ds_reference(sim: Simulation, logs: dict) -> SphereTrajectory:
    """The pure S^2 DS from the run's initial tool point, at rest."""
    p0 = logs["ee_p"][0]
    duration = float(logs["t"][-1])
    tree = sphere_tree(sim.config, sim.geometry)
    return rollout_sphere_ds(tree, S2, p0, np.zeros(3), REFERENCE_DT, max(duration, REFERENCE_DT))


def compute_metrics(sim: Simulation, logs: dict, reference: SphereTrajectory | None = None) -> dict:
    geo = sim.geometry
    sphere = geo.sphere
    n = sim.q0.size
    t = logs["t"]
    p = logs["ee_p"]
    q, v = logs["state"][:, :n], logs["state"][:, n:]
    tau = logs["tau"]
    diag = logs["diagnostics"]
    nominal = sim.nominal_limits

    w = p - sphere.center
    radial = np.linalg.norm(w, axis=1)
    clearance = geo.clearance(p)

    ref = ds_reference(sim, logs) if reference is None else reference
    idx = np.minimum(np.searchsorted(t, ref.t - 1e-9), len(t) - 1)
    err = p[idx] - ref.p
    rmse = np.sqrt(np.mean(err**2, axis=0))

    margin = np.minimum(q - nominal.q_min, nominal.q_max - q)
    col = {name: i for i, name in enumerate(DIAGNOSTICS)}
    return {
        "duration_s": float(t[-1]),
        "goal_distance_final_m": float(np.linalg.norm(p[-1] - geo.goal)),
        "obstacle_clearance_min_m": clearance,
        "sphere_deviation_max_m": float(np.max(np.abs(radial - sphere.radius))),
        "tracking_rmse_m": {"x": float(rmse[0]), "y": float(rmse[1]), "z": float(rmse[2])},
        "torque_ratio_max": float(np.max(np.abs(tau) / nominal.tau_max)),
        "velocity_ratio_max": float(np.max(np.abs(v) / nominal.v_max)),
        "joint_limit_margin_min_rad": float(np.min(margin)),
        "qp_failures": int(diag[-1, col["failures"]]),
        "invalid_states": int(diag[-1, col["invalid_states"]]),
        "nan_outputs": int(np.count_nonzero(~np.isfinite(tau).all(axis=1))),
    }
