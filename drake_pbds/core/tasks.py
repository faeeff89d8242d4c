"""Leaf tasks: second-order DS on the leaf manifolds (paper Eq. 1-2, Table 1).

Each task owns the map from its node to its leaf manifold and a DS

    ydd = -H^-1 grad(phi) - D yd - Gamma(y)(yd, yd)          (Eq. 1-2)

with metric H, potential phi and dissipation D, plus a weight metric W.
``terms(state, params=None)`` returns what the pullback (Eq. 3 and 8) needs:
``(J, W, b)`` with ``b = ydd_desired - Jdot yd``; ``W`` is a vector when the
weight metric is diagonal (most tasks: it avoids dense products).

``accumulate(A, B, state, params)`` adds the task's term of its node's
normal equations, A += J^T W J and B += J^T W b of ``terms``, into (A, B)
in place; the tree calls only it. This base class's accumulate sums what
``terms`` returns (:func:`~drake_pbds.core.linalg.add_terms`); the built-in
tasks have their own, one compiled call of the same formula (no J, W, b
reach Python). A subclass that defines ``terms`` and not ``accumulate``
gets this base's accumulate back (:meth:`Task.__init_subclass__`), so that
an inherited accumulate never sums other terms than the subclass's.

The tasks live with their families: :mod:`~drake_pbds.core.euclidean`
(spring-dampers, attractors on R^n), :mod:`~drake_pbds.core.sphere_tasks`
(S^2), :mod:`~drake_pbds.core.barrier` (distance barriers),
:mod:`~drake_pbds.core.joint_limits`, :mod:`~drake_pbds.core.whole_body`.

Parameters. What a user may change while the controller runs (goals,
obstacles, gains) is not held by the task: it is an argument of every
evaluation (None: the task's ``defaults``, its constructor's values);
``resolve(overrides)`` checks a mapping of new values (keys as in
``parameter_names``) and returns the object ``terms`` and ``energy`` take.
The PBDS block resolves what arrives on its ``task_parameters`` input, so a
task object is never mutated between steps.

``energy(state, params)`` is the task's weighted DS energy
``w (|yd|^2_H / 2 + phi)``, defined where W = w H; their sum never
increases along the pulled-back DS.
"""

from __future__ import annotations

import math
import operator

import numpy as np

from drake_pbds.core.linalg import add_terms


def _holds(value, compare) -> bool:
    """Whether ``value`` (a number or an array) is finite and ``compare(value,
    0)`` everywhere. A float, what most parameters are, skips numpy: these
    checks run on every control step that resolves new parameters."""
    if type(value) is float:
        return math.isfinite(value) and compare(value, 0.0)
    a = np.asarray(value)
    return bool(np.isfinite(a).all() and compare(a, 0).all())


def positive(who: str, **params) -> None:
    """ValueError naming ``who`` and the key unless every value is finite and > 0."""
    for key, value in params.items():
        if not _holds(value, operator.gt):
            raise ValueError(f"{who}: {key} must be positive, got {value!r}")


def non_negative(who: str, **params) -> None:
    """ValueError naming ``who`` and the key unless every value is finite and >= 0."""
    for key, value in params.items():
        if not _holds(value, operator.ge):
            raise ValueError(f"{who}: {key} must be non-negative, got {value!r}")


def center_velocities(who: str, velocities, k: int) -> np.ndarray:
    """(k, 3) velocities of k centres (None: at rest)."""
    if velocities is None:
        return np.zeros((k, 3))
    vel = np.asarray(velocities, float)
    if vel.size != 3 * k or not np.all(np.isfinite(vel)):
        raise ValueError(f"{who}: velocities must be one finite 3-vector per centre, "
                         f"got {velocities!r}")
    return vel.reshape(k, 3)


class Task:
    """Base of the leaf tasks: a name, a map, and parameters resolved from
    overrides (subclasses define ``_make(**values)``, which checks values and
    returns the parameter object, ``parameter_names`` and ``terms``)."""

    parameter_names: tuple = ()
    name: str
    defaults: object

    def __init_subclass__(cls, **kwargs):
        """A subclass that defines ``terms`` but not ``accumulate`` gets
        :meth:`Task.accumulate` (its own terms summed), not the accumulate
        of the class it derives from, which sums that class's terms."""
        super().__init_subclass__(**kwargs)
        if "terms" in vars(cls) and "accumulate" not in vars(cls):
            cls.accumulate = Task.accumulate

    def accumulate(self, A, B, state, p=None):
        """A += J^T W J and B += J^T W b of :meth:`terms`, in place."""
        add_terms(A, B, *self.terms(state, p))

    def resolve(self, overrides=None):
        """The parameter object for ``overrides`` (a mapping of some of
        ``parameter_names`` to new values) over the defaults; ValueError
        naming the task and the key for an unknown key or a bad value."""
        if not overrides:
            return self.defaults
        unknown = sorted(set(overrides) - set(self.parameter_names))
        if unknown:
            raise ValueError(f"task {self.name!r}: unknown parameter(s) {unknown} "
                             f"(it takes {', '.join(self.parameter_names)})")
        values = {key: getattr(self.defaults, key) for key in self.parameter_names}
        values.update(overrides)
        return self._make(**values)
