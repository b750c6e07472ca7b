"""Dense linear algebra of the coupled step: Cholesky factor and solves (LAPACK).

The coupled step solves one small symmetric positive definite system a step (the point
collocation's ``M + T``, the boundary integral's system of the force densities;
:mod:`magcilia.coupling`). Everything here is LAPACK through scipy; nothing is
reimplemented.

* :func:`cholesky_in_place`, :func:`factor_with_blocks` -- ``dpotrf`` of ``A`` (or
  ``A + blockdiag(B)``) in place;
* :func:`triangular_solve`, :func:`cholesky_solve` -- ``dtrtrs`` with the factor;
* :class:`CholeskyFactor` -- a factor of ``M + T`` at the beam nodes, in the form the
  coupled solve takes (:class:`magcilia.coupling.solve.CoupledFactor`);
* :func:`add_block_diagonal`, :func:`block_diagonal` -- block-diagonal matrices.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import lapack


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
    copy (LAPACK's ``dpotrf`` works in that memory). Raises ``numpy.linalg.LinAlgError``
    where ``A`` is not positive definite."""
    L = A.T
    out, info = lapack.dpotrf(L, lower=1, overwrite_a=1, clean=0)
    if out is not L:  # pragma: no cover - f2py works in place on a Fortran-ordered float64 array
        L[...] = out
    if info > 0:
        raise np.linalg.LinAlgError(f"leading minor {info} of the coupled matrix is not positive definite")
    return L


def factor_with_blocks(A: NDArray, blocks: NDArray) -> NDArray:
    """The lower Cholesky factor of ``A + blockdiag(blocks)``:
    ``cholesky_in_place(add_block_diagonal(A, blocks))`` (``A`` C-ordered, overwritten, its
    upper triangle read; ``blocks`` (nb, k, k))."""
    return cholesky_in_place(add_block_diagonal(A, blocks))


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


class CholeskyFactor:
    """The coupled system of forces at the beam nodes, ``M + T = L L^T`` (``L`` the lower
    factor of :func:`cholesky_in_place`), in the form of
    :class:`~magcilia.coupling.solve.CoupledFactor`: ``H = L^-1``, the forces on the fluid
    at the nodes themselves (``points`` (k, 2) [m]), their bulk flux ``flux_weights . f``
    (``flux_weights`` (2k,) [m/(N s)])."""

    def __init__(self, L: NDArray, points: NDArray, flux_weights: NDArray) -> None:
        self.L, self.points, self.flux_weights = L, points, flux_weights

    def half(self, b: NDArray) -> NDArray:
        return triangular_solve(self.L, b)

    def fluid_forces(self, y: NDArray) -> NDArray:
        return triangular_solve(self.L, y, transpose=True)

    def nodal(self, f: NDArray) -> NDArray:
        return f
