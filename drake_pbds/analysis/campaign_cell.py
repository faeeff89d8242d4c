"""The cell campaign family (``drake-pbds campaign --family cell``): random
cells placed by Drake's model directives, the whole arm avoiding their
boards and walls, its own links and balls.

A run's seed draws (:func:`draw_cell`):

- the robot: the iiwa14 or the Panda, with their collision spheres and
  ``self_collision`` on (as the whole-arm family,
  :mod:`drake_pbds.analysis.campaign_whole_body`);
- a fixture on the manipulation station's wide table (its top at the
  robot base's height): the shelves (three compartments open towards the
  robot) or the bin, at a random bearing and distance from the base (the
  bin also at a random yaw) (:data:`FIXTURES`);
- a start: joints uniform within the limits less ``JOINT_MARGIN``, every
  body at least ``START_CLEARANCE`` from the world's geometry and the
  arm's non-adjacent links ``SELF_CLEARANCE`` apart (SceneGraph's signed
  distances on the true geometry);
- a goal: the tool point at uniform random joints, in half of the draws
  inside the fixture (a compartment, the bin) (:data:`INSIDE_FRACTION`),
  every body at least ``GOAL_CLEARANCE`` from the world there and the arm
  clear of itself, and the base joint able to turn the short way round;
- 0-:data:`STATIC_MAX` static balls and 0-:data:`MOVING_MAX` moving balls
  (lines through the resting arm or in reach, and circles, 0.05-0.5 m/s),
  clear of the start pose (the static ones of the goal pose too);
- the tree and the duration of the whole-arm family; a draw is kept only if
  the scenario passes every check a file gets (the goal's inverse
  kinematics from the start among them).

Each draw is a YAML text read like any file; a failing or outlying run is
saved as a file that reruns it exactly (``drake-pbds simulate FILE``). The
runs and the table are the whole-arm family's
(:mod:`drake_pbds.analysis.campaign_whole_body_runs`), with the world as a
fourth kind of pair.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np

from drake_pbds.analysis import campaign_whole_body as wb

STATION = "package://drake_models/manipulation_station"
TABLE_DIRECTIVES = f"""- add_model: {{name: table, file: "{STATION}/table_wide.sdf"}}
- add_weld: {{parent: world, child: table::table_body, X_PC: {{translation: [0.55, 0.0, 0.0]}}}}
"""
INSIDE_FRACTION = 0.5  # of the goals drawn inside the fixture
# of the iiwa14's draws, with a depth camera and a forearm only it sees; the
# camera's robot filter needs the collision spheres that hold the visual
# links (diagrams/iiwa_camera_obstacle.yaml)
CAMERA_FRACTION = 0.3
DENSE_IIWA = "package://drake_models/iiwa_description/urdf/iiwa14_spheres_dense_collision.urdf"
CAMERA_DISTANCE, CAMERA_HEIGHT = (1.6, 2.0), (1.1, 1.5)  # m, from the base, above the table
CAMERA_BEARING_DEG = (-120.0, 120.0)
FOREARM_RADIUS, FOREARM_LENGTH = 0.045, 0.28  # m, the camera scene's
STATIC_MAX, MOVING_MAX = 6, 2
GOAL_SAMPLES = 2000    # joint samples per attempt at a goal inside the fixture


@dc.dataclass(frozen=True)
class Fixture:
    """A model placed on the table: its file and welded body, the height of
    its frame, the ranges of its bearing and distance from the robot's base
    (per robot, m), of its yaw relative to facing the base (deg), and the
    boxes of its frame a goal inside it lies in (lower, upper corners)."""

    name: str
    file: str
    body: str
    height: float
    bearing_deg: tuple[float, float]
    distance: dict
    yaw_deg: tuple[float, float]
    inside: tuple


FIXTURES = {
    # shelves.sdf faces +x of its frame: turned 180 deg to face the base;
    # its compartments between the boards at z = +-0.1312 and +-0.3995
    "shelves": Fixture("shelves", f"{STATION}/shelves.sdf", "shelves_body", 0.4075,
                       (-50.0, 50.0), {"iiwa14": (0.75, 0.9), "panda": (0.65, 0.8)},
                       (180.0, 180.0),
                       (((-0.10, -0.22, -0.33), (0.12, 0.22, -0.19)),
                        ((-0.10, -0.22, -0.06), (0.12, 0.22, 0.06)),
                        ((-0.10, -0.22, 0.20), (0.12, 0.22, 0.33)))),
    # bin.sdf: walls 0.21 high around 0.39 x 0.53 of floor
    "bin": Fixture("bin", f"{STATION}/bin.sdf", "bin_base", 0.0, (-70.0, 70.0),
                   {"iiwa14": (0.5, 0.65), "panda": (0.45, 0.6)}, (-90.0, 90.0),
                   (((-0.15, -0.21, 0.08), (0.15, 0.21, 0.26)),)),
}


@dc.dataclass(frozen=True)
class Placement:
    fixture: Fixture
    translation: np.ndarray
    yaw: float  # rad

    def directives(self) -> str:
        f, t = self.fixture, self.translation
        xyz = ", ".join(f"{x:.6f}" for x in t)
        return ("directives:\n" + TABLE_DIRECTIVES
                + f'- add_model: {{name: {f.name}, file: "{f.file}"}}\n'
                + f"- add_weld:\n    parent: world\n    child: {f.name}::{f.body}\n"
                + f"    X_PC: {{translation: [{xyz}], rotation: !Rpy {{deg: [0.0, 0.0, "
                + f"{np.degrees(self.yaw):.4f}]}}}}\n")

    def inside(self, p: np.ndarray) -> np.ndarray:
        """Whether each point of ``p`` (N x 3, world) lies in one of the
        fixture's inside boxes."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        d = np.asarray(p) - self.translation
        local = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]], 1)
        return np.any([np.all((local >= lo) & (local <= hi), axis=1)
                       for lo, hi in self.fixture.inside], axis=0)


