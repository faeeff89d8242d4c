"""Disturbance sources for reliability tests, for the hooks of
:func:`drake_pbds.scenario.diagram.build`.

- :class:`EndEffectorPush` (``applied_force`` hook): external wrenches on the
  tool body at the tool point, each during a time window, as Drake
  ``ExternallyAppliedSpatialForce``.
- :class:`StateCorruption` (``state_filter`` hook): passes the plant's state
  to the controllers, except that during given time windows some entries
  are replaced (NaN by default): a broken estimator or a dropped sensor
  packet.

Both read only the context time, so with the discrete plant a window
[t0, t1) acts on the steps stamped t0 <= t_k < t1 (those of the
controllers' periodic updates at t_k).

Typical use::

    sim = build(config,
                applied_force=lambda plant: EndEffectorPush.on_tool(
                    plant, config, [Push(2.0, 0.2, [0, 0, -40])]),
                state_filter=lambda plant: StateCorruption(
                    plant.num_multibody_states(), [(1.0, 1.005)]))
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce
from pydrake.systems.framework import BasicVector, LeafSystem


@dataclass
class Push:
    """A constant wrench during [start, start + duration): force (N) and
    torque (N m), both expressed in the world frame."""

    start: float
    duration: float
    force: tuple = (0.0, 0.0, 0.0)
    torque: tuple = (0.0, 0.0, 0.0)

    def __post_init__(self):
        self.force = np.asarray(self.force, float).reshape(3)
        self.torque = np.asarray(self.torque, float).reshape(3)
        if not (self.duration > 0 and np.isfinite(self.start)):
            raise ValueError(f"Push: need a finite start and a positive duration, got {self}")

    def active(self, t: float) -> bool:
        return self.start <= t < self.start + self.duration


class EndEffectorPush(LeafSystem):
    """Output ``spatial_forces`` (list[ExternallyAppliedSpatialForce]): the
    sum of the active pushes, applied at point ``p_BQ`` of body ``body_index``.
    """

    def __init__(self, body_index, p_BQ, pushes: list[Push]):
        super().__init__()
        self.body_index = body_index
        self.p_BQ = np.asarray(p_BQ, float).reshape(3)
        self.pushes = list(pushes)
        self.DeclareAbstractOutputPort(
            "spatial_forces",
            lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
            self._calc)

    @classmethod
    def on_tool(cls, plant, config, pushes: list[Push]) -> "EndEffectorPush":
        """Pushes on the scenario's tool body (``robot.tool_frame``'s body) at
        the tool point (``robot.tool_offset``)."""
        frame = plant.GetFrameByName(config.robot.tool_frame)
        X_BF = frame.GetFixedPoseInBodyFrame()
        p_BQ = X_BF.multiply(np.asarray(config.robot.tool_offset, float))
        return cls(frame.body().index(), p_BQ, pushes)

    def wrench(self, t: float):
        """(torque, force) in the world frame at time t."""
        f, m = np.zeros(3), np.zeros(3)
        for p in self.pushes:
            if p.active(t):
                f = f + p.force
                m = m + p.torque
        return m, f

    def _calc(self, context, output):
        m, f = self.wrench(context.get_time())
        force = ExternallyAppliedSpatialForce()
        force.body_index = self.body_index
        force.p_BoBq_B = self.p_BQ
        force.F_Bq_W = SpatialForce(m, f)
        output.set_value([force])


class StateCorruption(LeafSystem):
    """Input ``state``, output ``estimated_state`` (same size): the input,
    except during the windows [t0, t1), where the entries ``indices`` (all
    by default) are replaced by ``value`` (NaN by default; +-inf works too).
    """

    def __init__(self, size: int, windows, value: float = np.nan, indices=None):
        super().__init__()
        self.windows = [(float(a), float(b)) for a, b in windows]
        self.value = float(value)
        self.indices = slice(None) if indices is None else np.asarray(indices, int)
        self._in = self.DeclareVectorInputPort("state", size)
        self.DeclareVectorOutputPort("estimated_state", size, self._calc)

    def active(self, t: float) -> bool:
        return any(a <= t < b for a, b in self.windows)

    def _calc(self, context, output: BasicVector):
        x = self._in.Eval(context)  # a copy (Port.Eval copies)
        if self.active(context.get_time()):
            x[self.indices] = self.value
        output.SetFromVector(x)
