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

The *escape rate* (:func:`escape_rate`) says which, at each moment: the
best rate at which any joint velocity within the controller's viable
bounds (velocity limits, and toward a position limit no faster than
braking at ``a_brake`` stops it there) raises every pair within
``d_min`` + :data:`NEAR_M` at once, the obstacles' own motion included.
:func:`breach_kind` names the moment by it (:data:`BREACH_KINDS`):

- *late*: the escape rate is >= 0: a way out existed, and the arm's
  accelerations did not take it in time;
- *cornered*: only the position limits close the way out (with velocity
  bounds alone the escape rate is >= 0);
- *squeezed*: each pair alone could be escaped at the velocity bounds, but
  no velocity escapes all of them at once (two obstacles closing on a link);
- *outrun*: even one pair alone closes faster than the arm can give way at
  its velocity bounds.
"""

from __future__ import annotations

import dataclasses as dc
import math

import numpy as np
from pydrake.solvers import MathematicalProgram, Solve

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
    escape: float = math.nan  # m/s: escape_rate over the pairs within d_min + NEAR_M
    kind: str = ""            # breach_kind: late, cornered, squeezed or outrun


@dc.dataclass
class ContactReading:
    ball: int
    min_m: float
    t_min: float
    t_first_below: float
    samples_below: int
    moments: list             # Moment: before (BEFORE_S), at the first sample below, at the
                              # first breach (BREACH_M) and at the minimum (when distinct)


BEFORE_S = (0.3, 0.1)
"""s: the moments read before the first sample below d_min."""

BREACH_M = 1e-3
"""m: a clearance below d_min by more than this is a breach (the campaigns'
target is d >= d_min - 1 mm); the first breach is read too."""

NEAR_M = 0.015
"""m: the pairs within d_min + this, of any kind, enter the escape rate."""


def escape_rate(J: np.ndarray, drift: np.ndarray, u_lo: np.ndarray, u_hi: np.ndarray):
    """(t, u): the largest t such that some joint velocity u in [u_lo, u_hi]
    gives every pair a rate J_k u + drift_k >= t (``drift``: the rate at
    zero joint velocity, the obstacle's motion); t = inf without pairs."""
    if not len(drift):
        return math.inf, np.zeros(len(u_lo))
    prog = MathematicalProgram()
    u, t = prog.NewContinuousVariables(len(u_lo), "u"), prog.NewContinuousVariables(1, "t")
    prog.AddBoundingBoxConstraint(u_lo, u_hi, u)
    # J u - t >= -drift, row by row; t bounded, so that the LP stays bounded
    prog.AddLinearConstraint(np.hstack([J, -np.ones((len(drift), 1))]), -drift,
                             np.full(len(drift), np.inf), np.append(u, t))
    prog.AddBoundingBoxConstraint(-1e3, 1e3, t)
    prog.AddLinearCost([-1.0], t)
    result = Solve(prog)
    if not result.is_success():
        raise RuntimeError(f"escape_rate: the LP failed ({result.get_solution_result()})")
    return float(result.GetSolution(t)[0]), result.GetSolution(u)


BREACH_KINDS = ("late", "cornered", "squeezed", "outrun")


def breach_kind(J: np.ndarray, drift: np.ndarray, viable, velocity) -> tuple[float, str]:
    """(escape rate, kind) of the pairs with rows ``J`` and rates at zero
    joint velocity ``drift``: the rate within the ``viable`` velocity bounds
    (u_lo, u_hi), and its kind in :data:`BREACH_KINDS` (module docstring),
    "no pair near" without pairs; ``velocity``: the velocity bounds alone."""
    escape, _ = escape_rate(J, drift, *viable)
    if not len(drift):
        return escape, "no pair near"
    if escape >= 0.0:
        return escape, "late"
    if escape_rate(J, drift, *velocity)[0] >= 0.0:
        return escape, "cornered"
    lo, hi = velocity
    # one pair alone: its best rate is its own row's largest over the box
    alone = (np.maximum(J * lo, J * hi).sum(axis=1) + drift).min()
    return escape, "squeezed" if alone >= 0.0 else "outrun"


def viable_velocities(q, limits):
    """(u_lo, u_hi): the velocity limits, and toward each position limit no
    faster than braking at ``a_brake`` stops the joint there (the QP's
    viable position bound in continuous time)."""
    room_up = np.maximum(limits.q_max - q, 0.0)
    room_down = np.maximum(q - limits.q_min, 0.0)
    return (-np.minimum(limits.v_max, np.sqrt(2.0 * limits.a_brake * room_down)),
            np.minimum(limits.v_max, np.sqrt(2.0 * limits.a_brake * room_up)))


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
    breach = np.flatnonzero(d < d_min - BREACH_M)
    samples = [int(np.searchsorted(t, t[below[0]] - dt)) for dt in BEFORE_S] + [below[0]]
    samples += sorted({int(breach[0]), worst} - {int(below[0])}) if breach.size else \
        [worst] if worst != below[0] else []
    moments = [_moment(sim, logs, context, s, ball, d[s], pairs_per_moment, d_min)
               for s in samples]
    return ContactReading(ball, float(d[worst]), float(t[worst]), float(t[below[0]]),
                          int(below.size), moments)


def _moment(sim, logs, context, s: int, ball: int, d: float, k: int, d_min: float) -> Moment:
    n, plant = sim.q0.size, sim.plant
    x = logs["state"][s]
    plant.SetPositionsAndVelocities(plant.GetMyMutableContextFromRoot(context), x)
    context.SetTime(logs["t"][s])
    pbds = sim.pbds
    pairs = pbds.GetOutputPort("clearance_pairs").Eval(pbds.GetMyContextFromRoot(context))
    mine = np.flatnonzero((pairs.kinds() == _BALL) & (pairs.obstacle == ball))
    nearest = mine[np.argsort(pairs.d[mine])][:k]
    q, v = x[:n], x[n:]
    near = np.flatnonzero(pairs.d < d_min + NEAR_M)
    escape, kind = breach_kind(pairs.J[near], pairs.dd[near] - pairs.J[near] @ v,
                               viable_velocities(q, sim.limits),
                               (-sim.limits.v_max, sim.limits.v_max))
    return Moment(float(logs["t"][s]), float(d),
                  logs["body_names"][int(np.argmin(logs["body_clearance"][s, :, ball]))],
                  q - plant.GetPositionLowerLimits()[-n:], plant.GetPositionUpperLimits()[-n:] - q,
                  v / plant.GetVelocityUpperLimits()[-n:],
                  [(int(pairs.geometry[j]), float(pairs.d[j]), float(pairs.dd[j]),
                    pairs.J[j].copy()) for j in nearest], escape, kind)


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
                  f"  v / v_max              {np.round(m.velocity_ratio, 2)}",
                  f"  escape rate            {m.escape:+.3f} m/s ({m.kind}; every pair within "
                  f"d_min + {NEAR_M * 1e3:g} mm)"]
        lines += [f"  geometry {g}: d = {d * 1e3:6.1f} mm, d' = {dd:+.3f} m/s, "
                  f"J = {np.round(J, 3)}" for g, d, dd, J in m.pairs]
    return "\n".join(lines)


def summary_line(r: ContactReading | None) -> str:
    """One line: the minimum, and the kind and escape rate at each moment
    read (before, at the first sample below d_min, at the first breach, at
    the minimum)."""
    if r is None:
        return "no ball came within d_min"
    moments = ", ".join(f"{m.t:.2f} s {m.d * 1e3:.1f} mm {m.kind} {m.escape:+.2f}"
                        for m in r.moments)
    return f"ball {r.ball} {r.min_m * 1e3:.1f} mm at {r.t_min:.2f} s; {moments}"
