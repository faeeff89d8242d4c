"""What ``--realtime`` sets up for a control loop (``drake-pbds control
--realtime``, ``drake-pbds benchmark --realtime``): the CPU, locked memory,
SCHED_FIFO and the garbage collector (:class:`RealTime`)."""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import resource

from drake_pbds.hardware.systems import _stderr
from drake_pbds.scenario.errors import UserError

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
