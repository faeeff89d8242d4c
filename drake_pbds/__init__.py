"""drake_pbds: hybrid QP-PBDS control of torque-controlled robot arms in Drake.

The public API, what a user builds a controller from: the task manifolds,
the maps between them, the leaf tasks, the tree, the limits and the builder
that wires the PBDS and QP blocks into a ``DiagramBuilder``, and the sources
that move task parameters while it runs::

    from drake_pbds import PbdsTree, SphereAttractor, add_pbds_qp_controller

Everything here comes from the library layer, :mod:`drake_pbds.core`.
Names are loaded on first use, so that ``import drake_pbds`` (and the
command line's error messages) does not wait for Drake.
"""

__version__ = "0.1.0"

__all__ = [
    # task manifolds
    "Euclidean", "Sphere",
    # maps (the tree's edges)
    "Identity", "FunctionMap", "SphereRetraction", "SphereSurfaceDistance", "PlaneDistance",
    "BallDistances",
    # the robot and maps out of its configuration space
    "add_robot", "RobotModel", "BodyFrame", "BodyPoint", "BodyAxis", "FrameRotation",
    "ToolPosition", "ToolAxisAlignment", "tool_pose_joints",
    # leaf tasks
    "SpringDamper", "JointPosture", "EuclideanAttractor", "SphereAttractor", "SphereDamping", "SphereObstacles",
    "OrientationAttractor", "DistanceBarrier", "JointLimitBarrier", "BallObstacles",
    "WholeBodyObstacles", "make_scene_plant", "SceneRobotModel",
    # a motion learned from demonstrations (drake_pbds.learning fits it)
    "LpvDs", "LearnedDs",
    # the tree, its parameters and what moves them
    "PbdsTree", "TaskParameters", "TaskParameterMux", "ObstacleTrajectorySource",
    # limits and the builder
    "QpLimits", "ClearanceConstraints", "plant_limits", "add_pbds_qp_controller",
]


def __getattr__(name):
    if name not in __all__:
        raise AttributeError(f"module 'drake_pbds' has no attribute {name!r}")
    from drake_pbds import core

    value = getattr(core, name)
    globals()[name] = value
    return value


def __dir__():
    return __all__ + ["__version__"]
