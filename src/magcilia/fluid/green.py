"""The Green's function of the periodic channel, and the boundary-integral flux of a moving arc.

A second method for the Stokes flow of :mod:`magcilia.fluid`, with no mesh: the channel
``0 < y < H``, periodic in ``x`` with period ``W``, no slip on both walls and no mean
pressure gradient (the conditions of :class:`~magcilia.fluid.PeriodicChannel` with its
defaults). The velocity at ``x`` of a point force ``F`` [N/m] at ``x0`` is
``u = G(x, x0) F`` [m/s], with

    G = G_row + G_mean + G_walls:

* ``G_row``: the periodic row of free-space Stokeslets (the Fourier modes ``k >= 1`` of the
  free-space solution, summed in closed form; ``kappa = 2 pi / W``, ``s = y - y0``,
  ``xi = x - x0``, ``q = exp(-kappa |s|)``, ``D = 1 - 2 q cos(kappa xi) + q^2``)::

      G_row,xx = (S0 - |s| S1) / (2 mu W),   G_row,yy = (S0 + |s| S1) / (2 mu W),
      G_row,xy = G_row,yx = s T1 / (2 mu W),
      S0 = -log(D) / (2 kappa),  S1 = (q cos(kappa xi) - q^2) / D,  T1 = q sin(kappa xi) / D,

  which near ``x0`` is the free-space Stokeslet ``(-log r I + r r^T / r^2) / (4 pi mu)``
  up to a constant;
* ``G_mean``: the mean flow (mode ``k = 0``), ``u_x = F_x y_< (H - y_>) / (mu W H)``;
* ``G_walls``: for each mode ``k = m kappa`` the homogeneous solution that makes the mode
  satisfy no slip. With the stream function ``psi`` (``u = psi_y``, ``v = -psi_x``) a
  mode solves ``mu (D^2 - k^2)^2 psi_k = (i k F_y delta(y - y0) - F_x delta'(y - y0)) / W``;
  its Green's function ``g = g_inf + h`` with ``g_inf = (1 + k|s|) exp(-k|s|) / (4 k^3)``
  and ``h = (a + b y) e^{-ky} + (c + d (H - y)) e^{-k(H - y)}``, the four coefficients
  fixed by ``g = g_y = 0`` on both walls. The part that the bottom wall alone would give,
  ``h_0 = -exp(-k Y) (1 + k Y + 2 k^2 y y0) / (4 k^3)`` (``Y = y + y0``), is summed in
  closed form with ``z = exp(-kappa Y + i kappa xi)``, ``P_-1 = -log(1 - z)``,
  ``P_0 = z / (1 - z)``, ``P_1 = z / (1 - z)^2``::

      G_0,xx = -(Re P_-1 / kappa - Y Re P_0 + 2 y y0 kappa Re P_1) / (2 mu W),
      G_0,yy = -(Re P_-1 / kappa + Y Re P_0 + 2 y y0 kappa Re P_1) / (2 mu W),
      G_0,xy = ((y0 - y) Im P_0 - 2 y y0 kappa Im P_1) / (2 mu W),
      G_0,yx = ((y0 - y) Im P_0 + 2 y y0 kappa Im P_1) / (2 mu W);

  the rest, ``h - h_0``, is the top wall's, and its series converges as
  ``exp(-k (2H - y - y0))``: a handful of modes below mid-height.

The flux of the point force is ``F_x y0 (H - y0) / (2 mu W)``
(:func:`magcilia.analytical.point_force_flux`).

The boundary-integral method for an open arc (a cilium, a plate) that moves with a
prescribed velocity ``V(s)``: find the force density ``f`` on the arc with
``int G(x(s), x(s')) f(s') ds' = V(s)``. The arc is parametrised by ``t in [-1, 1]``
(proportional to arc length) and ``f ds = phi(t) / sqrt(1 - t^2) dt``: the force density
of a plate is singular as the inverse square root of the distance to a free edge, and
``phi`` is smooth. With ``G = -log|t - t'| I / (4 pi mu) + K(t, t')``, ``K`` smooth, the
logarithmic part is diagonal in Chebyshev polynomials
(``int -log|t - t'| T_n(t') / sqrt(1 - t'^2) dt' = (pi / n) T_n(t)``, ``pi log 2`` for
``n = 0``) and ``K`` is integrated by Gauss-Chebyshev quadrature; collocation at the ``N``
Chebyshev nodes converges spectrally for a smooth arc. The flux is ``q = int w f_x ds``
with the point-force flux weight ``w(y) = y (H - y) / (2 mu W)``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .._validate import positive, positive_int
from ..analytical import point_force_flux

#: the top wall's series is summed until its terms fall below exp(-SERIES_DECAY) of the first
SERIES_DECAY = 36.0


def chebyshev_nodes(n: int) -> NDArray:
    """The ``n`` Chebyshev nodes of the first kind, ``t_i = cos((2i - 1) pi / (2n))``."""
    positive_int("n", n)
    return np.cos((2 * np.arange(1, n + 1) - 1) * np.pi / (2 * n))


def chebyshev_log_matrix(n: int) -> NDArray:
    """``L[i, j]``: ``int -log|t_i - t'| phi(t') / sqrt(1 - t'^2) dt'`` for ``phi`` given by its
    values ``phi_j`` at the Chebyshev nodes (exact for a polynomial of degree ``< n``)."""
    t = chebyshev_nodes(n)
    order = np.arange(n)
    T = np.cos(np.outer(np.arccos(t), order))  # T[i, m] = T_m(t_i)
    weight = np.where(order == 0, np.pi * np.log(2.0), np.pi / np.maximum(order, 1))
    coefficient = np.where(order == 0, 1.0, 2.0) / n  # phi = sum_m c_m T_m, c_m = coefficient_m sum_j phi_j T_m(t_j)
    return (T * weight) @ (T * coefficient).T


def _homogeneous(coefficients: NDArray, k: NDArray, y: NDArray, H: float) -> tuple[NDArray, NDArray]:
    """``h = (a + b y) e^{-ky} + (c + d (H - y)) e^{-k(H - y)}`` and ``h_y`` for the coefficients
    (K, m, 4) of the sources, modes ``k`` (K, 1, 1), target heights ``y`` (1, n, 1): (K, n, m)."""
    a, b, c, d = (coefficients[:, None, :, i] for i in range(4))
    below, above = np.exp(-k * y), np.exp(-k * (H - y))
    return ((a + b * y) * below + (c + d * (H - y)) * above,
            (b - k * (a + b * y)) * below + (k * (c + d * (H - y)) - d) * above)


class ChannelGreen:
    """The Green's function of the periodic no-slip channel of width ``width`` [m], height
    ``height`` [m] and viscosity ``viscosity`` [Pa s] (module docstring)."""

    def __init__(self, width: float, height: float, viscosity: float) -> None:
        self.width = positive("width", width)
        self.height = positive("height", height)
        self.viscosity = positive("viscosity", viscosity)
        self.kappa = 2 * np.pi / width

    def modes(self, highest_height: float) -> int:
        """Modes of the top wall's series for sources and targets no higher than ``highest_height``."""
        clearance = max(2 * (self.height - highest_height), 1e-6 * self.height)
        return max(4, int(np.ceil(SERIES_DECAY / (self.kappa * clearance))))

    def _wall_coefficients(self, k: NDArray, y0: NDArray) -> tuple[NDArray, NDArray]:
        """``(a, b, c, d)`` of ``h - h_0`` (the top wall's part: ``h`` less the bottom wall's
        alone) for modes ``k`` (K, 1) and source heights ``y0`` (1, n), and their derivatives
        in ``y0``: two arrays (K, n, 4)."""
        H = self.height
        E = np.exp(-k * H) * np.ones_like(y0)
        one, zero, kk = np.ones_like(E), np.zeros_like(E), k * np.ones_like(E)
        rows = [  # h(0), h_y(0), h(H), h_y(H) in (a, b, c, d)
            [one, zero, E, H * E],
            [-kk, one, kk * E, (kk * H - 1) * E],
            [E, H * E, one, zero],
            [-kk * E, (1 - kk * H) * E, kk, -one],
        ]
        A = np.stack([np.stack(r, -1) for r in rows], -2)
        e0, eH, up = np.exp(-k * y0), np.exp(-k * (H - y0)), H - y0
        g_inf = [(1 + k * y0) * e0 / (4 * k**3), y0 * e0 / (4 * k), (1 + k * up) * eH / (4 * k**3),
                 -up * eH / (4 * k)]  # g_inf and its y-derivative on the two walls
        g_inf_y0 = [-y0 * e0 / (4 * k), (1 - k * y0) * e0 / (4 * k), up * eH / (4 * k), (1 - k * up) * eH / (4 * k)]
        rhs = -np.stack([np.stack(g_inf, -1), np.stack(g_inf_y0, -1)], -1)
        solved = np.linalg.solve(A, rhs)
        zero = np.zeros_like(e0)  # the bottom wall alone, h_0 (summed in closed form), taken out
        h0 = np.stack([-(1 + k * y0) * e0 / (4 * k**3), -(1 + 2 * k * y0) * e0 / (4 * k**2), zero, zero], -1)
        h0_y0 = np.stack([y0 * e0 / (4 * k), -(1 - 2 * k * y0) * e0 / (4 * k), zero, zero], -1)
        return solved[..., 0] - h0, solved[..., 1] - h0_y0

    def _bottom_wall(self, x: NDArray, x0: NDArray, out: NDArray) -> None:
        """Add ``G_0``, the bottom wall's part of ``G_walls`` in closed form (module docstring)."""
        kap, scale = self.kappa, 1 / (2 * self.viscosity * self.width)
        y, y0 = x[:, 1][:, None], x0[:, 1][None, :]
        Y, yy0 = y + y0, y * y0
        z = np.exp(-kap * Y + 1j * kap * (x[:, 0][:, None] - x0[:, 0][None, :]))
        p_1, p0, p1 = -np.log1p(-z), z / (1 - z), z / (1 - z) ** 2
        out[..., 0, 0] -= scale * (p_1.real / kap - Y * p0.real + 2 * yy0 * kap * p1.real)
        out[..., 1, 1] -= scale * (p_1.real / kap + Y * p0.real + 2 * yy0 * kap * p1.real)
        out[..., 0, 1] += scale * ((y0 - y) * p0.imag - 2 * yy0 * kap * p1.imag)
        out[..., 1, 0] += scale * ((y0 - y) * p0.imag + 2 * yy0 * kap * p1.imag)

    def _walls(self, x: NDArray, x0: NDArray, modes: int, out: NDArray) -> None:
        """Add ``G_walls`` for targets ``x`` (n, 2) and sources ``x0`` (m, 2) to ``out`` (n, m, 2, 2):
        the bottom wall's part in closed form, the top wall's by ``modes`` terms of its series."""
        self._bottom_wall(x, x0, out)
        self._top_wall(x, x0, modes, out)

    def _top_wall(self, x: NDArray, x0: NDArray, modes: int, out: NDArray) -> None:
        """Add the top wall's part of ``G_walls``, ``modes`` terms of its series."""
        H, scale = self.height, 2 / (self.viscosity * self.width)
        y = x[:, 1][None, :, None]
        xi = x[:, 0][:, None] - x0[:, 0][None, :]
        for start in range(1, modes + 1, 64):
            k = self.kappa * np.arange(start, min(start + 64, modes + 1))[:, None]
            c, c_y0 = self._wall_coefficients(k, x0[:, 1][None, :])
            k3 = k[:, :, None]
            h, h_y = _homogeneous(c, k3, y, H)
            h_y0, h_yy0 = _homogeneous(c_y0, k3, y, H)
            arg = k3 * xi[None]
            cos, sin = np.cos(arg), np.sin(arg)
            out[..., 0, 0] += scale * np.einsum("kij,kij->ij", h_yy0, cos)
            out[..., 0, 1] -= scale * np.einsum("kij,kij->ij", k3 * h_y, sin)
            out[..., 1, 0] += scale * np.einsum("kij,kij->ij", k3 * h_y0, sin)
            out[..., 1, 1] += scale * np.einsum("kij,kij->ij", k3**2 * h, cos)

    def _mean(self, x: NDArray, x0: NDArray, out: NDArray) -> None:
        y, y0 = x[:, 1][:, None], x0[:, 1][None, :]
        out[..., 0, 0] += np.minimum(y, y0) * (self.height - np.maximum(y, y0)) / (
            self.height * self.viscosity * self.width)

    def _row(self, xi: NDArray, s: NDArray, tangent: NDArray | None, out: NDArray) -> None:
        """Add ``G_row`` (with ``log r / (4 pi mu)`` taken out where ``tangent`` is given,
        its limit on the diagonal ``r = 0``)."""
        kap, scale = self.kappa, 1 / (2 * self.viscosity * self.width)
        q = np.exp(-kap * np.abs(s))
        cos, sin = np.cos(kap * xi), np.sin(kap * xi)
        same = (xi == 0) & (s == 0)
        D = np.where(same, 1.0, 1 - 2 * q * cos + q**2)
        s1 = np.abs(s) * (q * cos - q**2) / D
        t1 = s * q * sin / D
        if tangent is None:
            log = -np.log(D) / (2 * kap)
        else:  # -log(sqrt(D) / r) / kappa, -> -log(kappa) / kappa at r = 0, where s1 -> tau_y^2 / kappa
            r2 = np.where(same, 1.0, xi**2 + s**2)
            log = np.where(same, -np.log(kap), -0.5 * np.log(D / r2)) / kap
            s1 = np.where(same, tangent[:, None, 1] ** 2 / kap, s1)
            t1 = np.where(same, (tangent[:, 0] * tangent[:, 1])[:, None] / kap, t1)
        out[..., 0, 0] += scale * (log - s1)
        out[..., 1, 1] += scale * (log + s1)
        out[..., 0, 1] += scale * t1
        out[..., 1, 0] += scale * t1

    def matrix(self, x: NDArray, x0: NDArray, modes: int | None = None) -> NDArray:
        """``G(x_i, x0_j)`` (n, m, 2, 2) [m/(N s)] for targets ``x`` (n, 2) and sources ``x0`` (m, 2),
        no two of them at the same point or its periodic image."""
        x, x0 = np.atleast_2d(x).astype(float), np.atleast_2d(x0).astype(float)
        out = np.zeros((x.shape[0], x0.shape[0], 2, 2))
        self._mean(x, x0, out)
        self._walls(x, x0, modes or self.modes(max(x[:, 1].max(), x0[:, 1].max())), out)
        self._row(x[:, 0][:, None] - x0[:, 0][None, :], x[:, 1][:, None] - x0[:, 1][None, :], None, out)
        return out

    def regular_matrix(self, x: NDArray, tangent: NDArray, modes: int | None = None) -> NDArray:
        """``G(x_i, x_j) + log|x_i - x_j| I / (4 pi mu)`` (n, n, 2, 2) among the points ``x`` (n, 2)
        of an arc, with its limit on the diagonal (``tangent``: the arc's unit tangents)."""
        x = np.asarray(x, dtype=float)
        out = np.zeros((x.shape[0], x.shape[0], 2, 2))
        self._mean(x, x, out)
        self._walls(x, x, modes or self.modes(x[:, 1].max()), out)
        self._row(x[:, 0][:, None] - x[:, 0][None, :], x[:, 1][:, None] - x[:, 1][None, :], tangent, out)
        return out

    def arc_forces(self, x: NDArray, x_t: NDArray, velocity: NDArray) -> NDArray:
        """``phi`` (N, 2) [N/m] at the Chebyshev nodes of an arc: the force density on the
        fluid, ``f ds = phi / sqrt(1 - t^2) dt``, that moves it at ``velocity`` (N, 2) [m/s]
        there; ``x`` (N, 2) the arc at the nodes [m], ``x_t = dx/dt`` [m] (module docstring)."""
        n = x.shape[0]
        A = self.arc_matrix(x, x_t).reshape(2 * n, 2 * n)
        return np.linalg.solve(A, np.asarray(velocity, dtype=float).reshape(-1)).reshape(n, 2)

    def arc_matrix(self, x: NDArray, x_t: NDArray) -> NDArray:
        """The collocation matrix (N, 2, N, 2) of an arc: velocity at node ``i`` per ``phi`` at
        node ``j`` (see :meth:`arc_forces`)."""
        n = x.shape[0]
        t = chebyshev_nodes(n)
        speed = np.linalg.norm(x_t, axis=1)
        K = self.regular_matrix(x, x_t / speed[:, None])
        same = np.eye(n, dtype=bool)
        dt = np.where(same, 1.0, np.abs(t[:, None] - t[None, :]))
        dx = np.where(same, 1.0, np.linalg.norm(x[:, None] - x[None], axis=2))
        # K(t, t') = regular part + log(|t - t'| / |x - x'|) / (4 pi mu), -> -log|x_t| at t = t'
        to_t = np.where(same, -np.log(speed)[:, None], np.log(dt / dx)) / (4 * np.pi * self.viscosity)
        A = (np.pi / n) * K.transpose(0, 2, 1, 3)
        log = chebyshev_log_matrix(n) / (4 * np.pi * self.viscosity)
        for c in range(2):
            A[:, c, :, c] += (np.pi / n) * to_t + log
        return A

    def arc_flux(self, x: NDArray, x_t: NDArray, velocity: NDArray) -> float:
        """Bulk flux [m^2/s] driven by an arc moving at ``velocity`` (see :meth:`arc_forces`)."""
        forces = np.pi / x.shape[0] * self.arc_forces(x, x_t, velocity)  # Gauss-Chebyshev weights
        return point_force_flux(x, forces, self.width, self.height, self.viscosity)


def arc_at_nodes(polyline: NDArray, n: int) -> tuple[NDArray, NDArray]:
    """An arc given by the points ``polyline`` (m, 2) (e.g. the nodes of a cilium), as a cubic
    spline in arc length, at the ``n`` Chebyshev nodes: ``(x, x_t)``, each (n, 2) [m]."""
    from scipy.interpolate import CubicSpline

    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(polyline, axis=0).T))])
    spline = CubicSpline(s, polyline, axis=0)
    at = 0.5 * s[-1] * (chebyshev_nodes(n) + 1.0)
    return spline(at), spline(at, 1) * 0.5 * s[-1]

