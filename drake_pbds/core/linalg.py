"""Small dense linear algebra: 3-vectors, the normal equations of the
tree's weighted least squares (paper Eq. 3 and 8) and the SPD solve of a
node's equations. The in-place writers check sizes first: numba does not
check indices (a mismatch is a ValueError, as numpy would raise)."""

import math

import numpy as np

from drake_pbds.core.compiled import compiled, kernel

TINY = 1e-9
"""Norm below which a direction (a unit vector, sin theta) is undefined:
the distances and charts floor it or give it no gradient."""

RCOND = 1e-10
"""Reciprocal condition number below which a node's A is treated as
singular (its pseudo-inverse drops eigenvalues below RCOND * max)."""


@kernel
def cross(a, b):
    """a x b for two 3-vectors (``np.cross`` costs ~20 us per call)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


@kernel
def mv3(M, v):
    """M v for a 3x3 M (numba's @ needs scipy's BLAS)."""
    return np.array([M[0, 0] * v[0] + M[0, 1] * v[1] + M[0, 2] * v[2],
                     M[1, 0] * v[0] + M[1, 1] * v[1] + M[1, 2] * v[2],
                     M[2, 0] * v[0] + M[2, 1] * v[1] + M[2, 2] * v[2]])


@kernel
def dot3(a, b):
    """a . b for two 3-vectors, summed in index order."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@kernel
def norm3(w):
    """|w| of a 3-vector."""
    return math.sqrt(dot3(w, w))


@kernel
def all_are(sizes, n):
    """Whether every number of the tuple ``sizes`` is ``n``."""
    for size in sizes:
        if size != n:
            return False
    return True


@kernel
def total(a):
    """The sum of an array's numbers, in memory order."""
    s = 0.0
    for x in a.flat:
        s += x
    return s


@kernel
def normal_equations(A, B, J, W, b):
    """A += J^T W J and B += J^T W b, in place: one task's term of its
    node's normal equations (paper Eq. 8), W given by its diagonal."""
    m, n = J.shape
    if not (all_are((A.shape[0], A.shape[1], B.size), n) and all_are((W.size, b.size), m)):
        raise ValueError("normal_equations: the sizes of A, B, W and b do not match J's shape")
    for r in range(m):
        w = W[r]
        wb = w * b[r]
        for i in range(n):
            wji = w * J[r, i]
            B[i] += J[r, i] * wb
            for j in range(n):
                A[i, j] += wji * J[r, j]


@kernel
def add_diagonal(A, B, W, b, sign):
    """:func:`normal_equations` for J = sign I (sign +-1), by its diagonal:
    A_ii += W_i and B_i += sign W_i b_i, in place."""
    n = W.shape[0]
    if not all_are((A.shape[0], A.shape[1], B.size, b.size), n):
        raise ValueError("add_diagonal: the sizes of A, B and b do not match W's")
    for i in range(n):
        A[i, i] += W[i]
        B[i] += sign * (W[i] * b[i])


@kernel
def pullback(A, B, J, Ac, Bc, jdv):
    """A += J^T Ac J and B += J^T (Bc - Ac jdv), in place: a child's normal
    equations brought to its parent through the edge map (J, Jdot*v), the
    chain rule of the pullback (paper Eq. 3 and 8 on a tree)."""
    m, n = J.shape
    if not (all_are((A.shape[0], A.shape[1], B.size), n)
            and all_are((Ac.shape[0], Ac.shape[1], Bc.size, jdv.size), m)):
        raise ValueError("pullback: the sizes of A, B, Ac, Bc and jdv do not match J's shape")
    r = Bc.copy()
    for i in range(m):
        for k in range(m):
            r[i] -= Ac[i, k] * jdv[k]
    AJ = np.zeros((m, n))
    for i in range(m):
        for k in range(m):
            a = Ac[i, k]
            for j in range(n):
                AJ[i, j] += a * J[k, j]
    for i in range(n):
        for k in range(m):
            jki = J[k, i]
            B[i] += jki * r[k]
            for j in range(n):
                A[i, j] += jki * AJ[k, j]


