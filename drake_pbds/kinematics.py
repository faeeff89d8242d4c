"""The robot model and its forward kinematics as PBDS task maps.

The iiwa14 is loaded from ``package://drake_models``; when the environment
variable ``DRAKE_PBDS_MODELS_DIR`` is set, that folder is used as the
``drake_models`` package instead of Drake's download.

:class:`RobotModel` is the controller's model (its own plant and context):
Drake is queried once per step for the tool point's pose, spatial Jacobian
and bias acceleration (world frame) and for M and h; the task maps
:class:`ToolPosition` and :class:`ToolAxisAlignment` read from it and follow
the task-map protocol of :mod:`drake_pbds.task_maps`.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import BodyIndex, JacobianWrtVariable, ModelInstanceIndex

from drake_pbds.manifolds import Euclidean, Sphere

MODELS_ENV = "DRAKE_PBDS_MODELS_DIR"


class ModelError(RuntimeError):
    """The robot model cannot be found or loaded."""


def make_parser(plant: MultibodyPlant) -> Parser:
    """A Parser whose ``drake_models`` package honours DRAKE_PBDS_MODELS_DIR."""
    parser = Parser(plant)
    local = os.environ.get(MODELS_ENV)
    if local:
        path = Path(local).expanduser()
        if not (path / "package.xml").is_file():
            raise ModelError(
                f"{MODELS_ENV}={local!r} is not a drake_models package folder (no package.xml)"
            )
        pm = parser.package_map()
        if pm.Contains("drake_models"):
            pm.Remove("drake_models")
        pm.Add("drake_models", str(path.resolve()))
    return parser


def add_robot(plant: MultibodyPlant, url: str, base_frame: str) -> ModelInstanceIndex:
    """Add the robot model at ``url`` and weld ``base_frame`` to the world
    (ValueError if the model has no such frame)."""
    parser = make_parser(plant)
    try:
        (model,) = parser.AddModels(url=url)
    except RuntimeError as err:
        raise ModelError(
            f"cannot load robot model {url!r}: {err}. Without internet, set {MODELS_ENV} "
            "to a local copy of the drake_models package."
        ) from None
    if not plant.HasFrameNamed(base_frame, model):
        raise ValueError(f"no frame named {base_frame!r} in {url}")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(base_frame, model))
    return model


class RobotModel:
    """The controller's model of the robot (the paper's MODEL and FK blocks).

    Owns one context of a controller plant, separate from the simulated
    plant. ``set_state(q, v)`` marks it at a state (a no-op for an unchanged
    state, so the PBDS and QP controllers share one Drake query per step);
    ``tool()`` then gives, in the world frame, ``p`` the tool point, ``R`` the
    tool frame's rotation, ``Jw, Jv`` the angular and translational Jacobians
    (w.r.t. v; the rows of the spatial Jacobian ``J6``) and ``aw, av`` the
    bias accelerations Jdot*v (the parts of ``a6``); ``dynamics()``
    gives ``M`` and ``h`` of M qdd + h = tau (and keeps ``tau_g``, the
    generalized gravity force, a new array at each state).
    """

    def __init__(self, plant: MultibodyPlant, tool_frame: str, tool_offset, mass_scale=1.0):
        self.plant = plant
        self.context = plant.CreateDefaultContext()
        if mass_scale != 1.0:
            for i in range(plant.num_bodies()):
                body = plant.get_body(BodyIndex(i))
                if body.default_mass() > 0 and np.isfinite(body.default_mass()):
                    body.SetMass(self.context, body.default_mass() * mass_scale)
        self.frame = plant.GetFrameByName(tool_frame)
        self.offset = np.asarray(tool_offset, float).reshape(3)
        self.nq = plant.num_positions()
        self._world = plant.world_frame()
        self._q = self._v = self._key = None
        self._tool_ok = self._dyn_ok = False

    def set_state(self, q: np.ndarray, v: np.ndarray) -> None:
        if q is self._q and v is self._v:
            return
        x = np.concatenate((q, v))
        key = x.tobytes()  # cheaper than comparing arrays
        self._q, self._v = q, v
        if key == self._key:
            return
        self._key = key
        self.plant.SetPositionsAndVelocities(self.context, x)
        self._tool_ok = self._dyn_ok = False

    def tool(self) -> "RobotModel":
        if not self._tool_ok:
            plant, ctx, W = self.plant, self.context, self._world
            X = self.frame.CalcPoseInWorld(ctx).GetAsMatrix34()
            self.R = X[:, :3]
            self.p = X[:, 3] + self.R @ self.offset
            # rows [angular; translational], as one block for products with both
            self.J6 = plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, self.frame,
                                                        self.offset, W, W)
            self.Jw, self.Jv = self.J6[:3], self.J6[3:]
            self.a6 = plant.CalcBiasSpatialAcceleration(ctx, JacobianWrtVariable.kV, self.frame,
                                                        self.offset, W, W).get_coeffs()
            self.aw, self.av = self.a6[:3], self.a6[3:]  # [angular; translational]
            self._tool_ok = True
        return self

    def tool_trajectory(self, q: np.ndarray, v: np.ndarray):
        """Tool point positions and velocities (N, 3) along joint samples."""
        p = np.empty((len(q), 3))
        pd = np.empty((len(q), 3))
        for i in range(len(q)):
            self.set_state(q[i], v[i])
            self.tool()
            p[i] = self.p
            pd[i] = self.Jv @ v[i]
        return p, pd

    def dynamics(self):
        """(M, h) at the current state: h = C(q, v) v - tau_gravity(q)."""
        if not self._dyn_ok:
            plant, ctx = self.plant, self.context
            self.M = plant.CalcMassMatrix(ctx)
            self.tau_g = plant.CalcGravityGeneralizedForces(ctx)
            self.h = plant.CalcBiasTerm(ctx) - self.tau_g
            self._dyn_ok = True
        return self.M, self.h

    def gravity_torque(self) -> np.ndarray:
        """Torque holding the robot still against gravity at the current q."""
        self.dynamics()
        return -self.tau_g


class ToolPosition:
    """Q -> R^3: the tool point in the world frame (the paper's FK to SE(3),
    position part), J and Jdot*v from Drake."""

    def __init__(self, model: RobotModel):
        self.model = model
        self.domain = Euclidean(model.nq)
        self.codomain = Euclidean(3)

    def evaluate(self, state, chart=None):
        self.model.set_state(state.x, state.xd)
        k = self.model.tool()
        return k.p, k.Jv, k.av, None


class ToolAxisAlignment:
    """Q -> R^3: e = z_tool + (p - c) / |p - c|, zero when the tool z-axis
    points at the sphere's centre c.

    With w = p - c, n = |w|, u = w / n: zdot = omega x z, so
    J = -[z]x Jw + (I - u u^T) Jv / n, and with Jdot*v terms
    zdd = aw x z + omega x (omega x z),
    udd = (I - u u^T) av / n - (2 ud (u . pd) + u (ud . pd)) / n.
    """

    def __init__(self, model: RobotModel, sphere: Sphere):
        self.model, self.sphere = model, sphere
        self.domain = Euclidean(model.nq)
        self.codomain = Euclidean(3)

    def evaluate(self, state, chart=None):
        self.model.set_state(state.x, state.xd)
        k = self.model.tool()
        # scalar arithmetic on the 3-vectors: numpy's per-call overhead would
        # dominate (this runs every control step)
        z0, z1, z2 = k.R[:, 2].tolist()
        c0, c1, c2 = self.sphere.center.tolist()
        p0, p1, p2 = k.p.tolist()
        w0, w1, w2 = p0 - c0, p1 - c1, p2 - c2
        n = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
        u0, u1, u2 = w0 / n, w1 / n, w2 / n
        o0, o1, o2, d0, d1, d2 = (k.J6 @ state.xd).tolist()  # omega, pd
        a0, a1, a2, b0, b1, b2 = k.a6.tolist()  # aw, av
        # J = [-[z]x | P] [Jw; Jv] with P = (I - u u^T) / n
        J = np.array([[0.0, z2, -z1, (1.0 - u0 * u0) / n, -u0 * u1 / n, -u0 * u2 / n],
                      [-z2, 0.0, z0, -u1 * u0 / n, (1.0 - u1 * u1) / n, -u1 * u2 / n],
                      [z1, -z0, 0.0, -u2 * u0 / n, -u2 * u1 / n, (1.0 - u2 * u2) / n]]) @ k.J6
        up = u0 * d0 + u1 * d1 + u2 * d2
        e0, e1, e2 = (d0 - u0 * up) / n, (d1 - u1 * up) / n, (d2 - u2 * up) / n  # udot = P pd
        ua = u0 * b0 + u1 * b1 + u2 * b2
        f = 2.0 * up / n
        g = (e0 * d0 + e1 * d1 + e2 * d2) / n
        wz0, wz1, wz2 = o1 * z2 - o2 * z1, o2 * z0 - o0 * z2, o0 * z1 - o1 * z0  # omega x z
        jdv = np.array([
            a1 * z2 - a2 * z1 + o1 * wz2 - o2 * wz1 + (b0 - u0 * ua) / n - f * e0 - g * u0,
            a2 * z0 - a0 * z2 + o2 * wz0 - o0 * wz2 + (b1 - u1 * ua) / n - f * e1 - g * u1,
            a0 * z1 - a1 * z0 + o0 * wz1 - o1 * wz0 + (b2 - u2 * ua) / n - f * e2 - g * u2,
        ])
        return np.array([z0 + u0, z1 + u1, z2 + u2]), J, jdv, None
