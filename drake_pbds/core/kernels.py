"""Compiled kernels (numba) for the per-step arithmetic of the tree's hottest
leaf tasks, maps and sums, and of the QP block, used when numba is installed
(the ``fast`` extra) and not turned off.

Each kernel is one task's (or one step of the QP block's) whole arithmetic
in one call: on a few numbers numpy's per-call overhead (~1 us per
operation) is most of the cost, and a task here is 5-20 operations. A
task's ``*_into`` kernel (its ``accumulate``) calls its kernel and adds the
result into its node's normal equations, so that nothing is returned to
Python. The numpy code of the object that uses a kernel (a task in
:mod:`drake_pbds.core.tasks`, a map, the sphere, the tree, the QP, the
observer) stays the reference and the fallback: it is what runs without
numba or with ``DRAKE_PBDS_KERNELS=numpy``, and ``tests/test_kernels.py``
pins each kernel to it on random inputs. Every kernel implements the
formula of its docstring. numba does not check indices: the kernels that
write into arrays they are given check the sizes first (ValueError, as
numpy would raise).

numba is imported on the first use of a kernel (building a tree, task,
map, sphere, QP or observer: each looks its kernels up once, when built),
never at import of the package; compiled code is cached on disk
(``cache=True``: next to this file, or numba's user-wide cache when that is
read-only; in memory only when neither is writable), so only the first
process compiles.
"""

from __future__ import annotations

import math
import os

import numpy as np

_compiled: dict = {}
_DISABLED = "numpy"  # DRAKE_PBDS_KERNELS=numpy: the numpy path everywhere
# the functions the kernels call (a kernel calls only compiled functions), compiled with them
_HELPERS = ("_cross", "_mv", "_nan_min3", "_all_are", "sphere_embedding", "geodesic_ratios")


def compiled(name: str):
    """The compiled kernel ``name`` of this module, or None: numba missing
    or broken, or turned off by DRAKE_PBDS_KERNELS=numpy (the numpy code
    then runs). Compiled code is cached on disk when numba finds a writable
    place (next to this file, else its user-wide cache), else kept in memory."""
    if os.environ.get("DRAKE_PBDS_KERNELS", "") == _DISABLED:
        return None
    if name not in _compiled:
        try:
            import numba
        except Exception:  # not installed, or an install that cannot load
            _compiled[name] = None
            return None
        for helper in _HELPERS:
            if not hasattr(globals()[helper], "py_func"):
                globals()[helper] = _jit(numba, globals()[helper])
        kernel = globals()[name]  # already compiled if it is a helper too
        _compiled[name] = kernel if hasattr(kernel, "py_func") else _jit(numba, kernel)
    return _compiled[name]


def _jit(numba, function):
    try:
        return numba.njit(cache=True)(function)
    except RuntimeError:  # "cannot cache ...: no locator available": nowhere to write
        return numba.njit(function)


