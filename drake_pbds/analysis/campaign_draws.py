"""The random scenes of a reliability campaign: a start, a goal and 1-5
obstacles on the base scenario's sphere, drawn from a run's own seed.

Sampling (:class:`Space`): start and goal directions are uniform on the
part of the sphere that faces the robot's base and the arm reaches
(unit direction from the centre with x <= ``x_max`` and z >= ``z_min``);
obstacle radii are uniform in ``obstacle_radius``; most obstacles are
placed near the great-circle arc from the start to the goal (where they
matter), the others anywhere in the region. A draw is rejected, and drawn
again from the same generator, when it is geometrically impossible or
unreachable:

- start and goal closer than ``min_start_goal`` (geodesic);
- an obstacle within ``point_clearance`` of the start or the goal (distance
  to its boundary; 0 would be "covers it");
- two obstacles closer than ``obstacle_gap`` (boundary to boundary);
- inverse kinematics (tool point on the point, tool z-axis at the centre)
  fails for the start or for the goal (the goal seeded from the start's
  joints), or its solution lies within ``joint_margin`` of a joint limit;
- ``ConfigError`` from :func:`drake_pbds.scenario.validation.validate`.

Determinism: run ``i`` of a campaign with seed ``S`` draws from
``numpy.random.default_rng(run_seed)``, ``run_seed`` derived from
``(S, i)`` by ``numpy.random.SeedSequence`` (:func:`run_seed`); so a run
depends on its seed only, not on the number of workers or their scheduling.
"""

from __future__ import annotations

import dataclasses as dc
import math
from pathlib import Path

import numpy as np

from drake_pbds.core import angle_between

DEFAULT_SCENARIO = Path(__file__).resolve().parents[2] / "diagrams" / "iiwa_sphere_campaign.yaml"


@dc.dataclass(frozen=True)
class Space:
    """What a campaign draws, and which draws it rejects (see module doc)."""

    x_max: float = -0.3
    """Start/goal unit directions from the centre: x component at most this."""
    z_min: float = 0.1
    """... and z component at least this."""
    min_start_goal: float = 0.10
    """m, geodesic."""
    obstacles: tuple[int, int] = (1, 5)
    obstacle_radius: tuple[float, float] = (0.03, 0.06)
    """m, geodesic."""
    near_path_fraction: float = 0.7
    """Probability that an obstacle is put near the start-goal arc."""
    path_offset: float = 0.05
    """m: an obstacle near the arc is at most this far to its side."""
    point_clearance: float = 0.02
    """m: start and goal at least this far outside every obstacle."""
    obstacle_gap: float = 0.01
    """m: between the boundaries of two obstacles."""
    joint_margin: float = 0.1
    """rad: IK solutions at least this far from every joint limit."""
    max_attempts: int = 1000


def run_seed(seed: int, index: int) -> int:
    """The seed of run ``index`` of a campaign with seed ``seed``."""
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1, np.uint32)[0])


def _unit(v) -> np.ndarray:
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def _region_direction(rng, space: Space) -> np.ndarray:
    while True:
        d = _unit(rng.normal(size=3))
        if d[0] <= space.x_max and d[2] >= space.z_min:
            return d


def _near_path(rng, start, goal, r, space: Space) -> np.ndarray:
    """A direction near the great-circle arc from start to goal."""
    total = angle_between(start, goal)
    axis = _unit(np.cross(start, goal))
    s = rng.uniform(0.2, 0.8) * total
    tangent = np.cross(axis, start)
    on_arc = math.cos(s) * start + math.sin(s) * tangent
    lateral = rng.uniform(-space.path_offset, space.path_offset) / r
    return _unit(math.cos(lateral) * on_arc + math.sin(lateral) * axis)


def _misplaced(d, radius, start, goal, obstacles, r, space: Space) -> str | None:
    """Why an obstacle (direction ``d``, ``radius``) cannot go with the
    others, or None."""
    why = None
    for name, p in (("start", start), ("goal", goal)):
        if r * angle_between(d, p) - radius < space.point_clearance:
            why = f"obstacle covers or touches the {name}"
    for d2, r2 in obstacles:
        if r * angle_between(d, d2) - radius - r2 < space.obstacle_gap:
            why = "obstacles overlap"
    return why


def draw_geometry(rng, r: float, space: Space, reject=None):
    """One candidate draw: start and goal directions and obstacles
    [(direction, radius)], or None. The number k of obstacles is drawn
    first; obstacles are drawn again (100 k draws in all) until k fit, so
    that rejections do not bias the draws towards fewer obstacles. ``reject(why)``
    counts the rejections."""
    reject = reject or (lambda why: None)
    start = _region_direction(rng, space)
    goal = _region_direction(rng, space)
    if r * angle_between(start, goal) < space.min_start_goal:
        reject("start and goal too close")
        return None
    k = int(rng.integers(space.obstacles[0], space.obstacles[1] + 1))
    obstacles = []
    for _ in range(100 * k):
        if len(obstacles) == k:
            break
        radius = float(rng.uniform(*space.obstacle_radius))
        if rng.uniform() < space.near_path_fraction:
            d = _near_path(rng, start, goal, r, space)
        else:
            d = _region_direction(rng, space)
        why = _misplaced(d, radius, start, goal, obstacles, r, space)
        if why:
            reject(why)
        else:
            obstacles.append((d, radius))
    if len(obstacles) < k:
        reject(f"cannot place {k} obstacles")
        return None
    return start, goal, obstacles


