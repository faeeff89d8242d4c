"""drake_pbds: hybrid QP-PBDS control of torque-controlled robot arms in Drake.

The public API (the controller library in :mod:`drake_pbds.core`) is
importable from here: ``from drake_pbds import PbdsTree, add_pbds_qp_controller``.
Names are loaded on first use, so that ``import drake_pbds`` (and the
command line's error messages) does not wait for Drake.
"""

import importlib

__version__ = "0.1.0"

_EXPORTS = {
    "drake_pbds.core.manifolds": ("Euclidean", "Sphere", "NORTH", "SOUTH"),
    "drake_pbds.core.task_maps": ("Identity", "FunctionMap", "JointLimitDistances",
                                  "SphereRetraction", "SphereSurfaceDistance",
                                  "GeodesicDistances", "HalfSquaredGeodesicDistance",
                                  "PlaneDistance", "BallDistances", "stereographic_chart"),
    "drake_pbds.core.tasks": ("Task", "SpringDamper", "PointAttractor", "SphereDamping",
                              "ObstacleAvoidance", "JointLimitBarrier", "EuclideanAttractor",
                              "OrientationAttractor", "DistanceBarrier", "BallObstacles",
                              "rotation_error_angle"),
    "drake_pbds.core.tree": ("PbdsTree", "TaskParameters", "TreeResult", "NodeResult"),
    "drake_pbds.core.robot": ("RobotModel", "ModelWorkspace", "ToolPosition",
                              "ToolAxisAlignment", "BodyFrame", "FrameKinematics", "BodyPoint",
                              "BodyAxis", "FrameRotation"),
    "drake_pbds.core.qp": ("InverseDynamicsQp", "QpLimits", "QpSolution",
                           "DEFAULT_OSQP_OPTIONS", "ClearanceConstraints"),
    "drake_pbds.core.collision": ("make_scene_plant", "SceneRobotModel", "SceneWorkspace",
                                  "RobotGeometry", "ObstacleDistances", "ObstaclePairs",
                                  "WholeBodyObstacles", "ObstacleTrajectorySource"),
    "drake_pbds.core.observer": ("DisturbanceObserver",),
    "drake_pbds.core.systems": ("PbdsController", "QpInverseDynamicsController",
                                "TaskParameterMux", "DIAGNOSTICS"),
    "drake_pbds.core.builder": ("add_pbds_qp_controller", "PbdsQpController", "plant_limits"),
}
_WHERE = {name: module for module, names in _EXPORTS.items() for name in names}

__all__ = sorted(_WHERE) + ["__version__"]


def __getattr__(name):
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'drake_pbds' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    return __all__
