"""Why did a run's clearance to a moving ball fall below d_min? Rerun it and
print, around the first sample below d_min, the joints' margins to their
position limits, their velocities over their bounds, and the rows J of the
closest pairs with that ball (d'' = J qdd + bias, the PBDS block's pairs
at the logged state): an escape that needs a joint past its limit, or two
rows asking a joint for opposite signs, is an arm cornered there.

    python tools/pairs_at_contact.py RUN.yaml
    python tools/pairs_at_contact.py --log docs/campaigns/whole_body_seed1000.jsonl.gz --index 66

RUN.yaml: a scenario file with a !WholeBodyObstacles task (e.g. a run the
campaign saved with --save); --log/--index: a campaign log's run.
"""

from __future__ import annotations

import argparse
import gzip
import json

import numpy as np

from drake_pbds.analysis.body_clearance import add_body_clearance
from drake_pbds.analysis.campaign_whole_body import load_text
from drake_pbds.core.pairs import BALL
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


def report(sim, logs, d_min: float, times_before=(0.3, 0.1)) -> None:
    t, bc, names = logs["t"], logs["body_clearance"], logs["body_names"]
    n = sim.q0.size
    lo, hi = (f()[-n:] for f in (sim.plant.GetPositionLowerLimits,
                                 sim.plant.GetPositionUpperLimits))
    v_max = sim.plant.GetVelocityUpperLimits()[-n:]
    ball = int(np.argmin(bc.min(axis=(0, 1))))
    d = bc[:, :, ball].min(axis=1)
    below = np.flatnonzero(d < d_min)
    if below.size == 0:
        print(f"the clearance never fell below d_min = {d_min * 1e3:g} mm")
        return
    worst = int(np.argmin(d))
    print(f"ball {ball}: {d[worst] * 1e3:.1f} mm at {t[worst]:.3f} s; first below d_min at "
          f"{t[below[0]]:.3f} s; {below.size} samples below")
    context = sim.simulator().get_context()
    pbds = sim.pbds.GetMyContextFromRoot(context)
    for when in [t[below[0]] - dt for dt in times_before] + [t[below[0]], t[worst]]:
        s = int(np.searchsorted(t, when))
        x = logs["state"][s]
        sim.plant.SetPositionsAndVelocities(sim.plant.GetMyMutableContextFromRoot(context), x)
        context.SetTime(t[s])
        pairs = sim.pbds.GetOutputPort("clearance_pairs").Eval(pbds)
        body = names[int(np.argmin(bc[s, :, ball]))]
        print(f"t = {t[s]:.3f} s, d = {d[s] * 1e3:.1f} mm ({body})\n"
              f"  margin to lower limits {np.round(x[:n] - lo, 2)}\n"
              f"  margin to upper limits {np.round(hi - x[:n], 2)}\n"
              f"  v / v_max              {np.round(x[n:] / v_max, 2)}")
        mine = np.flatnonzero((pairs.kinds() == BALL) & (pairs.obstacle == ball))
        for j in mine[np.argsort(pairs.d[mine])][:3]:
            print(f"  geometry {pairs.geometry[j]}: d = {pairs.d[j] * 1e3:6.1f} mm, "
                  f"d' = {pairs.dd[j]:+.3f} m/s, J = {np.round(pairs.J[j], 3)}")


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
    report(sim, logs, sim.scene.whole_body.clearance.d_min)


if __name__ == "__main__":
    main()
