"""Why did a run's clearance fall below d_min? Rerun it and print, around
the first sample below d_min and the first below d_min - 1 mm, the joints'
margins to their position limits, their velocities over their bounds, the
escape rate and the breach's kind (late, cornered, squeezed, outrun), and
the rows J of the closest pairs with that ball (d'' = J qdd + bias, the
PBDS block's pairs at the logged state; :mod:`drake_pbds.analysis.contact_reading`
says how to read them).

    python tools/pairs_at_contact.py RUN.yaml
    python tools/pairs_at_contact.py --log docs/campaigns/whole_body_seed1000.jsonl.gz --index 66
    python tools/pairs_at_contact.py --log LOG --breaches [--workers 2]

RUN.yaml: a scenario file with a !WholeBodyObstacles task (e.g. a run the
campaign saved with --save); --log/--index: a campaign log's run;
--breaches: one line for each of the log's runs below d_min - 1 mm.
"""

from __future__ import annotations

import argparse
import gzip
import json
from concurrent.futures import ProcessPoolExecutor

from drake_pbds.analysis.body_clearance import add_body_clearance
from drake_pbds.analysis.campaign_whole_body import load_text
from drake_pbds.analysis.contact_reading import format_reading, read_contact, summary_line
from drake_pbds.scenario.diagram import build, simulate


def log_runs(log: str):
    """The runs (dicts with a scenario) of a campaign log, in its order."""
    with (gzip.open if log.endswith(".gz") else open)(log, "rt") as f:
        return [r for r in map(json.loads, f) if "scenario_yaml" in r]


def reading(text: str, file: str):
    """(ContactReading or None, d_min) of a scenario text, rerun."""
    sim = build(load_text(text), file=file)
    _, logs = simulate(sim)
    logs = add_body_clearance(sim, logs)
    d_min = sim.scene.whole_body.clearance.d_min
    return read_contact(sim, logs, d_min), d_min


def breach_line(run: dict) -> str:
    r, _ = reading(run["scenario_yaml"], f"run {run['index']}")
    return f"run {run['index']} ({run['whole_body']['robot']}): {summary_line(r)}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("file", nargs="?")
    parser.add_argument("--log")
    parser.add_argument("--index", type=int)
    parser.add_argument("--breaches", action="store_true")
    parser.add_argument("--workers", type=int, default=1)
    args = parser.parse_args()
    if (args.file is None) == (args.log is None) or \
            (args.log and (args.index is None) == (not args.breaches)):
        parser.error("give a scenario file, or --log and one of --index and --breaches")
    if args.breaches:
        runs = [r for r in log_runs(args.log)
                if r.get("whole_body", {}).get("below_d_min_by_more_than_1mm")]
        with ProcessPoolExecutor(args.workers) as pool:
            for line in pool.map(breach_line, runs):
                print(line, flush=True)
        return
    if args.file is not None:
        text, name = open(args.file).read(), args.file
    else:
        run = next((r for r in log_runs(args.log) if r.get("index") == args.index), None)
        if run is None:
            raise SystemExit(f"{args.log}: no run {args.index}")
        text, name = run["scenario_yaml"], f"{args.log}:{args.index}"
    print(format_reading(*reading(text, name)))


if __name__ == "__main__":
    main()
