"""The controller library: manifolds, task maps, tasks, the PBDS tree, the
inverse-dynamics QP, the two Drake LeafSystems and the builder that wires
them. It knows no scenario file and no command line.

The layers above import the library from here (``from drake_pbds.core
import PbdsTree``), never from its modules, so that the modules can be
reorganised without touching them; users import the public API from
:mod:`drake_pbds`. Names are loaded on first use.
"""

import importlib

_EXPORTS = {
    "compiled": ("kernel", "jit"),
    "manifolds": ("Euclidean", "angle_between"),
    "sphere": ("Sphere", "NORTH", "SOUTH"),
    "linalg": ("tangent_basis",),
    "task_maps": ("Identity", "FunctionMap", "SphereSurfaceDistance", "PlaneDistance",
                  "BallDistances"),
    "sphere_maps": ("SphereRetraction", "GeodesicDistances", "HalfSquaredGeodesicDistance",
                    "HalfSquaredChordalDistance"),
    "joint_limits": ("JointLimitDistances", "JointLimitBarrier"),
    "tasks": ("Task",),
    "euclidean": ("SpringDamper", "JointPosture", "EuclideanAttractor", "OrientationAttractor",
                  "rotation_error_angle"),
    "sphere_tasks": ("SphereAttractor", "SphereDamping", "SphereObstacles"),
    "barrier": ("DistanceBarrier", "BallObstacles"),
    "learned_ds": ("LpvDs", "LearnedDs", "SphereLogChart", "mahalanobis_squared", "lpv_gammas",
                   "certificate", "certified", "CERTIFICATE_MARGIN"),
    "tree": ("PbdsTree", "TaskParameters"),
    "robot": ("RobotModel", "ToolPosition", "ToolAxisAlignment", "BodyFrame", "BodyPoint",
              "BodyAxis", "FrameRotation"),
    "start_pose": ("tool_pose_joints", "default_ik_seed"),
    "models": ("add_robot", "make_parser", "ModelError", "MODELS_ENV"),
    "qp": ("InverseDynamicsQp", "QpLimits", "ClearanceConstraints", "LIMIT_KINDS",
           "DEFAULT_OSQP_OPTIONS"),
    "scene": ("make_scene_plant", "SceneRobotModel", "robot_instances"),
    "whole_body": ("WholeBodyObstacles", "LOOKAHEAD"),
    "pairs": ("ObstaclePairs", "PAIR_KINDS"),
    "geometry_pairs": ("GeometryPairs",),
    "point_cloud": ("PointCloudObstacles", "PointCloudSettings", "TaskParameterMerge",
                    "CAMERA_STATUS", "voxel_centers"),
    "camera": ("add_depth_camera", "use_perception_hulls", "MovingGeometry", "capsule_hull",
               "perception_properties"),
    "observer": ("DisturbanceObserver",),
    "systems": ("PbdsController", "QpInverseDynamicsController", "TaskReference",
                "DIAGNOSTICS", "declare_workspace"),
    "sources": ("TaskParameterMux", "ObstacleTrajectorySource", "TaskParameterSchedule"),
    "builder": ("add_pbds_qp_controller", "PbdsQpController", "plant_limits"),
}
_WHERE = {name: module for module, names in _EXPORTS.items() for name in names}

__all__ = sorted(_WHERE)


def __getattr__(name):
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'drake_pbds.core' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"drake_pbds.core.{module}"), name)
    globals()[name] = value
    return value


def __dir__():
    return __all__