def geodesic_barrier(vectors, points_T, offsets, rates_T, moving, scale, r, a_m, b, weight,
                     xd):
    """``(J, W, b)`` of :class:`~drake_pbds.core.tasks.SphereObstacles`:
    the geodesic distances y_i = r theta_i - offset_i of
    :meth:`~drake_pbds.core.task_maps.GeodesicDistances.at` (points moving
    at ``rates_T`` when ``moving``) and the approach-only barrier DS of
    :func:`~drake_pbds.core.tasks.approach_barrier_terms` on them.

    Per point g (c = g.u, theta = atan2(sin, c), dy/dc = -r / sin):
    J = (dy/dc) g^T E, ydot = J xd + (dy/dc) gdot.u, Jdot*v =
    (dy/dc) (cdd + c (r thetadot)^2 / r^2) with cdd including
    2 gdot.udot - |gdot|^2 c; W = w while ydot < 0; b = a_m/2 y^-(b+1)
    ydot^2 - Jdot*v (y floored at 1e-6)."""
    k = points_T.shape[1]
    J = np.empty((k, 2))
    W = np.empty(k)
    rhs = np.empty(k)
    for i in range(k):
        D = np.zeros(5)  # u, udot, udd0, E0, E1 dotted with g
        for row in range(5):
            for j in range(3):
                D[row] += vectors[row, j] * points_T[j, i]
        c, cd, cdd = D[0], D[1], D[2]
        sn = math.hypot(D[3], D[4]) / scale
        theta = math.atan2(sn, c)
        dydc = -r / sn if sn > 1e-9 else 0.0
        drift = 0.0
        if moving:
            ug = udg = gg = 0.0
            for j in range(3):
                ug += vectors[0, j] * rates_T[j, i]
                udg += vectors[1, j] * rates_T[j, i]
                gg += rates_T[j, i] * rates_T[j, i]
            cd += ug
            cdd += 2.0 * udg - gg * c
            drift = dydc * ug
        rate = cd * dydc
        jdv = dydc * (cdd + c * rate * rate / (r * r))
        J[i, 0] = dydc * D[3]
        J[i, 1] = dydc * D[4]
        yd = J[i, 0] * xd[0] + J[i, 1] * xd[1] + drift
        W[i] = weight if yd < 0.0 else 0.0
        y = max(r * theta - offsets[i], 1e-6)
        rhs[i] = 0.5 * a_m * y ** (-(b + 1.0)) * yd * yd - jdv
    return J, W, rhs


def joint_limit_barrier(x, xd, lower, upper, a_m, b, weight, floor):
    """``(W, b)`` of :class:`~drake_pbds.core.tasks.JointLimitBarrier` on
    y = [x - lower, upper - x] (J = [I; -I], Jdot = 0): W_i = w expm1(min(
    a_m / (b y_i^b), 20)) while ydot_i < 0, b_i = a_m/2 y_i^-(b+1) ydot_i^2
    (y floored at ``floor``, and at 1e-6 in b as barrier_acceleration does)."""
    n = x.shape[0]
    W = np.empty(2 * n)
    rhs = np.empty(2 * n)
    for i in range(2 * n):
        j = i % n
        if i < n:
            y, yd = x[j] - lower[j], xd[j]
        else:
            y, yd = upper[j] - x[j], -xd[j]
        y = max(y, floor)
        # (yd < 0) * w excess, as numpy: a NaN excess stays NaN
        W[i] = (1.0 if yd < 0.0 else 0.0) * (weight * math.expm1(min(a_m / b * y ** -b, 20.0)))
        rhs[i] = 0.5 * a_m * max(y, 1e-6) ** (-(b + 1.0)) * yd * yd
    return W, rhs


def tool_axis_alignment(R, p, center, J6, a6, xd):
    """``(y, J, Jdot_v)`` of :class:`~drake_pbds.core.robot.ToolAxisAlignment`,
    e = z + u with z = R[:, 2], u = (p - c) / |p - c|, from the frame's
    spatial Jacobian J6 = [Jw; Jv] and bias a6 = [aw; av]:
    J = -[z]x Jw + P Jv (P = (I - u u^T) / n, n = |p - c|),
    Jdot_v = aw x z + omega x (omega x z) + P av
    - (2 udot (u . pd) + u (udot . pd)) / n, udot = P pd."""
    nv = J6.shape[1]
    z = R[:, 2]
    w = p - center
    n = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    u = w / n
    V = np.zeros(6)  # [omega, pd] = J6 xd
    for i in range(6):
        for j in range(nv):
            V[i] += J6[i, j] * xd[j]
    omega, pd = V[:3], V[3:]
    P = (np.eye(3) - np.outer(u, u)) / n
    J = np.empty((3, nv))
    for j in range(nv):
        jw, jv = J6[:3, j], J6[3:, j]
        J[:, j] = _cross(jw, z) + _mv(P, jv)  # -[z]x jw = jw x z
    ud = _mv(P, pd)
    u_pd = u[0] * pd[0] + u[1] * pd[1] + u[2] * pd[2]
    ud_pd = ud[0] * pd[0] + ud[1] * pd[1] + ud[2] * pd[2]
    jdv = (_cross(a6[:3], z) + _cross(omega, _cross(omega, z)) + _mv(P, a6[3:])
           - (2.0 * u_pd * ud + ud_pd * u) / n)
    return z + u, J, jdv


