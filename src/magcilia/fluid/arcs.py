"""The boundary-integral mobility of beams in the periodic channel: cilia as moving arcs.

The default coupling of beams and fluid, beside the paper's point collocation on the
finite-element mesh (:class:`~magcilia.fluid.PointMobility`). Each cilium is an open arc
through its nodes (its clamped base first) and the fluid is the exact Green's function of
the channel (:class:`~magcilia.fluid.ChannelGreen`), so there is no fluid mesh and no
layer of elements under a cilium to resolve.

Per cilium, the arc is the cubic spline through its nodes in the reference arc length
``s`` (fixed knots: the beam barely stretches), ``t = 2 s / L - 1``, and its velocity is
the same spline through the nodal velocities: at the ``N`` Chebyshev nodes ``t_i``,
``x = S X`` and ``V = S v`` with one fixed matrix ``S`` (N, n + 1). The force density on
the fluid is ``f ds = phi(t) / sqrt(1 - t^2) dt`` (:mod:`magcilia.fluid.green`), and the
collocation ``A phi = V`` over all arcs of the cell gives ``phi = A^{-1} B v``
(``B = S`` without the base column, whose velocity is zero). The nodal forces that do the
same work, ``F . v = int f . V ds = (pi / N) phi . B v``, are ``F = (pi / N) B^T phi``.

In the coupled step the densities are the unknowns (:meth:`ArcMobility.factor`):
with the beams' response ``T``, ``(A + (pi / N) B T B^T) phi = B b``, one symmetric
positive definite system of the ``2 c N`` densities a step. Its nodal forces are those of
``(M + T) F = b`` with the nodal mobility ``M = R^{-1}``, ``R = (pi / N) B^T A^{-1} B``
(:meth:`ArcMobility.matrix_and_flux_weights`), but the step forms neither ``R`` nor an
inverse. ``N`` is set by accuracy: at least one node per beam node, ``N = n + 1``, which
is the default (:func:`least_arc_nodes`); more do not move the periodic flux. The flux is ``q = (pi / N)
sum_i w(y_i) phi_x,i`` with ``w(y) = y (H - y) / (2 mu W)``; the forces on the fluid at
the nodes are ``(pi / N) phi``.

The bottom wall's image of an arc lying a gap ``g`` above the wall varies over the
distance ``2 g``: at the Chebyshev node spacing (``pi L / 2N``, several times ``g`` in
the recovery stroke) its quadrature fails. The image's part of each arc's own block is
therefore integrated on ``fine`` Chebyshev nodes, ``phi`` interpolated there from the
``N`` nodes (exact for its polynomial); the rest of the kernel is smooth on the scale of
the node spacing.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline
from scipy.linalg import cho_factor, cho_solve

from .._validate import positive_int
from ..analytical import point_force_flux_weights
from ..linalg import cholesky_in_place, triangular_solve
from .green import ChannelGreen, chebyshev_log_matrix, chebyshev_nodes

#: the default nodes of the wall image's quadrature per Chebyshev node of an arc
#: (``numerics.arc_fine_nodes``)
FINE_PER_NODE = 4


def least_arc_nodes(n_elements: int) -> int:
    """The fewest Chebyshev nodes of an arc of ``n_elements`` beam elements, one per beam
    node, and the default. With fewer, the arc's velocity does not see every node's
    motion; the flux of a beat is then percents off. With these, the periodic net flow
    of one cilium and of six lies within 1e-5 of that with 1.8 times the nodes (the
    accuracy page of the documentation)."""
    return positive_int("n_elements", n_elements) + 1


def chebyshev_interpolation(n: int, t: NDArray) -> NDArray:
    """``P[f, j]``: the value at ``t_f`` of the polynomial of degree ``< n`` through values
    at the ``n`` Chebyshev nodes (:func:`~magcilia.fluid.green.chebyshev_nodes`)."""
    nodes = chebyshev_nodes(n)
    order = np.arange(n)
    T_nodes = np.cos(np.outer(np.arccos(nodes), order))
    T_at = np.cos(np.outer(np.arccos(np.clip(t, -1.0, 1.0)), order))
    coefficient = np.where(order == 0, 1.0, 2.0) / n
    return T_at @ (T_nodes * coefficient).T


def spline_matrices(knots: NDArray, t: NDArray) -> tuple[NDArray, NDArray]:
    """The cubic spline (not-a-knot) through values at ``knots`` (m,) [m of arc length]
    evaluated at ``s = (t + 1) s_end / 2``: ``S`` (len(t), m) and ``dS/dt``."""
    spline = CubicSpline(knots, np.eye(knots.size), axis=0)
    half = 0.5 * (knots[-1] - knots[0])
    s = knots[0] + half * (t + 1.0)
    return spline(s), spline(s, 1) * half


class ArcFactor:
    """The coupled system of one step with the arcs' mobility, factorised in the space of
    the force densities (:meth:`ArcMobility.factor`), in the form of
    :class:`~magcilia.coupling.solve.CoupledFactor`: with ``c = pi / N`` and
    ``K = A + c B T B^T = L L^T``, ``H = sqrt(c) L^-1 B``, the forces on the fluid at the
    quadrature nodes ``f = c phi = sqrt(c) L^-T y`` and the nodal forces ``B^T f``."""

    def __init__(self, mobility: ArcMobility, L: NDArray, points: NDArray) -> None:
        self.mobility, self.L, self.points = mobility, L, points
        self.root = math.sqrt(np.pi / mobility.nodes)
        g = mobility.green
        self.flux_weights = point_force_flux_weights(points, g.width, g.height, g.viscosity)

    def half(self, b: NDArray) -> NDArray:
        return self.root * triangular_solve(self.L, self.mobility.to_nodes(b))

    def fluid_forces(self, y: NDArray) -> NDArray:
        return self.root * triangular_solve(self.L, y, transpose=True)

    def nodal(self, f: NDArray) -> NDArray:
        return self.mobility.to_beam(f)


class ArcMobility:
    """The boundary integral of beams clamped at ``bases`` (c, 2) [m], their nodes at the
    reference arc lengths ``knots`` (n + 1,) [m] (the base first), in the channel ``green``:
    ``nodes`` Chebyshev nodes per arc, the wall's image integrated on ``fine`` (module
    docstring): the fluid method of the boundary integral (:meth:`factor`,
    :meth:`kinked_nodes`); :meth:`matrix_and_flux_weights` the nodal mobility itself."""

    #: the channel drivings the arcs couple to: the Green's function holds the mean pressure
    #: gradient, so an imposed one adds its Poiseuille flow; a prescribed flux does not
    drivings = ("none", "pressure_gradient")

    def __init__(self, green: ChannelGreen, bases: ArrayLike, knots: ArrayLike, nodes: int, fine: int) -> None:
        self.green = green
        self.bases = np.atleast_2d(np.asarray(bases, dtype=float))
        self.knots = np.asarray(knots, dtype=float)
        self.nodes, self.fine = positive_int("nodes", nodes), positive_int("fine", fine)
        t = chebyshev_nodes(self.nodes)
        self.spline, self.spline_t = spline_matrices(self.knots, t)
        self.fine_spline, _ = spline_matrices(self.knots, chebyshev_nodes(self.fine))
        self.to_fine = chebyshev_interpolation(self.nodes, chebyshev_nodes(self.fine))
        c, N = self.bases.shape[0], self.nodes
        log = chebyshev_log_matrix(N) / (4 * np.pi * green.viscosity)
        self._log_blocks = np.kron(log, np.eye(2))  # (2N, 2N), interleaved components
        self._labels, self._t = np.repeat(np.arange(c), N), np.tile(t, c)
        self.last: tuple | None = None  # (x at the nodes, Z M) of the last call

    @property
    def n_cilia(self) -> int:
        return self.bases.shape[0]

    def state_arrays(self) -> dict[str, NDArray]:
        """Nothing: each step's matrices depend on its points alone
        (:class:`~magcilia.coupling.solve.FluidMethod`)."""
        return {}

    def restore_state(self, saved: dict[str, NDArray]) -> None:
        """Nothing to restore (:meth:`state_arrays`)."""

    @property
    def contact_advice(self) -> str:
        """The wall image's quadrature: at some counts of its nodes the contact response of
        an arc on the wall is indefinite though the coupled collocation factorises (the
        fluid page of the documentation)."""
        return (f"; with the boundary integral the wall image's quadrature on numerics.arc_fine_nodes = {self.fine} "
                f"nodes can make the contact response indefinite: the default, {FINE_PER_NODE} numerics.arc_nodes = "
                f"{FINE_PER_NODE * self.nodes}, ran at every resolution measured")

    @property
    def reach(self) -> float:
        """The highest a node may lie [m]: the top wall."""
        return self.green.height

    def kinked_nodes(self, paths: NDArray) -> NDArray:
        """None: the arcs' mobility is smooth in the nodes' positions (no mesh), so every
        node's path keeps its error estimate; (n_cilia, n_free nodes) False."""
        return np.zeros(paths.shape[1:-1], dtype=bool)

    def arcs(self, points: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        """The arcs through the free nodes ``points`` (c n, 2) and their bases: the nodal
        positions (c, n + 1, 2), and ``x``, ``x_t`` at the Chebyshev nodes (c, N, 2)."""
        c = self.n_cilia
        X = np.concatenate([self.bases[:, None, :], np.asarray(points, dtype=float).reshape(c, -1, 2)], axis=1)
        return X, self.spline @ X, self.spline_t @ X

    def to_nodes(self, b: NDArray) -> NDArray:
        """``B b``: the spline of nodal values ``b`` (2 c n,) or (2 c n, m) of the free nodes
        (x, y per node, a zero base) at the Chebyshev nodes, (2 c N,) or (2 c N, m)."""
        c, free = self.n_cilia, self.spline[:, 1:]
        by_arc = b.reshape(c, free.shape[1], -1)  # (c, n, 2 m)
        return np.matmul(free, by_arc).reshape((-1,) + b.shape[1:])

    def to_beam(self, f: NDArray) -> NDArray:
        """``B^T f``: the nodal values that do the work of ``f`` (2 c N,) or (2 c N, m) at the
        Chebyshev nodes, (2 c n,) or (2 c n, m)."""
        c, free = self.n_cilia, self.spline[:, 1:]
        by_arc = f.reshape(c, self.nodes, -1)
        return np.matmul(free.T, by_arc).reshape((-1,) + f.shape[1:])

    def collocation_matrix(self, X: NDArray, x: NDArray, x_t: NDArray) -> NDArray:
        """``A`` (2 c N, 2 c N): velocity at node ``(a, i, alpha)`` per ``phi`` at node ``(b, j,
        beta)``, for the arcs through ``X`` (c, n + 1, 2), at the nodes ``x`` (c, N, 2) with
        ``x_t`` (c, N, 2); C-ordered, symmetric. The Green's function is reciprocal,
        ``G(x, x0) = G(x0, x)^T``, and so is the collocation on the Gauss-Chebyshev nodes but
        for the wall image's interpolation to its fine nodes: each arc's own block is
        symmetrised (the asymmetry is that interpolation's error, spectrally small)."""
        g, N, c = self.green, self.nodes, x.shape[0]
        A = np.zeros((c * N, 2, c * N, 2))
        g.arcs_kernel(x.reshape(-1, 2), x_t.reshape(-1, 2), self._labels, self._t, own_image=False,
                      out=A.transpose(0, 2, 1, 3))
        A = A.reshape(2 * c * N, 2 * c * N)
        A *= np.pi / N
        xf = self.fine_spline @ X  # (c, fine, 2)
        nf = self.fine
        for a in range(c):
            image = np.zeros((N, nf, 2, 2))
            g._bottom_wall(x[a], xf[a], image)
            # sum_f (pi / nf) G_0[i, f] P[f, j], as (N, 2, N, 2)
            fine = ((np.pi / nf) * image.transpose(0, 2, 3, 1).reshape(4 * N, nf) @ self.to_fine)
            own = slice(2 * a * N, 2 * (a + 1) * N)
            block = A[own, own]
            block += fine.reshape(N, 2, 2, N).transpose(0, 1, 3, 2).reshape(2 * N, 2 * N) + self._log_blocks
            A[own, own] = 0.5 * (block + block.T)
        return A

    def factor(self, points: ArrayLike, T_blocks: NDArray) -> ArcFactor:
        """The coupled system ``M + T`` of the free nodes ``points`` (c n, 2) [m] and the beams'
        response ``T_blocks`` (c, 2n, 2n) [m/(N s)], factorised in the force densities.

        With the force density ``phi`` at the Chebyshev nodes, the nodal forces on the fluid
        ``lam = c B^T phi`` and the node velocities ``w = b - T lam``, the collocation
        ``A phi = B w`` reads ``(A + c B T B^T) phi = B b``: one symmetric positive definite
        system of the 2 c N densities, the same solution as ``(M + T) lam = b`` with
        ``M = R^-1`` (``(M + T)^-1 = c B^T K^-1 B`` by Woodbury), but with no inverse, no
        nodal resistance and no second factorisation, and defined for any number of nodes.
        Raises ``numpy.linalg.LinAlgError`` naming ``numerics.arc_fine_nodes`` where ``K`` is
        not positive definite."""
        X, x, x_t = self.arcs(points)
        K = self.collocation_matrix(X, x, x_t)
        c, N, n = self.n_cilia, self.nodes, X.shape[1] - 1
        free = self.spline[:, 1:]
        for a in range(c):
            ST = np.tensordot(free, T_blocks[a].reshape(n, 2, n, 2), axes=(1, 0))  # (N, 2, n, 2)
            BTB = np.tensordot(ST, free, axes=(2, 1)).transpose(0, 1, 3, 2).reshape(2 * N, 2 * N)
            K[2 * a * N:2 * (a + 1) * N, 2 * a * N:2 * (a + 1) * N] += (np.pi / N) * BTB
        try:
            L = cholesky_in_place(K)
        except np.linalg.LinAlgError as err:
            raise np.linalg.LinAlgError(self._not_definite(err)) from err
        return ArcFactor(self, L, x.reshape(-1, 2))

    def _not_definite(self, err: Exception) -> str:
        return (f"the arcs' collocation is not positive definite ({err}): the wall's image of an arc close "
                f"to the wall is under-resolved on {self.fine} nodes; raise numerics.arc_fine_nodes")

    def matrix_and_flux_weights(self, points: ArrayLike) -> tuple[NDArray, NDArray]:
        """Mobility ``M`` (2k x 2k) [m/(N s)] and flux weights ``w`` (2k,) [m/(N s)] of the free
        nodes ``points`` (k, 2) [m] (as :meth:`PointMobility.matrix_and_flux_weights`):
        ``M = R^-1``, ``R = c B^T A^-1 B`` (for ``N`` at least the free nodes' count, where
        ``R`` is invertible), ``w = M Z^T w_q`` with ``Z = A^-1 B``."""
        X, x, x_t = self.arcs(points)
        N = self.nodes
        try:
            factor = cho_factor(self.collocation_matrix(X, x, x_t), lower=True, check_finite=False)
        except np.linalg.LinAlgError as err:
            raise np.linalg.LinAlgError(self._not_definite(err)) from err
        B = self.to_nodes(np.eye(np.asarray(points).size))
        Z = cho_solve(factor, B, check_finite=False)
        R = (np.pi / N) * (B.T @ Z)
        M = np.linalg.inv(0.5 * (R + R.T))
        M = 0.5 * (M + M.T)
        g = self.green
        weight = (np.pi / N) * point_force_flux_weights(x.reshape(-1, 2), g.width, g.height, g.viscosity)
        ZM = Z @ M  # phi per nodal force
        self.last = (x.reshape(-1, 2), ZM)
        return M, ZM.T @ weight

    def quadrature_forces(self, forces: ArrayLike) -> tuple[NDArray, NDArray]:
        """The Chebyshev nodes (c N, 2) [m] of the last call's arcs and the forces on the fluid
        there, ``(pi / N) phi`` (c N, 2) [N/m], for the nodal forces ``forces`` (k, 2)."""
        x, ZM = self.last
        phi = ZM @ np.asarray(forces, dtype=float).reshape(-1)
        return x, (np.pi / self.nodes) * phi.reshape(-1, 2)