def place(rng, robot: str) -> Placement:
    """A fixture at a random bearing, distance and yaw (:class:`Fixture`)."""
    fixture = FIXTURES[str(rng.choice(sorted(FIXTURES)))]
    bearing = np.radians(rng.uniform(*fixture.bearing_deg))
    r = rng.uniform(*fixture.distance[robot])
    yaw = bearing + np.radians(rng.uniform(*fixture.yaw_deg))
    return Placement(fixture, np.array([r * np.cos(bearing), r * np.sin(bearing),
                                        fixture.height]), float(yaw))


def cell_model(robot: str, placement: Placement, model_url: str | None = None):
    """The controller's model of the robot (``model_url``: another of its
    collision models) in the placed cell (its world and own links in
    SceneGraph), and the joint limits."""
    from drake_pbds.scenario.robot import controller_model

    _, lim = wb._model(robot)
    config = wb.load_text(wb.scenario_text(robot, [0.0] * 7, [0.5, 0.0, 0.5], [], [],
                                           directives=placement.directives(), family="cell",
                                           model_url=model_url))
    task = next(t for t in config.tree.tasks if type(t).__name__ == "WholeBodyObstacles")
    _, model = controller_model(config, collision=True, whole_body=task)
    return model, lim


# m: the dense iiwa14's link 2 passes within 25 mm of its base in ordinary
# poses: its own links need only be outside the clearance rows' margin
DENSE_SELF_CLEARANCE = wb.D_MIN


def _free(model, q, own: float) -> bool:
    """Whether every body is START_CLEARANCE from the world and the arm's
    own links ``own`` apart at joints q."""
    from drake_pbds.analysis.body_clearance import scene_clearances

    d = scene_clearances(model, np.asarray(q)[None])
    return bool(d["world"].min() >= wb.START_CLEARANCE and d["self"].min() >= own)


def _tool(model, q) -> np.ndarray:
    q = np.atleast_2d(q)
    return model.tool_trajectory(q, np.zeros_like(q))[0]


def _goal_joints(rng, model, lim, placement: Placement, inside: bool, own: float):
    """Joints whose tool point lies inside the fixture (or anywhere above
    the table and away from the base), the arm free there; None if no
    sample of this attempt is."""
    n = GOAL_SAMPLES if inside else 1
    q = rng.uniform(lim.q_min + wb.JOINT_MARGIN, lim.q_max - wb.JOINT_MARGIN, (n, lim.q_min.size))
    p = _tool(model, q)
    ok = (p[:, 2] >= 0.05) & (np.linalg.norm(p[:, :2], axis=1) >= 0.2)
    if inside:
        ok &= placement.inside(p)
    for k in np.flatnonzero(ok)[:8]:
        if _free(model, q[k], own):
            return q[k]
    return None


def camera_rpy_deg(position, target) -> np.ndarray:
    """Roll, pitch, yaw (deg) of a camera at ``position`` looking at
    ``target``: its z forward, y down (towards -z of the world), x right."""
    from pydrake.math import RollPitchYaw, RotationMatrix

    z = np.asarray(target, float) - position
    z /= np.linalg.norm(z)
    up = np.array([0.0, 0.0, 1.0])
    y = -up + (up @ z) * z
    y /= np.linalg.norm(y)
    return np.degrees(RollPitchYaw(RotationMatrix(np.column_stack([np.cross(y, z), y, z])))
                      .vector())


def _numbers(v) -> str:
    return ", ".join(f"{x:.6f}" for x in v)


