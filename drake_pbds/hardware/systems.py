"""The LCM controller's own systems between Drake's iiwa status receiver
and command sender: :class:`StatusWatchdog` (no command without a recent
valid status) and :class:`TorqueCommand` (the QP's torque as the
torque-mode iiwa takes it). Why they behave as they do:
:mod:`drake_pbds.hardware.lcm_control`.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from drake_pbds.core import QpLimits, RobotModel, declare_workspace

POSITION_SLACK = 0.05   # rad: a status this far outside a joint's range is not believed
VELOCITY_SLACK = 1.5    # nor one faster than this times a joint's velocity limit


def _stderr(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


@dataclass
class _Assessment:
    """What the current status means (see StatusWatchdog)."""

    stamp: float
    fresh: bool
    accepted: bool
    reason: str | None       # why a fresh status was rejected
    x: np.ndarray | None     # [q, v] of an accepted status
    commanding: bool


# StatusWatchdog's memory: the last status's stamp (s), the controller's times
# of the first and the last accepted one and of the last stop, and counts of
# accepted, rejected statuses and trips
_STAMP, _FIRST_AT, _ACCEPTED_AT, _STOPPED_AT, _ACCEPTED, _REJECTED, _TRIPS = range(7)


class StatusWatchdog(LeafSystem):
    """The decoded status in, the controller's estimated state out, and no
    command without a recent valid status.

    Inputs ``time_measured``, ``position_measured``, ``velocity_estimated``
    (``IiwaStatusReceiver``'s). A status is *fresh* when its time stamp
    differs from the last one's (the receiver's output before any message,
    all zeros, is none) and *accepted* when it is also finite, within the
    joints' ranges (plus :data:`POSITION_SLACK`) and velocity limits (times
    :data:`VELOCITY_SLACK`). *Commanding* holds while the last accepted
    status is at most ``timeout`` s old (controller time); after that it
    stops, says so once through ``log``, asks for the hold for ``hold_time``
    s, and resumes only with a fresh accepted status.

    Outputs ``estimated_state`` (the accepted status, held between two;
    NaN when not commanding, so that the QP block holds and its disturbance
    observer forgets the step), ``measured_state`` (the last accepted
    status; the initial pose at rest before any) and ``mode`` [commanding,
    hold] (hold: 1 for ``hold_time`` after it stopped commanding). The outputs are
    the same before and after an update at the same time, so the QP's
    update and the publish after it see the same status.
    """

    def __init__(self, limits: QpLimits, q0, period: float, timeout: float,
                 hold_time: float, log=_stderr):
        super().__init__()
        q0 = np.asarray(q0, float)
        n = q0.size
        self.n, self.timeout, self.hold_time, self._log = n, float(timeout), hold_time, log
        self._q_lo = limits.q_min - POSITION_SLACK
        self._q_hi = limits.q_max + POSITION_SLACK
        self._v_hi = VELOCITY_SLACK * limits.v_max
        self._stamp_in = self.DeclareVectorInputPort("time_measured", 1)
        self._q_in = self.DeclareVectorInputPort("position_measured", n)
        self._v_in = self.DeclareVectorInputPort("velocity_estimated", n)
        # NaN: the first status is fresh whatever its stamp (the station's is 0)
        self._memory = self.DeclareDiscreteState(
            np.array([np.nan, np.nan, -np.inf, -np.inf, 0.0, 0.0, 0.0]))
        self._measured = self.DeclareDiscreteState(np.concatenate((q0, np.zeros(n))))
        self._mode = self.DeclareDiscreteState(2)
        self._assessment = self.DeclareCacheEntry(
            "assessment",
            ValueProducer(allocate=lambda: AbstractValue.Make(object()), calc=self._assess),
            {self.all_sources_ticket()})
        self._nan = np.full(2 * n, np.nan)
        self.DeclareVectorOutputPort("estimated_state", 2 * n, self._estimated,
                                     {self._assessment.ticket()})
        self.DeclareStateOutputPort("measured_state", self._measured)
        self.DeclareStateOutputPort("mode", self._mode)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    def mode(self, root_context) -> tuple[bool, bool]:
        """(commanding, hold) after the last update."""
        m = self.GetMyContextFromRoot(root_context).get_discrete_state(self._mode).get_value()
        return bool(m[0]), bool(m[1])

    def counts(self, root_context) -> dict:
        """Statuses accepted and rejected, watchdog trips, and the controller
        time of the first accepted status (None before it)."""
        m = self.GetMyContextFromRoot(root_context).get_discrete_state(self._memory).get_value()
        return {"accepted": int(m[_ACCEPTED]), "rejected": int(m[_REJECTED]),
                "trips": int(m[_TRIPS]),
                "first_at": None if math.isnan(m[_FIRST_AT]) else float(m[_FIRST_AT])}

    def _rejection(self, q: np.ndarray, v: np.ndarray) -> str | None:
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
            return "not finite"
        outside = np.flatnonzero((q < self._q_lo) | (q > self._q_hi))
        if outside.size:
            return f"joint {outside[0] + 1} at {q[outside[0]]:.4g} rad, outside its range"
        fast = np.flatnonzero(np.abs(v) > self._v_hi)
        if fast.size:
            return (f"joint {fast[0] + 1} at {v[fast[0]]:.4g} rad/s, beyond "
                    f"{VELOCITY_SLACK:g} times its velocity limit")
        return None

    def _assess(self, context, value):
        memory = context.get_discrete_state(self._memory).get_value()
        stamp = self._stamp_in.Eval(context)[0]
        q, v = self._q_in.Eval(context), self._v_in.Eval(context)
        no_message = stamp == 0.0 and not q.any() and not v.any()
        fresh = stamp != memory[_STAMP] and not no_message
        reason = self._rejection(q, v) if fresh else None
        accepted = fresh and reason is None
        t = context.get_time()
        last = t if accepted else memory[_ACCEPTED_AT]
        value.set_value(_Assessment(stamp, fresh, accepted, reason,
                                    np.concatenate((q, v)) if accepted else None,
                                    t - last <= self.timeout))

    def _estimated(self, context, output: BasicVector):
        a = self._assessment.Eval(context)
        if a.accepted:
            output.SetFromVector(a.x)
        elif a.commanding:
            output.SetFromVector(context.get_discrete_state(self._measured).get_value())
        else:
            output.SetFromVector(self._nan)

    def _update(self, context, discrete_state):
        a = self._assessment.Eval(context)
        t = context.get_time()
        memory = discrete_state.get_mutable_vector(self._memory).get_mutable_value()
        was_commanding = context.get_discrete_state(self._mode).get_value()[0] > 0
        if a.fresh:
            memory[_STAMP] = a.stamp
        if a.accepted:
            if memory[_ACCEPTED] == 0:
                memory[_FIRST_AT] = t
            memory[_ACCEPTED_AT] = t
            memory[_ACCEPTED] += 1
            discrete_state.set_value(self._measured, a.x)
        elif a.fresh:
            memory[_REJECTED] += 1
            if memory[_REJECTED] == 1:  # the count is in the summary; the reason once
                self._log(f"watchdog: t = {t:.3f} s: rejected a status ({a.reason}); "
                          "rejected statuses are never commanded from")
        if was_commanding and not a.commanding:
            memory[_TRIPS] += 1
            memory[_STOPPED_AT] = t
            self._log(f"watchdog: t = {t:.3f} s: no valid status for more than "
                      f"{self.timeout * 1e3:g} ms: holding (zero-torque commands for "
                      f"{self.hold_time * 1e3:g} ms, then none) until a fresh status")
        elif a.commanding and not was_commanding:
            self._log(f"watchdog: t = {t:.3f} s: "
                      + ("first status: commanding" if memory[_ACCEPTED] == 1
                         else "fresh status: commanding again"))
        hold = not a.commanding and t - memory[_STOPPED_AT] < self.hold_time - 1e-9
        discrete_state.set_value(self._mode, [a.commanding, hold])


class TorqueCommand(LeafSystem):
    """The QP's joint torque as the torque-mode iiwa takes it.

    Inputs ``actuation`` (the QP's tau), ``measured_state`` and ``mode``
    (the watchdog's). Output ``torque`` = clip(tau, +-tau_max) - g(q): the
    joint torque clipped to the model's effort limits, minus the gravity
    compensation the robot adds itself (the controller model's, at the
    state the QP used). Its inputs are state outputs, so the update at the
    next tick sees what the publish after this one saw: it counts, in
    discrete state, the commands sent (mode commanding) and those clipped.
    """

    def __init__(self, model: RobotModel, tau_max, period: float):
        super().__init__()
        n = model.nv
        self.tau_max = np.asarray(tau_max, float)
        self._tau_in = self.DeclareVectorInputPort("actuation", n)
        self._x_in = self.DeclareVectorInputPort("measured_state", 2 * n)
        self._mode_in = self.DeclareVectorInputPort("mode", 2)
        self._workspace = declare_workspace(self, model)
        # (command, clipped): computed once for the publish and the next update
        self._command = self.DeclareCacheEntry(
            "command",
            ValueProducer(allocate=lambda: AbstractValue.Make(object()), calc=self._calc_command),
            {self._tau_in.ticket(), self._x_in.ticket()})
        self._counts = self.DeclareDiscreteState(2)  # [commands, clipped commands]
        self.DeclareVectorOutputPort(
            "torque", n, lambda context, output: output.SetFromVector(
                self._command.Eval(context)[0]),
            {self._command.ticket()})
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._count)

    def counts(self, root_context) -> dict:
        c = self.GetMyContextFromRoot(root_context).get_discrete_state(self._counts).get_value()
        return {"commands": int(c[0]), "clipped": int(c[1])}

    def _calc_command(self, context, value):
        tau = self._tau_in.Eval(context)
        clipped = np.clip(tau, -self.tau_max, self.tau_max)
        ws = self._workspace.Eval(context)
        ws.set_state_vector(self._x_in.Eval(context))
        value.set_value((clipped - ws.gravity_torque(), bool(np.any(clipped != tau))))

    def _count(self, context, discrete_state):
        if self._mode_in.Eval(context)[0] > 0:
            counts = discrete_state.get_mutable_vector(self._counts).get_mutable_value()
            counts += (1.0, self._command.Eval(context)[1])
