"""Every check of a scenario file's values, in one place; each failure is one
ConfigError ``<file>: <key path>: <what is wrong>``.

- :func:`validate`: what the file says, before anything is built: required
  keys, periods, the robot's tool, the start, the sphere scene's points,
  obstacles and gains, the tree's balls and paths, the QP's settings.
- :func:`check_driver`: the ``iiwa_driver`` the LCM controller needs.
- What needs the robot's model is checked by
  :mod:`drake_pbds.scenario.model_checks`, called by
  :func:`drake_pbds.scenario.scene.resolve`.

The tree's structure (names, parents, domains of maps, frames) is checked
as :mod:`drake_pbds.scenario.declared_tree` builds it, which resolve also does.
"""

from __future__ import annotations

import dataclasses as dc
import math

import numpy as np

from drake_pbds.core import Sphere
from drake_pbds.scenario import tree_schema as ts
from drake_pbds.scenario.config import (
    OSQP_OPTIONS,
    SPHERE_KEYS,
    ScenarioConfig,
    SphereConfig,
    TasksConfig,
    osqp_value,
)
from drake_pbds.scenario.errors import ConfigError

DEFAULT_TOOL_OFFSET = [0.0, 0.0, 0.1]


class Checks:
    """Value checks that raise ConfigError naming ``file`` and the key."""

    def __init__(self, file: str):
        self.file = file

    def fail(self, where: str, what: str) -> ConfigError:
        return ConfigError(f"{self.file}: {where}: {what}")

    def positive(self, where: str, value) -> None:
        if not (np.isfinite(value) and value > 0):
            raise self.fail(where, f"must be positive, got {value!r}")

    def non_negative(self, where: str, value) -> None:
        if not (np.isfinite(value) and value >= 0):
            raise self.fail(where, f"must be non-negative, got {value!r}")

    def vector(self, where: str, value, n: int) -> None:
        if len(value) != n:
            raise self.fail(where, f"must have {n} numbers, got {len(value)}")
        if not np.all(np.isfinite(value)):
            raise self.fail(where, f"must be finite numbers, got {list(value)}")

    def fraction(self, where: str, value) -> None:
        self.positive(where, value)
        if value > 1:  # a fraction of the model's own limit
            raise self.fail(where, f"must be at most 1 (a fraction of the model's limit), "
                                   f"got {value}")


# -- the file's values -----------------------------------------------------------
def validate(c: ScenarioConfig, file: str = "<config>") -> None:
    """Check the values of a read (or hand-made) scenario; ConfigError.
    Arithmetic on the file's numbers may overflow (1e308 is a number): the
    checks test what they compute for finiteness, so numpy's warnings
    (lines on stderr before the one-line error) are silenced."""
    check = Checks(file)
    with np.errstate(all="ignore"):
        _check_required(c, "", check)
        _check_scene_keys(c, check)
        _check_timing(c, check)
        _check_robot(c, check)
        _check_initial(c, check)
        if c.tree is None:
            _check_sphere_scene(c, check)
        else:
            _check_tree(c.tree, check)
        _check_qp(c, check)
        check_camera(c, check)


def _unset(value, default) -> bool:
    if isinstance(value, float) and isinstance(default, float):
        return value == default or (math.isnan(value) and math.isnan(default))
    return value == default


def _check_required(value, where: str, check: Checks) -> None:
    """A required field (tree_schema.REQUIRED) still at its default was not given."""
    if isinstance(value, list):
        for i, item in enumerate(value):
            _check_required(item, f"{where}[{i}]", check)
        return
    if not dc.is_dataclass(value):
        return
    for f in dc.fields(value):
        key = f"{where}.{f.name}" if where else f.name
        item = getattr(value, f.name)
        default = f.default if f.default_factory is dc.MISSING else f.default_factory()
        if f.metadata.get("required") and _unset(item, default):
            raise check.fail(key, "missing required value")
        _check_required(item, key, check)


def _check_scene_keys(c: ScenarioConfig, check: Checks) -> None:
    if c.tree is not None:
        for key in SPHERE_KEYS:
            if getattr(c, key) is not None:
                raise check.fail(key, "belongs to the sphere scene, which the file's own "
                                      "'tree' replaces: remove one of them")
        return
    for key in ("start", "goal"):
        if getattr(c, key) is None:
            raise check.fail(key, "missing required value (the sphere scene needs it; or "
                                  "declare a 'tree')")


