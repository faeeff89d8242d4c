"""A motion learned from demonstrations as a leaf task: the LPV-DS vector
field and its certificate (:class:`LpvDs`), and the second-order leaf that
follows it (:class:`LearnedDs`).

The field (Figueroa & Billard, CoRL 2018, Eq. 4-5), in the model's own
coordinates x (the attractor at the origin)::

    f(x) = sum_k gamma_k(x) A_k x,
    gamma_k(x) = pi_k N(x | mu_k, Sigma_k) / sum_j pi_j N(x | mu_j, Sigma_j)

The certificate: P = P^T > 0 and A_k^T P + P A_k <= -margin I for every k.
Then V = x^T P x decreases along f, dV/dt = sum_k gamma_k x^T (A_k^T P +
P A_k) x <= -margin |x|^2 (the gammas are convex weights), and V is radially
unbounded: the origin is globally asymptotically stable. :class:`LpvDs`
checks it (eigenvalues, with the margin) when it is built and refuses a
field that fails, so that no uncertified field is ever evaluated. How the
parameters are fitted is the learning layer's (:mod:`drake_pbds.learning`);
this module only holds the field.

The leaf (docs/learning.md has the derivation) turns the first-order field
into the second-order DS the tree pulls back (paper Eq. 1-3), in metres on
its leaf manifold R^m: u = E^T (y - o) for a node point y (E: m orthonormal
columns, o: where the attractor is placed), z = u / s in model units
(s: metres per model unit) and

    udd = -d (ud - f_s(u)),   f_s(u) = c s f(u / s)

with damping d > 0 (D = d I) and a time scale c (``speed``). The velocity
error e = ud - f_s(u) obeys ed = -d e - Df_s ud: for d large against the
field's Jacobian the velocity follows the certified field, and
W = V + |e|^2 / 2 decreases (the bound on d is in docs/learning.md).
"""

from __future__ import annotations

import dataclasses as dc
import math

import numpy as np

from drake_pbds.core.compiled import compiled, kernel
from drake_pbds.core.linalg import matvec, normal_equations
from drake_pbds.core.tasks import Task, positive

CERTIFICATE_MARGIN = 1e-3  # A_k^T P + P A_k <= -margin I, in model units (data scaled to ~1)


def certificate(A: np.ndarray, P: np.ndarray) -> dict:
    """The Lyapunov certificate's figures: P's smallest eigenvalue and, per
    component k, the largest eigenvalue of A_k^T P + P A_k."""
    P = np.asarray(P, float)
    sym = [np.linalg.eigvalsh(a.T @ P + P @ a).max() for a in np.asarray(A, float)]
    return {"p_min_eigenvalue": float(np.linalg.eigvalsh(0.5 * (P + P.T)).min()),
            "lyapunov_max_eigenvalues": [float(e) for e in sym]}


def certified(figures: dict, margin: float = CERTIFICATE_MARGIN) -> str | None:
    """None if the figures of :func:`certificate` pass with ``margin``, else
    what fails."""
    if not figures["p_min_eigenvalue"] >= margin:
        return f"P is not positive definite (smallest eigenvalue {figures['p_min_eigenvalue']:.3g}" \
               f" < {margin:g})"
    worst = max(figures["lyapunov_max_eigenvalues"])
    if not worst <= -margin:
        k = int(np.argmax(figures["lyapunov_max_eigenvalues"]))
        return f"A_{k}^T P + P A_{k} is not negative definite (largest eigenvalue {worst:.3g} " \
               f"> -{margin:g})"
    return None


@kernel
def mahalanobis_squared(x, means, whiten):
    """|L_k^-1 (x_i - mu_k)|^2, (N, K), for points x (N, n), means (K, n)
    and the inverse Cholesky factors L_k^-1 (K, n, n) of the covariances:
    the Gaussians' exponent (the mixture's fit and its weights share it)."""
    N, n = x.shape
    K = means.shape[0]
    out = np.empty((N, K))
    d = np.empty(n)
    for i in range(N):
        for k in range(K):
            for j in range(n):
                d[j] = x[i, j] - means[k, j]
            total = 0.0
            for a in range(n):
                w = 0.0
                for b in range(a + 1):  # L^-1 is lower triangular
                    w += whiten[k, a, b] * d[b]
                total += w * w
            out[i, k] = total
    return out


@kernel
def lpv_gammas(x, log_weight, means, whiten):
    """The mixing weights gamma_k(x_i), (N, K): a softmax of the components'
    log-densities log pi_k N(x_i | mu_k, Sigma_k) (no underflow far away)."""
    log = -0.5 * mahalanobis_squared(x, means, whiten)
    N, K = log.shape
    for i in range(N):
        top = -np.inf
        for k in range(K):
            log[i, k] += log_weight[k]
            if log[i, k] > top:  # max(), spelt out: the same NaN rule compiled and not
                top = log[i, k]
        total = 0.0
        for k in range(K):
            log[i, k] = math.exp(log[i, k] - top)
            total += log[i, k]
        for k in range(K):
            log[i, k] /= total
    return log


