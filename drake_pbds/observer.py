"""Estimate of the joint torques the controller's model does not explain.

The QP's dynamics (paper Eq. 4) hold for the model; a payload, mass error or
push adds an unmodelled torque tau_ext to the real robot's
M(q) qdd + h(q, v) = tau + tau_ext. Every control step, with the
acceleration measured over the last step, the residual

    r = M_prev (v - v_prev) / dt + h_prev - tau_prev

is tau_ext (exactly so for the simulator's semi-implicit step); a first-order
low-pass of time constant T gives the estimate, and the QP uses
h - tau_ext_hat in its dynamics. Without it an acceleration-level DS settles
with an offset: a 2 kg payload leaves the tool ~0.2 m from the goal.
"""

from __future__ import annotations

import numpy as np


class DisturbanceObserver:
    def __init__(self, n: int, dt: float, time_constant: float):
        if not dt > 0 or not time_constant > 0:
            raise ValueError(f"DisturbanceObserver: dt and time_constant must be positive, "
                             f"got {dt!r}, {time_constant!r}")
        self.dt = float(dt)
        self.gain = self.dt / (time_constant + self.dt)
        self.estimate = np.zeros(n)
        self._prev = None  # (v, M / dt, h - tau) of the last step
        self._pending = None  # (v, M / dt, h) of this step, until applied()

    def update(self, v: np.ndarray, M: np.ndarray, h: np.ndarray) -> np.ndarray:
        """The estimate after measuring velocity ``v`` (M, h at the new state)."""
        if self._prev is not None:
            v0, M0_dt, bias0 = self._prev
            residual = M0_dt @ (v - v0) + bias0  # M0 (v - v0) / dt + h0 - tau0
            self.estimate += self.gain * (residual - self.estimate)
        self._pending = (v.copy(), M / self.dt, h)
        return self.estimate

    def applied(self, tau: np.ndarray) -> None:
        """Record the torque sent for the step that starts now (after
        ``update``, in the same step)."""
        if self._pending is None:
            raise RuntimeError("DisturbanceObserver.applied() before update() in this step")
        v, M_dt, h = self._pending
        self._pending = None
        self._prev = (v, M_dt, h - tau)

    def reset(self) -> None:
        """Forget the last step (its state was not valid)."""
        self._prev = self._pending = None
