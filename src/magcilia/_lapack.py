"""LAPACK's Cholesky factorisation called with the interpreter lock released.

scipy's f2py wrapper ``scipy.linalg.lapack.dpotrf`` holds the lock for the whole
factorisation, so a second Python thread cannot run beside it (measured: two threads
factorising 480-row matrices took as long as one after the other, docs/performance.md).
The same routine, from the same library, is exported by ``scipy.linalg.cython_lapack``;
a ``ctypes`` call of it releases the lock for the call. Nothing is reimplemented: this
is the binding, with LAPACK's own argument convention (Fortran order, 32-bit integers
as in scipy's LP64 build).

:func:`dpotrf_lower_compiled` is the same call for compiled (numba) code, which holds no
interpreter lock to release: a caller's own compiled loop and the factorisation then run
as one call without the lock (the coupled step's fluid thread, :mod:`magcilia.coupling`).
"""

from __future__ import annotations

import ctypes

import numba
import numpy as np
from numpy.typing import NDArray
from scipy.linalg import cython_lapack, lapack

_INT_P = ctypes.POINTER(ctypes.c_int)
_DOUBLE_P = ctypes.POINTER(ctypes.c_double)


def _capsule_function(name: str, prototype):
    """The C function ``name`` of ``scipy.linalg.cython_lapack`` as a ``ctypes`` callable."""
    capsule = cython_lapack.__pyx_capi__[name]
    get_name = ctypes.pythonapi.PyCapsule_GetName
    get_name.restype, get_name.argtypes = ctypes.c_char_p, [ctypes.py_object]
    get_pointer = ctypes.pythonapi.PyCapsule_GetPointer
    get_pointer.restype, get_pointer.argtypes = ctypes.c_void_p, [ctypes.py_object, ctypes.c_char_p]
    return prototype(get_pointer(capsule, get_name(capsule)))


# void dpotrf(char *uplo, int *n, double *a, int *lda, int *info); CFUNCTYPE releases the lock.
# A scipy without the capsule (none is known) falls back to its f2py wrapper, lock held.
try:
    _dpotrf = _capsule_function("dpotrf", ctypes.CFUNCTYPE(None, ctypes.c_char_p, _INT_P, _DOUBLE_P, _INT_P, _INT_P))
except (AttributeError, KeyError, ValueError):  # pragma: no cover - every scipy >= 1.11 has it
    _dpotrf = None

#: The same function typed for numba, which calls ctypes functions of plain pointers: the
#: argument ``dpotrf`` of :func:`dpotrf_lower_compiled` (``None`` without the capsule).
DPOTRF_POINTERS = None if _dpotrf is None else ctypes.CFUNCTYPE(None, *[ctypes.c_void_p] * 5)(
    ctypes.cast(_dpotrf, ctypes.c_void_p).value)


def dpotrf_lower(a: NDArray) -> int:
    """Overwrite the Fortran-ordered square float64 ``a`` with its lower Cholesky factor
    (``a = L L^T``, lower triangle read and written, upper left as it was); LAPACK's ``info``:
    0, or ``k > 0`` where the leading minor of order k is not positive definite."""
    if a.dtype != np.float64 or a.ndim != 2 or a.shape[0] != a.shape[1] or not a.flags.f_contiguous:
        raise ValueError("dpotrf_lower needs a square, Fortran-ordered float64 array")
    if not a.flags.writeable:
        raise ValueError("dpotrf_lower overwrites its argument: it must be writeable")
    if _dpotrf is None:
        out, info = lapack.dpotrf(a, lower=1, overwrite_a=1, clean=0)
        if out is not a:  # pragma: no cover - f2py works in place on a Fortran-ordered float64 array
            a[...] = out
        return int(info)
    n = ctypes.c_int(a.shape[0])
    info = ctypes.c_int(0)
    _dpotrf(b"L", ctypes.byref(n), a.ctypes.data_as(_DOUBLE_P), ctypes.byref(n), ctypes.byref(info))
    return info.value


@numba.njit(nogil=True, cache=True)
def dpotrf_lower_compiled(a_t: NDArray, dpotrf) -> int:
    """:func:`dpotrf_lower` of ``a_t.T`` for compiled code: ``a_t`` is the C-ordered transpose
    of the matrix (so that ``a_t.T`` is its Fortran-ordered self), its upper triangle read
    and overwritten with ``L^T``; LAPACK's ``info``. ``dpotrf``: :data:`DPOTRF_POINTERS`
    (an argument, not a global, so that the compiled code can be cached: the address
    changes from process to process). The caller checks that ``a_t`` is square and
    C-contiguous."""
    n = np.full(1, a_t.shape[0], dtype=np.int32)
    info = np.zeros(1, dtype=np.int32)
    uplo = np.full(1, ord("L"), dtype=np.uint8)
    dpotrf(uplo.ctypes.data, n.ctypes.data, a_t.ctypes.data, n.ctypes.data, info.ctypes.data)
    return info[0]