def _all_are(sizes, n):
    """Whether every number of the tuple ``sizes`` is ``n``."""
    for size in sizes:
        if size != n:
            return False
    return True


def _nan_min3(a, b, c):
    """min(a, b, c), NaN if any is (Python's min skips a NaN after the first)."""
    if math.isnan(a) or math.isnan(b) or math.isnan(c):
        return math.nan
    return min(a, b, c)


def _cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def _mv(M, v):
    """M v for a 3x3 M (numba's @ needs scipy's BLAS)."""
    return np.array([M[0, 0] * v[0] + M[0, 1] * v[1] + M[0, 2] * v[2],
                     M[1, 0] * v[0] + M[1, 1] * v[1] + M[1, 2] * v[2],
                     M[2, 0] * v[0] + M[2, 1] * v[1] + M[2, 2] * v[2]])


def spd_solve(A, B, rcond):
    """``(A^-1 B, ok)`` for symmetric A by its Cholesky factor L (A = L L^T,
    A^-1 = L^-T L^-1), with :func:`~drake_pbds.core.tree.solve_psd`'s test
    of a well-conditioned A: ok when every pivot is positive and
    0 < tr(A) tr(A^-1) < 1 / rcond (that bound lies between cond(A) and
    n^2 cond(A)); otherwise the caller takes the pseudo-inverse."""
    n = A.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return np.zeros(n), False
        L[j, j] = math.sqrt(s)
        for i in range(j + 1, n):
            t = A[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / L[j, j]
    Li = np.zeros((n, n))  # L^-1, lower triangular
    for j in range(n):
        Li[j, j] = 1.0 / L[j, j]
        for i in range(j + 1, n):
            t = 0.0
            for k in range(j, i):
                t -= L[i, k] * Li[k, j]
            Li[i, j] = t / L[i, i]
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


def normal_equations(A, B, J, W, b):
    """A += J^T W J and B += J^T W b, in place: one task's term of its
    node's normal equations (Eq. 8), W given by its diagonal."""
    m, n = J.shape
    # numba does not check indices: sizes that do not match J's would write
    # past A and B (numpy raises)
    if not (_all_are((A.shape[0], A.shape[1], B.size), n) and _all_are((W.size, b.size), m)):
        raise ValueError("normal_equations: the sizes of A, B, W and b do not match J's shape")
    for r in range(m):
        w = W[r]
        wb = w * b[r]
        for i in range(n):
            wji = w * J[r, i]
            B[i] += J[r, i] * wb
            for j in range(n):
                A[i, j] += wji * J[r, j]


def pullback(A, B, J, Ac, Bc, jdv):
    """A += J^T Ac J and B += J^T (Bc - Ac jdv), in place: a child's normal
    equations brought to its parent through the edge map (J, Jdot*v)."""
    m, n = J.shape
    if not (_all_are((A.shape[0], A.shape[1], B.size), n)
            and _all_are((Ac.shape[0], Ac.shape[1], Bc.size, jdv.size), m)):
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


def spring_damper(y, J, jdv, xd, target, stiffness, damping):
    """b of :class:`~drake_pbds.core.tasks.SpringDamper`:
    ydd_desired - Jdot*v = -k (y - target) - d J xd - Jdot*v."""
    m, n = J.shape
    b = np.empty(m)
    for i in range(m):
        yd = 0.0
        for j in range(n):
            yd += J[i, j] * xd[j]
        b[i] = -stiffness * (y[i] - target[i]) - damping * yd - jdv[i]
    return b


# -- the S^2 node of the tree: its embedding, the retraction onto it, its tasks --
# (issue 18, "speed from structure": the numpy reference of each is in
# core/manifolds.py, core/task_maps.py and core/tasks.py)


def sphere_embedding(x, xd, sign):
    """``(F, scale)`` of :meth:`~drake_pbds.core.manifolds.Sphere.state` in
    the chart of sign s (north +1, south -1), with q = 1 / (1 + |x|^2):
    u = [2 q x, s (1 - 2 q)], E = du/dx = [2 q I - 4 q^2 x x^T; 4 s q^2 x^T],
    ud = E xd and udd0 = Edot xd = [4 qd xd + 2 qdd x, -2 s qdd] (qd, qdd
    the derivatives of q at xdd = 0); F = rows [u, ud, udd0, E^T], scale = 2 q."""
    x0, x1, v0, v1 = x[0], x[1], xd[0], xd[1]
    q = 1.0 / (1.0 + x0 * x0 + x1 * x1)
    sd = 2.0 * (x0 * v0 + x1 * v1)
    qq = q * q
    qd = -sd * qq
    qdd = -2.0 * (v0 * v0 + v1 * v1) * qq + 2.0 * sd * sd * qq * q
    f = 4.0 * qq
    F = np.empty((5, 3))
    F[0, 0], F[0, 1], F[0, 2] = 2.0 * x0 * q, 2.0 * x1 * q, sign * (1.0 - 2.0 * q)
    F[3, 0], F[3, 1], F[3, 2] = 2.0 * q - f * x0 * x0, -f * x0 * x1, sign * f * x0  # E^T
    F[4, 0], F[4, 1], F[4, 2] = -f * x0 * x1, 2.0 * q - f * x1 * x1, sign * f * x1
    for j in range(3):
        F[1, j] = F[3, j] * v0 + F[4, j] * v1
    F[2, 0], F[2, 1], F[2, 2] = 4.0 * v0 * qd + 2.0 * x0 * qdd, 4.0 * v1 * qd + 2.0 * x1 * qdd, \
        -2.0 * sign * qdd
    return F, 2.0 * q


def sphere_retraction(p, pd, center, chart):
    """``(x, xd, J, Jdot_v, chart, F, scale)``: the map of
    :class:`~drake_pbds.core.task_maps.SphereRetraction` and the state of
    its sphere at the value (:func:`sphere_embedding`), in one call. With
    w = p - c, n = |w| (floored at 1e-9), u = w / n, P = (I - u u^T) / n:
    ud = P pd, udd = -(2 ud (u.pd) + u (ud.pd)) / n (pdd = 0); in the chart
    of sign s (``chart`` -1: the chart of :meth:`Sphere.choose_chart`),
    a = 1 - s u3: x = u12 / a, Jc = [I / a | s u12 / a^2], J = Jc P,
    Jdot_v = udd12 / a - 2 ud12 adot / a^2 + u12 (2 adot^2 / a^3 - addot / a^2)
    and xd = J pd."""
    u = np.empty(3)
    for j in range(3):
        u[j] = p[j] - center[j]
    n = max(math.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]), 1e-9)
    u /= n
    up = u[0] * pd[0] + u[1] * pd[1] + u[2] * pd[2]
    ud = (pd - u * up) / n
    dp = ud[0] * pd[0] + ud[1] * pd[1] + ud[2] * pd[2]
    udd = (-2.0 * ud * up - u * dp) / n
    if chart < 0:
        chart = 0 if u[2] <= 0.0 else 1  # NORTH, SOUTH
    s = 1.0 if chart == 0 else -1.0
    ia = 1.0 / (1.0 - s * u[2])
    ad, add = -s * ud[2], -s * udd[2]
    k1 = -2.0 * ad * ia * ia
    k2 = -add * ia * ia + 2.0 * ad * ad * ia * ia * ia
    Jc = np.array([[ia, 0.0, s * u[0] * ia * ia], [0.0, ia, s * u[1] * ia * ia]])
    x = np.empty(2)
    jdv = np.empty(2)
    J = np.empty((2, 3))
    xd = np.zeros(2)
    for i in range(2):
        x[i] = u[i] * ia
        jdv[i] = udd[i] * ia + ud[i] * k1 + u[i] * k2
        g = Jc[i, 0] * u[0] + Jc[i, 1] * u[1] + Jc[i, 2] * u[2]  # (Jc u)_i
        for j in range(3):
            J[i, j] = (Jc[i, j] - g * u[j]) / n
            xd[i] += J[i, j] * pd[j]
    F, scale = sphere_embedding(x, xd, s)
    return x, xd, J, jdv, chart, F, scale


