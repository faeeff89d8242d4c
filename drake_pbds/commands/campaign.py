"""Randomized reliability campaign: many random scenes, each run to the end.

Each run draws, from its own seed, a start and a goal on the sphere and 1-5
obstacles (the base scenario's obstacles are replaced; everything else, the
gains and the limits, is kept), builds the closed loop in a worker process
and simulates it for the whole duration. The figures of merit of
:func:`drake_pbds.analysis.metrics.compute_metrics` are collected per run and
summarized (``--json FILE`` writes the summary and every run).

The draws and their rejection rules: :mod:`drake_pbds.analysis.campaign_draws`;
the runs, their safety checks, the engines and the summary:
:mod:`drake_pbds.analysis.campaign`. The results depend on the seed only,
not on the number of workers or their scheduling, and ``--replay RUN_SEED``
runs one reported run again.

Run with ``drake-pbds campaign --n 4 --seed 1`` or
``python -m drake_pbds.commands.campaign --n 4 --seed 1``.
"""

from __future__ import annotations

import argparse
import dataclasses as dc
import json
import math
import os
import signal
import sys
import threading
import time
from pathlib import Path

from drake_pbds.analysis.campaign_draws import DEFAULT_SCENARIO, Space


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", nargs="?", default=str(DEFAULT_SCENARIO),
                        help="base scenario YAML (gains, limits, sphere; its obstacles are "
                             "replaced) [default: %(default)s]")
    parser.add_argument("--n", "--runs", dest="n", type=int, default=20,
                        help="number of runs [%(default)s]")
    parser.add_argument("--seed", type=int, default=0, help="campaign seed [%(default)s]")
    parser.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1),
                        help="worker processes of the local engine; 0 runs in this process "
                             "[%(default)s]")
    parser.add_argument("--engine", choices=("local", "ray"), default="local",
                        help="where the runs go: worker processes on this machine, or a Ray "
                             "cluster (pip install 'drake_pbds[cluster]') [%(default)s]")
    parser.add_argument("--address", default=None,
                        help="with --engine ray: the cluster's address (e.g. "
                             "ray://head:10001, or auto); default: a local Ray instance")
    parser.add_argument("--duration", type=float, default=None,
                        help="simulated seconds per run [the scenario's duration]")
    parser.add_argument("--json", metavar="FILE", default=None,
                        help="write the summary and every run's results as JSON")
    parser.add_argument("--log", metavar="FILE", default=None,
                        help="keep each finished run in this JSON-lines file, and skip the "
                             "runs already in it: the same command resumes a stopped campaign "
                             "(--n may grow)")
    parser.add_argument("--replay", metavar="RUN_SEED", type=int, default=None,
                        help="run only the draw of this run seed (as reported in failures)")
    parser.add_argument("--min-converged", type=float, default=0.0, metavar="FRACTION",
                        help="exit 1 if the converged fraction is below this [%(default)s]")
    parser.add_argument("--quiet", action="store_true", help="no per-run progress lines")
    from drake_pbds.analysis.campaign_whole_body_runs import FAMILIES

    parser.add_argument("--family", choices=("sphere", *FAMILIES), default="sphere",
                        help="what is drawn: the sphere scene's start, goal and caps on the "
                             "base scenario; whole_body: whole-arm scenes among static and "
                             "moving balls; cell: whole-arm scenes in a table cell with shelves "
                             "or a bin placed by model directives, and balls; both on the "
                             "iiwa14 and the Panda, self-collision on (the base scenario is not "
                             "used) [%(default)s]")
    parser.add_argument("--save", metavar="DIR", default="campaign_runs",
                        help="with --family whole_body or cell: each failing or outlying run's "
                             "scenario file goes here (drake-pbds simulate FILE reruns it) "
                             "[%(default)s]")


def _progress(res: dict, k: int, n: int) -> None:
    if res.get("crashed") or res.get("draw_failed"):
        status = res["reason"]
    else:
        m = res["metrics"]
        status = (f"{'converged' if res['converged'] else 'NOT converged'} "
                  f"goal {m['goal_distance_final_m'] * 1e3:.2f} mm, "
                  f"clearance {m['obstacle_clearance_min_m'] * 1e3:.1f} mm, "
                  f"tau {m['torque_ratio_max']:.2f}, v {m['velocity_ratio_max']:.2f}, "
                  f"fallbacks {m['qp_failures']}")
    print(f"[{k}/{n}] run {res['index']} seed {res['seed']}: {status} "
          f"({res.get('wall_s', 0):.1f} s)", file=sys.stderr, flush=True)


def _terminate(signum, frame):
    raise KeyboardInterrupt(f"signal {signum}")


def _error(message: str) -> int:
    print(f"error: {message}", file=sys.stderr)
    return 2


def _load_base(base: Path):
    """(the base ScenarioConfig, None), or (None, what is wrong with it,
    naming the file)."""
    from drake_pbds.analysis.campaign_draws import check_base
    from drake_pbds.core import ModelError
    from drake_pbds.scenario.config import ConfigError

    try:
        return check_base(base), None
    except (ConfigError, ModelError) as err:
        msg = str(err)
        return None, msg if msg.startswith(str(base)) else f"{base}: {msg}"


def _log_header(args, base: Path, duration) -> dict:
    return {"family": args.family, "seed": args.seed, "duration": duration, "space": {},
            "base": str(base.resolve()) if args.family == "sphere" else None}


def _recorder(args, log: Path | None):
    """on_result: each run stamped with the code that ran it, kept in the
    log (if any) and printed (unless --quiet)."""
    from drake_pbds.analysis.campaign_log import append_run, code_version

    code = code_version()

    def on_result(res: dict, k: int, n: int) -> None:
        res.setdefault("code", code)
        if log is not None:
            append_run(log, res)
        if not args.quiet:
            _progress(res, k, n)
    return on_result


