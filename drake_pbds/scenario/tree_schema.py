"""The ``tree`` section of a scenario file: a PBDS tree declared in YAML.

A tree is its root (the robot's configuration space R^n, named ``root``),
``nodes`` (each a task manifold reached from its ``parent`` through an edge
``map``) and leaf ``tasks`` (each on a ``node``, with its own map to its leaf
manifold and its DS parameters). Maps, manifolds and tasks are chosen by a
YAML tag, the name of their dataclass below, which is the name of the core
class it builds (``!EuclideanAttractor`` builds a
:class:`~drake_pbds.core.tasks.EuclideanAttractor`)::

    tree:
      nodes:
        - {name: ee, parent: q, manifold: !Euclidean {dim: 3}, map: !BodyPoint {}}
      tasks:
        - !EuclideanAttractor {name: reach, node: ee, goal: [0.5, 0.2, 0.4], stiffness: 10}

:mod:`drake_pbds.scenario.declared_tree` builds the :class:`~drake_pbds.core.tree.PbdsTree`
from it and checks what needs the model (domains, frames, cycles). Units:
m, s, rad; frames are frames of the robot's model ("" means the tool frame,
``robot.tool_frame`` with ``robot.tool_offset`` / ``robot.tool_pose``).

A required field (``metadata=REQUIRED``) defaults to a value no file
means (an empty name or list, NaN, 0 dimensions, None):
:mod:`drake_pbds.scenario.validation` reports a required field still at its
default as missing, since Drake's loader leaves a key the file omits at the
field's default.

No ``from __future__ import annotations``: Drake's YAML loader reads the
field types at run time.
"""

import dataclasses as dc
import math

from pydrake.common.schema import Rotation

from drake_pbds.core import LOOKAHEAD, ClearanceConstraints

REQUIRED = {"required": True}
UNSET = math.nan  # the default of a required number

# tags of earlier versions: a file that uses one is told the new name
RENAMED_TAGS = {"PointAttractor": "EuclideanAttractor", "BallDistance": "SphereSurfaceDistance"}


def _vector(*values):
    return dc.field(default_factory=lambda: list(values))


@dc.dataclass
class SpherePoint:
    """A point on a sphere: ``direction`` from the centre (any length), or
    an explicit ``point`` in the world frame (must lie on the sphere)."""

    direction: list[float] | None = None
    point: list[float] | None = None


@dc.dataclass
class ObstacleConfig:
    """A cap on the sphere: centre (a point on it) and geodesic radius, m."""

    center: SpherePoint = dc.field(default_factory=SpherePoint, metadata=REQUIRED)
    radius: float = dc.field(default=UNSET, metadata=REQUIRED)


# -- manifolds of the nodes ----------------------------------------------------
@dc.dataclass
class Euclidean:
    """R^dim."""

    dim: int = dc.field(default=0, metadata=REQUIRED)


@dc.dataclass
class Sphere:
    """S^2 of ``center`` (m) and ``radius`` (m), in stereographic charts."""

    center: list[float] = dc.field(default_factory=list, metadata=REQUIRED)
    radius: float = dc.field(default=UNSET, metadata=REQUIRED)


ManifoldConfig = Euclidean | Sphere


# -- task maps (edges, and the maps of leaf tasks) -------------------------------
@dc.dataclass
class Identity:
    """M -> M (the default map of a task: the DS acts on the node itself)."""


@dc.dataclass
class BodyPoint:
    """Q -> R^3: a point fixed in ``frame`` at ``offset`` (m), in the world."""

    frame: str = ""
    offset: list[float] = _vector(0.0, 0.0, 0.0)


@dc.dataclass
class BodyAxis:
    """Q -> S^2 (the unit sphere at the origin): the world direction of
    ``axis`` (unit vector in ``frame``)."""

    frame: str = ""
    axis: list[float] = _vector(0.0, 0.0, 1.0)


@dc.dataclass
class FrameRotation:
    """Q -> R^9: the frame's rotation matrix R_WF, columns stacked."""

    frame: str = ""


@dc.dataclass
class ToolAxisAlignment:
    """Q -> R^3: z_tool + (p - center) / |p - center|; zero when the tool
    z-axis points at ``center`` (the paper's axis task)."""

    center: list[float] = dc.field(default_factory=list, metadata=REQUIRED)


@dc.dataclass
class SphereRetraction:
    """R^3 -> S^2: radial retraction onto the child node's sphere."""


