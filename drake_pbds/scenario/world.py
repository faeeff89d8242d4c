"""The scenario's world: Drake's model directives (``directives:``, the
``ModelDirective`` list Drake's ``hardware_sim`` example reads), processed
by Drake's own ``ProcessModelDirectives`` into a plant, one directive at a
time so that a fault names its entry: a file or package that does not
exist, a weld or frame to an unknown frame, a model without the collision
geometry avoidance needs. The same directives go into the simulated plant
(with contact: a controller's failure touches) and into the controller's
SceneGraph model (:func:`drake_pbds.scenario.robot.controller_model`).
"""

from __future__ import annotations

import os
import re

from pydrake.multibody.parsing import ModelDirectives, ProcessModelDirectives
from pydrake.multibody.plant import MultibodyPlant

from drake_pbds.core import make_parser
from drake_pbds.scenario.errors import ConfigError

_KINDS = ("add_model", "add_model_instance", "add_frame", "add_weld",
          "add_collision_filter_group", "add_directives")


def directive_kind(directive) -> str:
    """The one key a directive sets (``add_model``, ``add_weld``, ...)."""
    return next((k for k in _KINDS if getattr(directive, k) is not None), "")


def add_world(directives, plant: MultibodyPlant, file: str,
              need_collision: bool = False) -> list:
    """Process ``directives`` into ``plant`` (not finalized); with
    ``need_collision``, every model added must have collision geometry (the
    whole-body task avoids the world's). Returns Drake's ModelInstanceInfo
    list. ConfigError naming ``directives[i].<kind>`` for a fault."""
    parser = make_parser(plant)
    for i, directive in enumerate(directives):
        kind = directive_kind(directive)
        if not kind:
            raise ConfigError(f"{file}: directives[{i}]: the directive sets none of "
                              f"{', '.join(_KINDS)}")
        url = getattr(getattr(directive, kind), "file", None)
        if url is not None:
            _check_url(parser.package_map(), url, f"{file}: directives[{i}].{kind}.file")
    try:
        added = ProcessModelDirectives(ModelDirectives(directives=list(directives)), plant,
                                       parser)
    except (RuntimeError, ValueError) as err:
        i = _failing(directives)
        where = "directives" if i is None else f"directives[{i}].{directive_kind(directives[i])}"
        raise ConfigError(f"{file}: {where}: {_one_line(err)}") from None
    if need_collision:
        by_name = {d.add_model.name: i for i, d in enumerate(directives) if d.add_model}
        for info in added:
            i = by_name.get(info.model_name)
            _check_collision(plant, info, f"{file}: directives"
                             + ("" if i is None else f"[{i}].add_model"))
    return added


def _failing(directives) -> int | None:
    """The first directive that Drake refuses: the shortest failing prefix,
    processed into scratch plants (only after a failure)."""
    for k in range(1, len(directives) + 1):
        plant = MultibodyPlant(0.0)
        try:
            ProcessModelDirectives(ModelDirectives(directives=list(directives[:k])), plant,
                                   make_parser(plant))
        except (RuntimeError, ValueError):
            return k - 1
    return None


def _check_url(package_map, url: str, where: str) -> None:
    """A ``package://`` or ``file://`` URL (or path) that names a file."""
    match = re.match(r"^package://([^/]+)/(.*)$", url)
    if match:
        package, rest = match.groups()
        if not package_map.Contains(package):
            raise ConfigError(f"{where}: no package named {package!r} (known: "
                              f"{', '.join(sorted(package_map.GetPackageNames()))})")
        path = os.path.join(package_map.GetPath(package), rest)
    else:
        path = url.removeprefix("file://")
    if not os.path.isfile(path):
        raise ConfigError(f"{where}: no such file {url!r}" +
                          (f" ({path})" if path != url else ""))


def _check_collision(plant: MultibodyPlant, model, where: str) -> None:
    bodies = [plant.get_body(b) for b in plant.GetBodyIndices(model.model_instance)]
    if not any(plant.GetCollisionGeometriesForBody(b) for b in bodies):
        raise ConfigError(f"{where}: model {model.model_name!r} ({model.model_path}) has "
                          "no collision geometry, but the !WholeBodyObstacles task avoids "
                          "the world's (give the model collision geometry, or world: false)")


def _one_line(err: Exception) -> str:
    return " ".join(str(err).split())


def moving_models(plant: MultibodyPlant, whole_body, file: str, where: str) -> list:
    """The ``moving`` world models of a ``!WholeBodyObstacles`` task as
    balls of radius 0 at their frames' origins (at t = 0, world), for the
    paths' trajectories (:mod:`drake_pbds.scenario.obstacle_paths`);
    ConfigError for a frame that is not an ``add_frame`` on the world or a
    bad path."""
    from drake_pbds.scenario import tree_schema as ts
    from drake_pbds.scenario.obstacle_paths import check_path

    out = []
    context = plant.CreateDefaultContext()
    for i, m in enumerate(whole_body.moving if whole_body is not None else []):
        at = f"{file}: {where}.moving[{i}]"
        frame = plant.GetFrameByName(m.frame) if plant.HasFrameNamed(m.frame) else None
        if frame is None or not hasattr(frame, "SetPoseInParentFrame") \
                or not frame.CalcPoseInWorld(context).IsExactlyEqualTo(
                    frame.GetPoseInParentFrame(context)):
            raise ConfigError(f"{at}.frame: {m.frame!r} is not a frame the directives add "
                              "on the world (add_frame with X_PF.base_frame: world)")
        ball = ts.MovingBall(center=frame.GetPoseInParentFrame(context).translation().tolist(),
                             radius=0.0, path=m.path)
        problem = check_path(ball)
        if problem is not None:
            key, what = problem.split(": ", 1)
            raise ConfigError(f"{at}.path.{key}: !{ts.tag(m.path)}: {what}")
        out.append(ball)
    return out
