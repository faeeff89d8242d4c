"""The controller's model of the robot (the paper's MODEL and FK blocks) and
the forward kinematics as PBDS task maps.

:class:`RobotModel` describes the model: a controller plant (separate from
the simulated one), the tool frame (a :class:`BodyFrame`: a frame fixed in
a frame of the plant) and a mass scale for model-error studies. It holds no
run state: every system that queries the model owns a
:class:`ModelWorkspace` (a Context of the controller plant and the
quantities computed from it at the current state), created per system
Context by Drake.

The task maps out of the configuration space (:class:`BodyPoint`,
:class:`BodyAxis`, :class:`FrameRotation`, :class:`ToolPosition`,
:class:`ToolAxisAlignment`) read the workspace the tree hands to the root
state (``state.robot``, set to that state: one Drake query set per frame
and state, shared by every map) and follow the task-map protocol of
:mod:`drake_pbds.core.task_maps`. With omega = Jw v the frame's angular
velocity and aw its bias (Jdot*v) angular acceleration, a vector r fixed
in the frame moves as rdot = omega x r, and with vdot = 0
rddot = aw x r + omega x (omega x r).
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import BodyIndex, FrameIndex, JacobianWrtVariable

from drake_pbds.core.compiled import compiled, kernel
from drake_pbds.core.linalg import as_rotation, cross, dot3, matvec, mv3, norm3
from drake_pbds.core.manifolds import Euclidean
from drake_pbds.core.sphere import ANY_CHART, Sphere, chart_coordinates


class BodyFrame:
    """A frame T fixed in the frame F of ``plant`` named ``frame``.

    ``offset``: T's origin in F (m); ``rotation``: R_FT (a RotationMatrix or
    a 3x3 matrix, default identity); ``model_instance``: the model instance
    of F (a ModelInstanceIndex or its name), needed when the name occurs in
    several; ``pose`` is X_FT (a RigidTransform, so that Drake composes
    X_WT = X_WF X_FT in one call). ValueError (naming the frame) for an
    unknown frame or instance, a non-finite offset or a matrix that is not
    a rotation.
    """

    def __init__(self, plant: MultibodyPlant, frame: str, offset=(0.0, 0.0, 0.0),
                 rotation=None, model_instance=None):
        who = f"BodyFrame {frame!r}"
        if isinstance(model_instance, str):
            if not plant.HasModelInstanceNamed(model_instance):
                raise ValueError(f"{who}: no model instance named {model_instance!r}")
            model_instance = plant.GetModelInstanceByName(model_instance)
        found = (plant.HasFrameNamed(frame) if model_instance is None
                 else plant.HasFrameNamed(frame, model_instance))
        if not found:
            # the bodies' frames first: the names a user most likely means
            bodies = [plant.get_body(BodyIndex(i)).body_frame().name()
                      for i in range(plant.num_bodies())]
            names = bodies + sorted({plant.get_frame(FrameIndex(i)).name()
                                     for i in range(plant.num_frames())} - set(bodies))
            shown = ", ".join(names[:12]) + (", ..." if len(names) > 12 else "")
            where = "" if model_instance is None else \
                f" in model instance {plant.GetModelInstanceName(model_instance)!r}"
            raise ValueError(f"{who}: no frame of that name{where} (the plant has {shown})")
        try:
            self.frame = (plant.GetFrameByName(frame) if model_instance is None
                          else plant.GetFrameByName(frame, model_instance))
        except RuntimeError as err:  # the name is in several model instances
            raise ValueError(f"{who}: {err} (give model_instance)") from None
        self.plant, self.name, self.model_instance = plant, frame, model_instance
        self.offset = np.asarray(offset, float).reshape(3)
        if not np.all(np.isfinite(self.offset)):
            raise ValueError(f"{who}: offset must be 3 finite numbers, got {offset!r}")
        self.rotation = np.eye(3) if rotation is None else as_rotation(rotation, who)
        self.pose = RigidTransform(RotationMatrix(self.rotation), self.offset)  # X_FT

    def __repr__(self) -> str:
        return f"BodyFrame({self.name!r}, offset={self.offset.tolist()})"


class RobotModel:
    """The controller plant, the tool frame and the mass scale.

    The tool frame ``tool`` is the :class:`BodyFrame` in the plant's frame
    ``tool_frame`` (of ``model_instance`` if given) at ``tool_offset`` (m,
    in that frame) rotated by ``tool_rotation`` (R_FT, default identity):
    the tool point is its origin and the tool axis its z-axis.
    ``mass_scale`` scales every link mass of the controller's model (a
    model error; the simulated plant is unaffected).
    """

    def __init__(self, plant: MultibodyPlant, tool_frame: str, tool_offset=(0.0, 0.0, 0.0),
                 mass_scale: float = 1.0, tool_rotation=None, model_instance=None):
        if not plant.is_finalized():
            raise ValueError("RobotModel: the controller plant must be finalized")
        if not (math.isfinite(mass_scale) and mass_scale > 0):
            raise ValueError(f"RobotModel: mass_scale must be positive, got {mass_scale!r}")
        self.plant = plant
        self.tool = BodyFrame(plant, tool_frame, tool_offset, tool_rotation, model_instance)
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
            k = ws.tool()
            p[i] = k.p
            pd[i] = k.Jv @ v[i]
        return p, pd


class FrameKinematics:
    """A :class:`BodyFrame`'s kinematics at one state, in the world frame:
    ``p`` its origin, ``R`` = R_WT, ``J6`` the spatial Jacobian w.r.t. v
    (rows [angular; translational]) with its parts ``Jw, Jv``, ``a6`` the
    bias spatial acceleration Jdot*v with its parts ``aw, av``."""

    __slots__ = ("p", "R", "J6", "Jw", "Jv", "a6", "aw", "av")


class ModelWorkspace:
    """A Context of the controller plant and what was computed at its state.

    ``set_state(q, v)`` sets the Context (a no-op for an unchanged state, so
    the maps of one tree evaluation share one Drake query set per frame);
    ``kinematics(body_frame)`` then gives that frame's
    :class:`FrameKinematics` (computed once per state and frame), ``tool()``
    the tool frame's; ``dynamics()`` gives ``M`` and ``h`` of
    M qdd + h = tau (and keeps ``tau_g``, the generalized gravity force, a
    new array at each state).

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
        self._frames: dict = {}  # BodyFrame -> its FrameKinematics at this state
        self._dyn_ok = False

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
        self._frames.clear()
        self._dyn_ok = False

    def kinematics(self, body_frame: BodyFrame) -> FrameKinematics:
        """``body_frame``'s kinematics at the current state (one Drake query
        set per frame and state)."""
        k = self._frames.get(body_frame)
        if k is None:
            plant, ctx, W = self.model.plant, self.context, self._world
            F, offset = body_frame.frame, body_frame.offset
            k = self._frames[body_frame] = FrameKinematics()
            X_WT = F.CalcPoseInWorld(ctx).multiply(body_frame.pose).GetAsMatrix34()
            k.R, k.p = X_WT[:, :3], X_WT[:, 3]
            # rows [angular; translational], as one block for products with both
            k.J6 = plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, F, offset,
                                                     W, W)
            k.Jw, k.Jv = k.J6[:3], k.J6[3:]
            k.a6 = plant.CalcBiasSpatialAcceleration(ctx, JacobianWrtVariable.kV, F, offset,
                                                     W, W).get_coeffs()
            k.aw, k.av = k.a6[:3], k.a6[3:]  # [angular; translational]
        return k

    def tool(self) -> FrameKinematics:
        """The tool frame's kinematics at the current state."""
        return self.kinematics(self.model.tool)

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


