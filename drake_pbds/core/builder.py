"""The public builder: the PBDS block and the QP block wired for any robot.

:func:`add_pbds_qp_controller` adds to a user's ``DiagramBuilder`` one
subsystem (a Diagram named ``pbds_qp_controller``) holding the two
LeafSystems of paper Fig. 1, and returns the ports a user connects:

    estimated_state [q, v] --+--> PbdsController --qdd_d, xdd_d, J, Jdot v, A--+
    task_parameters ---------'                                                 |
                             +--> QpInverseDynamicsController <----------------'
                                    |--> actuation (tau), diagnostics, ...

Both blocks query their own Contexts of ``model.plant``, the controller plant
(the paper's MODEL block): a plant of the same robot, separate from the
simulated one. With ``plant`` and ``model_instance`` the state and actuation
ports are connected to that (simulated) plant too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Diagram, DiagramBuilder, InputPort, OutputPort

from drake_pbds.core.observer import DisturbanceObserver
from drake_pbds.core.point_cloud import PointCloudObstacles, PointCloudSettings, TaskParameterMerge
from drake_pbds.core.qp import ClearanceConstraints, InverseDynamicsQp, QpLimits
from drake_pbds.core.robot import RobotModel
from drake_pbds.core.systems import PbdsController, QpInverseDynamicsController
from drake_pbds.core.tree import PbdsTree

# PBDS outputs the QP block reads: its references as one value (TaskReference)
_PBDS_TO_QP = ("task_reference",)
# outputs of the controller subsystem: (its name, block, the block's port)
_EXPORTED = (
    ("actuation", "qp", "actuation"),
    ("diagnostics", "qp", "diagnostics"),
    ("qp_acceleration", "qp", "qp_acceleration"),
    ("reference", "qp", "reference"),
    ("task_state", "pbds", "task_state"),
)


def plant_limits(plant: MultibodyPlant, acceleration_limit=None, torque_scale: float = 1.0,
                 velocity_scale: float = 1.0, braking_fraction: float = 0.5) -> QpLimits:
    """The QP's limits from the plant's own: effort and velocity limits
    (scaled), position limits, and acceleration limits from the model, or
    ``acceleration_limit`` (rad/s^2, per joint or one for all) where given.
    ValueError when the model has no acceleration limit and none is given.
    """
    n = plant.num_velocities()
    if acceleration_limit is None:
        acc = plant.GetAccelerationUpperLimits()
        if not np.all(np.isfinite(acc)):
            raise ValueError("plant_limits: the model has no acceleration limits for joints "
                             f"{(np.flatnonzero(~np.isfinite(acc)) + 1).tolist()}: give "
                             "acceleration_limit")
    else:
        acc = np.broadcast_to(np.asarray(acceleration_limit, float), (n,)).copy() \
            if np.size(acceleration_limit) in (1, n) else None
        if acc is None:
            raise ValueError(f"plant_limits: acceleration_limit needs 1 or {n} numbers, "
                             f"got {np.size(acceleration_limit)}")
    for name, value in (("torque_scale", torque_scale), ("velocity_scale", velocity_scale),
                        ("braking_fraction", braking_fraction)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"plant_limits: {name} must be positive, got {value!r}")
    return QpLimits(plant.GetEffortUpperLimits() * torque_scale, acc,
                    plant.GetVelocityUpperLimits() * velocity_scale,
                    plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits(),
                    braking_fraction * acc)


@dataclass
class PbdsQpController:
    """What :func:`add_pbds_qp_controller` added, and the ports to connect.

    ``state_input`` takes [q, v]; ``task_parameters_input`` (optional) a
    :class:`~drake_pbds.core.tree.TaskParameters`; ``actuation_output`` is
    the torque; ``diagnostics_output`` the fields of
    :data:`~drake_pbds.core.systems.DIAGNOSTICS`. ``outputs`` has every
    exported output by name (also ``qp_acceleration``, ``reference``
    [qdd_d, xdd_d] and ``task_state`` [x, xd] of the tracked node, and
    the camera's outputs with ``point_cloud_input``).
    """

    system: Diagram
    pbds: PbdsController
    qp: QpInverseDynamicsController
    model: RobotModel
    tree: PbdsTree
    state_input: InputPort
    task_parameters_input: InputPort
    actuation_output: OutputPort
    diagnostics_output: OutputPort
    outputs: dict
    point_cloud_input: InputPort | None = None  # with point_cloud= (a Drake PointCloud)

    def warm_up(self, q) -> None:
        """Run one control step at joints ``q`` at rest, in a scratch
        Context: what is compiled or loaded on first use (the kernels of
        :mod:`drake_pbds.core.compiled`, ~0.2 s from numba's disk cache) is
        then, before a loop starts, so that no step of the loop pays for it
        (and a real-time setup that freezes the heap afterwards freezes it
        too)."""
        q = np.asarray(q, float)
        context = self.system.CreateDefaultContext()
        self.state_input.FixValue(context, np.concatenate([q, np.zeros_like(q)]))
        self.qp.EvalUniquePeriodicDiscreteUpdate(self.system.GetSubsystemContext(self.qp, context))


def add_pbds_qp_controller(builder: DiagramBuilder, model: RobotModel, tree: PbdsTree,
                           limits: QpLimits, control_period: float, *,
                           tracked_node: str, q_weight=1.0, r_weight=0.0,
                           slack_weight: float = 1e4, osqp_options: dict | None = None,
                           disturbance_time_constant: float = 0.0, initial_q=None,
                           plant: MultibodyPlant | None = None, model_instance=None,
                           clearance: ClearanceConstraints | None = None,
                           point_cloud: PointCloudSettings | None = None,
                           known_model: RobotModel | None = None,
                           name: str = "pbds_qp_controller") -> PbdsQpController:
    """Add the hybrid QP-PBDS controller of ``tree`` for ``model`` to ``builder``.

    ``tracked_node`` is the Euclidean tree node whose DS the QP's task
    equality tracks (Eq. 7); ``q_weight``, ``r_weight``, ``slack_weight`` the
    QP's weights (Eq. 5) and ``osqp_options`` OSQP settings over
    :data:`~drake_pbds.core.qp.DEFAULT_OSQP_OPTIONS`;
    ``disturbance_time_constant`` > 0 adds the estimate of unmodelled joint
    torques (:mod:`drake_pbds.core.observer`); ``initial_q`` sets the hold
    torque used before the first valid state; ``clearance`` adds the QP's
    hard clearance rows for the pairs of the tree's task ``clearance.task``
    (the PBDS block's ``clearance_pairs`` output feeds the QP's input of
    that name). ``point_cloud`` adds a camera's input (:func:`_add_point_cloud`;
    ``known_model``: see ``PointCloudObstacles``). ValueError for
    inconsistent arguments.
    """
    if not (math.isfinite(control_period) and control_period > 0):
        raise ValueError(f"add_pbds_qp_controller: control_period must be positive, "
                         f"got {control_period!r}")
    if (plant is None) != (model_instance is None):
        raise ValueError("add_pbds_qp_controller: give both plant and model_instance, or "
                         "neither")
    inner = DiagramBuilder()
    pbds = inner.AddSystem(PbdsController(model, tree, tracked_node,
                                          _row_tasks(clearance, point_cloud)))
    pbds.set_name("pbds")
    qp = InverseDynamicsQp(model.nv, pbds.m, limits, control_period, q_weight, r_weight,
                           slack_weight, osqp_options, clearance)
    observer = (DisturbanceObserver(model.nv, control_period, disturbance_time_constant)
                if disturbance_time_constant > 0 else None)
    qpc = inner.AddSystem(QpInverseDynamicsController(model, qp, control_period, observer,
                                                      initial_q=initial_q))
    qpc.set_name("qp")
    inner.ExportInput(pbds.GetInputPort("estimated_state"), "estimated_state")
    inner.ConnectInput("estimated_state", qpc.GetInputPort("estimated_state"))
    _add_point_cloud(inner, model, point_cloud, pbds, known_model)
    for port in _PBDS_TO_QP + (("clearance_pairs",) if clearance is not None else ()):
        inner.Connect(pbds.GetOutputPort(port), qpc.GetInputPort(port))
    blocks = {"pbds": pbds, "qp": qpc}
    for out, block, port in _EXPORTED:
        inner.ExportOutput(blocks[block].GetOutputPort(port), out)
    system = builder.AddSystem(inner.Build())
    system.set_name(name)
    outputs = {out: system.GetOutputPort(out) for out, _, _ in _EXPORTED}
    if point_cloud is not None:
        outputs.update({out: system.GetOutputPort(out) for out in _CAMERA_OUTPUTS})
    cloud = system.GetInputPort("point_cloud") if point_cloud is not None else None
    handle = PbdsQpController(system, pbds, qpc, model, tree,
                              system.GetInputPort("estimated_state"),
                              system.GetInputPort("task_parameters"),
                              outputs["actuation"], outputs["diagnostics"], outputs, cloud)
    if plant is not None:
        builder.Connect(plant.get_state_output_port(model_instance), handle.state_input)
        builder.Connect(handle.actuation_output, plant.get_actuation_input_port(model_instance))
    return handle


_CAMERA_OUTPUTS = ("obstacle_cloud", "obstacle_centers", "camera_status")


def _row_tasks(clearance, point_cloud) -> tuple | None:
    """The tasks whose pairs fill the clearance rows: the rows' own, and
    the camera's balls' when there are rows."""
    if clearance is None:
        return None
    if point_cloud is None or point_cloud.task == clearance.task:
        return (clearance.task,)
    return (clearance.task, point_cloud.task)


def _add_point_cloud(inner: DiagramBuilder, model, settings: PointCloudSettings | None, pbds,
                     known_model) -> None:
    """The camera's obstacles inside the controller: the input
    ``point_cloud`` (a Drake ``PointCloud``) -> PointCloudObstacles at the
    camera's period -> the balls of the tree's task ``settings.task`` (a
    ``WholeBodyObstacles``; its pairs join the clearance rows when there
    are rows), merged with ``task_parameters`` -> the PBDS block; outputs
    ``obstacle_cloud``, ``obstacle_centers``, ``camera_status``. Without
    ``settings``, ``task_parameters`` is the PBDS block's own."""
    if settings is None:
        inner.ExportInput(pbds.GetInputPort("task_parameters"), "task_parameters")
        return
    if settings.task not in pbds.tree.tasks:
        raise ValueError(f"add_pbds_qp_controller: point_cloud.task {settings.task!r} is not "
                         f"a task of the tree (have {sorted(pbds.tree.tasks)})")
    camera = inner.AddSystem(PointCloudObstacles(model, settings, known_model))
    camera.set_name("point_cloud_obstacles")
    merge = inner.AddSystem(TaskParameterMerge(2))
    merge.set_name("task_parameter_merge")
    inner.ExportInput(merge.get_input_port(0), "task_parameters")
    inner.Connect(camera.GetOutputPort("task_parameters"), merge.get_input_port(1))
    inner.Connect(merge.get_output_port(), pbds.GetInputPort("task_parameters"))
    inner.ConnectInput("estimated_state", camera.GetInputPort("estimated_state"))
    inner.ExportInput(camera.GetInputPort("point_cloud"), "point_cloud")
    for out in _CAMERA_OUTPUTS:
        inner.ExportOutput(camera.GetOutputPort(out), out)
