"""Why a whole-body run's clearance to a ball fell below d_min: the arm's
state and the rows of that ball's closest pairs around the first sample
below it (``python tools/pairs_at_contact.py``).

The ball is the one the run came closest to (the logs' ``body_clearance``:
the true geometry, :mod:`~drake_pbds.analysis.body_clearance`). At each
moment the PBDS block's own pairs are evaluated at the logged state and
time (its ``clearance_pairs`` output: d, d' and the row J of
d'' = J qdd + bias). Two readings follow from them:

- *saturated*: joints at their velocity bounds (|v| / v_max near 1) whose
  rows' coefficients are large: the arm gives way as fast as it may;
- *cornered*: the rows ask a joint on its position limit (margin near 0)
  to go past it, and the joints left free pull the ball's pairs opposite
  ways (coefficients of both signs): no acceleration raises every distance.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np

from drake_pbds.core import PAIR_KINDS

_BALL = PAIR_KINDS.index("ball")


@dc.dataclass
class Moment:
    """The state and the ball's closest pairs at one logged sample."""

    t: float
    d: float                  # m: the ball's clearance on the true geometry
    body: str                 # the body nearest the ball
    margin_lower: np.ndarray  # rad: q - q_min
    margin_upper: np.ndarray  # rad: q_max - q
    velocity_ratio: np.ndarray  # v / v_max
    pairs: list               # (geometry index, d (m), d' (m/s), J row), nearest first


@dc.dataclass
class ContactReading:
    ball: int
    min_m: float
    t_min: float
    t_first_below: float
    samples_below: int
    moments: list             # Moment: before (BEFORE_S), at the first sample below, at the minimum


BEFORE_S = (0.3, 0.1)
"""s: the moments read before the first sample below d_min."""


def read_contact(sim, logs: dict, d_min: float, pairs_per_moment: int = 3):
    """The :class:`ContactReading` of a simulated whole-body run (``logs``
    with ``body_clearance``), or None if no ball came within ``d_min``."""
    t, clearance = logs["t"], logs["body_clearance"]
    if clearance.shape[2] == 0:
        return None
    ball = int(np.argmin(clearance.min(axis=(0, 1))))
    d = clearance[:, :, ball].min(axis=1)
    below = np.flatnonzero(d < d_min)
    if below.size == 0:
        return None
    worst = int(np.argmin(d))
    context = sim.simulator().get_context()
    samples = [int(np.searchsorted(t, t[below[0]] - dt)) for dt in BEFORE_S] + [below[0], worst]
    moments = [_moment(sim, logs, context, s, ball, d[s], pairs_per_moment) for s in samples]
    return ContactReading(ball, float(d[worst]), float(t[worst]), float(t[below[0]]),
                          int(below.size), moments)


def _moment(sim, logs, context, s: int, ball: int, d: float, k: int) -> Moment:
    n, plant = sim.q0.size, sim.plant
    x = logs["state"][s]
    plant.SetPositionsAndVelocities(plant.GetMyMutableContextFromRoot(context), x)
    context.SetTime(logs["t"][s])
    pbds = sim.pbds
    pairs = pbds.GetOutputPort("clearance_pairs").Eval(pbds.GetMyContextFromRoot(context))
    mine = np.flatnonzero((pairs.kinds() == _BALL) & (pairs.obstacle == ball))
    nearest = mine[np.argsort(pairs.d[mine])][:k]
    q, v = x[:n], x[n:]
    return Moment(float(logs["t"][s]), float(d),
                  logs["body_names"][int(np.argmin(logs["body_clearance"][s, :, ball]))],
                  q - plant.GetPositionLowerLimits()[-n:], plant.GetPositionUpperLimits()[-n:] - q,
                  v / plant.GetVelocityUpperLimits()[-n:],
                  [(int(pairs.geometry[j]), float(pairs.d[j]), float(pairs.dd[j]),
                    pairs.J[j].copy()) for j in nearest])


def format_reading(r: ContactReading | None, d_min: float) -> str:
    """The reading as text, one block per moment."""
    if r is None:
        return f"no ball came within d_min = {d_min * 1e3:g} mm"
    lines = [f"ball {r.ball}: {r.min_m * 1e3:.1f} mm at {r.t_min:.3f} s; first below d_min at "
             f"{r.t_first_below:.3f} s; {r.samples_below} samples below"]
    for m in r.moments:
        lines += [f"t = {m.t:.3f} s, d = {m.d * 1e3:.1f} mm ({m.body})",
                  f"  margin to lower limits {np.round(m.margin_lower, 2)}",
                  f"  margin to upper limits {np.round(m.margin_upper, 2)}",
                  f"  v / v_max              {np.round(m.velocity_ratio, 2)}"]
        lines += [f"  geometry {g}: d = {d * 1e3:6.1f} mm, d' = {dd:+.3f} m/s, "
                  f"J = {np.round(J, 3)}" for g, d, dd, J in m.pairs]
    return "\n".join(lines)