@dc.dataclass
class SphereSurfaceDistance:
    """R^3 -> R: |p - center| - radius, the signed distance to the sphere's
    surface (negative inside the ball), m."""

    center: list[float] = dc.field(default_factory=list, metadata=REQUIRED)
    radius: float = dc.field(default=UNSET, metadata=REQUIRED)


@dc.dataclass
class PlaneDistance:
    """R^3 -> R: n . (p - point), the signed distance to the plane through
    ``point`` with normal ``normal`` (positive on the normal's side), m."""

    normal: list[float] = dc.field(default_factory=list, metadata=REQUIRED)
    point: list[float] = dc.field(default_factory=list, metadata=REQUIRED)


@dc.dataclass
class SphereLogChart:
    """R^3 -> R^2: the log map at ``attractor`` (a direction from
    ``center``) of the point's radial projection on the sphere, m along the
    surface: the chart a learned field lives in on a sphere."""

    center: list[float] = dc.field(default_factory=list, metadata=REQUIRED)
    radius: float = dc.field(default=UNSET, metadata=REQUIRED)
    attractor: list[float] = dc.field(default_factory=list, metadata=REQUIRED)


MapConfig = (Identity | BodyPoint | BodyAxis | FrameRotation | ToolAxisAlignment
             | SphereRetraction | SphereSurfaceDistance | PlaneDistance | SphereLogChart)


@dc.dataclass
class NodeConfig:
    name: str = dc.field(default="", metadata=REQUIRED)
    parent: str = dc.field(default="", metadata=REQUIRED)
    manifold: ManifoldConfig | None = dc.field(default=None, metadata=REQUIRED)
    map: MapConfig | None = dc.field(default=None, metadata=REQUIRED)
    chart: str | None = None
    """"north" or "south" to fix a sphere node's chart (default: chosen at
    each step away from its pole)."""


# -- leaf tasks ------------------------------------------------------------------
@dc.dataclass
class SpringDamper:
    """H = I, phi = k |y - target|^2 / 2, D = d I, W = w I on ``map``'s R^m
    (target default 0): holds a distance at a value, e.g. on a plane."""

    name: str = dc.field(default="", metadata=REQUIRED)
    node: str = dc.field(default="", metadata=REQUIRED)
    map: MapConfig = dc.field(default_factory=Identity)
    stiffness: float = 0.0
    damping: float = 0.0
    weight: float = 1.0
    target: list[float] | None = None


@dc.dataclass
class JointPosture:
    """SpringDamper on the root's joints toward ``target`` (rad; default the
    initial joints): the regularizer that makes the root's A full rank."""

    name: str = dc.field(default="", metadata=REQUIRED)
    node: str = dc.field(default="", metadata=REQUIRED)
    stiffness: float = 1.0
    damping: float = 5.0
    weight: float = 1.0
    target: list[float] | None = None


@dc.dataclass
class JointLimitBarrier:
    """Barrier exp(a / (b (y/L)^b)) at both ends of every joint (root only),
    y the distance to the limit, rad; L = length_scale, rad."""

    name: str = dc.field(default="", metadata=REQUIRED)
    node: str = dc.field(default="", metadata=REQUIRED)
    a: float = 0.01
    b: float = 2.0
    weight: float = 1.0
    length_scale: float = 1.0


@dc.dataclass
class SphereAttractor:
    """Attractor to ``goal`` on a sphere node: potential k y with
    y = |p - goal|^2 / 2 ("chordal", smooth everywhere) or d^2 / 2
    ("geodesic", the paper's, a cone at the goal's antipode)."""

    name: str = dc.field(default="", metadata=REQUIRED)
    node: str = dc.field(default="", metadata=REQUIRED)
    goal: SpherePoint = dc.field(default_factory=SpherePoint, metadata=REQUIRED)
    stiffness: float = 10.0
    damping: float = 0.0
    weight: float = 1.0
    potential: str = "chordal"


@dc.dataclass
class SphereDamping:
    """Damping D = d I with the round metric on a sphere node."""

    name: str = dc.field(default="", metadata=REQUIRED)
    node: str = dc.field(default="", metadata=REQUIRED)
    damping: float = 5.0
    weight: float = 1.0


@dc.dataclass
class SphereObstacles:
    """Caps on a sphere node (geodesic distance to each cap's boundary),
    barrier exp(a / (b (y/L)^b)), L = length_scale (m; default the radius)."""

    name: str = dc.field(default="", metadata=REQUIRED)
    node: str = dc.field(default="", metadata=REQUIRED)
    obstacles: list[ObstacleConfig] = dc.field(default_factory=list, metadata=REQUIRED)
    a: float = 0.04
    b: float = 3.0
    weight: float = 1.0
    length_scale: float | None = None


