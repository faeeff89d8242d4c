"""The leaf tasks on R^n (paper Table 1, Euclidean rows): the
spring-damper (:class:`SpringDamper`, and on the joints
:class:`JointPosture`), the orientation attractor on vec(R) and the point
attractor :class:`EuclideanAttractor`. The spring-damper's b is one kernel
(:func:`spring_damper`, Eq. 1-2 pulled back, Eq. 3), its accumulate that
kernel and its sum into the node's normal equations (Eq. 8) in one
compiled call."""

from __future__ import annotations

import dataclasses as dc

import numpy as np

from drake_pbds.core.compiled import compiled, kernel
from drake_pbds.core.linalg import as_rotation, matvec, normal_equations
from drake_pbds.core.task_maps import Identity
from drake_pbds.core.tasks import Task, non_negative, positive


@kernel
def spring_damper(y, J, jdv, xd, target, stiffness, damping):
    """b of :class:`SpringDamper`: ydd_desired - Jdot*v = -k (y - target)
    - d J xd - Jdot*v."""
    yd = matvec(J, xd)
    b = np.empty(y.shape[0])
    for i in range(y.shape[0]):
        b[i] = -stiffness * (y[i] - target[i]) - damping * yd[i] - jdv[i]
    return b


@kernel
def spring_damper_into(A, B, y, J, jdv, xd, target, stiffness, damping, weights):
    """A += J^T W J and B += J^T W b with W = diag(``weights``) and b of
    :func:`spring_damper`, in place."""
    normal_equations(A, B, J, weights, spring_damper(y, J, jdv, xd, target, stiffness, damping))


@dc.dataclass(frozen=True)
class GainParameters:
    stiffness: float
    damping: float
    weight: float
    target: np.ndarray
    weights: np.ndarray  # the weight per coordinate (diagonal W)


class SpringDamper(Task):
    """Euclidean leaf: H = I, phi = k |y - y*|^2 / 2, D = d I, W = w I.

    Holds the end effector on the sphere (map: surface distance), aligns the
    tool axis, and regularizes the joints (map: identity, y* = posture).
    Parameters: ``stiffness``, ``damping``, ``weight``, ``target``.
    """

    parameter_names = ("stiffness", "damping", "weight", "target")

    def __init__(self, task_map, stiffness: float, damping: float, weight: float = 1.0,
                 target=None, name: str = "spring_damper"):
        if not task_map.codomain.is_euclidean:
            raise ValueError(f"{name}: codomain must be Euclidean, got {task_map.codomain}")
        self.map, self.name = task_map, name
        self._m = task_map.codomain.dim
        self._rhs, self._into = compiled(spring_damper), compiled(spring_damper_into)
        self.defaults = self._make(stiffness, damping, weight,
                                   np.zeros(self._m) if target is None else target)

    def _make(self, stiffness, damping, weight, target) -> GainParameters:
        non_negative(self.name, stiffness=stiffness, damping=damping)
        positive(self.name, weight=weight)
        target = np.asarray(target, float).reshape(-1)
        if target.size != self._m or not np.all(np.isfinite(target)):
            raise ValueError(f"{self.name}: target must be {self._m} finite numbers, "
                             f"got {target!r}")
        return GainParameters(float(stiffness), float(damping), float(weight), target,
                              np.full(self._m, float(weight)))

    def terms(self, state, p: GainParameters | None = None):
        p = self.defaults if p is None else p
        y, J, jdv, _ = self.map.evaluate(state)
        return J, p.weights, self._rhs(y, J, jdv, state.xd, p.target, p.stiffness, p.damping)

    def accumulate(self, A, B, state, p: GainParameters | None = None):
        """A += J^T W J, B += J^T W b of :meth:`terms`, in one compiled call."""
        p = self.defaults if p is None else p
        y, J, jdv, _ = self.map.evaluate(state)
        self._into(A, B, y, J, jdv, state.xd, p.target, p.stiffness, p.damping, p.weights)

    def energy(self, state, p: GainParameters | None = None):
        p = self.defaults if p is None else p
        y, J, _, _ = self.map.evaluate(state)
        yd = J @ state.xd
        e = y - p.target
        return p.weight * 0.5 * (yd @ yd + p.stiffness * (e @ e))