def geodesic_attractor(vectors, goal, r2, stiffness, damping, xd):
    """``(J, b)`` of :class:`~drake_pbds.core.tasks.SphereAttractor` on
    y = d^2 / 2 (:class:`~drake_pbds.core.task_maps.HalfSquaredGeodesicDistance`,
    r2 = r^2): with (c, cd, cdd, dc) = the rows of ``vectors`` dotted with
    the goal g, theta = atan2(|g x u|, c): J = -r^2 (theta / sin) dc^T,
    Jdot_v = r^2 (-(theta / sin) cdd + kappa cd^2) (:func:`geodesic_ratios`),
    J = 0 and Jdot_v = 0 at the antipode; b = -k - d J xd - Jdot_v."""
    D = np.zeros(5)  # c, cd, cdd, dc0, dc1
    for row in range(5):
        for j in range(3):
            D[row] += vectors[row, j] * goal[j]
    c, cd, cdd = D[0], D[1], D[2]
    gxu = _cross(goal, vectors[0])
    sn = math.sqrt(gxu[0] * gxu[0] + gxu[1] * gxu[1] + gxu[2] * gxu[2])
    theta = math.atan2(sn, c)
    J = np.zeros((1, 2))
    b = np.empty(1)
    if sn < 1e-9 and theta > 1.0:  # antipode
        b[0] = -stiffness
        return J, b
    ratio, kappa = geodesic_ratios(theta, c, sn)
    k = -r2 * ratio
    J[0, 0], J[0, 1] = k * D[3], k * D[4]
    yd = J[0, 0] * xd[0] + J[0, 1] * xd[1]
    b[0] = -stiffness - damping * yd - r2 * (-ratio * cdd + kappa * cd * cd)
    return J, b


