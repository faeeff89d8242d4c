"""The whole-arm campaign family (``drake-pbds campaign --family whole_body``):
random scenes of a whole arm among balls, each a scenario file of its own.

A run's seed draws (:func:`draw_whole_body`):

- the robot: the iiwa14 or the Panda, with their collision spheres;
- a start: joints uniform within the limits less :data:`JOINT_MARGIN`;
- a goal: the tool point at uniform random joints (so inverse kinematics
  reaches it by construction), refused unless every body is at least
  :data:`GOAL_CLEARANCE` from every static ball there; at the start and
  the goal the arm's own non-adjacent links are at least
  :data:`SELF_CLEARANCE` apart (the controller avoids them too:
  ``self_collision`` is on); and the base joint can turn the tool the
  short way round to the goal's bearing within its limits (a reactive
  policy follows its pull: it cannot go the long way round a base joint
  stopped at its limit, and a goal that needs it is a planner's);
- 1-20 static balls (radius 3-8 cm) in the arm's reach, each at least
  :data:`START_CLEARANCE` from every body at the start and at the goal
  (SceneGraph's signed distances: the true geometry);
- 0-3 moving balls (radius 4-8 cm) at 0.05-0.5 m/s, on lines (back and
  forth) or circles; half of the lines cross the resting arm (through a
  point of the start pose's links), the others anywhere in reach; each
  starts clear of the start pose, and none passes through the shoulder
  (:data:`SHOULDER_RADIUS` around the base's axis, below
  :data:`SHOULDER_TOP`), where the first links cannot give way;
- a draw is kept only if the scenario passes every check a file gets (the
  goal's inverse kinematics from the start among them);
- the tree: the tool's attractor, the whole-arm barrier with the QP's
  clearance rows, the joint-limit barrier, and a posture toward the middle
  of every joint's range (:func:`range_middle`);
- its duration (:func:`run_duration`): long enough for the tool to cover
  the straight path at its cruising speed 1.5 times over, and settle; at
  least :data:`DURATION`.

Each draw is a YAML text (:func:`scenario_text`), read like any file, so a
failing or outlying run is saved as a file that reruns it exactly
(``drake-pbds simulate FILE``). The runs, their figures and the table:
:mod:`drake_pbds.analysis.campaign_whole_body_runs`.
"""

from __future__ import annotations

import numpy as np

ROBOTS = {
    "iiwa14": ("package://drake_models/iiwa_description/urdf/iiwa14_spheres_collision.urdf",
               "base", "iiwa_link_7"),
    "panda": ("package://drake_models/franka_description/urdf/panda_arm.urdf", "panda_link0",
              "panda_link8"),
}
JOINT_MARGIN = 0.15     # rad: starts and goals this far inside every joint limit
START_CLEARANCE = 0.05  # m: every ball this far from every body at the start (and goal)
GOAL_CLEARANCE = 0.05   # m
SELF_CLEARANCE = 0.03   # m: the arm's own non-adjacent links this far apart at the start and goal
D_MIN = 0.02            # m: the clearance rows' margin
# m: around the base's vertical axis, up to above the shoulder, the first links
# (base, links 1-2) can hardly move: a moving ball through there cannot be avoided
SHOULDER_RADIUS, SHOULDER_TOP = 0.15, 0.5
DURATION = 8.0          # s: the shortest run
# the tool's attractor (soft_norm): its pull saturates at STIFFNESS x
# LENGTH_SCALE, so the tool cruises at TOOL_SPEED (m/s); a run lasts long
# enough to cover the straight path at that speed RUN_TIME_FACTOR times
# over, and to settle (RUN_TIME_BASE, s)
STIFFNESS, DAMPING, LENGTH_SCALE = 10.0, 6.0, 0.15
TOOL_SPEED = STIFFNESS * LENGTH_SCALE / DAMPING
RUN_TIME_FACTOR, RUN_TIME_BASE = 1.5, 4.0
# s: a run that a moving ball kept from settling goes on at most this much longer
EXTENSION_MAX_S = 12.0
MAX_ATTEMPTS = 200