def _check_timing(c: ScenarioConfig, check: Checks) -> None:
    for key in ("time_step", "control_period", "duration", "reference_accuracy"):
        check.positive(key, getattr(c, key))
    if c.control_period < c.time_step * (1 - 1e-9):
        raise check.fail("control_period", f"{c.control_period} must not be shorter than "
                                           f"time_step {c.time_step}")


def _check_robot(c: ScenarioConfig, check: Checks) -> None:
    r = c.robot
    check.vector("robot.tool_offset", r.tool_offset, 3)
    if r.tool_pose is not None:
        if list(r.tool_offset) != DEFAULT_TOOL_OFFSET:
            raise check.fail("robot.tool_pose", "give either tool_pose or tool_offset "
                                                "(tool_pose's translation is the offset)")
        if r.tool_pose.base_frame not in (None, "", r.tool_frame):
            raise check.fail("robot.tool_pose.base_frame",
                             f"the tool pose is given in robot.tool_frame ({r.tool_frame!r}), "
                             f"not {r.tool_pose.base_frame!r}")
        try:
            X = r.tool_pose.GetDeterministicValue()
        except RuntimeError as err:
            raise check.fail("robot.tool_pose", f"must be a fixed pose: {err}") from None
        check.vector("robot.tool_pose.translation", X.translation(), 3)
    check.positive("robot.controller_mass_scale", r.controller_mass_scale)
    check.non_negative("robot.payload_kg", r.payload_kg)


def _check_initial(c: ScenarioConfig, check: Checks) -> None:
    for key in ("tool_position", "tool_axis"):
        value = getattr(c.initial, key)
        if value is not None:
            check.vector(f"initial.{key}", value, 3)
    if c.initial.tool_axis is not None and not 0 < np.linalg.norm(c.initial.tool_axis) < math.inf:
        raise check.fail("initial.tool_axis", "must be a non-zero direction (of finite length)")
    if c.tree is not None and not c.initial.q and c.initial.tool_position is None:
        raise check.fail("initial", "a file with its own tree needs initial.q or "
                                    "initial.tool_position (where the run starts)")


def sphere_point(p: ts.SpherePoint, center, radius: float, file: str, where: str):
    """World point of a SpherePoint, checked to lie on the sphere."""
    center = np.asarray(center, float)
    if (p.direction is None) == (p.point is None):
        raise ConfigError(f"{file}: {where}: give exactly one of 'direction' or 'point'")
    if p.direction is not None:
        d = np.asarray(p.direction, float)
        with np.errstate(over="ignore"):  # a norm that overflows is refused below
            norm = np.linalg.norm(d) if d.shape == (3,) else math.nan
        if not (math.isfinite(norm) and norm > 0):
            raise ConfigError(f"{file}: {where}.direction: must be a non-zero 3-vector of "
                              f"finite numbers, got {p.direction}")
        return center + radius * d / norm
    x = np.asarray(p.point, float)
    if x.shape != (3,) or not np.all(np.isfinite(x)):
        raise ConfigError(f"{file}: {where}.point: must be 3 finite numbers, got {p.point}")
    with np.errstate(over="ignore", invalid="ignore"):
        off = abs(np.linalg.norm(x - center) - radius)
    if not math.isfinite(off):
        off = math.inf
    if off > 1e-6:
        raise ConfigError(f"{file}: {where}.point: {p.point} is {off:.4g} m off the sphere "
                          f"(centre {center.tolist()}, radius {radius:g})")
    return x


def _check_sphere_scene(c: ScenarioConfig, check: Checks) -> None:
    """The shorthand's own keys (what it expands to is checked with every tree)."""
    sphere = c.sphere or SphereConfig()
    check.vector("sphere.center", sphere.center, 3)
    check.positive("sphere.radius", sphere.radius)
    center, r = np.asarray(sphere.center, float), sphere.radius
    points = {"start": sphere_point(c.start, center, r, check.file, "start"),
              "goal": sphere_point(c.goal, center, r, check.file, "goal")}
    for i, ob in enumerate(c.obstacles or ()):
        where = f"obstacles[{i}]"
        check.positive(f"{where}.radius", ob.radius)
        oc = sphere_point(ob.center, center, r, check.file, f"{where}.center")
        for name in ("goal", "start"):
            d = Sphere(center, r).geodesic_distance(points[name], oc)
            if d <= ob.radius:
                raise check.fail(where, f"covers the {name} (geodesic distance {d:.4g} m <= "
                                        f"radius {ob.radius:g} m)")
    _check_gains(c.tasks or TasksConfig(), check)


