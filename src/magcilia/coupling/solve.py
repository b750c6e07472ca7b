"""The coupled solve of one step, as a function of plain arrays.

At every constrained beam node the fluid moves with the node, ``P v = M lam + u_d``, with
``lam`` the forces of the beams on the fluid at the nodes (2k,) [N/m] (the fluid pushes
the beams with ``-lam``), ``M`` the fluid's mobility there (2k, 2k) [m/(N s)], ``P`` the
selection of the node translations from the beams' free DOFs and ``u_d`` the velocity of
an imposed flow without the beams (2k,) [m/s]. Each beam's Newmark step relation reads
``S (v - v*) = r - P^T lam``. Eliminating the beams with ``T = P S^-1 P^T`` (block
diagonal, one block per cilium) and ``v' = v* + S^-1 r`` leaves

    (M + T) lam = P v' - u_d,        v = v' - S^-1 P^T lam,

one small dense symmetric positive definite solve, well posed even where the mobility
alone is nearly singular. Wall contact adds multipliers ``mu >= 0`` on the node
y-velocities (:mod:`magcilia.coupling.contact`): ``lam = lam~ + E^T mu`` with
``z(mu) = z0 + W mu >= bounds``.

The fluid method (:class:`FluidMethod`) gives the solve as a :class:`CoupledFactor`: a
factor ``H`` with ``(M + T)^-1 = H^T H``, where ``H^T y`` is found in two maps: from the
half-solved ``y = H b`` to the forces on the fluid at the method's own points (the beam
nodes of the point collocation, the quadrature nodes of the arcs), and from those to the
nodal forces that do the same work. The solve, the contact response and the flux all go
through it.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray

from ..beam import active_set_multipliers
from .contact import CONTACT_COMPLIANCE, WallResponse


class CoupledFactor(Protocol):
    """The factorised coupled system ``M + T`` of one step, as a fluid method gives it:
    ``(M + T)^-1 = H^T H`` with ``H^T y = nodal(fluid_forces(y))``.

    * ``half(b)``: ``H b`` for ``b`` (2k,) or (2k, m) (right-hand sides at the nodes);
    * ``fluid_forces(y)``: the forces on the fluid [N/m] at ``points`` of the half-solved
      ``y``, flattened (2p,) (or (2p, m));
    * ``nodal(f)``: the forces at the beam nodes (2k,) that do the work of ``f``;
    * ``points`` (p, 2) [m]: where the method's forces act on the fluid;
    * ``flux_weights`` (2p,) [m/(N s)]: the bulk flux of those forces, ``q = w . f``.
    """

    points: NDArray
    flux_weights: NDArray

    def half(self, b: NDArray) -> NDArray: ...

    def fluid_forces(self, y: NDArray) -> NDArray: ...

    def nodal(self, f: NDArray) -> NDArray: ...


class FluidMethod(Protocol):
    """A coupling of the beams to the fluid, as the coupled step
    (:class:`~magcilia.coupling.CoupledStep`) uses it: the point collocation on the mesh
    (:class:`~magcilia.fluid.PointMobility`) or the boundary integral of the arcs
    (:class:`~magcilia.fluid.ArcMobility`).

    * ``factor(points, T_blocks)``: the coupled system ``M + T`` of the free nodes
      ``points`` (k, 2) [m] and the beams' response ``T_blocks`` (c, 2n, 2n), factorised
      (:class:`CoupledFactor`); ``numpy.linalg.LinAlgError`` where it is not positive
      definite, saying why;
    * ``kinked_nodes(paths)``: the nodes (c, n) whose paths ``paths`` (states, c, n, 2) [m]
      cross a kink of the method's mobility, which the error estimate of the adaptive step
      must not read as a truncation error;
    * ``reach`` [m]: the highest a node may lie; ``drivings``: the channel drivings
      (:class:`~magcilia.fluid.PeriodicChannel`) it couples to;
    * ``contact_advice``: what in the method's numerics can make the wall contact's
      response fail, and the key to change, for the message of a failed contact solve
      (empty where nothing is known);
    * ``state_arrays()``, ``restore_state(saved)``: whatever the method keeps between steps
      that changes the bits of the next one (a buffer's layout), as named arrays for a
      checkpoint, and back; ``ValueError`` where ``saved`` does not fit the method.
    """

    reach: float
    drivings: tuple[str, ...]
    contact_advice: str

    def factor(self, points: NDArray, T_blocks: NDArray) -> CoupledFactor: ...

    def kinked_nodes(self, paths: NDArray) -> NDArray: ...

    def state_arrays(self) -> dict[str, NDArray]: ...

    def restore_state(self, saved: dict[str, NDArray]) -> None: ...


class CoupledSolution(NamedTuple):
    """Node velocities ``v`` (n_cilia, n_free) [m/s, rad/s], forces on the fluid ``lam``
    (2k,) [N/m] at the beam nodes, the same forces ``forces`` (2p,) [N/m] at the fluid
    method's points (:class:`CoupledFactor`), and the contact set (n_cilia * n,) bool
    (``None`` where no node touches)."""

    v: NDArray
    lam: NDArray
    forces: NDArray
    contact: NDArray | None


def apply_blocks(blocks: NDArray, x: NDArray) -> NDArray:
    """``blocks[c] @ x_c`` for each cilium c: ``blocks`` (nc, m, k), ``x`` (nc k,) -> (nc, m)."""
    nc = blocks.shape[0]
    return np.matmul(blocks, x.reshape(nc, -1, 1))[..., 0]


def coupled_solve(factor: CoupledFactor, Sinv_Pt: NDArray, v_prime: NDArray, u_d: NDArray, bounds: NDArray,
                  translations: NDArray, contact_start: NDArray | None = None) -> CoupledSolution:
    """Velocities and forces of one coupled step (module docstring).

    ``factor``: the coupled system ``M + T`` factorised (:class:`CoupledFactor`);
    ``Sinv_Pt`` (n_cilia, n_free, 2n): the beams' response ``S^-1 P^T`` to unit node
    forces; ``v_prime`` (n_cilia, n_free): the velocities ``v'`` of the loaded step
    relation; ``u_d`` (2k,) [m/s]; ``bounds`` (n_cilia n,) [m/s]: the lower bounds on the
    node y-velocities (``-inf`` for no wall); ``translations`` (2n,): the free DOFs of the
    node translations (x, y per node), so that ``T`` = ``Sinv_Pt[:, translations]``;
    ``contact_start``: the contact set where the active set starts (the last step's), a
    hint that changes the iterations, not the result. Raises
    :class:`~magcilia.beam.ContactError` where the contact problem has no solution.
    """
    y = factor.half(v_prime[:, translations].reshape(-1) - u_d)
    forces = factor.fluid_forces(y)
    lam = factor.nodal(forces)
    v = v_prime - apply_blocks(Sinv_Pt, lam)
    z0 = v[:, 1::3].reshape(-1)
    if (z0 >= bounds).all():
        return CoupledSolution(v, lam, forces, None)
    T_blocks = Sinv_Pt[:, translations, :]
    compliance = CONTACT_COMPLIANCE * float(np.max(np.diagonal(T_blocks, axis1=1, axis2=2)))
    ydofs = np.arange(1, lam.size, 2)
    response = WallResponse(factor, T_blocks, ydofs, compliance)
    mu = active_set_multipliers(z0, response, bounds, start=contact_start)
    a = np.flatnonzero(mu > 0.0)
    forces = factor.fluid_forces(y + response.half_forces(a, mu[a]))
    lam = factor.nodal(forces)
    lam_net = lam.copy()
    lam_net[ydofs] -= mu  # the beams feel the fluid and the wall
    v = v_prime - apply_blocks(Sinv_Pt, lam_net)
    return CoupledSolution(v, lam, forces, mu > 0.0)
