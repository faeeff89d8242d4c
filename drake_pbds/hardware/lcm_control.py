"""The scenario's controller and a simulated iiwa, talking Drake's iiwa LCM
messages in torque-only mode (``drake-pbds control`` and ``drake-pbds
station``: :mod:`drake_pbds.commands.control`, :mod:`drake_pbds.commands.station`).

The controller diagram (:func:`build_controller`)::

    IIWA_STATUS -> LcmSubscriberSystem -> IiwaStatusReceiver -> StatusWatchdog
        -> estimated_state -> pbds_qp_controller (diagram.add_scenario_controller)
        -> actuation -> TorqueCommand -> IiwaCommandSender (torque_only)
        -> LcmPublisherSystem -> IIWA_COMMAND

The station diagram (:func:`build_station`) is the simulated iiwa as
Drake's ``BuildIiwaControl`` wires it: a MultibodyPlant, ``SimIiwaDriver``
and the same two messages, from the same ``IiwaDriver`` config.

Conventions, from Drake 1.58's ``manipulation/kuka_iiwa`` and the robot's
driver (RobotLocomotion/drake-iiwa-driver, ``kuka_driver.cc`` and
``DrakeFRITorqueOnlyDriver.java``):

- In torque-only mode the iiwa adds its own gravity compensation to the
  commanded torque: the real arm runs a joint impedance controller with zero
  stiffness and damping, which compensates gravity, and the FRI torque is
  added to it; Drake's ``SimIiwaDriver`` feeds ``InverseDynamics`` in
  gravity-compensation mode into an adder with the ``torque`` input, then
  saturates the sum at the effort limits. So the command is the QP's joint
  torque minus the model's gravity compensation at the measured state, and
  a zero command holds the arm against gravity.
- The command's position field is empty in torque-only mode:
  ``lcmt_iiwa_command.lcm`` says the positions "must be of size zero in
  torque control mode", ``IiwaCommandSender`` sends none, and the driver in
  ``--torque_only`` mode commands FRI the measured position itself.
- The station publishes a status every ``kIiwaLcmStatusPeriod`` (5 ms;
  ``BuildIiwaControl`` uses that constant whatever ``lcm_status_period``
  says); the real driver publishes one per FRI cycle (1 ms in torque-only).
  The controller ticks at the scenario's ``control_period`` (1 ms) and
  between two statuses solves again from the last one (zero-order hold):
  each status is used within one tick of its arrival.

Every tick (:func:`advance`) hands the LCM messages that arrived to the
subscriber (a forced update: the tick's own updates then see them, not the
next tick's), then runs the diagram to the next multiple of the period; the
controller's tick then publishes (:func:`control_step`). The loop, not a
periodic publish event, publishes, because what the watchdog asks for is
zero-torque commands for one status period and then nothing: the robot's
driver engages its own position hold (with damping, from its fresh
measurements) when commands stop (``--command_expire``, 50 ms), which is
what it treats as safe; Drake's ``SimIiwaDriver`` has no such expiry and
applies the last command it got, so that one must be zero. Why a whole
status period of them: Drake's LCM subscriptions queue one message and drop
newer ones until it is handled, so a receiver that pumps once a tick can
miss the second of two commands that arrive within one of its ticks.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import ipaddress
import math
import os
import resource
import signal
import sys
import time
import typing
import urllib.parse
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from drake import lcmt_iiwa_command, lcmt_iiwa_status
from pydrake.common.value import AbstractValue
from pydrake.common.yaml import yaml_load_data
from pydrake.geometry import SceneGraph
from pydrake.lcm import DrakeLcm
from pydrake.manipulation import (
    BuildIiwaControl,
    IiwaCommandSender,
    IiwaControlMode,
    IiwaDriver,
    IiwaStatusReceiver,
    ParseIiwaControlMode,
)
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import (
    BasicVector,
    DiagramBuilder,
    LeafSystem,
    TriggerType,
    ValueProducer,
)
from pydrake.systems.lcm import LcmPublisherSystem, LcmSubscriberSystem
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput
from pydrake.systems.rendering import MultibodyPositionToGeometryPose

from drake_pbds.analysis.visualization import start_meshcat
from drake_pbds.scenario.diagram import pace_to_real_time
from drake_pbds.scenario.errors import UserError
from drake_pbds.scenario.config import ConfigError, ScenarioConfig, _check, load_scenario, validate
from drake_pbds.core import QpLimits
from drake_pbds.core import RobotModel
from drake_pbds.core import declare_workspace
from drake_pbds.scenario.diagram import (
    ScenarioController,
    add_scenario_controller,
    initial_joints,
    make_plant,
    simulator_at_rest,
)
from drake_pbds.core import ModelError
from drake_pbds.scenario.sphere_scene import Geometry, geometry

# the channels Drake's BuildIiwaControl and the robot's driver use
STATUS_CHANNEL, COMMAND_CHANNEL = "IIWA_STATUS", "IIWA_COMMAND"
DEFAULT_LCM_URL = DrakeLcm().get_lcm_url()  # LCM's own default: this machine only (ttl=0)
WATCHDOG_STATUS_PERIODS = 3  # the watchdog's timeout, in lcm_status_period
POSITION_SLACK = 0.05   # rad: a status this far outside a joint's range is not believed
VELOCITY_SLACK = 1.5    # nor one faster than this times a joint's velocity limit


def _stderr(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


# -- the driver config ---------------------------------------------------------
def load(path) -> tuple[ScenarioConfig, IiwaDriver]:
    """The scenario file and its ``iiwa_driver``; ConfigError names the key."""
    path = Path(path)
    try:
        raw = yaml_load_data(path.read_text())
    except Exception:  # no such file, not YAML, ...: load_scenario says which
        raw = None
    if isinstance(raw, dict) and raw.get("iiwa_driver") is not None:
        # before Drake reads it: Drake's own message names neither the file nor the key
        _check_driver_yaml(raw["iiwa_driver"], str(path))
    config = load_scenario(path)
    return config, driver_config(config, str(path))


def _check_driver_yaml(raw, file: str) -> None:
    if not isinstance(raw, dict):
        raise ConfigError(f"{file}: iiwa_driver: expected a mapping of IiwaDriver's fields, "
                          f"got {raw!r}")
    kinds = {f.name: f.type for f in IiwaDriver.__fields__}
    for key, value in raw.items():
        if key not in kinds:
            raise ConfigError(f"{file}: iiwa_driver.{key}: unknown key (expected one of "
                              f"{', '.join(kinds)})")
        kind = kinds[key]
        if typing.get_args(kind) and typing.get_args(kind)[0] is np.ndarray:
            kind = list[float] | None  # desired_kp_gains: YAML gives a list
        _check(value, kind, file, f"iiwa_driver.{key}")


def driver_config(config: ScenarioConfig, file: str = "<config>") -> IiwaDriver:
    """The scenario's IiwaDriver (unset: torque_only with Drake's defaults),
    checked for what this controller needs."""
    driver = config.iiwa_driver or IiwaDriver(control_mode="torque_only")
    where = f"{file}: iiwa_driver"
    try:
        mode = ParseIiwaControlMode(driver.control_mode)
    except (RuntimeError, ValueError) as err:
        raise ConfigError(f"{where}.control_mode: {err}") from None
    if mode != IiwaControlMode.kTorqueOnly:
        raise ConfigError(f"{where}.control_mode: must be 'torque_only' (the controller "
                          f"commands joint torques only), got {driver.control_mode!r}")
    if driver.desired_kp_gains is not None:
        raise ConfigError(f"{where}.desired_kp_gains: position gains have no effect in "
                          "torque_only mode; leave them out")
    for key in ("lcm_status_period", "ext_joint_filter_tau"):
        value = getattr(driver, key)
        if not (math.isfinite(value) and value > 0):
            raise ConfigError(f"{where}.{key}: must be positive, got {value!r}")
    if WATCHDOG_STATUS_PERIODS * driver.lcm_status_period <= config.control_period:
        raise ConfigError(f"{where}.lcm_status_period: the watchdog's timeout, "
                          f"{WATCHDOG_STATUS_PERIODS} status periods, must be longer than "
                          f"control_period {config.control_period}")
    return driver


def watchdog_timeout(driver: IiwaDriver) -> float:
    return WATCHDOG_STATUS_PERIODS * driver.lcm_status_period


# -- the controller's systems --------------------------------------------------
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


# -- the two diagrams ----------------------------------------------------------------
@dataclass
class LcmController:
    """A built controller diagram and its parts (:func:`build_controller`)."""

    config: ScenarioConfig
    driver: IiwaDriver
    diagram: object
    lcm: object
    scenario: ScenarioController
    geometry: Geometry
    status_subscriber: LcmSubscriberSystem
    watchdog: StatusWatchdog
    command: TorqueCommand
    publisher: LcmPublisherSystem       # the command
    hold_publisher: LcmPublisherSystem  # zero torque
    loggers: dict = field(default_factory=dict)
    meshcat: object = None
    visual_plant: MultibodyPlant | None = None  # kept alive for the Meshcat scene

    @property
    def period(self) -> float:
        return self.config.control_period

    def simulator(self) -> Simulator:
        sim = Simulator(self.diagram)
        sim.Initialize()
        return sim


def build_controller(config: ScenarioConfig, driver: IiwaDriver, lcm, meshcat=None,
                     file: str = "<config>", log_period: float | None = None,
                     log=_stderr) -> LcmController:
    """The scenario's controller, talking LCM on ``lcm`` (not pumped by the
    diagram: :func:`advance` does it). With ``meshcat``, the robot at its
    last accepted status and the scenario's scene; with ``log_period``,
    loggers of the QP's ``diagnostics`` and acceleration (``qdd_qp``), the
    watchdog's ``mode`` and the ``torque`` command at that period."""
    validate(config, file)
    geo = geometry(config, file)
    builder = DiagramBuilder()
    made = add_scenario_controller(builder, config, geo, file)
    n = made.q0.size
    period = config.control_period
    status = builder.AddSystem(LcmSubscriberSystem.Make(STATUS_CHANNEL, lcmt_iiwa_status, lcm,
                                                        use_cpp_serializer=True))
    receiver = builder.AddSystem(IiwaStatusReceiver(n))
    builder.Connect(status.get_output_port(), receiver.get_input_port())
    watchdog = builder.AddSystem(StatusWatchdog(made.nominal_limits, made.q0, period,
                                                watchdog_timeout(driver),
                                                driver.lcm_status_period, log))
    for port in ("time_measured", "position_measured", "velocity_estimated"):
        builder.Connect(receiver.GetOutputPort(port), watchdog.GetInputPort(port))
    builder.Connect(watchdog.GetOutputPort("estimated_state"), made.controller.state_input)
    command = builder.AddSystem(TorqueCommand(made.model, made.nominal_limits.tau_max, period))
    builder.Connect(made.controller.actuation_output, command.GetInputPort("actuation"))
    for port in ("measured_state", "mode"):
        builder.Connect(watchdog.GetOutputPort(port), command.GetInputPort(port))

    def publisher(name, torque_port):
        sender = builder.AddNamedSystem(f"{name}_sender",
                                        IiwaCommandSender(n, IiwaControlMode.kTorqueOnly))
        builder.Connect(torque_port, sender.get_torque_input_port())
        pub = builder.AddNamedSystem(f"{name}_publisher", LcmPublisherSystem.Make(
            COMMAND_CHANNEL, lcmt_iiwa_command, lcm, use_cpp_serializer=True,
            publish_triggers={TriggerType.kForced}))
        builder.Connect(sender.get_output_port(), pub.get_input_port())
        return pub

    command_pub = publisher("command", command.GetOutputPort("torque"))
    zero = builder.AddNamedSystem("zero_torque", ConstantVectorSource(np.zeros(n)))
    hold_pub = publisher("hold", zero.get_output_port())

    loggers = {}
    if log_period is not None:
        for name, port in (("diagnostics", made.controller.diagnostics_output),
                           ("qdd_qp", made.controller.outputs["qp_acceleration"]),
                           ("mode", watchdog.GetOutputPort("mode")),
                           ("torque", command.GetOutputPort("torque"))):
            loggers[name] = LogVectorOutput(port, builder, log_period)
    visual = None
    if meshcat is not None:
        from drake_pbds.analysis.visualization import add_meshcat

        # a plant only for its geometry, posed by the last accepted status
        scene_graph = builder.AddSystem(SceneGraph())
        visual = MultibodyPlant(0.0)
        visual.RegisterAsSourceForSceneGraph(scene_graph)
        make_plant(config, visual, payload=False, file=file)
        to_pose = builder.AddSystem(MultibodyPositionToGeometryPose(visual,
                                                                    input_multibody_state=True))
        builder.Connect(watchdog.GetOutputPort("measured_state"), to_pose.get_input_port())
        builder.Connect(to_pose.get_output_port(),
                        scene_graph.get_source_pose_port(visual.get_source_id()))
        add_meshcat(builder, scene_graph, meshcat, geo)
    return LcmController(config, driver, builder.Build(), lcm, made, geo, status, watchdog,
                         command, command_pub, hold_pub, loggers, meshcat, visual)


