"""The compile machinery of the library's per-step formulas (numba).

A formula is written once, as a plain function in the subset of Python
numba compiles, and marked :func:`kernel` where it is defined (with its
family: the sphere's in :mod:`~drake_pbds.core.sphere`, the QP's in
:mod:`~drake_pbds.core.qp_kernels`, ...). The object that uses it (a task,
a map, the sphere, the tree, the QP, the observer) looks it up once, when
it is built, with :func:`compiled`: the function compiled by
``numba.njit(cache=True)``, or, with ``DRAKE_PBDS_KERNELS=numpy`` or
without a numba that imports, the same function run by Python. There is no
second copy of any formula: the Python run is the fallback and the
reference (tests/core/test_compiled.py checks numba's semantics against
it).

A kernel may call other kernels: marked functions are registered with
numba (``register_jitable``), so that compiled code compiles them in and
Python calls stay Python. numba is imported on the first look-up, never at
import of the package. Compiled code is cached on disk (next to the
module, or numba's user-wide cache when that is read-only; in memory only
when neither is writable), so only the first process compiles. numba's
cache is keyed on the file of the function looked up: after editing a
kernel that a kernel of another file calls, delete
``drake_pbds/core/__pycache__/*.nb[ic]``.
"""

from __future__ import annotations

import os

ENVIRONMENT = "DRAKE_PBDS_KERNELS"
DISABLED = "numpy"  # DRAKE_PBDS_KERNELS=numpy: every kernel run by Python

_kernels: list = []  # every marked function, in import order
_compiled: dict = {}  # function -> its compiled dispatcher
_numba = None  # the numba module once imported; False: it cannot be


def kernel(function):
    """Mark ``function`` as a kernel (it is returned unchanged): one that
    :func:`compiled` compiles and that other kernels may call."""
    _kernels.append(function)
    if _numba:
        _numba.extending.register_jitable(function)
    return function


def enabled() -> bool:
    """Whether look-ups compile now (numba imports and is not turned off)."""
    return os.environ.get(ENVIRONMENT, "") != DISABLED and _load() is not None


def compiled(function):
    """``function`` compiled by numba, or ``function`` itself (run by Python)
    with ``DRAKE_PBDS_KERNELS=numpy`` or without numba."""
    if not enabled():
        return function
    jitted = _compiled.get(function)
    if jitted is None:
        jitted = _compiled[function] = _jit(_numba, function)
    return jitted


# the name the layers above import it by (in drake_pbds.core, ``compiled``
# is this module)
jit = compiled


def _load():
    """numba, imported on first use (None when it cannot be), with every
    kernel marked so far registered."""
    global _numba
    if _numba is None:
        try:
            import numba
            import numba.extending
        except Exception:  # not installed, or an install that cannot load
            _numba = False
            return None
        _numba = numba
        for function in _kernels:
            numba.extending.register_jitable(function)
    return _numba or None


def _jit(numba, function):
    """``numba.njit(cache=True)(function)``; in memory only where numba
    finds nowhere to write its cache."""
    try:
        return numba.njit(cache=True)(function)
    except RuntimeError:  # "cannot cache ...: no locator available": nowhere to write
        return numba.njit(function)