def _check_gains(t: TasksConfig, check: Checks) -> None:
    check.positive("tasks.attractor.stiffness", t.attractor.stiffness)
    if t.attractor.potential not in ("chordal", "geodesic"):
        raise check.fail("tasks.attractor.potential", f"must be 'chordal' or 'geodesic', got "
                                                      f"{t.attractor.potential!r}")
    for name in ("attractor", "sphere_damping", "surface", "tool_axis", "posture"):
        g = getattr(t, name)
        check.non_negative(f"tasks.{name}.stiffness", g.stiffness)
        check.non_negative(f"tasks.{name}.damping", g.damping)
        weight = check.non_negative if name == "tool_axis" else check.positive
        weight(f"tasks.{name}.weight", g.weight)
    check.positive("tasks.sphere_damping.damping", t.sphere_damping.damping)
    for name in ("obstacle", "joint_limits"):
        b = getattr(t, name)
        for key in ("a", "b", "weight"):
            check.positive(f"tasks.{name}.{key}", getattr(b, key))
        if b.length_scale is not None:
            check.positive(f"tasks.{name}.length_scale", b.length_scale)


def _check_qp(c: ScenarioConfig, check: Checks) -> None:
    q = c.qp
    check.positive("qp.q_weight", q.q_weight)
    check.non_negative("qp.r_weight", q.r_weight)
    check.positive("qp.slack_weight", q.slack_weight)
    for i, a in enumerate(q.acceleration_limit or ()):
        check.positive(f"qp.acceleration_limit[{i}]", a)
    for key in ("braking_fraction", "torque_scale", "velocity_scale"):
        check.fraction(f"qp.{key}", getattr(q, key))
    check.non_negative("qp.disturbance_time_constant", q.disturbance_time_constant)
    for key, value in q.osqp.items():
        if key not in OSQP_OPTIONS:
            raise check.fail(f"qp.osqp.{key}", f"not an OSQP option (known: "
                                               f"{', '.join(sorted(OSQP_OPTIONS))})")
        try:
            osqp_value(key, value)
        except ValueError as err:
            raise check.fail(f"qp.osqp.{key}", str(err)) from None


# -- the tree's values (its structure: declared_tree) ---------------------------------
def _check_tree(spec: ts.TreeConfig, check: Checks) -> None:
    spheres = {n.name: n.manifold for n in spec.nodes if isinstance(n.manifold, ts.Sphere)}
    for k, node in enumerate(spec.nodes):  # before the tasks on them use the spheres
        if isinstance(node.manifold, ts.Sphere):
            check.vector(f"tree.nodes[{k}].manifold.center", node.manifold.center, 3)
            check.positive(f"tree.nodes[{k}].manifold.radius", node.manifold.radius)
    wholes = [i for i, t in enumerate(spec.tasks) if isinstance(t, ts.WholeBodyObstacles)]
    if len(wholes) > 1:  # the QP's clearance rows serve one task
        raise check.fail(f"tree.tasks[{wholes[1]}]", "a second !WholeBodyObstacles task "
                         f"(merge its balls into {spec.tasks[wholes[0]].name!r})")
    for i, task in enumerate(spec.tasks):
        where = f"tree.tasks[{i}]"
        sphere = spheres.get(task.node)
        if isinstance(task, ts.SphereAttractor) and sphere is not None:
            sphere_point(task.goal, sphere.center, sphere.radius, check.file, f"{where}.goal")
        if isinstance(task, ts.SphereObstacles) and sphere is not None:
            for j, o in enumerate(task.obstacles):
                sphere_point(o.center, sphere.center, sphere.radius, check.file,
                             f"{where}.obstacles[{j}].center")
        if isinstance(task, ts.WholeBodyObstacles):
            _check_whole_body(task, where, check)
        if isinstance(task, ts.EuclideanAttractor):
            _check_waypoints(task, where, check)
        if isinstance(task, ts.LearnedDs):
            learned_model(task, check.file, where)


