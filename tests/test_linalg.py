"""Dense linear algebra of the coupled step: the lock-free LAPACK binding gives scipy's
Cholesky factor bit for bit; the factor and solves against numpy's."""

import numpy as np
import pytest
from scipy.linalg import lapack

from magcilia import linalg
from magcilia.linalg import (
    add_block_diagonal,
    block_diagonal,
    cholesky_in_place,
    cholesky_solve,
    dpotrf_lower,
    factor_with_blocks,
)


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
        monkeypatch.setattr(linalg, "_dpotrf", None)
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
    if linalg.DPOTRF_POINTERS is None:  # pragma: no cover - every scipy >= 1.11 has the capsule
        pytest.skip("no cython_lapack capsule")
    a = spd(37, 2)
    f = a.copy(order="F")
    assert dpotrf_lower(f) == 0
    t = np.ascontiguousarray(a.T)
    assert linalg.dpotrf_lower_compiled(t, linalg.DPOTRF_POINTERS) == 0
    assert np.array_equal(np.tril(t.T), np.tril(f))
    b = spd(6, 0)
    b[3, 3] = -1e3
    assert linalg.dpotrf_lower_compiled(np.ascontiguousarray(b.T), linalg.DPOTRF_POINTERS) == 4


def test_cholesky_in_place_is_the_lower_factor_of_the_upper_triangle():
    """The factor equals numpy's Cholesky of the symmetric matrix whose upper triangle was
    given (the lower triangle of the input is never read), solves with it, and a matrix that
    is not positive definite raises ``LinAlgError``."""
    rng = np.random.default_rng(11)
    X = rng.normal(size=(30, 30))
    S = X @ X.T + np.eye(30)
    given = np.triu(S) + np.tril(rng.normal(size=(30, 30)), -1)  # junk below the diagonal
    factor = cholesky_in_place(given.copy())
    assert factor.flags.f_contiguous
    L = np.tril(factor)
    assert np.allclose(L, np.linalg.cholesky(S), rtol=0, atol=1e-12 * np.abs(L).max())
    b = rng.normal(size=30)
    assert np.allclose(S @ cholesky_solve(factor, b), b, rtol=0, atol=1e-10 * np.abs(b).max())
    with pytest.raises(np.linalg.LinAlgError, match="not positive definite"):
        cholesky_in_place(S - 2.0 * np.max(np.linalg.eigvalsh(S)) * np.eye(30))


@pytest.mark.parametrize("binding", ["compiled", "numpy fallback"])
def test_factor_with_blocks_is_the_cholesky_of_the_matrix_plus_the_blocks(binding, monkeypatch):
    """The one compiled call (block addition and LAPACK's factorisation) gives the factor
    of ``add_block_diagonal`` + ``cholesky_in_place`` to the last bit, also through the
    fallback for a scipy without the LAPACK capsule; ``L L^T`` is the matrix; not positive
    definite raises."""
    if binding != "compiled":
        monkeypatch.setattr(linalg, "DPOTRF_POINTERS", None)
    rng = np.random.default_rng(3)
    nb, k = 4, 10
    X = rng.normal(size=(nb * k, nb * k))
    A = X @ X.T + 1e-3 * np.eye(nb * k)
    Y = rng.normal(size=(nb, k, k))
    blocks = Y @ Y.transpose(0, 2, 1)
    reference = cholesky_in_place(add_block_diagonal(A.copy(), blocks))
    factor = factor_with_blocks(A.copy(), blocks)
    assert factor.flags.f_contiguous
    assert np.array_equal(np.tril(factor), np.tril(reference))
    L = np.tril(factor)
    exact = A + block_diagonal(blocks)
    assert np.allclose(L @ L.T, exact, rtol=0, atol=1e-12 * np.abs(exact).max())
    with pytest.raises(np.linalg.LinAlgError, match="leading minor 1 "):
        factor_with_blocks(-A, blocks)
