"""Wall contact in the coupled step: the bounds on the node velocities and the response
of the wall nodes to their contact forces.

A node may not come closer to the wall than the gap ``g``. With the Newmark position
update ``y_{n+1} = y* + gain (v_y - v*_y)`` (``y*`` the height after the trial velocity
``v*``, ``gain = beta dt / gamma``) the constraint at the end of the step is a lower bound
on the node's y-velocity, :func:`velocity_bounds`. The contact forces ``mu >= 0`` act on
the y-velocities through the response ``W`` of the coupled system (:class:`WallResponse`);
the active set of :func:`magcilia.beam.active_set_multipliers` solves the complementarity
problem ``z0 + W mu >= bounds``, ``mu >= 0``, ``mu (z0 + W mu - bounds) = 0``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..linalg import block_diagonal

#: The contact compliance relative to the largest diagonal entry of the beams' response
#: ``T``. ``W`` is singular where more wall nodes share a fluid element than its quadratic
#: velocity can distinguish (their contact forces are then not unique); this compliance
#: makes every active set solvable and moves the node velocities by that fraction of the
#: contact response.
CONTACT_COMPLIANCE = 1e-10


def velocity_bounds(q_star: NDArray, v_star: NDArray, gap: float, gain: float) -> NDArray:
    """Lower bounds ``v*_y + (gap - y*) / gain`` [m/s] on the y-velocities of the constrained
    nodes (n_cilia * n,), which keep them at least ``gap`` [m] above the wall at the end of
    the step; ``q_star`` (n_cilia, n + 1, 3) the trial configuration (the clamped node
    first), ``v_star`` (n_cilia, 3 n) the trial velocities of the free DOFs, ``gain`` [s]."""
    return (v_star[:, 1::3] + (gap - q_star[:, 1:, 1]) / gain).reshape(-1)


def on_wall(y: NDArray, gap: float) -> NDArray:
    """Mask of the heights ``y`` [m] that lie on the wall: at most 0.1 % of the gap above it."""
    return y <= gap + 1e-3 * abs(gap)


class WallResponse:
    """The response ``W = E (T^-1 + M^-1)^-1 E^T`` of the wall nodes' y-velocities to their
    contact forces ``mu`` in the coupled step, in the form
    :func:`~magcilia.beam.active_set_multipliers` asks for.

    With the coupled system factorised as ``(M + T)^-1 = H^T H``
    (:class:`~magcilia.coupling.solve.CoupledFactor`) and ``Y = H T E^T``:
    ``W = E T E^T - Y^T Y`` (+ the contact compliance on the diagonal), formed from the
    well-scaled ``T``, not the near-singular ``M``, so it is symmetric positive definite
    to round-off. A contact force ``mu`` adds ``Y mu`` to the half-solved forces, changes
    the net forces on the beams by ``(H^T Y - I) E^T mu`` and the y-velocities by ``W mu``.
    Only the columns of ``Y`` of the nodes the active set visits are formed (one
    half-solve each); the response of all nodes to the active ones comes from one more
    product with ``H^T`` and with ``T``, not from all of ``W``.

    ``factor``: the :class:`~magcilia.coupling.solve.CoupledFactor` of the step;
    ``T_blocks`` (n_cilia, 2n, 2n): the diagonal blocks of ``T``; ``ydofs`` (m,): the
    y-components of the node forces among the 2k; ``compliance`` [m/(N s)].
    """

    def __init__(self, factor, T_blocks: NDArray, ydofs: NDArray, compliance: float) -> None:
        self.factor, self.ydofs, self.compliance = factor, ydofs, compliance
        self.T = block_diagonal(T_blocks)
        self.m = ydofs.size
        self._Y: NDArray | None = None  # columns of Y, allocated at the first one formed
        self._gram = np.zeros((self.m, self.m))  # Y^T Y, for the columns formed so far
        self._have = np.zeros(self.m, dtype=bool)

    def _form(self, a: NDArray) -> None:
        """Form the columns of ``Y`` (and their Gram products) of the nodes ``a`` not yet formed."""
        missing = a[~self._have[a]]
        if missing.size == 0:
            return
        Ynew = self.factor.half(self.T[:, self.ydofs[missing]])
        if self._Y is None:
            self._Y = np.zeros((Ynew.shape[0], self.m))
        self._Y[:, missing] = Ynew
        self._have[missing] = True
        have = np.flatnonzero(self._have)
        G = Ynew.T @ self._Y[:, have]
        self._gram[np.ix_(missing, have)] = G
        self._gram[np.ix_(have, missing)] = G.T

    def block(self, a: NDArray) -> NDArray:
        """``W[a][:, a]``."""
        self._form(a)
        ya = self.ydofs[a]
        W = self.T[np.ix_(ya, ya)] - self._gram[np.ix_(a, a)]
        W = 0.5 * (W + W.T)
        W[np.diag_indices_from(W)] += self.compliance
        return W

    def half_forces(self, a: NDArray, mu_a: NDArray) -> NDArray:
        """``Y[:, a] mu_a``: the contact forces' part of the half-solved forces ``H b``."""
        self._form(a)
        return self._Y[:, a] @ mu_a

    def forces(self, a: NDArray, mu_a: NDArray) -> NDArray:
        """Change of the net forces on the beams' nodes, ``(H^T Y - I) E^T mu``."""
        f = self.factor
        d = f.nodal(f.fluid_forces(self.half_forces(a, mu_a)))
        d[self.ydofs[a]] -= mu_a
        return d

    def response(self, a: NDArray, mu_a: NDArray) -> NDArray:
        """``W[:, a] mu_a``: the change of the y-velocities of all wall-constrained nodes."""
        dz = -(self.T @ self.forces(a, mu_a))[self.ydofs]
        dz[a] += self.compliance * mu_a
        return dz

    def full(self) -> NDArray:
        """All of ``W`` (the fallback of a cycling active set)."""
        return self.block(np.arange(self.m))