def learned_model(spec: ts.LearnedDs, file: str, where: str):
    """The model file a !LearnedDs names (relative to the scenario file),
    loaded and its certificate checked; ConfigError naming the key."""
    from pathlib import Path

    from drake_pbds.learning.demonstrations import DemonstrationError
    from drake_pbds.learning.lpv_fit import load

    path = Path(spec.model)
    if not path.is_absolute() and not file.startswith("<"):
        path = Path(file).parent / path
    try:
        return load(str(path))
    except DemonstrationError as err:
        raise ConfigError(f"{file}: {where}.model: {err}") from None


def _check_waypoints(spec: ts.EuclideanAttractor, where: str, check: Checks) -> None:
    last = 0.0
    for i, w in enumerate(spec.waypoints):
        at = f"{where}.waypoints[{i}]"
        if not (np.isfinite(w.time) and w.time > last):
            raise check.fail(f"{at}.time", f"must be after the previous goal's ({last:g} s), "
                                           f"got {w.time!r}")
        if len(w.goal) != len(spec.goal) or not np.all(np.isfinite(w.goal)):
            raise check.fail(f"{at}.goal", f"must be {len(spec.goal)} finite numbers like "
                                           f"goal, got {w.goal}")
        last = w.time


def _check_whole_body(spec: ts.WholeBodyObstacles, where: str, check: Checks) -> None:
    from drake_pbds.scenario.obstacle_paths import check_path

    for i, pair in enumerate(spec.self_collision.allowed):
        if len(pair) != 2:
            raise check.fail(f"{where}.self_collision.allowed[{i}]",
                             f"must be two body names, got {pair}")
    for i, m in enumerate(spec.moving):
        if not m.frame:
            raise check.fail(f"{where}.moving[{i}].frame", "is required: the directives' "
                                                          "add_frame that carries the model")
    for i, ball in enumerate(spec.balls):
        at = f"{where}.balls[{i}]"
        if len(ball.center) != 3 or not np.all(np.isfinite(ball.center)):
            raise check.fail(f"{at}.center", f"must be 3 finite numbers, got {ball.center}")
        if not (np.isfinite(ball.radius) and ball.radius > 0):
            raise check.fail(f"{at}.radius", f"must be positive (m), got {ball.radius!r}")
        problem = check_path(ball)
        if problem is not None:
            key, what = problem.split(": ", 1)
            raise check.fail(f"{at}.path.{key}", f"!{ts.tag(ball.path)}: {what}")
    _check_clearance_values(spec.clearance, f"{where}.clearance", check)


# -- the LCM driver ------------------------------------------------------------------------
def check_driver(c: ScenarioConfig, file: str, watchdog_periods: int):
    """The scenario's IiwaDriver (unset: torque_only with Drake's defaults),
    checked for what the LCM controller needs: torque_only, and a watchdog
    timeout of ``watchdog_periods`` status periods longer than a tick."""
    from pydrake.manipulation import IiwaControlMode, IiwaDriver, ParseIiwaControlMode

    driver = c.iiwa_driver or IiwaDriver(control_mode="torque_only")
    check = Checks(file)
    try:
        mode = ParseIiwaControlMode(driver.control_mode)
    except (RuntimeError, ValueError) as err:
        raise check.fail("iiwa_driver.control_mode", str(err)) from None
    if mode != IiwaControlMode.kTorqueOnly:
        raise check.fail("iiwa_driver.control_mode", "must be 'torque_only' (the controller "
                         f"commands joint torques only), got {driver.control_mode!r}")
    if driver.desired_kp_gains is not None:
        raise check.fail("iiwa_driver.desired_kp_gains", "position gains have no effect in "
                                                         "torque_only mode; leave them out")
    for key in ("lcm_status_period", "ext_joint_filter_tau"):
        value = getattr(driver, key)
        if not (math.isfinite(value) and value > 0):
            raise check.fail(f"iiwa_driver.{key}", f"must be positive, got {value!r}")
    if watchdog_periods * driver.lcm_status_period <= c.control_period:
        raise check.fail("iiwa_driver.lcm_status_period",
                         f"the watchdog's timeout, {watchdog_periods} status periods, must be "
                         f"longer than control_period {c.control_period}")
    return driver


