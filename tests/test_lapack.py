"""The GIL-free LAPACK binding: the same Cholesky factor as scipy's wrapper, bit for bit."""

import numpy as np
import pytest
from scipy.linalg import lapack

from magcilia import _lapack
from magcilia._lapack import dpotrf_lower


def spd(n: int, seed: int) -> np.ndarray:
    a = np.random.default_rng(seed).standard_normal((n, n))
    return a @ a.T + n * np.eye(n)


@pytest.mark.parametrize("binding", ["ctypes", "f2py fallback"])
@pytest.mark.parametrize("n", [1, 7, 120, 481])
def test_dpotrf_lower_is_scipys_factor(n, binding, monkeypatch):
    """Lower factor equal to ``scipy.linalg.lapack.dpotrf`` to the last bit (the same
    routine of the same library), ``L L^T`` the matrix, the upper triangle untouched; the
    same through the fallback for a scipy without the ``cython_lapack`` capsule."""
    if binding != "ctypes":
        monkeypatch.setattr(_lapack, "_dpotrf", None)
    a = spd(n, n)
    ref, info_ref = lapack.dpotrf(a, lower=1, clean=0)
    f = a.copy(order="F")
    assert dpotrf_lower(f) == 0 == info_ref
    assert np.array_equal(np.tril(f), np.tril(ref))
    assert np.array_equal(np.triu(f, 1), np.triu(a, 1))
    L = np.tril(f)
    assert np.allclose(L @ L.T, a, rtol=0, atol=1e-12 * np.abs(a).max())


def test_dpotrf_lower_reports_the_first_non_positive_minor():
    a = spd(6, 0)
    a[3, 3] = -1e3  # the leading minor of order 4 is not positive definite
    assert dpotrf_lower(np.asfortranarray(a)) == 4


def test_dpotrf_lower_refuses_what_lapack_would_misread():
    with pytest.raises(ValueError, match="Fortran-ordered"):
        dpotrf_lower(np.ascontiguousarray(spd(5, 1)))
    with pytest.raises(ValueError, match="Fortran-ordered"):
        dpotrf_lower(np.asfortranarray(spd(5, 1), dtype=np.float32))
    read_only = np.asfortranarray(spd(5, 1))
    read_only.flags.writeable = False
    with pytest.raises(ValueError, match="writeable"):
        dpotrf_lower(read_only)


def test_the_compiled_binding_is_the_same_call():
    """``dpotrf_lower_compiled`` (for numba code) on the C-ordered transpose gives the factor
    of ``dpotrf_lower`` bit for bit, and the same ``info`` for a matrix that is not positive definite."""
    if _lapack.DPOTRF_POINTERS is None:  # pragma: no cover - every scipy >= 1.11 has the capsule
        pytest.skip("no cython_lapack capsule")
    a = spd(37, 2)
    f = a.copy(order="F")
    assert dpotrf_lower(f) == 0
    t = np.ascontiguousarray(a.T)
    assert _lapack.dpotrf_lower_compiled(t, _lapack.DPOTRF_POINTERS) == 0
    assert np.array_equal(np.tril(t.T), np.tril(f))
    b = spd(6, 0)
    b[3, 3] = -1e3
    assert _lapack.dpotrf_lower_compiled(np.ascontiguousarray(b.T), _lapack.DPOTRF_POINTERS) == 4