class JointPosture(SpringDamper):
    """The joints' spring-damper toward a posture: :class:`SpringDamper` on
    the identity map of the configuration space ``root`` (a Euclidean
    manifold), y* = ``target`` (rad). The regularizer that makes the root's
    A full rank; with stiffness 0 it is a joint damping alone.
    Parameters: ``stiffness``, ``damping``, ``weight``, ``target``.
    """

    def __init__(self, root, target, stiffness: float = 1.0, damping: float = 5.0,
                 weight: float = 1.0, name: str = "posture"):
        super().__init__(Identity(root), stiffness, damping, weight, target, name)


def rotation_error_angle(R, R_target) -> float:
    """The angle (rad, in [0, pi]) of the rotation R_target^T R, from its
    skew part and its trace by atan2: accurate near 0 and near pi (unlike
    arccos((tr - 1) / 2)). Either may be a 3x3 array or a RotationMatrix."""
    E = as_rotation(R_target, "rotation_error_angle", "R_target").T @ \
        as_rotation(R, "rotation_error_angle", "R")
    s = np.linalg.norm([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]])  # 2 sin
    return float(np.arctan2(0.5 * s, 0.5 * (np.trace(E) - 1.0)))


class OrientationAttractor(SpringDamper):
    """Orientation attractor: the spring-damper of :class:`SpringDamper` on
    y = vec(R) in R^9 (map: :class:`~drake_pbds.core.robot.FrameRotation`)
    toward vec(R*), R* = ``target``.

    H = I, phi = k |R - R*|_F^2 / 2 = 2k (1 - cos theta) with theta the
    angle of R*^T R (:func:`rotation_error_angle`), D = d I, W = w I, so
    ydd = -k (y - vec R*) - d yd. phi is smooth everywhere on SO(3) (no
    chart, no cone); near the target it is k theta^2, and |yd|^2 / 2 =
    |omega|^2, so the angle follows theta_dd = -k theta - d theta_d
    (natural frequency sqrt(k), damping ratio d / (2 sqrt(k))). Its other
    critical points are exactly the rotations at theta = pi from the target
    (its maxima, one per rotation axis up to sign: a projective plane of
    them): no smooth potential on SO(3) has a single critical point, so a
    start there (measure zero) stays unless disturbed.
    Parameters: ``target`` (3x3 rotation matrix or RotationMatrix; the
    resolved ``target`` is vec(R*), the columns stacked), ``stiffness``,
    ``damping``, ``weight``.
    """

    def __init__(self, task_map, target, stiffness: float, damping: float = 0.0,
                 weight: float = 1.0, name: str = "orientation_attractor"):
        if task_map.codomain.dim != 9:
            raise ValueError(f"{name}: the map must give vec(R) in R^9 (FrameRotation), "
                             f"got codomain {task_map.codomain}")
        super().__init__(task_map, stiffness, damping, weight, target, name)

    def _make(self, stiffness, damping, weight, target) -> GainParameters:
        if not hasattr(target, "matrix") and np.ndim(target) == 1 and np.size(target) == 9:
            target = np.reshape(target, (3, 3)).T  # vec(R*), as the parameters hold it
        R = as_rotation(target, self.name, "target")
        return super()._make(stiffness, damping, weight, R.T.reshape(9))


@dc.dataclass(frozen=True)
class EuclideanAttractorParameters:
    goal: np.ndarray
    stiffness: float
    damping: float
    weight: float
    weights: np.ndarray  # the weight per coordinate (diagonal W)


ATTRACTOR_POTENTIALS = ("soft_norm", "quadratic")


