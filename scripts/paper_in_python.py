#!/usr/bin/env python3
"""The paper's scenario built in Python, without a YAML file.

The ScenarioConfig dataclasses of drake_pbds.scenario.config are the YAML schema:
fill them in code, validate them (the same checks as for a file), build the
Drake diagram and run it.

    python scripts/paper_in_python.py [--duration S]
"""

import argparse

from drake_pbds.scenario.config import (
    AttractorConfig,
    BarrierConfig,
    GainConfig,
    ObstacleConfig,
    ScenarioConfig,
    SphereConfig,
    SpherePoint,
    TasksConfig,
    validate,
)
from drake_pbds.scenario.diagram import build, simulate
from drake_pbds.analysis.metrics import compute_metrics


def paper_config(duration: float) -> ScenarioConfig:
    """Sphere c = (0.7, 0, 0.5) m, r = 0.3 m; start, goal and one obstacle on it."""
    return ScenarioConfig(
        duration=duration,
        time_step=1e-3,
        control_period=1e-3,
        sphere=SphereConfig(center=[0.7, 0.0, 0.5], radius=0.3),
        start=SpherePoint(direction=[-1, 1, 1]),
        goal=SpherePoint(direction=[-1, -1, 1]),
        obstacles=[ObstacleConfig(center=SpherePoint(direction=[-1, 0, 1.1]), radius=0.05)],
        tasks=TasksConfig(
            # the paper's DS: geodesic potential, obstacle metric with y in metres
            attractor=AttractorConfig(stiffness=10.0, damping=0.0, weight=1.0,
                                      potential="geodesic"),
            sphere_damping=GainConfig(damping=5.0, weight=1.0),
            obstacle=BarrierConfig(a=1.0, b=3.0, weight=1.0, length_scale=1.0),
        ),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=10.0, help="simulated time, s")
    args = parser.parse_args()

    config = paper_config(args.duration)
    validate(config, "<paper_in_python>")      # raises ConfigError on bad values
    sim = build(config, file="<paper_in_python>")
    _, logs = simulate(sim)
    metrics = compute_metrics(sim, logs)
    for key, value in metrics.items():
        print(f"{key:28s} {value}")


if __name__ == "__main__":
    main()