@kernel
def lpv_velocity(x, log_weight, means, whiten, A):
    """f(x_i) = sum_k gamma_k(x_i) A_k x_i, (N, n)."""
    g = lpv_gammas(x, log_weight, means, whiten)
    N, n = x.shape
    f = np.zeros((N, n))
    for i in range(N):
        for k in range(A.shape[0]):
            for a in range(n):
                s = 0.0
                for b in range(n):
                    s += A[k, a, b] * x[i, b]
                f[i, a] += g[i, k] * s
    return f


class LpvDs:
    """The LPV-DS field f(x) = sum_k gamma_k(x) A_k x (module docstring), in
    model units, with its certificate checked: ValueError if any parameter
    is malformed or the certificate fails (the field is refused).

    ``priors`` (K,), ``means`` (K, n), ``covariances`` (K, n, n), ``A``
    (K, n, n), ``P`` (n, n)."""

    def __init__(self, priors, means, covariances, A, P, margin: float = CERTIFICATE_MARGIN):
        self.priors = np.asarray(priors, float).reshape(-1)
        self.means = np.ascontiguousarray(means, float)
        self.covariances = np.asarray(covariances, float)
        self.A, self.P = np.ascontiguousarray(A, float), np.asarray(P, float)
        k, n = self.means.shape if self.means.ndim == 2 else (0, 0)
        shapes = {"priors": (self.priors, (k,)), "covariances": (self.covariances, (k, n, n)),
                  "A": (self.A, (k, n, n)), "P": (self.P, (n, n))}
        if k < 1 or n < 1:
            raise ValueError(f"LpvDs: means must be (K, n) with K, n >= 1, got shape "
                             f"{self.means.shape}")
        for key, (value, shape) in shapes.items():
            if value.shape != shape or not np.all(np.isfinite(value)):
                raise ValueError(f"LpvDs: {key} must be finite of shape {shape}, got "
                                 f"{value.shape}")
        if not np.all(self.priors > 0):
            raise ValueError(f"LpvDs: priors must be positive, got {self.priors.tolist()}")
        self.dim, self.components = n, k
        try:  # gamma's log-densities from the inverse Cholesky factors
            chol = np.linalg.cholesky(self.covariances)
        except np.linalg.LinAlgError:
            raise ValueError("LpvDs: every covariance must be positive definite") from None
        self._whiten = np.ascontiguousarray(np.linalg.inv(chol))  # L^-1, lower triangular
        self._gammas, self._velocity = compiled(lpv_gammas), compiled(lpv_velocity)
        self._log_weight = np.log(self.priors / self.priors.sum()) \
            - np.log(np.abs(np.diagonal(chol, axis1=1, axis2=2))).sum(axis=1)
        self.margin = float(margin)
        self.certificate = certificate(self.A, self.P)
        failure = certified(self.certificate, self.margin)
        if failure is not None:
            raise ValueError(f"LpvDs: the stability certificate fails: {failure}; the model "
                             "is refused")

    def gammas(self, x: np.ndarray) -> np.ndarray:
        """The mixing weights (N, K) at points x (N, n) (:func:`lpv_gammas`)."""
        return self._gammas(np.ascontiguousarray(x, float), self._log_weight, self.means,
                            self._whiten)

    def velocity(self, x: np.ndarray) -> np.ndarray:
        """f at x: one point (n,) or many (N, n) (:func:`lpv_velocity`)."""
        x = np.asarray(x, float)
        f = self._velocity(np.ascontiguousarray(x.reshape(-1, self.dim)), self._log_weight,
                           self.means, self._whiten, self.A)
        return f if x.ndim == 2 else f[0]

    def lyapunov(self, x: np.ndarray) -> np.ndarray:
        """V = x^T P x at points x (N, n)."""
        return np.einsum("ni,ij,nj->n", x, self.P, x)


@kernel
def learned_ds_terms(y, J, jdv, xd, origin, axes, scale, speed, damping, log_weight, means,
                     whiten, A):
    """(J_u, b) of :class:`LearnedDs`: J_u = E^T J and b = -d (J_u xd -
    c s f(u / s)) - E^T Jdot*v at u = E^T (y - o) (f: :func:`lpv_velocity`)."""
    n, m = axes.shape
    Ju = np.zeros((m, J.shape[1]))
    z = np.zeros((1, m))
    tjdv = np.zeros(m)
    for a in range(m):
        for i in range(n):
            z[0, a] += axes[i, a] * (y[i] - origin[i]) / scale
            tjdv[a] += axes[i, a] * jdv[i]
            for j in range(J.shape[1]):
                Ju[a, j] += axes[i, a] * J[i, j]
    f = lpv_velocity(z, log_weight, means, whiten, A)
    ud = matvec(Ju, xd)
    b = np.empty(m)
    for a in range(m):
        b[a] = -damping * (ud[a] - speed * scale * f[0, a]) - tjdv[a]
    return Ju, b


