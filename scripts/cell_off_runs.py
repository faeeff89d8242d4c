#!/usr/bin/env python3
"""A cell scene run as it is and with one kind of pair switched off (the
"off" run: drake_pbds.analysis.cell_runs); prints both runs' figures as
JSON: the clearance per kind on the true geometry (negative: contact), the
goal, the limits, the QP's failures, the controller's step time.

    python scripts/cell_off_runs.py DIAGRAM.yaml --off world|self [--duration S]
"""

import argparse
import json

from drake_pbds.analysis.cell_runs import FEATURES, figures, switched_off
from drake_pbds.analysis.metrics import compute_metrics
from drake_pbds.scenario.config import load_scenario
from drake_pbds.scenario.diagram import build, simulate


def main() -> None:
    parser = argparse.ArgumentParser(description="A cell scene with and without one kind of "
                                                 "pair avoided.")
    parser.add_argument("diagram", metavar="DIAGRAM.yaml")
    parser.add_argument("--off", choices=FEATURES, required=True)
    parser.add_argument("--duration", type=float, help="simulated time, s")
    parser.add_argument("--only-off", action="store_true", help="run the off run only")
    args = parser.parse_args()
    config = load_scenario(args.diagram)
    runs = {} if args.only_off else {"on": config}
    runs[f"{args.off} off"] = switched_off(config, args.off)
    out = {}
    for name, c in runs.items():
        sim = build(c, file=args.diagram)
        _, logs = simulate(sim, args.duration)
        out[name] = figures(compute_metrics(sim, logs), logs)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