def geodesic_ratios(theta, c, sn):
    """``(theta / sin theta, kappa)`` with kappa = (1 - theta cot theta) /
    sin^2 theta, for c = cos theta, sn = sin theta > 0: the factors of
    :class:`~drake_pbds.core.task_maps.HalfSquaredGeodesicDistance` (its
    numpy code calls this too), by their series (1 and 1/3 + 2 theta^2 / 15)
    near theta = 0."""
    ratio = 1.0 if theta < 1e-8 else theta / sn
    if theta < 1e-3:
        return ratio, 1.0 / 3.0 + 2.0 * theta * theta / 15.0
    return ratio, (1.0 - theta * c / sn) / (sn * sn)


def sphere_damping(x, xd, radius, damping, weight):
    """``(W, b)`` of :class:`~drake_pbds.core.tasks.SphereDamping`:
    W = w lambda^2 [1, 1] with lambda = 2 r / (1 + |x|^2) and
    b = -d xd - Gamma(xd, xd), Gamma(v, v) = 2 v (v . k x) - |v|^2 k x with
    k = -2 / (1 + |x|^2) (:meth:`~drake_pbds.core.manifolds.Sphere.christoffel`)."""
    s = 1.0 + x[0] * x[0] + x[1] * x[1]
    lam = 2.0 * radius / s
    k = -2.0 / s
    vs = k * (xd[0] * x[0] + xd[1] * x[1])
    vv = k * (xd[0] * xd[0] + xd[1] * xd[1])
    W = np.full(2, weight * (lam * lam))
    b = np.empty(2)
    for i in range(2):
        b[i] = -damping * xd[i] - (2.0 * xd[i] * vs - vv * x[i])
    return W, b