@kernel
def learned_ds_into(AA, BB, y, J, jdv, xd, origin, axes, scale, speed, damping, weights,
                    log_weight, means, whiten, A):
    """AA += J_u^T W J_u and BB += J_u^T W b of :func:`learned_ds_terms`, in place."""
    Ju, b = learned_ds_terms(y, J, jdv, xd, origin, axes, scale, speed, damping, log_weight,
                             means, whiten, A)
    normal_equations(AA, BB, Ju, weights, b)


@dc.dataclass(frozen=True)
class LearnedDsParameters:
    damping: float
    weight: float
    speed: float
    weights: np.ndarray  # the weight per coordinate (diagonal W)


class LearnedDs(Task):
    """Leaf udd = -d (ud - f_s(u)) that follows a certified :class:`LpvDs`
    (module docstring), H = I, W = w I on R^m, m the field's dimension.

    ``task_map``: from the node to R^n (the node itself by default);
    ``origin`` (n,): where the field's attractor is placed; ``axes``
    (n, m) orthonormal columns, the plane (or space) the field is drawn in
    (None: the identity, n = m); ``scale``: metres per model unit;
    ``demonstrations``: what the field was learned from, in model units
    (figures only). Parameters: ``damping`` (1/s), ``weight``, ``speed`` (the time scale c).
    """

    parameter_names = ("damping", "weight", "speed")

    def __init__(self, task_map, ds: LpvDs, origin, axes=None, scale: float = 1.0,
                 damping: float = 50.0, weight: float = 1.0, speed: float = 1.0,
                 name: str = "learned_ds", demonstrations=()):
        if not task_map.codomain.is_euclidean:
            raise ValueError(f"{name}: codomain must be Euclidean, got {task_map.codomain}")
        if not isinstance(ds, LpvDs):
            raise ValueError(f"{name}: ds must be a certified LpvDs, got {type(ds).__name__}")
        n, m = task_map.codomain.dim, ds.dim
        E = np.eye(n) if axes is None else np.asarray(axes, float)
        if E.shape != (n, m) or not np.allclose(E.T @ E, np.eye(m), atol=1e-6):
            raise ValueError(f"{name}: axes must be {m} orthonormal columns in R^{n} (shape "
                             f"({n}, {m})), got shape {E.shape}")
        self.origin = np.asarray(origin, float).reshape(-1)
        if self.origin.shape != (n,) or not np.all(np.isfinite(self.origin)):
            raise ValueError(f"{name}: origin must be {n} finite numbers, got {origin!r}")
        positive(name, scale=scale)
        self.map, self.name, self.ds = task_map, name, ds
        self.axes, self.scale = np.ascontiguousarray(E), float(scale)
        self._terms, self._into = compiled(learned_ds_terms), compiled(learned_ds_into)
        self.demonstrations = [np.asarray(d, float) for d in demonstrations]
        self.defaults = self._make(damping, weight, speed)

    def _make(self, damping, weight, speed) -> LearnedDsParameters:
        positive(self.name, damping=damping, weight=weight, speed=speed)
        return LearnedDsParameters(float(damping), float(weight), float(speed),
                                   np.full(self.ds.dim, float(weight)))

    def leaf_point(self, y: np.ndarray) -> np.ndarray:
        """u = E^T (y - o), m, of a node point y (n,) or points (N, n)."""
        return (np.asarray(y, float) - self.origin) @ self.axes

    def world_point(self, u: np.ndarray) -> np.ndarray:
        """The node point o + E u of leaf coordinates u (m,) or (N, m)."""
        return self.origin + np.asarray(u, float) @ self.axes.T

    def field(self, u: np.ndarray, speed: float | None = None) -> np.ndarray:
        """f_s(u) = c s f(u / s), m/s, at leaf coordinates u (m,) or (N, m)."""
        c = self.defaults.speed if speed is None else speed
        return c * self.scale * self.ds.velocity(np.asarray(u, float) / self.scale)

    def _field_arrays(self):
        ds = self.ds
        return ds._log_weight, ds.means, ds._whiten, ds.A

    def terms(self, state, p: LearnedDsParameters | None = None):
        p = self.defaults if p is None else p
        y, J, jdv, _ = self.map.evaluate(state)
        Ju, b = self._terms(np.asarray(y, float), np.ascontiguousarray(J), jdv, state.xd,
                            self.origin, self.axes, self.scale, p.speed, p.damping,
                            *self._field_arrays())
        return Ju, p.weights, b

    def accumulate(self, A, B, state, p: LearnedDsParameters | None = None):
        """A += J_u^T W J_u, B += J_u^T W b of :meth:`terms`, in one compiled call."""
        p = self.defaults if p is None else p
        y, J, jdv, _ = self.map.evaluate(state)
        self._into(A, B, np.asarray(y, float), np.ascontiguousarray(J), jdv, state.xd,
                   self.origin, self.axes, self.scale, p.speed, p.damping, p.weights,
                   *self._field_arrays())

    def goal_distance(self, state) -> float:
        """|u|, m: the distance of the node's point, in the field's plane, to
        the attractor (the metrics' goal figure)."""
        return float(np.linalg.norm(self.leaf_point(self.map.evaluate(state)[0])))



