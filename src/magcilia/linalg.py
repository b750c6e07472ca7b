"""Dense linear algebra of the coupled step: Cholesky factor and solves (LAPACK).

The coupled step solves one small symmetric positive definite system a step, ``(M + T)
lam = b`` with ``M`` the fluid mobility and ``T`` the block-diagonal beam response
(:mod:`magcilia.coupling`). Everything here is LAPACK through scipy; nothing is
reimplemented.

* :func:`cholesky_in_place`, :func:`factor_with_blocks` -- ``dpotrf`` of ``A`` (or
  ``A + blockdiag(B)``) in place, with the interpreter lock released, so that the
  factorisation runs in the coupled step's fluid thread beside the main thread;
* :func:`triangular_solve`, :func:`cholesky_solve` -- ``dtrtrs`` with the factor;
* :func:`add_block_diagonal`, :func:`block_diagonal` -- block-diagonal matrices.

Why a binding of ``dpotrf``: scipy's f2py wrapper ``scipy.linalg.lapack.dpotrf`` holds the
interpreter lock for the whole factorisation, so no other Python thread can run beside
it. The same routine of the same library is exported by ``scipy.linalg.cython_lapack``;
a ``ctypes`` call of it releases the lock (:func:`dpotrf_lower`), and compiled code can
call it as a plain function pointer (:func:`dpotrf_lower_compiled`). LAPACK's own
argument convention applies: Fortran order, 32-bit integers as in scipy's LP64 build.
"""

from __future__ import annotations

import ctypes

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import cython_lapack, lapack

from .accel import kernel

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

#: The same function typed for compiled code, which calls ctypes functions of plain
#: pointers: the argument ``dpotrf`` of :func:`dpotrf_lower_compiled` (``None`` without
#: the capsule).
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


@kernel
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


def add_block_diagonal(A: NDArray, blocks: NDArray) -> NDArray:
    """``A += blockdiag(blocks)`` in place for a C-ordered ``A`` (nb k, nb k) and ``blocks``
    (nb, k, k); returns ``A`` (no dense block-diagonal matrix is formed)."""
    nb, k, _ = blocks.shape
    idx = np.arange(nb)
    A.reshape(nb, k, nb, k)[idx, :, idx, :] += blocks
    return A


def block_diagonal(blocks: NDArray) -> NDArray:
    """Dense block-diagonal matrix (nb k, nb k) of ``blocks`` (nb, k, k)."""
    nb, k, _ = blocks.shape
    return add_block_diagonal(np.zeros((nb * k, nb * k)), blocks)


def cholesky_in_place(A: NDArray) -> NDArray:
    """Lower Cholesky factor ``L`` (``A = L L^T``) of the symmetric positive definite ``A``
    (C order, its upper triangle read), overwriting ``A``: ``L`` is returned as ``A.T``, in
    Fortran order, with only its lower triangle meaningful (as LAPACK, :func:`cholesky_solve`
    and ``scipy.linalg.cho_solve((L, True), ...)`` use it). The transposed view needs no
    copy. Raises ``numpy.linalg.LinAlgError`` where ``A`` is not positive definite."""
    L = A.T
    info = dpotrf_lower(L)
    if info > 0:
        raise np.linalg.LinAlgError(f"leading minor {info} of the coupled matrix is not positive definite")
    return L


def factor_with_blocks(A: NDArray, blocks: NDArray) -> NDArray:
    """The lower Cholesky factor of ``A + blockdiag(blocks)``, as
    ``cholesky_in_place(add_block_diagonal(A, blocks))`` (``A`` C-ordered, overwritten, its
    upper triangle read; ``blocks`` (nb, k, k)), the same numbers. Where the compiled
    binding is available the addition and the factorisation are one compiled call that
    never takes the interpreter lock, so that it runs in full beside the main thread."""
    nb, k, _ = blocks.shape
    compiled = DPOTRF_POINTERS is not None and A.flags.c_contiguous and A.dtype == np.float64
    if not (compiled and A.shape == (nb * k, nb * k)):
        return cholesky_in_place(add_block_diagonal(A, blocks))
    info = _add_blocks_and_factor(A, np.ascontiguousarray(blocks, dtype=np.float64), DPOTRF_POINTERS)
    if info > 0:
        raise np.linalg.LinAlgError(f"leading minor {info} of the coupled matrix is not positive definite")
    return A.T


@kernel
def _add_blocks_and_factor(A, blocks, dpotrf):
    """``A += blockdiag(blocks)`` on the upper triangle (all the factorisation reads), then
    LAPACK's lower Cholesky of ``A.T`` in place; LAPACK's ``info``."""
    nb, k, _ = blocks.shape
    for c in range(nb):
        for i in range(k):
            row = A[c * k + i]
            for j in range(i, k):
                row[c * k + j] += blocks[c, i, j]
    return dpotrf_lower_compiled(A, dpotrf)


def triangular_solve(L: NDArray, b: NDArray, transpose: bool = False) -> NDArray:
    """``L^-1 b`` (or ``L^-T b``) for the lower-triangular ``L`` of :func:`cholesky_in_place`
    (Fortran order), ``b`` (m,) or (m, k): LAPACK's ``dtrtrs``, the numbers of
    ``scipy.linalg.solve_triangular`` without its argument checks and copies, which cost
    more than the solve at the sizes of the coupled step."""
    x, info = lapack.dtrtrs(L, b, lower=1, trans=int(transpose))
    if info != 0:
        raise ValueError(f"dtrtrs: {'singular factor' if info > 0 else 'illegal argument'} ({info})")
    return x


def cholesky_solve(L: NDArray, b: NDArray) -> NDArray:
    """``x`` with ``L L^T x = b`` for the factor of :func:`cholesky_in_place`, by two
    triangular solves (:func:`triangular_solve`). The contact response of the coupled step
    (:class:`magcilia.coupling.contact.WallResponse`) is formed by the same triangular
    solves, so that the free solve and the contact correction share their round-off: steps
    started from different contact sets then agree to round-off, which LAPACK's
    ``dpotrs`` (a different order of operations) does not give."""
    return triangular_solve(L, triangular_solve(L, b), transpose=True)
