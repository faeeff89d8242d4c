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