# -- a task's term of its node's normal equations, in one call ------------------
# (issue 18, "speed from structure": a task's ``accumulate``) Each ``*_into``
# kernel is its task's kernel above followed by the sum of its rows into the
# node's (A, B), so that no J, W, b reach Python: normal_equations for dense
# rows, add_diagonal for rows of +-I.

_HELPERS += ("normal_equations", "spring_damper", "geodesic_barrier", "joint_limit_barrier",
             "geodesic_attractor", "sphere_damping", "add_diagonal")


def add_diagonal(A, B, W, b, sign):
    """:func:`normal_equations` for J = sign I (sign +-1), by its diagonal:
    A_ii += W_i and B_i += sign W_i b_i, in place."""
    n = W.shape[0]
    if not _all_are((A.shape[0], A.shape[1], B.size, b.size), n):
        raise ValueError("add_diagonal: the sizes of A, B and b do not match W's")
    for i in range(n):
        A[i, i] += W[i]
        B[i] += sign * (W[i] * b[i])


def spring_damper_into(A, B, y, J, jdv, xd, target, stiffness, damping, weights):
    """A += J^T W J and B += J^T W b with W = diag(``weights``) and b of
    :func:`spring_damper`, in place."""
    normal_equations(A, B, J, weights, spring_damper(y, J, jdv, xd, target, stiffness, damping))


def geodesic_barrier_into(A, B, vectors, points_T, offsets, rates_T, moving, scale, r, a_m, b,
                          weight, xd):
    """A += J^T W J and B += J^T W b with (J, W, b) of
    :func:`geodesic_barrier`, in place."""
    J, W, rhs = geodesic_barrier(vectors, points_T, offsets, rates_T, moving, scale, r, a_m, b,
                                 weight, xd)
    normal_equations(A, B, J, W, rhs)


def joint_limit_barrier_into(A, B, x, xd, lower, upper, a_m, b, weight, floor):
    """A += J^T W J and B += J^T W b with (W, b) of
    :func:`joint_limit_barrier` and J = [I; -I], in place: by the diagonal,
    A_jj += W_lo,j + W_hi,j and B_j += W_lo,j b_lo,j - W_hi,j b_hi,j."""
    W, rhs = joint_limit_barrier(x, xd, lower, upper, a_m, b, weight, floor)
    n = x.shape[0]
    add_diagonal(A, B, W[:n], rhs[:n], 1.0)
    add_diagonal(A, B, W[n:], rhs[n:], -1.0)


def geodesic_attractor_into(A, B, vectors, goal, r2, stiffness, damping, xd, weights):
    """A += J^T W J and B += J^T W b with W = diag(``weights``) and (J, b)
    of :func:`geodesic_attractor`, in place."""
    J, rhs = geodesic_attractor(vectors, goal, r2, stiffness, damping, xd)
    normal_equations(A, B, J, weights, rhs)


def sphere_damping_into(A, B, x, xd, radius, damping, weight):
    """A += W and B += W b with (W, b) of :func:`sphere_damping` (J = I),
    in place."""
    W, rhs = sphere_damping(x, xd, radius, damping, weight)
    add_diagonal(A, B, W, rhs, 1.0)


# --- The QP block's per-step arithmetic (issue 18) ---------------------------
# InverseDynamicsQp's acceleration box, limit flags, terms and recovery,
# the disturbance observer's two steps and the QP block's check of its
# inputs, one call each; the numpy code in core/qp.py, core/observer.py and
# core/systems.py is the reference.
# What Drake copies at once is written into the caller's scratch arrays (a
# returned array costs ~0.5 us to box).

_HELPERS += ("_total",)