@dataclass
class LcmStation:
    """A built station diagram and its parts (:func:`build_station`)."""

    config: ScenarioConfig
    driver: IiwaDriver
    diagram: object
    lcm: object
    plant: MultibodyPlant
    robot: object
    driver_plant: MultibodyPlant
    command_subscriber: LcmSubscriberSystem
    q0: np.ndarray
    geometry: Geometry
    loggers: dict = field(default_factory=dict)
    meshcat: object = None

    @property
    def period(self) -> float:
        return self.config.time_step

    def simulator(self) -> Simulator:
        """A new Simulator with the arm at rest at the scenario's start."""
        return simulator_at_rest(self.diagram, self.plant, self.robot, self.q0)


def build_station(config: ScenarioConfig, driver: IiwaDriver, lcm, meshcat=None,
                  file: str = "<config>", log_period: float | None = None) -> LcmStation:
    """The simulated iiwa (with the scenario's payload) behind Drake's
    ``BuildIiwaControl``, on ``lcm`` (pumped by :func:`advance`). The
    driver's own model of the arm knows no payload, as a real robot's knows
    none it was not told of. With ``log_period``: loggers of the plant's
    ``state`` and the ``torque`` the driver applies."""
    validate(config, file)
    geo = geometry(config, file)
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=config.time_step)
    robot = make_plant(config, plant, payload=True, file=file)
    driver_plant = MultibodyPlant(0.0)
    make_plant(config, driver_plant, payload=False, file=file)
    if driver_plant.num_positions() != 7:
        raise ConfigError(f"{file}: robot.model_url: Drake's iiwa driver needs 7 joints, "
                          f"{config.robot.model_url} has {driver_plant.num_positions()}")
    q0 = initial_joints(driver_plant, config, geo)
    BuildIiwaControl(builder, lcm, plant, robot, driver, driver_plant)
    name = plant.GetModelInstanceName(robot)  # BuildIiwaControl names its systems by it
    subscriber = builder.GetSubsystemByName(f"{name}_iiwa_command_subscriber")
    loggers = {}
    if log_period is not None:
        sim_driver = builder.GetSubsystemByName(name)
        for name, port in (("state", plant.get_state_output_port(robot)),
                           ("torque", sim_driver.GetOutputPort("torque_commanded"))):
            loggers[name] = LogVectorOutput(port, builder, log_period)
    if meshcat is not None:
        from drake_pbds.analysis.visualization import add_meshcat

        add_meshcat(builder, scene_graph, meshcat, geo)
    return LcmStation(config, driver, builder.Build(), lcm, plant, robot, driver_plant,
                      subscriber, q0, geo, loggers, meshcat)