def _results(args, base: Path, duration: float, finished: dict) -> list[dict]:
    """The runs of the campaign (or the one of --replay); ``finished``:
    those of the log, not run again."""
    from drake_pbds.analysis import campaign

    log = Path(args.log) if args.log and args.replay is None else None
    on_result = _recorder(args, log)
    if args.replay is not None:
        res = campaign.run_one({"index": 0, "seed": args.replay, "base": str(base),
                                "duration": duration, "family": args.family})
        if on_result:
            on_result(res, 1, 1)
        return [res]
    if args.engine == "ray":
        return campaign.run_campaign_ray(args.n, args.seed, base, duration,
                                         address=args.address, on_result=on_result,
                                         progress=not args.quiet, family=args.family,
                                         finished=finished)
    return campaign.run_campaign(args.n, args.seed, base, duration, args.workers,
                                 on_result=on_result, family=args.family, finished=finished)


def _saved(args, results: list[dict]) -> list[dict]:
    """Write each failing or outlying whole-body run's scenario file; their list."""
    from drake_pbds.analysis.campaign_whole_body_runs import outlying

    saved = []
    for r in results:
        why = outlying(r)
        if why and "scenario_yaml" in r:
            path = Path(args.save) / f"{args.family}_seed_{r['seed']}.yaml"
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(f"# {why}: {r.get('reason') or ''}\n" + r["scenario_yaml"])
            saved.append({"index": r["index"], "seed": r["seed"], "why": why,
                          "file": str(path)})
    return saved


def _provenance(results: list[dict], finished: dict) -> dict:
    """Which code ran the runs (count per version) and how many came from the log."""
    versions: dict = {}
    for r in results:
        versions[r.get("code", "unknown")] = versions.get(r.get("code", "unknown"), 0) + 1
    indices = {r["index"] for r in results}
    return {"code_versions": versions, "runs_from_log": len(indices & set(finished))}


def _summary(args, base: Path, duration: float, results: list[dict], t0: float,
             finished: dict) -> dict:
    from drake_pbds.analysis.campaign import summarize
    from drake_pbds.analysis.campaign_whole_body_runs import summarize_whole_body

    if args.family != "sphere":
        return {"command": " ".join(["drake-pbds campaign"] + sys.argv[2:]),
                "family": args.family, "seed": args.seed, "replay": args.replay,
                "engine": args.engine, **summarize_whole_body(results),
                "saved": _saved(args, results),
                "failures": [{"index": r["index"], "seed": r["seed"], "reason": r["reason"]}
                             for r in results if r.get("reason")],
                "space": {}, **_provenance(results, finished),
                "wall_time_s": time.perf_counter() - t0}

    return {
        "command": " ".join([Path(sys.argv[0]).name if sys.argv else "campaign"] + sys.argv[1:]),
        "seed": args.seed if args.replay is None else None,
        "replay": args.replay,
        "base_scenario": str(base),
        "duration_s": duration,
        "engine": args.engine,
        "workers": args.workers if args.engine == "local" else None,
        "space": dc.asdict(Space()),
        **summarize(results),
        **_provenance(results, finished),
        "wall_time_s": time.perf_counter() - t0,
    }


def run(args) -> int:
    """The ``campaign`` command. Exit code 0 if no run crashed, violated a
    limit, entered an obstacle or output NaN (and the converged fraction is
    at least --min-converged); 1 otherwise; 2 for bad arguments; 130 if
    interrupted (with --log, the report then covers the finished runs)."""
    from drake_pbds.analysis.campaign import EngineError, failed

    base = Path(args.scenario)
    base_config, why = _load_base(base)
    if why is not None:
        return _error(why)
    if args.n < 1 and args.replay is None:
        return _error("--n must be at least 1")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        return _error("--duration must be positive")
    duration = base_config.duration if args.duration is None else args.duration
    if args.family != "sphere" and args.duration is None:
        duration = None  # each drawn scene lasts as long as its path needs
    finished = {}
    if args.log and args.replay is None:
        from drake_pbds.analysis.campaign_log import LogError, open_log
        try:
            finished = open_log(Path(args.log), _log_header(args, base, duration))
        except LogError as err:
            return _error(str(err))
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _terminate)
    t0 = time.perf_counter()
    complete = True
    try:
        results = _results(args, base, duration, finished)
    except EngineError as err:
        return _error(str(err))
    except KeyboardInterrupt:
        if args.replay is not None:  # one run: interrupted as any command
            raise
        if not args.log:
            print("campaign: interrupted; no report written", file=sys.stderr)
            return 130
        from drake_pbds.analysis.campaign_log import open_log
        done = open_log(Path(args.log), _log_header(args, base, duration))
        results, complete = [done[i] for i in sorted(done) if i < args.n], False
        print(f"campaign: interrupted; the report covers the {len(results)} finished runs of "
              f"{args.n} (kept in {args.log}: the same command resumes)", file=sys.stderr)
    summary = {**_summary(args, base, duration, results, t0, finished), "complete": complete}
    _report(args, summary, results)
    return 130 if not complete else 1 if failed(summary, args.min_converged) else 0


def _report(args, summary: dict, results: list[dict]) -> None:
    """Print the summary and the failures; write the --json file."""
    print(json.dumps({k: v for k, v in summary.items() if k not in ("failures", "space")},
                     indent=2))
    for f in summary["failures"]:
        print(f"FAILED run {f['index']} (seed {f['seed']}): {f['reason']}", file=sys.stderr)
    if args.json:
        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({**summary, "results": results}, indent=2) + "\n")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m drake_pbds.commands.campaign",
                                     description=__doc__.split("\n\n")[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
