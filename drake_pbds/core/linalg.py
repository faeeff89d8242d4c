"""Small dense 3-vector helpers (``np.cross`` costs ~20 us per call)."""

import numpy as np


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b for two 3-vectors."""
    return np.array([a[1] * b[2] - a[2] * b[1],
                     a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def tangent_basis(d: np.ndarray):
    """An orthonormal pair (e1, e2) perpendicular to the unit vector d."""
    helper = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    e1 = cross3(d, helper)
    e1 /= np.linalg.norm(e1)
    return e1, cross3(d, e1)


# _CROSS[c, (a, b)] = eps_acb (Levi-Civita): [r]x_ab = sum_c r_c eps_acb
_CROSS = np.zeros((3, 3, 3))
_CROSS[0, 2, 1] = _CROSS[1, 0, 2] = _CROSS[2, 1, 0] = 1.0
_CROSS[0, 1, 2] = _CROSS[1, 2, 0] = _CROSS[2, 0, 1] = -1.0
_CROSS = _CROSS.reshape(3, 9)


def cross_matrix(a: np.ndarray) -> np.ndarray:
    """[a]x, the matrix of b -> a x b, for a 3-vector; for a 3 x m matrix
    the m matrices of its columns stacked (3m x 3), in one product."""
    return (np.reshape(a, (3, -1)).T @ _CROSS).reshape(-1, 3)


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