# -- running them -------------------------------------------------------------------
def advance(simulator: Simulator, lcm, period: float, subscriber) -> None:
    """One tick: the messages that arrived go to ``subscriber``'s state,
    then the diagram runs to the next multiple of ``period``. Its updates
    at the tick it starts from see them: left to the Simulator, a message
    reaches the subscriber's state after the events already due at that
    time, one tick late."""
    lcm.HandleSubscriptions(0)
    root = simulator.get_mutable_context()
    subscriber.ExecuteForcedEvents(subscriber.GetMyMutableContextFromRoot(root), publish=False)
    k = math.floor(root.get_time() / period + 0.5) + 1
    simulator.AdvanceTo(k * period)


def _publish(system, root_context) -> None:
    system.ForcedPublish(system.GetMyContextFromRoot(root_context))


def control_step(ctl: LcmController, simulator: Simulator) -> None:
    """One controller tick, then its message: the command while the
    watchdog is satisfied; once it has tripped, zero-torque commands for
    one status period, then nothing."""
    advance(simulator, ctl.lcm, ctl.period, ctl.status_subscriber)
    root = simulator.get_context()
    commanding, hold = ctl.watchdog.mode(root)
    if commanding:
        _publish(ctl.publisher, root)
    elif hold:
        _publish(ctl.hold_publisher, root)


