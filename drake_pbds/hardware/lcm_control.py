"""The scenario's controller and a simulated iiwa, talking Drake's iiwa LCM
messages in torque-only mode (``drake-pbds control`` and ``drake-pbds
station``: :mod:`drake_pbds.commands.control`, :mod:`drake_pbds.commands.station`):
what they do and why. The code: :mod:`~drake_pbds.hardware.driver` (the
channels, the ``iiwa_driver`` config), :mod:`~drake_pbds.hardware.systems`
(the watchdog, the torque command), :mod:`~drake_pbds.hardware.controller`,
:mod:`~drake_pbds.hardware.station` (the two diagrams),
:mod:`~drake_pbds.hardware.loop` (running them),
:mod:`~drake_pbds.hardware.realtime` (``--realtime``); this module gathers
their names.

The controller diagram (:func:`~drake_pbds.hardware.controller.build_controller`)::

    IIWA_STATUS -> LcmSubscriberSystem -> IiwaStatusReceiver -> StatusWatchdog
        -> estimated_state -> pbds_qp_controller (diagram.add_scenario_controller)
        -> actuation -> TorqueCommand -> IiwaCommandSender (torque_only)
        -> LcmPublisherSystem -> IIWA_COMMAND

The station diagram (:func:`~drake_pbds.hardware.station.build_station`) is the simulated iiwa as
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

from drake_pbds.hardware.controller import LcmController, build_controller
from drake_pbds.hardware.driver import (
    COMMAND_CHANNEL,
    DEFAULT_LCM_URL,
    STATUS_CHANNEL,
    WATCHDOG_STATUS_PERIODS,
    driver_config,
    load,
    watchdog_timeout,
)
from drake_pbds.hardware.loop import (
    LCM_PROVIDERS,
    advance,
    built,
    control_step,
    open_command,
    open_lcm,
    run_in_real_time,
    send_hold,
)
from drake_pbds.hardware.realtime import (
    DEFAULT_PRIORITY,
    GC_SAFE_POINT_TICKS,
    RealTime,
    add_realtime_arguments,
    realtime_request,
)
from drake_pbds.hardware.station import LcmStation, build_station
from drake_pbds.hardware.systems import (
    POSITION_SLACK,
    VELOCITY_SLACK,
    StatusWatchdog,
    TorqueCommand,
)

__all__ = [
    "COMMAND_CHANNEL", "DEFAULT_LCM_URL", "DEFAULT_PRIORITY", "GC_SAFE_POINT_TICKS",
    "LCM_PROVIDERS", "POSITION_SLACK", "STATUS_CHANNEL", "VELOCITY_SLACK",
    "WATCHDOG_STATUS_PERIODS", "LcmController", "LcmStation", "RealTime", "StatusWatchdog",
    "TorqueCommand", "add_realtime_arguments", "advance", "build_controller", "build_station",
    "built", "control_step", "driver_config", "load", "open_command", "open_lcm",
    "realtime_request", "run_in_real_time", "send_hold", "watchdog_timeout",
]
