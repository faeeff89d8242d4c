"""Running the LCM diagrams: one tick (:func:`advance`, :func:`control_step`),
the hold (:func:`send_hold`), pacing to the wall clock
(:func:`run_in_real_time`), and what ``drake-pbds control`` and
``station`` start from (:func:`open_command`, :func:`open_lcm`,
:func:`built`). Why a tick is run so: :mod:`drake_pbds.hardware.lcm_control`.
"""

from __future__ import annotations

import ipaddress
import math
import signal
import time
import urllib.parse
from pathlib import Path

from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import Simulator

from drake_pbds.analysis.visualization import start_meshcat
from drake_pbds.core import ModelError
from drake_pbds.hardware.controller import LcmController
from drake_pbds.hardware.driver import DEFAULT_LCM_URL, load
from drake_pbds.scenario.diagram import pace_to_real_time
from drake_pbds.scenario.errors import ConfigError, UserError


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


def run_in_real_time(simulator: Simulator, duration: float, step, stop_button=None) -> str:
    """``step()`` once a tick, each tick started at its time of the wall
    clock, until ``duration``, SIGINT / SIGTERM or ``stop_button()`` (the
    tick under way ends first); returns why it stopped."""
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
        if stop_button is not None and stop_button():
            return "the page's Stop button"
        pace_to_real_time(context.get_time(), wall0)
        step()
    return "end of --duration"