def send_hold(ctl: LcmController, simulator: Simulator, sleep=time.sleep) -> None:
    """Zero-torque commands (the robot's own gravity compensation alone),
    one per period for one status period, as the watchdog sends them."""
    for i in range(max(1, round(ctl.watchdog.hold_time / ctl.period))):
        if i:
            sleep(ctl.period)
        _publish(ctl.hold_publisher, simulator.get_context())


# -- command-line helpers (control.py, station.py) ------------------------------------
LCM_PROVIDERS = ("udpm", "mpudpm", "memq", "tcpq", "file")


def open_lcm(url: str):
    """The LCM bus at ``url``. LCM itself only prints a bad URL's error and
    leaves a bus that delivers nothing, so the URL is checked here."""
    where = f"--lcm-url {url}"
    parts = urllib.parse.urlsplit(url)
    if parts.scheme not in LCM_PROVIDERS:
        raise UserError(f"{where}: unknown LCM provider {parts.scheme!r} (expected one of "
                       f"{', '.join(LCM_PROVIDERS)}; a robot's is udpm)")
    if parts.scheme in ("udpm", "mpudpm"):
        try:
            address, port = ipaddress.IPv4Address(parts.hostname or ""), parts.port
        except ValueError as err:  # a bad address, or a port that is no number
            raise UserError(f"{where}: {err}") from None
        if not address.is_multicast or port is None:
            raise UserError(f"{where}: needs a multicast address and a port, e.g. "
                           f"{DEFAULT_LCM_URL}")
        for key, values in urllib.parse.parse_qs(parts.query).items():
            if key == "ttl" and not (values[-1].isdigit() and int(values[-1]) <= 255):
                raise UserError(f"{where}: ttl must be a whole number from 0 to 255 (0: this "
                               "machine only)")
    return DrakeLcm(url)


