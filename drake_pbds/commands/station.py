"""``drake-pbds station``: a simulated iiwa that speaks the robot's LCM messages.

    drake-pbds station DIAGRAM.yaml [--lcm-url URL] [--duration S] [--meshcat]

The scenario's arm (with its payload) in a MultibodyPlant behind Drake's
``BuildIiwaControl`` and the file's ``iiwa_driver`` config: ``IIWA_STATUS``
every 5 ms, ``IIWA_COMMAND`` in, torque_only (the command is added to the
driver's own gravity compensation), paced to real time. It starts at rest
at the scenario's start pose and holds it until commanded. Ctrl-C or SIGTERM
stop it (exit 0).
"""

from __future__ import annotations

import argparse
import math

from drake_pbds.hardware.lcm_control import (
    COMMAND_CHANNEL,
    DEFAULT_LCM_URL,
    STATUS_CHANNEL,
    advance,
    build_station,
    built,
    open_command,
    run_in_real_time,
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("diagram", metavar="DIAGRAM.yaml")
    parser.add_argument("--lcm-url", default=DEFAULT_LCM_URL, metavar="URL",
                        help=f"the LCM bus (default: {DEFAULT_LCM_URL}, this machine only)")
    parser.add_argument("--duration", type=float, metavar="S",
                        help="simulated time, s (default: until interrupted)")
    parser.add_argument("--meshcat", action="store_true",
                        help="show the simulated robot in Meshcat")


def run(args) -> int:
    path, config, driver, duration, lcm, meshcat = open_command(args, args.meshcat, math.inf)
    station = built(path, build_station, config, driver, lcm, meshcat)
    simulator = station.simulator()
    print(f"station: {path}: simulated iiwa on {args.lcm_url}: {STATUS_CHANNEL} out, "
          f"{COMMAND_CHANNEL} in (torque_only); Ctrl-C stops", flush=True)
    if meshcat is not None:
        print(f"Meshcat: {meshcat.web_url()}", flush=True)
    why = run_in_real_time(simulator, duration, lambda: advance(
        simulator, lcm, station.period, station.command_subscriber))
    print(f"station: stopped at t = {simulator.get_context().get_time():.3f} s ({why})")
    return 0