def _tool_at(state) -> FrameKinematics:
    """The tool's kinematics from the root state's workspace, which whoever
    made the state has set to it (the tree does, once per evaluation)."""
    return state.robot.tool()


def _frame_of(model: RobotModel, body_frame: BodyFrame, who: str) -> BodyFrame:
    if not isinstance(body_frame, BodyFrame) or body_frame.plant is not model.plant:
        raise ValueError(f"{who}: body_frame must be a BodyFrame of the model's plant, "
                         f"got {body_frame!r}")
    return body_frame


@kernel
def frame_vectors(R, V, J6, a6, xd):
    """``(y, J, Jdot_v, ydot)`` of vectors fixed in a frame (the columns
    r_i of V, in the frame) seen in the world, stacked: y_i = R r_i, with
    omega = Jw xd: block i of J is -[y_i]x Jw (column j: jw_j x y_i),
    ydot_i = omega x y_i and Jdot_v_i = aw x y_i + omega x (omega x y_i)."""
    k, nv = V.shape[1], J6.shape[1]
    omega = matvec(J6[:3], xd)
    y, yd, jdv = np.empty(3 * k), np.empty(3 * k), np.empty(3 * k)
    J = np.empty((3 * k, nv))
    for i in range(k):
        r = mv3(R, V[:, i])
        y[3 * i:3 * i + 3] = r
        yd[3 * i:3 * i + 3] = cross(omega, r)
        jdv[3 * i:3 * i + 3] = cross(a6[:3], r) + cross(omega, cross(omega, r))
        for j in range(nv):
            J[3 * i:3 * i + 3, j] = cross(J6[:3, j], r)
    return y, J, jdv, yd