def open_command(args, meshcat: bool, default_duration: float | None = None):
    """What both commands start from: (path, config, driver, duration,
    lcm, meshcat or None), every argument checked (UserError, ConfigError);
    the duration defaults to ``default_duration``, else the file's."""
    path = Path(args.diagram)
    config, driver = load(path)
    duration = args.duration if args.duration is not None else \
        config.duration if default_duration is None else default_duration
    if not duration > 0:  # also NaN; inf runs until interrupted
        raise UserError(f"--duration: must be a positive number of seconds or inf, got "
                       f"{duration!r}")
    lcm = open_lcm(args.lcm_url)
    return path, config, driver, float(duration), lcm, \
        start_meshcat(announce=False) if meshcat else None


def built(path: Path, make, *args, **kwargs):
    """``make(...)`` with every error message naming the scenario file (as
    ``cli._build``): building depends on the file alone."""
    try:
        return make(*args, file=str(path), **kwargs)
    except (ConfigError, ModelError, ValueError, RuntimeError) as err:
        msg = str(err)
        raise UserError(msg if msg.startswith(str(path)) else f"{path}: {msg}") from None


def run_in_real_time(simulator: Simulator, duration: float, step) -> str:
    """``step()`` once a tick, each tick started at its time of the wall
    clock, until ``duration`` or SIGINT / SIGTERM (the tick under way ends
    first); returns why it stopped."""
    stop = []

    def handler(signum, frame):
        stop.append(signal.Signals(signum).name)

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    context = simulator.get_context()
    wall0 = time.perf_counter()
    while context.get_time() < duration - 1e-9:
        if stop:
            return stop[0]
        pace_to_real_time(context.get_time(), wall0)
        step()
    return "end of --duration"


# -- real-time deployment (control --realtime; also benchmark --realtime) -------------
DEFAULT_PRIORITY = 50      # SCHED_FIFO priority of --realtime without --priority
GC_SAFE_POINT_TICKS = 1000  # a full collection once every this many ticks
_MCL_CURRENT, _MCL_FUTURE = 1, 2  # <sys/mman.h>
BLAS_THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def add_realtime_arguments(parser) -> None:
    parser.add_argument("--realtime", action="store_true",
                        help="real-time setup: garbage collector frozen and off (a full "
                             "collection in the slack after every "
                             f"{GC_SAFE_POINT_TICKS}th tick), memory locked, SCHED_FIFO "
                             "(see README, Latency jitter and real-time deployment)")
    parser.add_argument("--priority", type=int, metavar="P",
                        help=f"with --realtime: SCHED_FIFO priority, 1-99 (default "
                             f"{DEFAULT_PRIORITY}; 0: keep the normal scheduler)")
    parser.add_argument("--cpu", type=int, metavar="N",
                        help="with --realtime: run on CPU N only (one isolated with "
                             "isolcpus=N, say)")


