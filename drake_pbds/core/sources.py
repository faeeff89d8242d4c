"""Sources of the PBDS block's ``task_parameters`` input: vector signals
(:class:`TaskParameterMux`), ball obstacles and moved world frames on
trajectories (:class:`ObstacleTrajectorySource`), parameters that change at
given times (:class:`TaskParameterSchedule`, e.g. an attractor's
waypoints)."""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from drake_pbds.core.tree import TaskParameters


class TaskParameterMux(LeafSystem):
    """Vector signals to a :class:`~drake_pbds.core.tree.TaskParameters`,
    so that any Drake source (``TrajectorySource``, ``ConstantVectorSource``,
    a LeafSystem of the user's) can drive the PBDS block's
    ``task_parameters`` input.

    ``fields`` lists (task name, parameter name, size); each becomes a vector
    input named ``"<task>.<parameter>"``; the output ``task_parameters``
    carries, per task, those parameters (size-1 signals as scalars; tasks
    read 3k numbers as k points). An input left unconnected leaves that
    parameter at its default.
    """

    def __init__(self, fields):
        super().__init__()
        self._fields = []
        for task, parameter, size in fields:
            port = self.DeclareVectorInputPort(f"{task}.{parameter}", int(size))
            self._fields.append((task, parameter, int(size), port))
        self.DeclareAbstractOutputPort("task_parameters",
                                       lambda: AbstractValue.Make(TaskParameters()), self._calc)

    def _calc(self, context, output):
        values = TaskParameters()
        for task, parameter, size, port in self._fields:
            if not port.HasValue(context):
                continue
            v = port.Eval(context)
            values.setdefault(task, {})[parameter] = v[0] if size == 1 else v
        output.set_value(values)


class ObstacleTrajectorySource(LeafSystem):
    """Ball obstacles moving along a Drake ``Trajectory`` (3N rows: the
    centres stacked, e.g. a PiecewisePolynomial), as the
    :class:`~drake_pbds.core.tree.TaskParameters` of the task ``task``:
    centres, velocities and accelerations (the trajectory's first two
    derivatives) at the Context's time plus ``lead`` (s), and the fixed
    ``radii``. With
    ``movers`` = M, 3M more rows are the origins of the task's moved world
    frames (``mover_positions``, ``mover_velocities``,
    ``mover_accelerations``). Its output ``task_parameters`` drives the
    PBDS block's input; ``extra`` (task parameters, e.g. of other tasks or
    this one's gains) is merged in.

    ``lead``: the balls must be where they are at the time of the state the
    controller is given. Against a discrete MultibodyPlant, the QP block's
    update stamped t reads the state the plant has computed for t + time_step,
    so a simulation passes its plant's time step: without it the clearance
    rows see every ball one step late, and keep the true clearance
    d_min - (closing speed) x time_step (0.3 mm at 0.3 m/s).
    """

    def __init__(self, task: str, radii, trajectory, extra: TaskParameters | None = None,
                 movers: int = 0, lead: float = 0.0):
        super().__init__()
        if not (math.isfinite(lead) and lead >= 0):
            raise ValueError(f"ObstacleTrajectorySource: lead must be a non-negative time, s, "
                             f"got {lead!r}")
        self.lead = float(lead)
        self.radii = np.asarray(radii, float).reshape(-1)
        self.movers = int(movers)
        rows = 3 * (self.radii.size + self.movers)
        if trajectory.rows() != rows or trajectory.cols() != 1 or rows == 0:
            raise ValueError(f"ObstacleTrajectorySource: the trajectory needs 3 x "
                             f"({self.radii.size} + {self.movers}) > 0 rows and one column, "
                             f"has {trajectory.rows()} x {trajectory.cols()}")
        self.task, self.trajectory = task, trajectory
        self._extra = TaskParameters(extra or {})
        self._velocity = trajectory.MakeDerivative(1)
        self._acceleration = self._velocity.MakeDerivative(1)
        self.DeclareAbstractOutputPort("task_parameters",
                                       lambda: AbstractValue.Make(TaskParameters()), self._calc)

    def motion(self, t: float):
        """Centres, velocities and accelerations (N x 3 each) at time t."""
        return tuple(m[:self.radii.size] for m in self._rows(t))

    def mover_motion(self, t: float):
        """The moved frames' origins, velocities and accelerations (M x 3)."""
        return tuple(m[self.radii.size:] for m in self._rows(t))

    def _rows(self, t: float):
        return tuple(f.value(t).reshape(-1, 3)
                     for f in (self.trajectory, self._velocity, self._acceleration))

    def _calc(self, context, output):
        x, v, a = self._rows(context.get_time() + self.lead)
        N = self.radii.size
        values = TaskParameters(self._extra)
        values[self.task] = {**self._extra.get(self.task, {}), "centers": x[:N],
                             "radii": self.radii, "velocities": v[:N], "accelerations": a[:N]}
        if self.movers:
            values[self.task].update(mover_positions=x[N:], mover_velocities=v[N:],
                                     mover_accelerations=a[N:])
        output.set_value(values)


class TaskParameterSchedule(LeafSystem):
    """Task parameters that change at given times: ``schedule`` is a list
    of (time, TaskParameters) in increasing time; at the Context's time t
    the entries with time <= t are merged in order (later ones win) over
    the optional abstract input ``upstream`` (another source's
    TaskParameters, e.g. an :class:`ObstacleTrajectorySource`'s). Its output
    ``task_parameters`` drives the PBDS block's input."""

    def __init__(self, schedule):
        super().__init__()
        self.schedule = [(float(t), TaskParameters(p)) for t, p in schedule]
        if any(b[0] < a[0] for a, b in zip(self.schedule, self.schedule[1:])):
            raise ValueError("TaskParameterSchedule: the times must increase")
        self._upstream = self.DeclareAbstractInputPort(
            "upstream", AbstractValue.Make(TaskParameters()))
        self.DeclareAbstractOutputPort("task_parameters",
                                       lambda: AbstractValue.Make(TaskParameters()), self._calc)

    def _calc(self, context, output):
        t = context.get_time()
        values = TaskParameters(self._upstream.Eval(context) if self._upstream.HasValue(context)
                                else {})
        for time, params in self.schedule:
            if time > t:
                break
            for task, entries in params.items():
                values[task] = {**values.get(task, {}), **entries}
        output.set_value(values)