SERIES_BELOW = 0.02  # rad: k(theta) and k'(theta) / sin(theta) by their series below this


def _log_ratios(theta: float, s: float, c: float) -> tuple[float, float, float]:
    """h = theta / sin, k = h' / sin and k' / sin at theta (series near 0,
    where the closed forms cancel)."""
    if theta < SERIES_BELOW:
        t2 = theta * theta
        return 1.0 + t2 / 6.0, 1.0 / 3.0 + 2.0 * t2 / 15.0, 4.0 / 15.0
    return theta / s, (s - theta * c) / s ** 3, theta / s ** 3 - 3.0 * c * (s - theta * c) / s ** 5


class SphereLogChart:
    """R^3 -> R^2: the log map at ``attractor`` (a direction from the
    sphere's centre) of the point's radial projection on the sphere, in
    metres along the surface: y = r theta w / |w| = r h(theta) w with
    u = (p - c) / |p - c|, w = E^T u (E: :func:`~drake_pbds.core.linalg.tangent_basis`
    at the attractor), theta = atan2(|w|, a . u) the geodesic angle and
    h = theta / sin(theta). A learned field on R^2 in this chart is a field
    on the sphere (less the attractor's antipode), certified there by the
    same V. Closed-form J and Jdot*v (finite-difference tested)."""

    def __init__(self, sphere, attractor):
        from drake_pbds.core.linalg import tangent_basis
        from drake_pbds.core.manifolds import Euclidean

        a = np.asarray(attractor, float).reshape(-1)
        if a.shape != (3,) or not np.linalg.norm(a) > 0:
            raise ValueError(f"SphereLogChart: attractor must be a non-zero 3-vector, got "
                             f"{attractor!r}")
        self.sphere, self.attractor = sphere, a / np.linalg.norm(a)
        self.basis = np.column_stack(tangent_basis(self.attractor))  # E (3, 2)
        self.domain, self.codomain = Euclidean(3), Euclidean(2)

    def point(self, y: np.ndarray) -> np.ndarray:
        """The sphere's point of chart coordinates y (2,) (the exp map)."""
        theta = np.linalg.norm(y) / self.sphere.radius
        d = self.basis @ (np.asarray(y, float) / max(np.linalg.norm(y), 1e-300))
        return self.sphere.center + self.sphere.radius * (np.cos(theta) * self.attractor
                                                          + np.sin(theta) * d)

    def evaluate(self, state, chart=None):
        a, E, r = self.attractor, self.basis, self.sphere.radius
        q, v = state.x - self.sphere.center, state.xd
        rho = np.linalg.norm(q)
        u = q / rho
        w, c = E.T @ u, a @ u
        s = np.linalg.norm(w)
        theta = np.arctan2(s, c)
        h, k, k2 = _log_ratios(theta, s, c)
        P = (np.eye(3) - np.outer(u, u)) / rho
        J = r * (k * c * np.outer(w, E @ w) - k * s * s * np.outer(w, a) + h * E.T) @ P
        ud = P @ v
        wd, cd = E.T @ ud, a @ ud
        alpha = k * (c * (w @ wd) - s * s * cd)  # = h-dot; y-dot = r (alpha w + h wd)
        udd = -(2.0 * ud * (u @ v) + u * (ud @ v)) / rho  # at pdd = 0
        wdd, cdd = E.T @ udd, a @ udd
        alpha_d = k2 * alpha ** 2 / k ** 2 + k * (cd * (w @ wd) + c * (wd @ wd + w @ wdd)
                                                   + 2.0 * c * cd ** 2 - s * s * cdd)
        jdv = r * (alpha_d * w + 2.0 * alpha * wd + h * wdd)
        return r * h * w, J, jdv, None