# -- the depth camera ------------------------------------------------------------------------
def check_camera(c: ScenarioConfig, check: Checks) -> None:
    """The ``camera:`` section (:mod:`drake_pbds.scenario.camera`): the
    sensor's settings (Drake's own checks, its frame rate, depth on), the
    cloud's settings and their consistency with the clearance rows, the
    barrier's gains and the unknown bodies' shapes and paths."""
    from drake_pbds.scenario.camera_rig import camera_settings
    from drake_pbds.scenario.obstacle_paths import check_path

    cam = c.camera
    if cam is None:
        return
    s = cam.sensor
    try:
        s.MakeCameras()  # Drake checks the config there
    except RuntimeError as err:
        raise check.fail("camera.sensor", str(err).splitlines()[0]) from None
    check.positive("camera.sensor.fps", s.fps)
    if not s.depth:
        raise check.fail("camera.sensor.depth", "must be true: the obstacles come from the "
                                                "depth image")
    if not s.X_BD.GetDeterministicValue().IsExactlyIdentity():
        raise check.fail("camera.sensor.X_BD", "must be the identity: the cloud is posed by "
                                               "the sensor's body (RgbdSensor's "
                                               "body_pose_in_world)")
    for key in ("voxel_size", "reach", "activation", "a", "b", "weight", "length_scale"):
        check.positive(f"camera.{key}", getattr(cam, key))
    for key in ("robot_margin", "obstacle_speed"):
        check.non_negative(f"camera.{key}", getattr(cam, key))
    for key in ("max_balls", "perception_vertices"):
        value = getattr(cam, key)
        if int(value) != value or (value < 1 if key == "max_balls" else 0 < value < 4):
            raise check.fail(f"camera.{key}", f"must be a positive integer"
                             f"{' of at least 4, or 0' if key == 'perception_vertices' else ''}"
                             f", got {value!r}")
    _check_clearance_values(cam.clearance, "camera.clearance", check)
    settings = camera_settings(cam)
    if cam.reach < cam.activation + settings.radius:
        raise check.fail("camera.reach", f"{cam.reach:g} m drops balls that would be active: "
                         f"it must be at least activation + ball radius = "
                         f"{cam.activation + settings.radius:.3f} m")
    if cam.clearance.enabled and not settings.holds_visible(cam.clearance.d_min):
        raise check.fail("camera.robot_margin", f"{cam.robot_margin:g} m: the clearance rows "
                         f"hold the obstacle's points only {cam.clearance.d_min:g} + "
                         f"obstacle_speed / fps = "
                         f"{cam.clearance.d_min + settings.obstacle_speed * settings.period:.3f}"
                         " m from the robot, where they would count as the robot's: lower it "
                         "or raise clearance.d_min")
    for i, body in enumerate(cam.unknown_bodies):
        _check_unknown_body(body, f"camera.unknown_bodies[{i}]", check, check_path)


def _check_unknown_body(body, where: str, check: Checks, check_path) -> None:
    from drake_pbds.scenario.camera import capsule_ball

    check.positive(f"{where}.radius", body.radius)
    check.positive(f"{where}.length", body.length)
    check.vector(f"{where}.center", body.center, 3)
    check.vector(f"{where}.axis", body.axis, 3)
    if not np.linalg.norm(body.axis) > 0:
        raise check.fail(f"{where}.axis", "must be non-zero")
    problem = check_path(capsule_ball(body))
    if problem is not None:
        key, what = problem.split(": ", 1)
        raise check.fail(f"{where}.path.{key}", f"!{ts.tag(body.path)}: {what}")


def _check_clearance_values(c: ts.ClearanceConfig, where: str, check: Checks) -> None:
    for key in ("k1", "k2", "max_pairs"):
        check.positive(f"{where}.{key}", getattr(c, key))
    if not (np.isfinite(c.d_min) and c.d_min >= 0):
        raise check.fail(f"{where}.d_min", f"must be a non-negative margin (m), got "
                                           f"{c.d_min!r}")