@dc.dataclass
class Waypoint:
    """A later goal of an attractor, from ``time`` (s) on."""

    time: float = dc.field(default=UNSET, metadata=REQUIRED)
    goal: list[float] = dc.field(default_factory=list, metadata=REQUIRED)


@dc.dataclass
class EuclideanAttractor:
    """Attractor to ``goal`` on a Euclidean node (through ``map``): H = I,
    potential "soft_norm" k l^2 (sqrt(1 + |e|^2 / l^2) - 1) (smooth, linear
    far away: the approach speed does not grow with the distance) or
    "quadratic" k |e|^2 / 2; l = length_scale (the map's unit)."""

    name: str = dc.field(default="", metadata=REQUIRED)
    node: str = dc.field(default="", metadata=REQUIRED)
    goal: list[float] = dc.field(default_factory=list, metadata=REQUIRED)
    map: MapConfig = dc.field(default_factory=Identity)
    stiffness: float = 10.0
    damping: float = 5.0
    weight: float = 1.0
    potential: str = "soft_norm"
    length_scale: float = 0.1
    waypoints: list[Waypoint] = dc.field(default_factory=list)
    """Later goals: from each waypoint's ``time`` (s) on, its ``goal``
    (played through the controller's task_parameters input)."""



@dc.dataclass
class OrientationAttractor:
    """Spring-damper of ``frame``'s rotation toward ``target`` (``!Rpy {deg:
    [r, p, y]}`` or ``!AngleAxis {angle_deg, axis}``, world frame) on
    R^9: phi = k |R - R*|_F^2 / 2 = 2 k (1 - cos theta) (root node)."""

    name: str = dc.field(default="", metadata=REQUIRED)
    node: str = dc.field(default="", metadata=REQUIRED)
    target: Rotation.Rpy | Rotation.AngleAxis | None = dc.field(default=None,
                                                                 metadata=REQUIRED)
    frame: str = ""
    stiffness: float = 10.0
    damping: float = 5.0
    weight: float = 1.0


@dc.dataclass
class DistanceBarrier:
    """Barrier exp(a / (b (y/L)^b)) on a distance ``map`` (e.g. a plane's
    half-space, a ball), approach-only: acts while the distance shrinks."""

    name: str = dc.field(default="", metadata=REQUIRED)
    node: str = dc.field(default="", metadata=REQUIRED)
    map: MapConfig | None = dc.field(default=None, metadata=REQUIRED)
    a: float = 0.04
    b: float = 3.0
    weight: float = 1.0
    length_scale: float = 0.1


@dc.dataclass
class Ball:
    """A ball in R^3: ``center`` (m), ``radius`` (m)."""

    center: list[float] = dc.field(default_factory=list, metadata=REQUIRED)
    radius: float = dc.field(default=UNSET, metadata=REQUIRED)


@dc.dataclass
class BallObstacles:
    """Balls in R^3 avoided by a point node (|p - c| - r each), barrier as
    DistanceBarrier."""

    name: str = dc.field(default="", metadata=REQUIRED)
    node: str = dc.field(default="", metadata=REQUIRED)
    balls: list[Ball] = dc.field(default_factory=list, metadata=REQUIRED)
    a: float = 0.04
    b: float = 3.0
    weight: float = 1.0
    length_scale: float = 0.1


@dc.dataclass
class LearnedDs:
    """The leaf udd = -d (ud - c s f(u / s)) that follows a certified LPV-DS
    f learned by ``drake-pbds learn`` (``model``: its file, relative to this
    one), on a Euclidean node (through ``map``): u = E^T (y - origin) in the
    plane spanned by ``axes`` (the columns of E, orthonormal; none: the
    node's own coordinates), s = ``size`` (m per model unit: the
    demonstrations' largest distance from their attractor), c = ``speed``,
    d = ``damping`` (1/s)."""

    name: str = dc.field(default="", metadata=REQUIRED)
    node: str = dc.field(default="", metadata=REQUIRED)
    model: str = dc.field(default="", metadata=REQUIRED)
    origin: list[float] = dc.field(default_factory=list, metadata=REQUIRED)
    map: MapConfig = dc.field(default_factory=Identity)
    axes: list[list[float]] | None = None
    size: float = 0.15
    speed: float = 1.0
    damping: float = 50.0
    weight: float = 1.0


# -- whole-body obstacles (drake_pbds.scenario.obstacle_paths plays their paths) ---------
@dc.dataclass
class Static:
    """The ball stays at its ``center``."""


