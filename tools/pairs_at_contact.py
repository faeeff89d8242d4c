"""Why did a run's clearance to a moving ball fall below d_min? Rerun it and
print, around the first sample below d_min, the joints' margins to their
position limits, their velocities over their bounds, and the rows J of the
closest pairs with that ball (d'' = J qdd + bias, the PBDS block's pairs
at the logged state; :mod:`drake_pbds.analysis.contact_reading` says how
to read them).

    python tools/pairs_at_contact.py RUN.yaml
    python tools/pairs_at_contact.py --log docs/campaigns/whole_body_seed1000.jsonl.gz --index 66

RUN.yaml: a scenario file with a !WholeBodyObstacles task (e.g. a run the
campaign saved with --save); --log/--index: a campaign log's run.
"""

from __future__ import annotations

import argparse
import gzip
import json

from drake_pbds.analysis.body_clearance import add_body_clearance
from drake_pbds.analysis.campaign_whole_body import load_text
from drake_pbds.analysis.contact_reading import format_reading, read_contact
from drake_pbds.scenario.diagram import build, simulate


def scenario_text(args) -> str:
    if args.log is None:
        return open(args.file).read()
    with (gzip.open if args.log.endswith(".gz") else open)(args.log, "rt") as f:
        for line in f:
            run = json.loads(line)
            if run.get("index") == args.index:
                return run["scenario_yaml"]
    raise SystemExit(f"{args.log}: no run {args.index}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("file", nargs="?")
    parser.add_argument("--log")
    parser.add_argument("--index", type=int)
    args = parser.parse_args()
    if (args.file is None) == (args.log is None) or (args.log and args.index is None):
        parser.error("give a scenario file, or --log and --index")
    sim = build(load_text(scenario_text(args)), file=args.file or f"{args.log}:{args.index}")
    _, logs = simulate(sim)
    logs = add_body_clearance(sim, logs)
    d_min = sim.scene.whole_body.clearance.d_min
    print(format_reading(read_contact(sim, logs, d_min), d_min))


if __name__ == "__main__":
    main()
