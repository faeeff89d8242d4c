"""Loading robot models, offline when asked.

Drake fetches ``package://drake_models`` from the internet on first use; when
the environment variable ``DRAKE_PBDS_MODELS_DIR`` is set, that folder is
used as the ``drake_models`` package instead.
"""

from __future__ import annotations

import os
from pathlib import Path

from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex

MODELS_ENV = "DRAKE_PBDS_MODELS_DIR"


class ModelError(RuntimeError):
    """The robot model cannot be found or loaded."""


# the project's own small world models (package://drake_pbds/...)
OWN_MODELS = Path(__file__).resolve().parents[1] / "models"


def make_parser(plant: MultibodyPlant) -> Parser:
    """A Parser whose ``drake_models`` package honours DRAKE_PBDS_MODELS_DIR,
    with the project's own models as the package ``drake_pbds``."""
    parser = Parser(plant)
    if not parser.package_map().Contains("drake_pbds"):
        parser.package_map().Add("drake_pbds", str(OWN_MODELS))
    local = os.environ.get(MODELS_ENV)
    if local:
        path = Path(local).expanduser()
        if not (path / "package.xml").is_file():
            raise ModelError(
                f"{MODELS_ENV}={local!r} is not a drake_models package folder (no package.xml)"
            )
        pm = parser.package_map()
        if pm.Contains("drake_models"):
            pm.Remove("drake_models")
        pm.Add("drake_models", str(path.resolve()))
    return parser


def add_robot(plant: MultibodyPlant, url: str, base_frame: str) -> ModelInstanceIndex:
    """Add the robot model at ``url`` and weld ``base_frame`` to the world
    (ValueError if the model has no such frame)."""
    parser = make_parser(plant)
    try:
        (model,) = parser.AddModels(url=url)
    except RuntimeError as err:
        raise ModelError(
            f"cannot load robot model {url!r}: {err}. Without internet, set {MODELS_ENV} "
            "to a local copy of the drake_models package."
        ) from None
    if not plant.HasFrameNamed(base_frame, model):
        raise ValueError(f"no frame named {base_frame!r} in {url}")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(base_frame, model))
    return model