def _ball_text(center, radius, path=None) -> str:
    c = ", ".join(f"{x:.6f}" for x in center)
    return f"        - {{center: [{c}], radius: {radius:.4f}" + (f", path: {path}}}" if path
                                                                else "}")


def scenario_text(robot: str, q0, goal, static, moving, duration: float = DURATION,
                  posture=None, directives: str = "", family: str = "whole_body",
                  model_url: str | None = None, camera: str = "") -> str:
    """The YAML of one draw: ``static`` [(center, radius)], ``moving``
    [(center, radius, path YAML)], the joints' ``posture`` target (None:
    the start's); the cell family's ``directives`` (the YAML of a
    ``directives:`` list), ``camera`` (of a ``camera:`` section) and
    ``model_url`` (another collision model of the robot), empty for none."""
    url, base, tool = ROBOTS[robot]
    url = model_url or url
    balls = [_ball_text(c, r) for c, r in static] + [_ball_text(c, r, p) for c, r, p in moving]
    ball_list = f"balls:\n{chr(10).join(balls)}" if balls else "balls: []"
    q = ", ".join(f"{x:.6f}" for x in q0)
    g = ", ".join(f"{x:.6f}" for x in goal)
    target = "" if posture is None else (
        f",\n                   target: [{', '.join(f'{x:.6f}' for x in posture)}]")
    return f"""# drake-pbds campaign --family {family}: one drawn scene ({robot})
duration: {duration:.1f}
robot: {{model_url: {url}, base_frame: {base}, tool_frame: {tool}}}
{directives}initial: {{q: [{q}]}}
tree:
  nodes:
    - {{name: ee, parent: q, manifold: !Euclidean {{dim: 3}}, map: !BodyPoint {{}}}}
  tasks:
    - !EuclideanAttractor {{name: reach, node: ee, goal: [{g}], stiffness: {STIFFNESS},
                         damping: {DAMPING}, potential: soft_norm, length_scale: {LENGTH_SCALE}}}
    - !WholeBodyObstacles
      name: balls
      node: q
      {ball_list}
      activation: 0.15
      self_collision: {{enabled: true}}
      clearance: {{enabled: true, k1: 20.0, k2: 100.0, d_min: {D_MIN}, max_pairs: 32}}
    - !JointLimitBarrier {{name: joint_limits, node: q}}
    - !JointPosture {{name: posture, node: q, stiffness: 1.0, damping: 5.0{target}}}
qp: {{tracked_node: ee}}
{camera}"""


_MODELS: dict = {}


def load_text(text: str, name: str = "whole_body_run.yaml"):
    """A ScenarioConfig from a YAML text (read and validated as a file)."""
    import tempfile
    from pathlib import Path

    from drake_pbds.scenario.config import load_scenario

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / name
        path.write_text(text)
        return load_scenario(path)


def _model(robot: str):
    """(SceneRobotModel, limits) of a robot, once per process."""
    if robot not in _MODELS:
        from drake_pbds.scenario.robot import controller_model, scenario_limits

        config = load_text(scenario_text(robot, [0.0] * 7, [0.5, 0.0, 0.5],
                                         [((5.0, 5.0, 5.0), 0.05)], []))
        task = next(t for t in config.tree.tasks if type(t).__name__ == "WholeBodyObstacles")
        plant, model = controller_model(config, collision=True, whole_body=task)
        _MODELS[robot] = model, scenario_limits(plant, config, scaled=False)
    return _MODELS[robot]


def _on_the_arm(rng, model, q) -> np.ndarray:
    """The centre of one of the arm's collision spheres at joints q."""
    from pydrake.multibody.tree import BodyIndex

    plant = model.plant
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    geo = model.geometry
    k = int(rng.integers(len(geo.body)))
    pose = plant.EvalBodyPoseInWorld(context, plant.get_body(BodyIndex(int(geo.body[k]))))
    return pose.multiply(geo.X_BG[k].translation())