_CACHE: dict = {}


def base_scenario(path: str):
    """The base scenario, a controller plant for IK and its nominal limits
    (once per process)."""
    if path not in _CACHE:
        from pydrake.multibody.plant import MultibodyPlant

        from drake_pbds.scenario.config import load_scenario
        from drake_pbds.scenario.diagram import make_plant, scenario_limits

        config = load_scenario(path)
        plant = MultibodyPlant(0.0)
        make_plant(config, plant, payload=False, file=path)
        _CACHE[path] = (config, plant, scenario_limits(plant, config, scaled=False, file=path))
    return _CACHE[path]


def check_base(path):
    """The base ScenarioConfig, with what the file alone decides (robot
    frames, models, IK seed, limits) checked once: ConfigError or
    ModelError here, instead of a failure of every run."""
    from drake_pbds.scenario.config import load_scenario
    from drake_pbds.scenario.robot import start_joints
    from drake_pbds.scenario.sphere_scene import expand

    config = load_scenario(path)
    _, plant, _ = base_scenario(str(path))
    start_joints(plant, config.robot, expand(config)[1])
    return config


def scenario_for(base, start, goal, obstacles, duration=None):
    """A copy of the base ScenarioConfig with this draw's points."""
    from drake_pbds.scenario.config import ObstacleConfig, SpherePoint

    config = dc.replace(base)
    config.start = SpherePoint(direction=[float(x) for x in start])
    config.goal = SpherePoint(direction=[float(x) for x in goal])
    config.obstacles = [ObstacleConfig(SpherePoint(direction=[float(x) for x in d]), float(rr))
                        for d, rr in obstacles]
    # the draw's start is reached by IK: the base's fixed joints (if any) would
    # start every run from the base's own start
    config.initial = dc.replace(base.initial, q=[])
    if duration is not None:
        config.duration = float(duration)
    return config


def _ik(plant, config, limits, space: Space):
    """IK joints of config's start, or (None, reason)."""
    from drake_pbds.scenario.config import ConfigError
    from drake_pbds.scenario.robot import start_joints
    from drake_pbds.scenario.sphere_scene import expand

    try:
        q = start_joints(plant, config.robot, expand(config)[1])
    except ConfigError:
        return None, "unreachable (IK fails)"
    margin = float(np.min(np.minimum(q - limits.q_min, limits.q_max - q)))
    if margin < space.joint_margin:
        return None, f"IK solution within {space.joint_margin:g} rad of a joint limit"
    return q, None


def _accepted(base, plant, limits, draw, seed, space: Space, duration):
    """The ScenarioConfig of a geometric draw with its start joints, or
    (None, why it is rejected)."""
    from drake_pbds.scenario.errors import ConfigError
    from drake_pbds.scenario.validation import validate

    start, goal, obstacles = draw
    config = scenario_for(base, start, goal, obstacles, duration)
    try:
        validate(config, f"<run seed {seed}>")
    except ConfigError as err:
        return None, f"config: {str(err).split(': ', 2)[-1]}"
    q0, why = _ik(plant, config, limits, space)
    if q0 is None:
        return None, f"start {why}"
    at_goal = scenario_for(base, goal, goal, [], duration)
    at_goal.initial.ik_seed = q0.tolist()
    qg, why = _ik(plant, at_goal, limits, space)
    if qg is None:
        return None, f"goal {why}"
    config.initial.q = q0.tolist()
    return config, None


def draw_scenario(base_path: str, seed: int, space: Space = Space(), duration=None):
    """The accepted ScenarioConfig of a run seed, and the rejections
    {reason: count} on the way. Raises RuntimeError after max_attempts."""
    base, plant, limits = base_scenario(base_path)
    rng = np.random.default_rng(seed)
    rejected: dict[str, int] = {}

    def reject(why):
        rejected[why] = rejected.get(why, 0) + 1

    for _ in range(space.max_attempts):
        draw = draw_geometry(rng, base.sphere.radius, space, reject)
        if draw is None:
            continue
        config, why = _accepted(base, plant, limits, draw, seed, space, duration)
        if config is not None:
            return config, rejected
        reject(why)
    raise RuntimeError(f"run seed {seed}: no acceptable draw in {space.max_attempts} attempts "
                       f"(rejections: {rejected})")


def describe(config) -> dict:
    """The drawn part of a scenario, in world coordinates."""
    from drake_pbds.scenario.scene import scene_geometry

    geo = scene_geometry(config)
    return {
        "start": np.round(geo.start, 6).tolist(),
        "goal": np.round(geo.goal, 6).tolist(),
        "start_direction": np.round(_unit(geo.start - geo.sphere.center), 6).tolist(),
        "goal_direction": np.round(_unit(geo.goal - geo.sphere.center), 6).tolist(),
        "start_goal_geodesic_m": round(geo.sphere.geodesic_distance(geo.start, geo.goal), 6),
        "obstacles": [{"center": np.round(c, 6).tolist(), "radius": round(float(r), 6)}
                      for c, r in zip(geo.obstacle_centers, geo.obstacle_radii)],
        "q0": np.round(np.asarray(config.initial.q), 6).tolist(),
    }