class BodyPoint:
    """Q -> R^3: the origin of ``body_frame`` in the world frame, J and
    Jdot*v from Drake (the translational rows)."""

    def __init__(self, model: RobotModel, body_frame: BodyFrame):
        self.model = model
        self.frame = _frame_of(model, body_frame, "BodyPoint")
        self.domain = Euclidean(model.nq)
        self.codomain = Euclidean(3)

    def evaluate(self, state, chart=None):
        k = state.robot.kinematics(self.frame)
        return k.p, k.Jv, k.av, None


class ToolPosition(BodyPoint):
    """Q -> R^3: the tool point (the paper's FK to SE(3), position part)."""

    def __init__(self, model: RobotModel):
        super().__init__(model, model.tool)


class BodyAxis:
    """Q -> S^2: the world direction a = R_WT axis of an axis fixed in
    ``body_frame`` (default its z-axis), on the unit sphere
    ``Sphere(0, 1)`` in the stereographic charts of :class:`Sphere`.

    adot = omega x a and, with vdot = 0, addot = aw x a + omega x (omega x a);
    the chart coordinates are those of
    :func:`~drake_pbds.core.sphere.chart_coordinates` (the chart valid at a
    when ``chart`` is None).
    """

    def __init__(self, model: RobotModel, body_frame: BodyFrame, axis=(0.0, 0.0, 1.0)):
        self.model = model
        self.frame = _frame_of(model, body_frame, "BodyAxis")
        axis = np.asarray(axis, float).reshape(-1)
        n = np.linalg.norm(axis) if axis.size == 3 else 0.0
        if not (np.isfinite(n) and n > 0.0):
            raise ValueError(f"BodyAxis: axis must be a non-zero finite 3-vector, got {axis!r}")
        self.axis = axis / n
        self._V = self.axis[:, None]
        self.domain = Euclidean(model.nq)
        self.codomain = Sphere(np.zeros(3), 1.0)
        self._chart = compiled(chart_coordinates)
        self._vectors = compiled(frame_vectors)

    def evaluate(self, state, chart=None):
        k = state.robot.kinematics(self.frame)
        a, Ja, add, ad = self._vectors(k.R, self._V, k.J6, k.a6, state.xd)
        x, Jc, jdv, chart = self._chart(a, ad, add, ANY_CHART if chart is None else chart)
        return x, Jc @ Ja, jdv, chart


class FrameRotation:
    """Q -> R^9: y = vec(R_WT), the frame's x, y and z axes in the world
    frame stacked (smooth everywhere, unlike any 3-parameter chart of
    SO(3)). Block i of J is -[r_i]x Jw (rdot_i = omega x r_i); block i of
    Jdot*v is aw x r_i + omega x (omega x r_i)."""

    def __init__(self, model: RobotModel, body_frame: BodyFrame):
        self.model = model
        self.frame = _frame_of(model, body_frame, "FrameRotation")
        self.domain = Euclidean(model.nq)
        self.codomain = Euclidean(9)
        self._V = np.eye(3)
        self._vectors = compiled(frame_vectors)

    def evaluate(self, state, chart=None):
        k = state.robot.kinematics(self.frame)
        y, J, jdv, _ = self._vectors(k.R, self._V, k.J6, k.a6, state.xd)
        return y, J, jdv, None


@kernel
def tool_axis_alignment(R, p, center, J6, a6, xd):
    """``(y, J, Jdot_v)`` of :class:`ToolAxisAlignment`, e = z + u with z
    the frame's z-axis (:func:`frame_vectors`) and u = (p - c) / |p - c|,
    from the frame's spatial Jacobian J6 = [Jw; Jv] and bias a6 = [aw; av]:
    J = -[z]x Jw + P Jv (P = (I - u u^T) / n, n = |p - c|),
    Jdot_v = aw x z + omega x (omega x z) + P av
    - (2 udot (u . pd) + u (udot . pd)) / n, udot = P pd."""
    z, Jz, zdd, _ = frame_vectors(R, _Z_AXIS, J6, a6, xd)
    w = p - center
    n = norm3(w)
    u = w / n
    pd = matvec(J6[3:], xd)
    P = (np.eye(3) - np.outer(u, u)) / n
    J = np.empty((3, J6.shape[1]))
    for j in range(J6.shape[1]):
        J[:, j] = Jz[:, j] + mv3(P, J6[3:, j])
    ud = mv3(P, pd)
    jdv = zdd + mv3(P, a6[3:]) - (2.0 * dot3(u, pd) * ud + dot3(ud, pd) * u) / n
    return z + u, J, jdv


_Z_AXIS = np.array([[0.0], [0.0], [1.0]])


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
        self._kernel = compiled(tool_axis_alignment)

    def evaluate(self, state, chart=None):
        k = _tool_at(state)
        y, J, jdv = self._kernel(k.R, k.p, self.center, k.J6, k.a6, state.xd)
        return y, J, jdv, None