def acceleration_box(q, v, sides_dt, v_max_dt, a_max, limit, sides, two_a_dt2, a_brake2,
                     a_brake, neg_a_max, lo, hi, kinds):
    """``(lo, hi, kinds)`` of
    :meth:`~drake_pbds.core.qp.InverseDynamicsQp.acceleration_bounds`,
    written into those arrays (a returned array costs ~0.5 us to box): per
    side s (rows: towards the upper, the lower limit) the bounds on s qdd of
    the kinds acceleration (a_max), velocity ((v_max - s v) / dt) and viable
    position (sqrt(a^2 + 2 a room / dt^2) - a - s v / dt, room = the
    distance to the limit, >= 0); hi = max(min over kinds, -a_max) and
    lo = min(-min over kinds of the lower side, hi)."""
    n = q.shape[0]
    # numba does not check indices: sizes that do not match q's would write past the arrays
    if not (_all_are((v.size, lo.size, hi.size, kinds.shape[2]), n) and kinds.shape[:2] == (3, 2)):
        raise ValueError("acceleration_box: the arrays' sizes do not match q's")
    for j in range(n):
        for s in range(2):
            towards = sides_dt[s, 0] * v[j]
            room = max(limit[s, j] - sides[s, 0] * q[j], 0.0)
            kinds[0, s, j] = a_max[s, j]
            kinds[1, s, j] = v_max_dt[s, j] - towards
            kinds[2, s, j] = math.sqrt(room * two_a_dt2[s, j] + a_brake2[s, j]) \
                - a_brake[s, j] - towards
        # as numpy's minimum and maximum: a NaN anywhere gives NaN
        up = _nan_min3(kinds[0, 0, j], kinds[1, 0, j], kinds[2, 0, j])
        down = _nan_min3(kinds[0, 1, j], kinds[1, 1, j], kinds[2, 1, j])
        hi[j] = up if math.isnan(up) else max(up, neg_a_max[j])
        lo[j] = math.nan if math.isnan(down) or math.isnan(hi[j]) else min(-down, hi[j])


def active_limits(qdd, tau, lo, hi, kinds, tau_active, box_tol):
    """The limit flags of :meth:`~drake_pbds.core.qp.InverseDynamicsQp._active`
    (rows: torque, acceleration, velocity, position; a column per joint):
    |tau| at its limit; and, where qdd sits on a side of its box (within
    ``box_tol``), each kind whose bound on that side is the box's."""
    n = qdd.shape[0]
    act = np.zeros((4, n), np.bool_)
    for j in range(n):
        act[0, j] = abs(tau[j]) >= tau_active[j]
        for s in range(2):
            bound = hi[j] if s == 0 else -lo[j]
            side_qdd = qdd[j] if s == 0 else -qdd[j]
            if side_qdd + box_tol[j] >= bound:
                for k in range(3):
                    if kinds[k, s, j] <= bound:
                        act[1 + k, j] = True
    return act


def qp_terms(M, h, J, xdd_d, Jdot_qd, qdd_d, S, Q, R, w, tau_max, H, g, lb, ub, b):
    """:meth:`~drake_pbds.core.qp.InverseDynamicsQp.terms`, written into
    H, g, lb, ub, b: b = xdd_d - Jdot_qd, H = Q + M R M + w J^T S J,
    g = M R h - Q qdd_d - w J^T S b (Q, R diagonal, given by their
    diagonals) and the torque rows' bounds lb = -tau_max - h, ub = tau_max - h."""
    m, n = J.shape
    # numba does not check indices: sizes that do not match J's would read
    # and write past the arrays (numpy raises)
    if not (_all_are((M.shape[0], M.shape[1], h.size, qdd_d.size, Q.size, R.size, tau_max.size,
                      H.shape[0], H.shape[1], g.size, lb.size, ub.size), n)
            and _all_are((S.shape[0], S.shape[1], xdd_d.size, Jdot_qd.size, b.size), m)):
        raise ValueError("qp_terms: the arrays' sizes do not match J's shape")
    for k in range(m):
        b[k] = xdd_d[k] - Jdot_qd[k]
    wSJ = np.empty((m, n))
    for k in range(m):
        for j in range(n):
            s = 0.0
            for r in range(m):
                s += S[k, r] * J[r, j]
            wSJ[k, j] = s * w
    for i in range(n):
        for j in range(n):
            jsj = 0.0
            for k in range(m):
                jsj += J[k, i] * wSJ[k, j]
            mrm = 0.0
            for k in range(n):
                mrm += M[i, k] * R[k] * M[k, j]
            H[i, j] = (jsj + (Q[i] if i == j else 0.0)) + mrm
        jsb = mrh = 0.0
        for k in range(m):
            jsb += b[k] * wSJ[k, i]
        for k in range(n):
            mrh += M[i, k] * R[k] * h[k]
        g[i] = -(Q[i] * qdd_d[i] + jsb) + mrh
        lb[i] = -tau_max[i] - h[i]
        ub[i] = tau_max[i] - h[i]