@kernel
def cholesky_inverse(A):
    """``(L^-1, ok)`` of the Cholesky factor L of symmetric A (A = L L^T,
    A^-1 = L^-T L^-1); not ok when a pivot is not positive."""
    n = A.shape[0]
    L = np.zeros((n, n))
    Li = np.zeros((n, n))  # L^-1, lower triangular
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return Li, False
        L[j, j] = math.sqrt(s)
        for i in range(j + 1, n):
            t = A[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / L[j, j]
    for j in range(n):
        Li[j, j] = 1.0 / L[j, j]
        for i in range(j + 1, n):
            t = 0.0
            for k in range(j, i):
                t -= L[i, k] * Li[k, j]
            Li[i, j] = t / L[i, i]
    return Li, True


@kernel
def spd_solve(A, B, rcond):
    """``(A^-1 B, ok)`` for symmetric A by its Cholesky factor
    (:func:`cholesky_inverse`): ok when every pivot is positive and
    0 < tr(A) tr(A^-1) < 1 / rcond (that bound lies between cond(A) and
    n^2 cond(A)); otherwise the caller takes the pseudo-inverse."""
    n = A.shape[0]
    Li, ok = cholesky_inverse(A)
    if not ok:
        return np.zeros(n), False
    trace_a = trace_inv = 0.0
    for i in range(n):
        trace_a += A[i, i]
        for k in range(n):
            trace_inv += Li[k, i] * Li[k, i]
    if not 0.0 < trace_a * trace_inv < 1.0 / rcond:
        return np.zeros(n), False
    y = np.zeros(n)  # L^-1 B, then L^-T y
    for i in range(n):
        for k in range(i + 1):
            y[i] += Li[i, k] * B[k]
    x = np.zeros(n)
    for i in range(n):
        for k in range(i, n):
            x[i] += Li[k, i] * y[k]
    return x, True


def tangent_basis(d: np.ndarray):
    """An orthonormal pair (e1, e2) perpendicular to the unit vector d."""
    helper = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    e1 = cross(d, helper)
    e1 /= np.linalg.norm(e1)
    return e1, cross(d, e1)


def as_rotation(R, who: str, what: str = "rotation") -> np.ndarray:
    """A 3x3 rotation matrix from a 3x3 array or a pydrake RotationMatrix
    (anything with ``matrix()``); ValueError naming ``who`` and ``what`` when
    it is not one (R R^T = I to 1e-9, det R = +1)."""
    M = R.matrix() if hasattr(R, "matrix") else R
    try:
        M = np.asarray(M, dtype=float).reshape(3, 3)
    except (TypeError, ValueError):
        raise ValueError(f"{who}: {what} must be a 3x3 rotation matrix, got {R!r}") from None
    if not (np.all(np.isfinite(M)) and np.allclose(M @ M.T, np.eye(3), atol=1e-9)
            and np.linalg.det(M) > 0.0):
        raise ValueError(f"{who}: {what} is not a rotation matrix (orthonormal, det +1): "
                         f"{M.tolist()!r}")
    return M


@kernel
def matvec(J, x):
    """J x, each row summed in index order from 0."""
    m, n = J.shape
    y = np.zeros(m)
    for i in range(m):
        for j in range(n):
            y[i] += J[i, j] * x[j]
    return y


def add_terms(A, B, J, W, b) -> None:
    """A += J^T W J and B += J^T W b, in place, for a task's terms: W a
    vector (its diagonal: :func:`normal_equations`, compiled) or a matrix."""
    if W.ndim == 1:
        compiled(normal_equations)(A, B, J, W, b)
        return
    JW = J.T @ W
    A += JW @ J
    B += JW @ b
