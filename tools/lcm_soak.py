"""A soak of the LCM loop, a command and not a CI test (tools/, not
scripts/: the suite runs every example in scripts/): ``drake-pbds station`` and
``drake-pbds control`` as two processes over UDP multicast on this machine
(ttl=0), with a relay between them that drops and delays the robot's
status messages at random, for ``--minutes``. Reports the controller's own
summary (statuses taken and rejected, watchdog trips, step times), its
resident set at the start and the end, and the relay's counts.

    python tools/lcm_soak.py diagrams/iiwa_sphere_obstacles.yaml --minutes 30

The station and the controller sit on two buses (ports 7667 and 7668); the
relay forwards IIWA_STATUS from the station's to the controller's (dropping
``--drop`` of them, delaying the others by up to ``--delay-ms``) and
IIWA_COMMAND back unchanged."""

from __future__ import annotations

import argparse
import heapq
import random
import signal
import subprocess
import sys
import time

STATION = "udpm://239.255.76.67:7667?ttl=0"
CONTROL = "udpm://239.255.76.67:7668?ttl=0"


def _rss_kb(pid: int) -> int:
    with open(f"/proc/{pid}/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS:"))


def _relay(seconds: float, drop: float, delay_ms: float, rng: random.Random, control) -> dict:
    from pydrake.lcm import DrakeLcm

    a, b = DrakeLcm(STATION), DrakeLcm(CONTROL)
    queue: list = []
    counts = {"statuses": 0, "dropped": 0, "delayed_ms_max": 0.0, "commands": 0}

    def status(data):
        counts["statuses"] += 1
        if rng.random() < drop:
            counts["dropped"] += 1
            return
        delay = rng.uniform(0.0, delay_ms) * 1e-3
        counts["delayed_ms_max"] = max(counts["delayed_ms_max"], delay * 1e3)
        heapq.heappush(queue, (time.monotonic() + delay, counts["statuses"], data))

    def command(data):
        counts["commands"] += 1
        a.Publish("IIWA_COMMAND", data)

    a.Subscribe("IIWA_STATUS", status)
    b.Subscribe("IIWA_COMMAND", command)
    end = time.monotonic() + seconds
    while time.monotonic() < end and control.poll() is None:
        a.HandleSubscriptions(0)
        b.HandleSubscriptions(0)
        now = time.monotonic()
        while queue and queue[0][0] <= now:
            b.Publish("IIWA_STATUS", heapq.heappop(queue)[2])
        time.sleep(0.0002)
    return counts


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("scenario")
    p.add_argument("--minutes", type=float, default=30.0)
    p.add_argument("--drop", type=float, default=0.05, help="fraction of statuses dropped")
    p.add_argument("--delay-ms", type=float, default=8.0, help="statuses delayed by up to this")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    seconds = 60.0 * args.minutes
    cli = [sys.executable, "-m", "drake_pbds.commands.cli"]
    station = subprocess.Popen(cli + ["station", args.scenario, "--lcm-url", STATION])
    time.sleep(5.0)  # the station builds its plant
    control = subprocess.Popen(cli + ["control", args.scenario, "--lcm-url", CONTROL,
                                      "--duration", "inf", "--no-meshcat"],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        time.sleep(10.0)  # built and warmed up: the resident set from here
        rss0 = _rss_kb(control.pid)
        counts = _relay(seconds, args.drop, args.delay_ms, random.Random(args.seed), control)
        rss1 = _rss_kb(control.pid) if control.poll() is None else None
        control.send_signal(signal.SIGINT)  # it sends the hold and prints its summary
        out, _ = control.communicate(timeout=120)
    finally:
        station.terminate()
        station.wait(timeout=30)
    print(out)
    print(f"relay: {counts}")
    print(f"controller resident set: {rss0} kB after start-up, "
          f"{rss1 if rss1 is not None else 'n/a (it had ended)'} kB at the end")
    return 0 if control.returncode in (0, 2) else control.returncode  # 2: interrupted


if __name__ == "__main__":
    sys.exit(main())
