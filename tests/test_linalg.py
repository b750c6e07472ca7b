"""Dense linear algebra of the coupled step: the factor and solves against numpy's."""

import numpy as np
import pytest

from magcilia.linalg import (
    block_diagonal,
    cholesky_in_place,
    cholesky_solve,
    factor_with_blocks,
)


def spd(n: int, seed: int) -> np.ndarray:
    a = np.random.default_rng(seed).standard_normal((n, n))
    return a @ a.T + n * np.eye(n)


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


def test_factor_with_blocks_is_the_cholesky_of_the_matrix_plus_the_blocks():
    """The factor of ``A`` plus the diagonal blocks: ``L L^T`` is the matrix against the dense
    block-diagonal sum, the lower triangle of ``A`` never read; not positive definite raises."""
    rng = np.random.default_rng(3)
    nb, k = 4, 10
    X = rng.normal(size=(nb * k, nb * k))
    A = X @ X.T + 1e-3 * np.eye(nb * k)
    Y = rng.normal(size=(nb, k, k))
    blocks = Y @ Y.transpose(0, 2, 1)
    junk = np.triu(A) + np.tril(rng.normal(size=A.shape), -1)  # the lower triangle is not read
    factor = factor_with_blocks(junk, blocks)
    assert factor.flags.f_contiguous
    L = np.tril(factor)
    exact = A + block_diagonal(blocks)
    assert np.allclose(L @ L.T, exact, rtol=0, atol=1e-12 * np.abs(exact).max())
    with pytest.raises(np.linalg.LinAlgError, match="leading minor 1 "):
        factor_with_blocks(-A, blocks)
