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

from drake_pbds.core.compiled import compiled, kernel
from drake_pbds.core.linalg import all_are


@kernel
def observer_estimate(memory, v, gain):
    """:meth:`~drake_pbds.core.observer.DisturbanceObserver.estimate` from
    its memory [e, v0, M0 / dt (row-major), h0 - tau0, valid]:
    e + gain (M0 (v - v0) / dt + h0 - tau0 - e) when valid, else e."""
    n = v.shape[0]
    e = memory[:n].copy()
    if memory[-1]:
        for i in range(n):
            r = 0.0
            for j in range(n):
                r += memory[2 * n + i * n + j] * (v[j] - memory[n + j])
            r += memory[2 * n + n * n + i]
            e[i] += gain * (r - e[i])
    return e


@kernel
def observer_remember(memory, estimate, v, M, h, tau, inv_dt):
    """:meth:`~drake_pbds.core.observer.DisturbanceObserver.remember`, in
    place: memory = [estimate, v, M / dt (row-major), h - tau, 1]."""
    n = v.shape[0]
    # numba does not check indices: sizes that do not match would write past the memory
    if not (memory.size == n * n + 3 * n + 1
            and all_are((M.shape[0], M.shape[1], estimate.size, h.size, tau.size), n)):
        raise ValueError("observer_remember: the arrays' sizes do not match the memory's")
    for i in range(n):
        memory[i] = estimate[i]
        memory[n + i] = v[i]
        for j in range(n):
            memory[2 * n + i * n + j] = M[i, j] * inv_dt
        memory[2 * n + n * n + i] = h[i] - tau[i]
    memory[-1] = 1.0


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
        self._estimate_kernel = compiled(observer_estimate)
        self._remember_kernel = compiled(observer_remember)

    def initial(self) -> np.ndarray:
        """The memory before the first step: no estimate, no previous step."""
        return np.zeros(self.size)

    def estimate(self, memory: np.ndarray, v: np.ndarray, M: np.ndarray,
                 h: np.ndarray) -> np.ndarray:
        """The estimate after measuring velocity ``v`` (M, h at the new state)."""
        return self._estimate_kernel(memory, v, self.gain)

    def remember(self, memory: np.ndarray, estimate: np.ndarray, v: np.ndarray, M: np.ndarray,
                 h: np.ndarray, tau: np.ndarray) -> None:
        """Write into ``memory`` what the next step needs, after sending
        ``tau`` for the step that starts at this state (``h`` the model's,
        without the estimate)."""
        self._remember_kernel(memory, estimate, v, M, h, tau, 1.0 / self.dt)

    def forget(self, memory: np.ndarray) -> None:
        """After a step whose state was not valid: the estimate is kept in
        ``memory``, the last step forgotten."""
        memory[-1] = 0.0