def camera_text(rng, placement: Placement, model, q0, reject) -> str | None:
    """A ``camera:`` section: the sensor on a ring around the base looking
    between the base and the fixture, and a forearm (a capsule) only the
    camera sees on a whole-arm ball's path (:func:`campaign_whole_body._moving`),
    along its motion, clear of the start pose and the shoulder; None if
    none of 50 tries is."""
    bearing = np.radians(rng.uniform(*CAMERA_BEARING_DEG))
    r, h = rng.uniform(*CAMERA_DISTANCE), rng.uniform(*CAMERA_HEIGHT)
    position = np.array([r * np.cos(bearing), r * np.sin(bearing), h])
    target = np.r_[0.5 * placement.translation[:2], 0.45]
    reach = FOREARM_RADIUS + 0.5 * FOREARM_LENGTH  # the capsule within this of its centre
    for _ in range(50):
        c, _, path, points = wb._moving(rng, model, "iiwa14", q0)
        if wb._clear(model, q0, [c], [reach], wb.START_CLEARANCE) and wb._avoidable(points,
                                                                                    reach):
            axis = points[1] - points[0]
            return f"""camera:
  sensor:
    name: cell_camera
    width: 320
    height: 240
    fps: 30.0
    X_PB: {{translation: [{_numbers(position)}], rotation: !Rpy {{deg: [{_numbers(camera_rpy_deg(position, target))}]}}}}
  reach: 0.25
  clearance: {{enabled: true, k1: 20.0, k2: 100.0, d_min: {wb.D_MIN}, max_pairs: 24}}
  unknown_bodies:
    - {{name: forearm, radius: {FOREARM_RADIUS}, length: {FOREARM_LENGTH}, center: [{_numbers(c)}],
       axis: [{_numbers(axis / np.linalg.norm(axis))}], path: {path}}}
"""
        reject("forearm on the start pose or through the shoulder")
    return None


REPLACE_EVERY = 25  # attempts: a placement none of whose draws is kept is drawn again


def _start_joints(rng, model, lim, own, reject):
    q0 = wb._joints(rng, lim)
    if _tool(model, q0)[0][2] < 0.05 or not _free(model, q0, own):
        reject("start on the cell, below the table or with the arm on itself")
        return None
    return q0


@dc.dataclass
class CellDraw:
    text: str          # the scenario file
    rejected: dict     # {why: count} of the draws refused on the way
    q0: np.ndarray     # the start joints
    qg: np.ndarray     # joints that put the tool point on the goal, the arm free there
    placement: Placement


def draw_cell(seed: int):
    """(YAML text, rejections {why: count}) of a run seed (module docstring)."""
    d = drawn(seed)
    return d.text, d.rejected


def drawn(seed: int) -> CellDraw:
    """The draw of a run seed, with its start and goal joints and placement."""
    rng = np.random.default_rng(seed)
    rejected: dict[str, int] = {}

    def reject(why):
        rejected[why] = rejected.get(why, 0) + 1

    robot = str(rng.choice(sorted(wb.ROBOTS)))
    inside = bool(rng.uniform() < INSIDE_FRACTION)
    url = DENSE_IIWA if robot == "iiwa14" and rng.uniform() < CAMERA_FRACTION else None
    own = wb.SELF_CLEARANCE if url is None else DENSE_SELF_CLEARANCE
    for attempt in range(wb.MAX_ATTEMPTS):
        if attempt % REPLACE_EVERY == 0:
            placement = place(rng, robot)
            model, lim = cell_model(robot, placement, url)
        q0 = _start_joints(rng, model, lim, own, reject)
        if q0 is None:
            continue
        qg = _goal_joints(rng, model, lim, placement, inside, own)
        if qg is None:
            reject(f"no free goal {'inside the fixture' if inside else 'in reach'} in a try")
            continue
        goal = _tool(model, qg)[0]
        if not wb._base_turns_the_short_way(model, lim, q0, goal):
            reject("goal the base joint would turn to the short way round past its limit")
            continue
        static = wb.static_balls(rng, model, robot, q0, qg, int(rng.integers(0, STATIC_MAX + 1)),
                                 reject)
        moving = wb.moving_balls(rng, model, robot, q0, int(rng.integers(0, MOVING_MAX + 1)),
                                 reject)
        camera = "" if url is None else camera_text(rng, placement, model, q0, reject)
        if camera is None:
            continue
        text = wb.scenario_text(robot, q0, goal, static, moving,
                                wb.run_duration(model, q0, goal), posture=wb.range_middle(lim),
                                directives=placement.directives(), family="cell",
                                model_url=url, camera=camera)
        if wb._resolves(text):
            return CellDraw(text, rejected, q0, qg, placement)
        reject("goal that inverse kinematics from the start does not reach")
    raise RuntimeError(f"run seed {seed}: no acceptable draw in {wb.MAX_ATTEMPTS} attempts "
                       f"(rejections: {rejected})")
