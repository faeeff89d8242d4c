"""The controller's model of the robot (the paper's MODEL and FK blocks) and
the forward kinematics as PBDS task maps.

:class:`RobotModel` describes the model: a controller plant (separate from
the simulated one), the tool frame (a frame of the plant, optionally offset
and rotated) and a mass scale for model-error studies. It holds no run
state: every system that queries the model owns a :class:`ModelWorkspace`
(a Context of the controller plant and the quantities computed from it at
the current state), created per system Context by Drake.

The task maps :class:`ToolPosition` and :class:`ToolAxisAlignment` start at
the configuration space; they read the workspace the tree hands to the root
state (``state.robot``, set to that state: one Drake query per evaluation
for every map) and follow the task-map protocol of
:mod:`drake_pbds.core.task_maps`.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.math import RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import BodyIndex, JacobianWrtVariable

from drake_pbds.core.manifolds import Euclidean


class RobotModel:
    """The controller plant, the tool frame and the mass scale.

    ``tool_frame`` names a frame of ``plant`` (of ``model_instance`` if
    given); the tool frame T is that frame moved by ``tool_offset`` (m, in
    the named frame) and rotated by ``tool_rotation`` (a RotationMatrix or
    3x3 matrix R_FT, default identity): the tool point is T's origin and the
    tool axis its z-axis. ``mass_scale`` scales every link mass of the
    controller's model (a model error; the simulated plant is unaffected).
    """

    def __init__(self, plant: MultibodyPlant, tool_frame: str, tool_offset=(0.0, 0.0, 0.0),
                 mass_scale: float = 1.0, tool_rotation=None, model_instance=None):
        if not plant.is_finalized():
            raise ValueError("RobotModel: the controller plant must be finalized")
        if not (math.isfinite(mass_scale) and mass_scale > 0):
            raise ValueError(f"RobotModel: mass_scale must be positive, got {mass_scale!r}")
        self.plant = plant
        if model_instance is None:
            self.frame = plant.GetFrameByName(tool_frame)
        else:
            self.frame = plant.GetFrameByName(tool_frame, model_instance)
        self.offset = np.asarray(tool_offset, float).reshape(3)
        if not np.all(np.isfinite(self.offset)):
            raise ValueError(f"RobotModel: tool_offset must be finite, got {tool_offset!r}")
        R = tool_rotation.matrix() if isinstance(tool_rotation, RotationMatrix) else tool_rotation
        self.rotation = np.eye(3) if R is None else np.asarray(R, float).reshape(3, 3)
        if not np.allclose(self.rotation @ self.rotation.T, np.eye(3), atol=1e-9):
            raise ValueError(f"RobotModel: tool_rotation is not a rotation matrix: {R!r}")
        self.mass_scale = float(mass_scale)
        self.nq = plant.num_positions()
        self.nv = plant.num_velocities()

    def workspace(self) -> "ModelWorkspace":
        """A new Context of the controller plant, with the mass scale applied."""
        return ModelWorkspace(self)

    def tool_trajectory(self, q: np.ndarray, v: np.ndarray):
        """Tool point positions and velocities (N, 3) along joint samples."""
        ws = self.workspace()
        p = np.empty((len(q), 3))
        pd = np.empty((len(q), 3))
        for i in range(len(q)):
            ws.set_state(q[i], v[i])
            ws.tool()
            p[i] = ws.p
            pd[i] = ws.Jv @ v[i]
        return p, pd


class ModelWorkspace:
    """A Context of the controller plant and what was computed at its state.

    ``set_state(q, v)`` sets the Context (a no-op for an unchanged state, so
    the maps of one tree evaluation share one Drake query); ``tool()`` then
    gives, in the world frame, ``p`` the tool point, ``R`` the tool frame's
    rotation, ``Jw, Jv`` the angular and translational Jacobians (w.r.t. v;
    the rows of the spatial Jacobian ``J6``) and ``aw, av`` the bias
    accelerations Jdot*v (the parts of ``a6``); ``dynamics()`` gives ``M``
    and ``h`` of M qdd + h = tau (and keeps ``tau_g``, the generalized
    gravity force, a new array at each state).

    It carries nothing from one state to the next that changes a result, so
    a copy is a fresh workspace (Drake copies it with the system's Context).
    """

    def __init__(self, model: RobotModel):
        self.model = model
        plant = model.plant
        self.context = plant.CreateDefaultContext()
        if model.mass_scale != 1.0:
            for i in range(plant.num_bodies()):
                body = plant.get_body(BodyIndex(i))
                if body.default_mass() > 0 and np.isfinite(body.default_mass()):
                    body.SetMass(self.context, body.default_mass() * model.mass_scale)
        self._world = plant.world_frame()
        self._key = None
        self._tool_ok = self._dyn_ok = False

    def __deepcopy__(self, memo) -> "ModelWorkspace":
        return ModelWorkspace(self.model)

    def set_state(self, q: np.ndarray, v: np.ndarray) -> None:
        self.set_state_vector(np.concatenate((q, v)))

    def set_state_vector(self, x: np.ndarray) -> None:
        """``set_state`` from x = [q, v] (a copy is kept only as a key)."""
        key = x.tobytes()  # cheaper than comparing arrays
        if key == self._key:
            return
        self._key = key
        self.model.plant.SetPositionsAndVelocities(self.context, x)
        self._tool_ok = self._dyn_ok = False

    def tool(self) -> "ModelWorkspace":
        if not self._tool_ok:
            m = self.model
            plant, ctx, W = m.plant, self.context, self._world
            X = m.frame.CalcPoseInWorld(ctx).GetAsMatrix34()
            R_WF = X[:, :3]
            self.R = R_WF @ m.rotation
            self.p = X[:, 3] + R_WF @ m.offset
            # rows [angular; translational], as one block for products with both
            self.J6 = plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, m.frame,
                                                        m.offset, W, W)
            self.Jw, self.Jv = self.J6[:3], self.J6[3:]
            self.a6 = plant.CalcBiasSpatialAcceleration(ctx, JacobianWrtVariable.kV, m.frame,
                                                        m.offset, W, W).get_coeffs()
            self.aw, self.av = self.a6[:3], self.a6[3:]  # [angular; translational]
            self._tool_ok = True
        return self

    def dynamics(self):
        """(M, h) at the current state: h = C(q, v) v - tau_gravity(q)."""
        if not self._dyn_ok:
            plant, ctx = self.model.plant, self.context
            self.M = plant.CalcMassMatrix(ctx)
            self.tau_g = plant.CalcGravityGeneralizedForces(ctx)
            self.h = plant.CalcBiasTerm(ctx) - self.tau_g
            self._dyn_ok = True
        return self.M, self.h

    def gravity_torque(self) -> np.ndarray:
        """Torque holding the robot still against gravity at the current q."""
        self.dynamics()
        return -self.tau_g


def _tool_at(state) -> ModelWorkspace:
    """The tool's kinematics from the root state's workspace, which whoever
    made the state has set to it (the tree does, once per evaluation)."""
    return state.robot.tool()


class ToolPosition:
    """Q -> R^3: the tool point in the world frame (the paper's FK to SE(3),
    position part), J and Jdot*v from Drake."""

    def __init__(self, model: RobotModel):
        self.model = model
        self.domain = Euclidean(model.nq)
        self.codomain = Euclidean(3)

    def evaluate(self, state, chart=None):
        k = _tool_at(state)
        return k.p, k.Jv, k.av, None


class ToolAxisAlignment:
    """Q -> R^3: e = z_tool + (p - c) / |p - c|, zero when the tool z-axis
    points at the point c (the sphere's centre in the paper's scene).

    With w = p - c, n = |w|, u = w / n: zdot = omega x z, so
    J = -[z]x Jw + (I - u u^T) Jv / n, and with Jdot*v terms
    zdd = aw x z + omega x (omega x z),
    udd = (I - u u^T) av / n - (2 ud (u . pd) + u (ud . pd)) / n.
    """

    def __init__(self, model: RobotModel, center):
        self.model = model
        self.center = np.asarray(center, float).reshape(3)
        self.domain = Euclidean(model.nq)
        self.codomain = Euclidean(3)

    def evaluate(self, state, chart=None):
        k = _tool_at(state)
        # scalar arithmetic on the 3-vectors: numpy's per-call overhead would
        # dominate (this runs every control step)
        z0, z1, z2 = k.R[:, 2].tolist()
        c0, c1, c2 = self.center.tolist()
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
