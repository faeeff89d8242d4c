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


def cell_model(robot: str, placement: Placement):
    """The controller's model of the robot in the placed cell (its world and
    own links in SceneGraph), and the joint limits."""
    from drake_pbds.scenario.robot import controller_model

    _, lim = wb._model(robot)
    config = wb.load_text(wb.scenario_text(robot, [0.0] * 7, [0.5, 0.0, 0.5], [], [],
                                           directives=placement.directives(), family="cell"))
    task = next(t for t in config.tree.tasks if type(t).__name__ == "WholeBodyObstacles")
    _, model = controller_model(config, collision=True, whole_body=task)
    return model, lim


def _free(model, q) -> bool:
    """Whether every body is START_CLEARANCE from the world and the arm's
    own links SELF_CLEARANCE apart at joints q."""
    from drake_pbds.analysis.body_clearance import scene_clearances

    d = scene_clearances(model, np.asarray(q)[None])
    return bool(d["world"].min() >= wb.START_CLEARANCE and d["self"].min() >= wb.SELF_CLEARANCE)


def _tool(model, q) -> np.ndarray:
    q = np.atleast_2d(q)
    return model.tool_trajectory(q, np.zeros_like(q))[0]


def _goal_joints(rng, model, lim, placement: Placement, inside: bool):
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
        if _free(model, q[k]):
            return q[k]
    return None


REPLACE_EVERY = 25  # attempts: a placement none of whose draws is kept is drawn again


def _start_joints(rng, model, lim, reject):
    q0 = wb._joints(rng, lim)
    if _tool(model, q0)[0][2] < 0.05 or not _free(model, q0):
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
    for attempt in range(wb.MAX_ATTEMPTS):
        if attempt % REPLACE_EVERY == 0:
            placement = place(rng, robot)
            model, lim = cell_model(robot, placement)
        q0 = _start_joints(rng, model, lim, reject)
        if q0 is None:
            continue
        qg = _goal_joints(rng, model, lim, placement, inside)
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
        text = wb.scenario_text(robot, q0, goal, static, moving,
                                wb.run_duration(model, q0, goal), posture=wb.range_middle(lim),
                                directives=placement.directives(), family="cell")
        if wb._resolves(text):
            return CellDraw(text, rejected, q0, qg, placement)
        reject("goal that inverse kinematics from the start does not reach")
    raise RuntimeError(f"run seed {seed}: no acceptable draw in {wb.MAX_ATTEMPTS} attempts "
                       f"(rejections: {rejected})")