def _clear(model, q, centers, radii, margin) -> bool:
    from drake_pbds.analysis.body_clearance import body_clearances

    if not len(radii):
        return True
    _, d = body_clearances(model, np.asarray(q)[None], np.asarray(centers)[None],
                           np.asarray(radii))
    return bool(d.min() >= margin)


def _self_clear(model, q, margin) -> bool:
    """Whether every pair of the arm's own non-adjacent links is at least
    ``margin`` apart at joints q."""
    from drake_pbds.analysis.body_clearance import scene_clearances

    return bool(scene_clearances(model, np.asarray(q)[None])["self"].min() >= margin)


def _base_turns_the_short_way(model, lim, q0, goal) -> bool:
    """Whether the base joint can turn the tool the short way round to the
    goal's bearing within its limits: a reactive policy follows its pull,
    and cannot go the long way round a base joint stopped at its limit."""
    start = model.tool_trajectory(np.asarray(q0)[None], np.zeros((1, len(q0))))[0][0]
    turn = np.angle(complex(*goal[:2]) / complex(*start[:2]))  # (-pi, pi]
    q1 = q0[0] + turn
    return bool(lim.q_min[0] + JOINT_MARGIN <= q1 <= lim.q_max[0] - JOINT_MARGIN)


def run_duration(model, q0, goal) -> float:
    """s: long enough for the tool to cover the straight path from the start
    at its cruising speed RUN_TIME_FACTOR times over, and settle."""
    start = model.tool_trajectory(np.asarray(q0)[None], np.zeros((1, len(q0))))[0][0]
    path = float(np.linalg.norm(np.asarray(goal) - start))
    return max(DURATION, RUN_TIME_BASE + RUN_TIME_FACTOR * path / TOOL_SPEED)


def range_middle(lim) -> np.ndarray:
    """The middle of each joint's range: the posture the campaign's trees
    pull the joints to, in the arm's redundancy (Liegeois' joint-limit
    avoidance), rather than back to the start, which may lie by a limit."""
    return 0.5 * (lim.q_min + lim.q_max)


def _joints(rng, lim):
    return rng.uniform(lim.q_min + JOINT_MARGIN, lim.q_max - JOINT_MARGIN)


def _in_reach(rng, robot):
    reach = 0.8 if robot == "iiwa14" else 0.75
    while True:
        p = rng.uniform([-reach, -reach, 0.05], [reach, reach, reach + 0.3])
        if 0.25 < np.linalg.norm(p[:2]) < reach:
            return p


def _avoidable(points: np.ndarray, r: float) -> bool:
    """Whether a ball of radius r along ``points`` (K x 3) stays out of the
    shoulder's cylinder, where the arm cannot give way."""
    near_axis = np.linalg.norm(points[:, :2], axis=1) < SHOULDER_RADIUS + r + D_MIN
    return not np.any(near_axis & (points[:, 2] < SHOULDER_TOP + r))


def _moving(rng, model, robot, q0):
    """One moving ball (center, radius, path YAML, points along its path)
    clear of the start pose."""
    r = float(rng.uniform(0.04, 0.08))
    speed = float(rng.uniform(0.05, 0.5))
    if rng.uniform() < 0.5:  # a line, half of them through the resting arm
        through = _on_the_arm(rng, model, q0) if rng.uniform() < 0.5 else _in_reach(rng, robot)
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        half = float(rng.uniform(0.3, 0.6))
        c0, c1 = through - half * u, through + half * u
        return c0, r, (f"!Linear {{to: [{', '.join(f'{x:.6f}' for x in c1)}], "
                       f"speed: {speed:.4f}, start_time: {rng.uniform(0, 2):.3f}}}"), \
            np.linspace(c0, c1, 64)
    o = _in_reach(rng, robot)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    e = np.cross(axis, rng.normal(size=3))
    e /= np.linalg.norm(e)
    radius = float(rng.uniform(0.1, 0.3))
    c0 = o + radius * e
    angle = np.linspace(0.0, 2.0 * np.pi, 64)[:, None]
    circle = o + radius * (np.cos(angle) * e + np.sin(angle) * np.cross(axis, e))
    return c0, r, (f"!Circle {{center: [{', '.join(f'{x:.6f}' for x in o)}], axis: "
                   f"[{', '.join(f'{x:.6f}' for x in axis)}], speed: {speed:.4f}}}"), circle