class EuclideanAttractor(Task):
    """Point attractor on R^n (the codomain of ``task_map``: e.g.
    Identity(Euclidean(3)) on an R^3 node, or a
    :class:`~drake_pbds.core.robot.BodyPoint`), e = y - goal.

    H = I, D = d I, W = w I, ydd = -grad phi(e) - d yd, with ``potential``:

    - ``"quadratic"``: phi = k |e|^2 / 2, grad = k e: a linear spring, whose
      pull (and so the approach speed) grows with the distance;
    - ``"soft_norm"`` (default): phi = k l^2 (sqrt(1 + |e|^2 / l^2) - 1),
      grad = k e / sqrt(1 + |e|^2 / l^2), l = ``length_scale``: smooth
      everywhere, k |e|^2 / 2 near the goal (|e| << l), and |grad| < k l
      everywhere, so from afar the point approaches at a bounded speed
      (~ k l / d with damping d) instead of one growing with the distance.

    Use ``"soft_norm"`` for goals that may be far (reaching), ``"quadratic"``
    for a spring whose force should grow with the error (holding a point).
    Parameters: ``goal``, ``stiffness``, ``damping``, ``weight``.
    """

    parameter_names = ("goal", "stiffness", "damping", "weight")

    def __init__(self, task_map, goal, stiffness: float, damping: float = 0.0,
                 weight: float = 1.0, potential: str = "soft_norm", length_scale: float = 0.1,
                 name: str = "euclidean_attractor"):
        if not task_map.codomain.is_euclidean:
            raise ValueError(f"{name}: codomain must be Euclidean, got {task_map.codomain}")
        if potential not in ATTRACTOR_POTENTIALS:
            raise ValueError(f"{name}: potential must be one of {list(ATTRACTOR_POTENTIALS)}, "
                             f"got {potential!r}")
        positive(name, length_scale=length_scale)
        self.map, self.name, self.potential = task_map, name, potential
        self.length_scale = float(length_scale)
        self._m = task_map.codomain.dim
        self.defaults = self._make(goal, stiffness, damping, weight)

    def _make(self, goal, stiffness, damping, weight) -> EuclideanAttractorParameters:
        positive(self.name, stiffness=stiffness, weight=weight)
        non_negative(self.name, damping=damping)
        goal = np.asarray(goal, float).reshape(-1)
        if goal.size != self._m or not np.all(np.isfinite(goal)):
            raise ValueError(f"{self.name}: goal must be {self._m} finite numbers, got {goal!r}")
        return EuclideanAttractorParameters(goal, float(stiffness), float(damping),
                                            float(weight), np.full(self._m, float(weight)))

    def gradient(self, e: np.ndarray, stiffness: float) -> np.ndarray:
        """grad phi at the error e."""
        if self.potential == "quadratic":
            return stiffness * e
        return stiffness * e / np.sqrt(1.0 + (e @ e) / self.length_scale ** 2)

    def potential_energy(self, e: np.ndarray, stiffness: float) -> float:
        """phi at the error e."""
        if self.potential == "quadratic":
            return 0.5 * stiffness * (e @ e)
        l2 = self.length_scale ** 2
        # l^2 (sqrt(1 + s) - 1) = l^2 s / (sqrt(1 + s) + 1): no cancellation at small s
        s = (e @ e) / l2
        return stiffness * l2 * s / (np.sqrt(1.0 + s) + 1.0)

    def terms(self, state, p: EuclideanAttractorParameters | None = None):
        p = self.defaults if p is None else p
        y, J, jdv, _ = self.map.evaluate(state)
        yd = J @ state.xd
        return J, p.weights, -self.gradient(y - p.goal, p.stiffness) - p.damping * yd - jdv

    def energy(self, state, p: EuclideanAttractorParameters | None = None):
        p = self.defaults if p is None else p
        y, J, _, _ = self.map.evaluate(state)
        yd = J @ state.xd
        return p.weight * (0.5 * (yd @ yd) + self.potential_energy(y - p.goal, p.stiffness))

