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

The observer holds no run state: its memory (the estimate and the last
step's v, M / dt and h - tau) is a vector the caller keeps, the QP block in
its discrete state, so that a Context can be copied, reset and simulated
again.
"""

from __future__ import annotations

import numpy as np

from drake_pbds.core.kernels import compiled


class DisturbanceObserver:
    """Memory layout (``size`` numbers): [estimate (n), v (n), M / dt (n x n,
    row-major), h - tau (n), valid (1)], the last four of the previous step
    (valid 0: none yet, or it was not a valid state)."""

    def __init__(self, n: int, dt: float, time_constant: float):
        if not dt > 0 or not time_constant > 0:
            raise ValueError(f"DisturbanceObserver: dt and time_constant must be positive, "
                             f"got {dt!r}, {time_constant!r}")
        self.n = n
        self.dt = float(dt)
        self.gain = self.dt / (time_constant + self.dt)
        self.size = n * n + 3 * n + 1
        self._v = slice(n, 2 * n)
        self._M = slice(2 * n, 2 * n + n * n)
        self._bias = slice(2 * n + n * n, 3 * n + n * n)
        self._estimate_kernel = compiled("observer_estimate")
        self._remember_kernel = compiled("observer_remember")

    def initial(self) -> np.ndarray:
        """The memory before the first step: no estimate, no previous step."""
        return np.zeros(self.size)

    def estimate(self, memory: np.ndarray, v: np.ndarray, M: np.ndarray,
                 h: np.ndarray) -> np.ndarray:
        """The estimate after measuring velocity ``v`` (M, h at the new state)."""
        if self._estimate_kernel is not None:  # the same, compiled (core/kernels.py)
            return self._estimate_kernel(memory, v, self.gain)
        n = self.n
        estimate = memory[:n]
        if not memory[-1]:
            return estimate.copy()
        M0_dt = memory[self._M].reshape(n, n)
        residual = M0_dt @ (v - memory[self._v]) + memory[self._bias]  # M0 (v - v0)/dt + h0 - tau0
        return estimate + self.gain * (residual - estimate)

    def remember(self, memory: np.ndarray, estimate: np.ndarray, v: np.ndarray, M: np.ndarray,
                 h: np.ndarray, tau: np.ndarray) -> None:
        """Write into ``memory`` what the next step needs, after sending
        ``tau`` for the step that starts at this state (``h`` the model's,
        without the estimate)."""
        if self._remember_kernel is not None:  # the same, compiled (core/kernels.py)
            self._remember_kernel(memory, estimate, v, M, h, tau, 1.0 / self.dt)
            return
        n = self.n
        memory[:n] = estimate
        memory[self._v] = v
        # M is symmetric: its transpose is a C-ordered view of Drake's Fortran array
        np.multiply(M.T.reshape(-1), 1.0 / self.dt, out=memory[self._M])
        np.subtract(h, tau, out=memory[self._bias])
        memory[-1] = 1.0

    def forget(self, memory: np.ndarray) -> None:
        """After a step whose state was not valid: the estimate is kept in
        ``memory``, the last step forgotten."""
        memory[-1] = 0.0