def static_balls(rng, model, robot, q0, qg, count: int, reject) -> list:
    """``count`` static balls [(center, radius)] in reach, each clear of the
    start and goal poses (50 tries each; ``reject(why)`` counts a refusal)."""
    static = []
    for _ in range(count):
        for _ in range(50):
            c, r = _in_reach(rng, robot), float(rng.uniform(0.03, 0.08))
            if (_clear(model, q0, [c], [r], START_CLEARANCE)
                    and _clear(model, qg, [c], [r], GOAL_CLEARANCE)):
                static.append((c, r))
                break
            reject("static ball on the start or goal pose")
    return static


def moving_balls(rng, model, robot, q0, count: int, reject) -> list:
    """``count`` moving balls [(center, radius, path YAML)] (:func:`_moving`),
    each clear of the start pose and of the shoulder."""
    moving = []
    for _ in range(count):
        for _ in range(50):
            c, r, path, points = _moving(rng, model, robot, q0)
            if not _clear(model, q0, [c], [r], START_CLEARANCE):
                reject("moving ball on the start pose")
            elif not _avoidable(points, r):
                reject("moving ball through the shoulder")
            else:
                moving.append((c, r, path))
                break
    return moving


def draw_whole_body(seed: int):
    """(YAML text, rejections {why: count}) of a run seed (module docstring)."""
    rng = np.random.default_rng(seed)
    rejected: dict[str, int] = {}

    def reject(why):
        rejected[why] = rejected.get(why, 0) + 1

    robot = str(rng.choice(sorted(ROBOTS)))
    model, lim = _model(robot)
    for _ in range(MAX_ATTEMPTS):
        q0, qg = _joints(rng, lim), _joints(rng, lim)
        goal = model.tool_trajectory(qg[None], np.zeros((1, qg.size)))[0][0]
        if goal[2] < 0.05 or np.linalg.norm(goal[:2]) < 0.2:
            reject("goal below the table or at the base")
            continue
        if not _base_turns_the_short_way(model, lim, q0, goal):
            reject("goal the base joint would turn to the short way round past its limit")
            continue
        if not (_self_clear(model, q0, SELF_CLEARANCE) and _self_clear(model, qg, SELF_CLEARANCE)):
            reject("the arm's own links near each other at the start or goal")
            continue
        static = static_balls(rng, model, robot, q0, qg, int(rng.integers(1, 21)), reject)
        moving = moving_balls(rng, model, robot, q0, int(rng.integers(0, 4)), reject)
        text = scenario_text(robot, q0, goal, static, moving, run_duration(model, q0, goal),
                             posture=range_middle(lim))
        if _resolves(text):
            return text, rejected
        reject("goal that inverse kinematics from the start does not reach")
    raise RuntimeError(f"run seed {seed}: no acceptable draw in {MAX_ATTEMPTS} attempts "
                       f"(rejections: {rejected})")


def _resolves(text: str) -> bool:
    """Whether the scenario passes every check a file gets (the goal's
    inverse kinematics from the start among them)."""
    from drake_pbds.scenario.errors import ConfigError
    from drake_pbds.scenario.scene import resolve

    try:
        resolve(load_text(text))
    except ConfigError:
        return False
    return True