def qp_recovery(qdd, M, h, J, b, tau_max):
    """``(finite, xi, tau, |xi|)`` of
    :meth:`~drake_pbds.core.qp.InverseDynamicsQp.recover`: whether OSQP's
    qdd is finite, xi = b - J qdd and tau = clip(M qdd + h, -tau_max, tau_max)."""
    m, n = J.shape
    xi = np.empty(m)
    slack2 = 0.0
    for k in range(m):
        Jq = 0.0
        for j in range(n):
            Jq += J[k, j] * qdd[j]
        xi[k] = b[k] - Jq
        slack2 += xi[k] * xi[k]
    tau = np.empty(n)
    for i in range(n):
        t = 0.0
        for j in range(n):
            t += M[i, j] * qdd[j]
        tau[i] = max(min(t + h[i], tau_max[i]), -tau_max[i])
    return math.isfinite(_total(qdd)), xi, tau, math.sqrt(slack2)


def observer_estimate(memory, v, gain):
    """:meth:`~drake_pbds.core.observer.DisturbanceObserver.estimate` from
    its memory [e, v0, M0 / dt (row-major), h0 - tau0, valid]:
    e + gain (M0 (v - v0) / dt + h0 - tau0 - e) when valid, else e."""
    n = v.shape[0]
    e = memory[:n].copy()
    if memory[-1]:
        for i in range(n):
            r = 0.0
            for j in range(n):
                r += memory[2 * n + i * n + j] * (v[j] - memory[n + j])
            r += memory[2 * n + n * n + i]
            e[i] += gain * (r - e[i])
    return e


def observer_remember(memory, estimate, v, M, h, tau, inv_dt):
    """:meth:`~drake_pbds.core.observer.DisturbanceObserver.remember`, in
    place: memory = [estimate, v, M / dt (row-major), h - tau, 1]."""
    n = v.shape[0]
    # numba does not check indices: sizes that do not match would write past the memory
    if not (memory.size == n * n + 3 * n + 1
            and _all_are((M.shape[0], M.shape[1], estimate.size, h.size, tau.size), n)):
        raise ValueError("observer_remember: the arrays' sizes do not match the memory's")
    for i in range(n):
        memory[i] = estimate[i]
        memory[n + i] = v[i]
        for j in range(n):
            memory[2 * n + i * n + j] = M[i, j] * inv_dt
        memory[2 * n + n * n + i] = h[i] - tau[i]
    memory[-1] = 1.0


def sum_is_finite(x, qdd_d, xdd_d, J, jdv, S):
    """Whether the sum of the QP block's inputs is finite, as in
    :meth:`~drake_pbds.core.systems.QpInverseDynamicsController._update`
    (a sum is finite iff every term is, short of an overflow)."""
    return math.isfinite(_total(x) + _total(qdd_d) + _total(xdd_d) + _total(J) + _total(jdv)
                         + _total(S))


def _total(a):
    """The sum of an array's numbers."""
    s = 0.0
    for x in a.flat:
        s += x
    return s