def realtime_request(args) -> tuple[int, int | None] | None:
    """``--realtime``'s (priority, cpu), checked (UserError); None without it."""
    if not args.realtime:
        for option in ("priority", "cpu"):
            if getattr(args, option) is not None:
                raise UserError(f"--{option}: goes with --realtime")
        return None
    priority = DEFAULT_PRIORITY if args.priority is None else args.priority
    low, high = (os.sched_get_priority_min(os.SCHED_FIFO),
                 os.sched_get_priority_max(os.SCHED_FIFO))
    if priority != 0 and not low <= priority <= high:
        raise UserError(f"--priority: must be 0 or from {low} to {high}, got {priority}")
    allowed = os.sched_getaffinity(0)
    if args.cpu is not None and args.cpu not in allowed:
        raise UserError(f"--cpu: CPU {args.cpu} is not one this process may use "
                       f"({', '.join(map(str, sorted(allowed)))})")
    return priority, args.cpu


class RealTime:
    """What ``--realtime`` sets up (arguments from :func:`realtime_request`),
    in this order: the process pinned to ``cpu`` (if given), its memory locked (``mlockall``, when the memlock
    limit allows: a limited MCL_FUTURE lock makes later allocations fail),
    SCHED_FIFO at ``priority`` (0: not), and last the garbage collector:
    ``gc.collect(); gc.freeze(); gc.disable()``, so that no automatic
    collection lands inside a step. Nothing the loop allocates per step
    forms reference cycles (the paper's scene: 0 objects found by a full
    collection after 1000 steps), so with the collector off memory does
    not grow; :meth:`tick` still runs a full collection every
    :data:`GC_SAFE_POINT_TICKS` ticks, called right after a tick's command
    went out, in the time left before the next one (after the freeze a full
    collection only walks what was allocated since: ~15-80 us here). What
    is not permitted (EPERM: no root or CAP_SYS_NICE, an rtprio limit of
    0) is said in one line each through ``log`` and skipped; ``lines``
    keeps what was done and skipped."""

    def __init__(self, priority: int, cpu: int | None, log=_stderr):
        self.lines, self._log, self._ticks = [], log, 0
        if cpu is not None:
            os.sched_setaffinity(0, {cpu})
            self._say(f"pinned to CPU {cpu}")
        self._lock_memory()
        if priority:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
                self._say(f"SCHED_FIFO priority {priority}")
            except PermissionError:
                self._say(f"SCHED_FIFO priority {priority} not permitted (EPERM): needs root, "
                          f"CAP_SYS_NICE or an rtprio limit >= {priority} (ulimit -r); "
                          "running on the normal scheduler")
        unset = [v for v in BLAS_THREAD_VARIABLES if os.environ.get(v) != "1"]
        if unset:
            self._say(f"{', '.join(unset)} not 1: set them to 1 before the start "
                      "(numpy's BLAS reads them when it loads)")
        gc.collect()
        gc.freeze()
        gc.disable()
        self._say(f"garbage collector frozen ({gc.get_freeze_count()} objects) and off")

    def _say(self, line: str) -> None:
        self.lines.append(line)
        self._log(f"realtime: {line}")

    def _lock_memory(self) -> None:
        soft, _ = resource.getrlimit(resource.RLIMIT_MEMLOCK)
        if soft != resource.RLIM_INFINITY and os.geteuid() != 0:
            self._say(f"memory not locked: the memlock limit is {soft // 1024} KiB (ulimit -l "
                      "unlimited, or LimitMEMLOCK=infinity in a systemd unit)")
            return
        libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
        if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
            errno = ctypes.get_errno()
            self._say(f"memory not locked: mlockall: {os.strerror(errno)}")
        else:
            self._say("memory locked (mlockall, current and future pages)")

    def tick(self) -> None:
        """After each tick: the periodic full collection (see the class)."""
        self._ticks += 1
        if self._ticks % GC_SAFE_POINT_TICKS == 0:
            gc.collect()
