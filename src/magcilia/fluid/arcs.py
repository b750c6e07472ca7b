"""The boundary-integral mobility of beams in the periodic channel: cilia as moving arcs.

The second coupling of beams and fluid, beside the point collocation on the finite-element
mesh (:class:`~magcilia.fluid.PointMobility`), with the same interface: for forces ``F``
(2k,) [N/m] at the ``k`` free beam nodes, their velocities ``v = M F`` and the bulk flux
``q = w . F``. Each cilium is an open arc through its nodes (its clamped base first) and
the fluid is the exact Green's function of the channel (:class:`~magcilia.fluid.ChannelGreen`),
so there is no fluid mesh and no layer of elements under a cilium to resolve.

Per cilium, the arc is the cubic spline through its nodes in the reference arc length
``s`` (fixed knots: the beam barely stretches), ``t = 2 s / L - 1``, and its velocity is
the same spline through the nodal velocities: at the ``N`` Chebyshev nodes ``t_i``,
``x = S X`` and ``V = S v`` with one fixed matrix ``S`` (N, n + 1). The force density on
the fluid is ``f ds = phi(t) / sqrt(1 - t^2) dt`` (:mod:`magcilia.fluid.green`), and the
collocation ``A phi = V`` over all arcs of the cell gives ``phi = A^{-1} B v``
(``B = S`` without the base column, whose velocity is zero). The nodal forces that do the
same work, ``F . v = int f . V ds = (pi / N) phi . B v``, are ``F = R v`` with the
resistance

    R = (pi / N) B^T A^{-1} B,        M = R^{-1},

symmetrised (the collocation's asymmetry is a discretisation error, spectrally small).
``B`` has full column rank for ``N`` well above ``n``: :func:`arc_nodes_for` takes
``N = 2 (n + 1)``, rounded up to a multiple of eight. The flux is ``q = (pi / N) sum_i
w(y_i) phi_x,i`` with ``w(y) = y (H - y) / (2 mu W)``; per nodal force, ``w_F = M Z^T c``
with ``Z = A^{-1} B``; the forces on the fluid at the nodes are ``(pi / N) Z M F``.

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
from scipy.linalg import cho_factor, cho_solve, lu_factor, lu_solve

from .._validate import positive_int
from .green import ChannelGreen, chebyshev_log_matrix, chebyshev_nodes


def least_arc_nodes(n_elements: int) -> int:
    """The fewest Chebyshev nodes of an arc of ``n_elements`` beam elements for which the
    nodal resistance is invertible: ``1.6 (n_elements + 1)``, rounded up."""
    return math.ceil(1.6 * (positive_int("n_elements", n_elements) + 1) - 1e-9)


def arc_nodes_for(n_elements: int) -> int:
    """The default number of Chebyshev nodes of an arc of ``n_elements`` beam elements:
    ``2 (n_elements + 1)`` rounded up to a multiple of eight."""
    return int(8 * np.ceil(2 * (positive_int("n_elements", n_elements) + 1) / 8))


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


class ArcMobility:
    """Mobility and flux weights of the free nodes of beams clamped at ``bases`` (c, 2) [m],
    their nodes at the reference arc lengths ``knots`` (n + 1,) [m] (the base first), in the
    channel ``green``: ``nodes`` Chebyshev nodes per arc, the wall's image integrated on
    ``fine`` (module docstring)."""

    def __init__(self, green: ChannelGreen, bases: ArrayLike, knots: ArrayLike, nodes: int, fine: int) -> None:
        self.green = green
        self.bases = np.atleast_2d(np.asarray(bases, dtype=float))
        self.knots = np.asarray(knots, dtype=float)
        self.nodes, self.fine = positive_int("nodes", nodes), positive_int("fine", fine)
        n_free = self.knots.size - 1
        if self.nodes < least_arc_nodes(n_free):
            raise ValueError(f"nodes must be >= 1.6 x (beam nodes) = {least_arc_nodes(n_free)} for the "
                             f"resistance to be invertible, got {nodes}")
        t = chebyshev_nodes(self.nodes)
        self.spline, self.spline_t = spline_matrices(self.knots, t)
        self.fine_spline, _ = spline_matrices(self.knots, chebyshev_nodes(self.fine))
        self.to_fine = chebyshev_interpolation(self.nodes, chebyshev_nodes(self.fine))
        c, N, n = self.bases.shape[0], self.nodes, n_free
        log = chebyshev_log_matrix(N) / (4 * np.pi * green.viscosity)
        self._log_blocks = np.kron(log, np.eye(2))  # (2N, 2N), interleaved components
        self._labels, self._t = np.repeat(np.arange(c), N), np.tile(t, c)
        B = np.zeros((c, N, 2, c, n, 2))  # V at the nodes per free nodal velocity, one arc at a time
        for a in range(c):
            for k in range(2):
                B[a, :, k, a, :, k] = self.spline[:, 1:]
        self._B = B.reshape(2 * c * N, 2 * c * n)
        self.last: tuple | None = None  # (x at the nodes, Z M) of the last call

    def arcs(self, points: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        """The arcs through the free nodes ``points`` (c n, 2) and their bases: the nodal
        positions (c, n + 1, 2), and ``x``, ``x_t`` at the Chebyshev nodes (c, N, 2)."""
        c = self.bases.shape[0]
        X = np.concatenate([self.bases[:, None, :], np.asarray(points, dtype=float).reshape(c, -1, 2)], axis=1)
        return X, self.spline @ X, self.spline_t @ X

    def collocation_matrix(self, X: NDArray, x: NDArray, x_t: NDArray) -> NDArray:
        """``A`` (2 c N, 2 c N): velocity at node ``(a, i, alpha)`` per ``phi`` at node ``(b, j, beta)``,
        for the arcs through ``X`` (c, n + 1, 2), at the nodes ``x`` (c, N, 2) with ``x_t`` (c, N, 2)."""
        g, N, c = self.green, self.nodes, x.shape[0]
        out = g.arcs_kernel(x.reshape(-1, 2), x_t.reshape(-1, 2), self._labels, self._t, own_image=False)
        A = (np.pi / N) * out.transpose(0, 2, 1, 3).reshape(2 * c * N, 2 * c * N)
        xf = self.fine_spline @ X  # (c, fine, 2)
        nf = self.fine
        for a in range(c):
            image = np.zeros((N, nf, 2, 2))
            g._bottom_wall(x[a], xf[a], image)
            # sum_f (pi / nf) G_0[i, f] P[f, j], as (N, 2, N, 2)
            fine = ((np.pi / nf) * image.transpose(0, 2, 3, 1).reshape(4 * N, nf) @ self.to_fine)
            block = A[2 * a * N:2 * (a + 1) * N, 2 * a * N:2 * (a + 1) * N]
            block += fine.reshape(N, 2, 2, N).transpose(0, 1, 3, 2).reshape(2 * N, 2 * N) + self._log_blocks
        return A

    def matrix_and_flux_weights(self, points: ArrayLike) -> tuple[NDArray, NDArray]:
        """Mobility ``M`` (2k x 2k) [m/(N s)] and flux weights ``w`` (2k,) [m/(N s)] of the free
        nodes ``points`` (k, 2) [m] (as :meth:`PointMobility.matrix_and_flux_weights`)."""
        X, x, x_t = self.arcs(points)
        N, B = self.nodes, self._B
        Z = lu_solve(lu_factor(self.collocation_matrix(X, x, x_t), check_finite=False), B, check_finite=False)
        R = (np.pi / N) * (B.T @ Z)
        try:
            factor = cho_factor(0.5 * (R + R.T), check_finite=False)
        except np.linalg.LinAlgError as err:
            raise np.linalg.LinAlgError(
                f"the arcs' resistance is not positive definite ({err}): the wall's image of an arc close "
                f"to the wall is under-resolved on {self.fine} nodes; raise numerics.arc_fine_nodes") from err
        M = cho_solve(factor, np.eye(R.shape[0]), check_finite=False)
        M = 0.5 * (M + M.T)
        y = x.reshape(-1, 2)[:, 1]
        weight = np.zeros((y.size, 2))
        weight[:, 0] = (np.pi / N) * y * (self.green.height - y) / (2 * self.green.viscosity * self.green.width)
        ZM = Z @ M  # phi per nodal force, kept apart from M (which the caller may factorise in place)
        self.last = (x.reshape(-1, 2), ZM)
        return M, ZM.T @ weight.reshape(-1)

    def quadrature_forces(self, forces: ArrayLike) -> tuple[NDArray, NDArray]:
        """The Chebyshev nodes (c N, 2) [m] of the last call's arcs and the forces on the fluid
        there, ``(pi / N) phi`` (c N, 2) [N/m], for the nodal forces ``forces`` (k, 2)."""
        x, ZM = self.last
        phi = ZM @ np.asarray(forces, dtype=float).reshape(-1)
        return x, (np.pi / self.nodes) * phi.reshape(-1, 2)
