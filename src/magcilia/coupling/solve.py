"""The coupled solve of one step, as a function of plain arrays.

Fictitious-domain coupling by point collocation: at every constrained beam node the
fluid velocity equals the node velocity, ``P v = M lam + u_d``, with ``lam`` the point
forces of the beams on the fluid (2k,) [N/m] (the fluid pushes the beams with ``-lam``),
``M`` the fluid's point mobility (2k, 2k) [m/(N s)], ``P`` the selection of the node
translations from the beams' free DOFs and ``u_d`` the velocity of an imposed flow
without the beams (2k,) [m/s]. Each beam's Newmark step relation reads
``S (v - v*) = r - P^T lam``. Eliminating the beams with ``T = P S^-1 P^T`` (block
diagonal, one block per cilium) and ``v' = v* + S^-1 r`` leaves

    (M + T) lam = P v' - u_d,        v = v' - S^-1 P^T lam,

one small dense symmetric positive definite solve, well posed even where the mobility
alone is nearly singular (several nodes in one fluid element). Wall contact adds
multipliers ``mu >= 0`` on the node y-velocities (:mod:`magcilia.coupling.contact`):
``lam = lam~ + E^T mu`` with ``z(mu) = z0 + W mu >= bounds``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..beam import active_set_multipliers
from ..linalg import block_diagonal, cholesky_solve
from .contact import CONTACT_COMPLIANCE, WallResponse


class CoupledSolution(NamedTuple):
    """Node velocities ``v`` (n_cilia, n_free) [m/s, rad/s], forces on the fluid ``lam``
    (2k,) [N/m] and the contact set (n_cilia * n,) bool (``None`` where no node touches)."""

    v: NDArray
    lam: NDArray
    contact: NDArray | None


def apply_blocks(blocks: NDArray, x: NDArray) -> NDArray:
    """``blocks[c] @ x_c`` for each cilium c: ``blocks`` (nc, m, k), ``x`` (nc k,) -> (nc, m)."""
    nc = blocks.shape[0]
    return np.matmul(blocks, x.reshape(nc, -1, 1))[..., 0]


def coupled_solve(L: NDArray, Sinv_Pt: NDArray, v_prime: NDArray, u_d: NDArray, bounds: NDArray,
                  translations: NDArray, contact_start: NDArray | None = None) -> CoupledSolution:
    """Velocities and forces of one coupled step (module docstring).

    ``L`` (2k, 2k): the lower Cholesky factor of ``M + T``; ``Sinv_Pt`` (n_cilia, n_free, 2n):
    the beams' response ``S^-1 P^T`` to unit node forces; ``v_prime`` (n_cilia, n_free): the
    velocities ``v'`` of the loaded step relation; ``u_d`` (2k,) [m/s]; ``bounds`` (n_cilia n,)
    [m/s]: the lower bounds on the node y-velocities (``-inf`` for no wall);
    ``translations`` (2n,): the free DOFs of the node translations (x, y per node), so that
    ``T`` = ``Sinv_Pt[:, translations]``; ``contact_start``: the contact set where the active
    set starts (the last step's), a hint that changes the iterations, not the result.
    Raises :class:`~magcilia.beam.ContactError` where the contact problem has no solution.
    """
    lam_net = cholesky_solve(L, v_prime[:, translations].reshape(-1) - u_d)
    v = v_prime - apply_blocks(Sinv_Pt, lam_net)
    z0 = v[:, 1::3].reshape(-1)
    if (z0 >= bounds).all():
        return CoupledSolution(v, lam_net, None)
    T_blocks = Sinv_Pt[:, translations, :]
    compliance = CONTACT_COMPLIANCE * float(np.max(np.diagonal(T_blocks, axis1=1, axis2=2)))
    ydofs = np.arange(1, lam_net.size, 2)
    response = WallResponse(L, block_diagonal(T_blocks), ydofs, compliance)
    mu = active_set_multipliers(z0, response, bounds, start=contact_start)
    a = np.flatnonzero(mu > 0.0)
    lam_net = lam_net + response.forces(a, mu[a])
    v = v_prime - apply_blocks(Sinv_Pt, lam_net)
    lam = lam_net.copy()
    lam[ydofs] += mu
    return CoupledSolution(v, lam, mu > 0.0)
