"""A start pose by inverse kinematics: the joints that put a tool frame's
origin at a point, its z-axis along a direction, closest to a seed (Drake's
``InverseKinematics``)."""

from __future__ import annotations

import numpy as np
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.plant import MultibodyPlant
from pydrake.solvers import Solve

from drake_pbds.core.robot import BodyFrame

POSITION_TOLERANCE = 1e-6  # m, on the tool point
AXIS_TOLERANCE = 1e-4      # rad, on the tool axis when it is exact


def default_ik_seed(plant: MultibodyPlant) -> np.ndarray:
    """The middle of each joint's range (0 for an unlimited joint), with the
    iiwa's elbow and wrist bent (-pi/4, pi/4 on joints 4 and 6) where their
    ranges allow, as the paper's runs."""
    lo, hi = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    seed = np.where(np.isfinite(lo) & np.isfinite(hi), 0.5 * (lo + hi), 0.0)
    for j, value in ((3, -np.pi / 4), (5, np.pi / 4)):
        if j < seed.size and lo[j] < value < hi[j]:
            seed[j] = value
    return seed


def tool_pose_joints(tool: BodyFrame, point, axis=None, seed=None,
                     axis_exact: bool = True) -> np.ndarray | None:
    """The joints of ``tool.plant`` that put the origin of ``tool`` (a
    :class:`~drake_pbds.core.robot.BodyFrame`) at the world ``point`` and its
    z-axis along the world direction ``axis`` (None: free), exactly or, with
    ``axis_exact=False``, as close as the arm allows; closest to ``seed``
    (None: :func:`default_ik_seed`). None when there is no such pose."""
    plant = tool.plant
    n = plant.num_positions()
    seed = default_ik_seed(plant) if seed is None else np.asarray(seed, float)
    point = np.asarray(point, float)
    ik = InverseKinematics(plant)
    ik.AddPositionConstraint(tool.frame, tool.offset, plant.world_frame(),
                             point - POSITION_TOLERANCE, point + POSITION_TOLERANCE)
    if axis is not None:
        axis = np.asarray(axis, float) / np.linalg.norm(axis)
        z = tool.rotation[:, 2]
        if axis_exact:
            ik.AddAngleBetweenVectorsConstraint(plant.world_frame(), axis, tool.frame, z,
                                                0.0, AXIS_TOLERANCE)
        else:
            ik.AddAngleBetweenVectorsCost(plant.world_frame(), axis, tool.frame, z, 1.0)
    prog = ik.get_mutable_prog()
    prog.AddQuadraticErrorCost(np.eye(n), seed, ik.q())
    prog.SetInitialGuess(ik.q(), seed)
    result = Solve(prog)
    return result.GetSolution(ik.q()) if result.is_success() else None