@dc.dataclass
class Linear:
    """Back and forth between the ball's ``center`` and ``to`` (m) at
    ``speed`` (m/s), from ``start_time`` (s; at rest at ``center`` before).
    ``turnaround`` (s): each reversal takes this long, braking to rest at
    the end and back to speed at constant acceleration (2 speed /
    turnaround), and so does the start (half of it, from rest); 0: the
    velocity jumps (reverses in no time)."""

    to: list[float] = dc.field(default_factory=list, metadata=REQUIRED)
    speed: float = dc.field(default=UNSET, metadata=REQUIRED)
    start_time: float = 0.0
    turnaround: float = 0.0


@dc.dataclass
class Circle:
    """Around the circle through the ball's ``center``, centred at
    ``center`` (m) in the plane normal to ``axis`` (right-handed about it),
    at ``speed`` (m/s), from ``start_time`` (s)."""

    center: list[float] = dc.field(default_factory=list, metadata=REQUIRED)
    axis: list[float] = _vector(0.0, 0.0, 1.0)
    speed: float = dc.field(default=UNSET, metadata=REQUIRED)
    start_time: float = 0.0


PathConfig = Static | Linear | Circle


@dc.dataclass
class MovingBall(Ball):
    """A ball obstacle: ``center`` at t = 0 (m), ``radius`` (m), ``path``."""

    path: PathConfig = dc.field(default_factory=Static)


@dc.dataclass
class ClearanceConfig:
    """The QP's hard clearance rows (drake_pbds.core.qp.ClearanceConstraints):
    per pair within the activation distance, dd' + k1 dd + k2 (d - d_min) >= 0;
    k1 in 1/s, k2 in 1/s^2, d_min in m, at most ``max_pairs`` rows."""

    enabled: bool = True
    k1: float = 20.0
    k2: float = 100.0
    d_min: float = 0.01
    max_pairs: int = 32

    def constraints(self, task: str) -> ClearanceConstraints:
        """The QP's rows of this section, for the pairs of the task ``task``."""
        return ClearanceConstraints(task, self.k1, self.k2, self.d_min, int(self.max_pairs))


@dc.dataclass
class SelfCollision:
    """Pairs of the robot's own links (not adjacent: Drake filters those),
    but for the ``allowed`` pairs of body names."""

    enabled: bool = False
    allowed: list[list[str]] = dc.field(default_factory=list)


@dc.dataclass
class MovingModel:
    """A world model moved kinematically: the directives' frame ``frame``
    (an ``add_frame`` on the world; the models welded to it move with it)
    has its origin follow ``path`` from where the directive puts it."""

    frame: str = dc.field(default="", metadata=REQUIRED)
    path: PathConfig = dc.field(default_factory=Static)


@dc.dataclass
class WholeBodyObstacles:
    """What every collision geometry of the robot avoids (root node only;
    the model needs collision geometry): ``balls``, with ``world`` the
    collision geometry of the models the file's ``directives`` place, with
    ``self_collision.enabled`` its own non-adjacent links; ``moving``:
    world models that follow a path. Each pair within ``activation`` (m)
    is a leaf with the barrier exp(a / (b (d/L)^b)) on its distance d,
    approach-only, L = length_scale (m); a ball moving at speed u is
    paired from activation + lookahead u (lookahead in s); ``clearance``
    adds the QP's hard clearance rows."""

    name: str = dc.field(default="", metadata=REQUIRED)
    node: str = dc.field(default="", metadata=REQUIRED)
    balls: list[MovingBall] = dc.field(default_factory=list)
    world: bool = True
    self_collision: SelfCollision = dc.field(default_factory=SelfCollision)
    moving: list[MovingModel] = dc.field(default_factory=list)
    activation: float = 0.2
    lookahead: float = LOOKAHEAD
    a: float = 1.0
    b: float = 3.0
    weight: float = 1.0
    length_scale: float = 1.0
    clearance: ClearanceConfig = dc.field(default_factory=ClearanceConfig)


TaskConfig = (SpringDamper | JointPosture | JointLimitBarrier | SphereAttractor | SphereDamping
              | SphereObstacles | EuclideanAttractor | OrientationAttractor | DistanceBarrier
              | BallObstacles | WholeBodyObstacles | LearnedDs)


@dc.dataclass
class TreeConfig:
    root: str = "q"
    """Name of the root node, the robot's configuration space."""
    nodes: list[NodeConfig] = dc.field(default_factory=list)
    tasks: list[TaskConfig] = dc.field(default_factory=list)


def tag(value) -> str:
    """The YAML tag of a map, manifold or task config: its class name."""
    return type(value).__name__
