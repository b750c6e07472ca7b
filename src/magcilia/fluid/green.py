"""The Green's function of the periodic channel, and the boundary-integral flux of a moving arc.

The Stokes flow of :mod:`magcilia.fluid` with no mesh (the fluid of the boundary-integral
coupling, :class:`~magcilia.fluid.ArcMobility`, and reference values): the channel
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

The sums over all pairs are compiled kernels (:func:`_row_pairs`, :func:`_bottom_wall_pairs`,
:func:`_top_wall_pairs`); where the sources are the targets (the same array), each pair is
formed once and mirrored, ``G(x_j, x_i) = G(x_i, x_j)^T`` (the Green's function and each of
its parts are reciprocal). From per-point half angles ``cos, sin(kappa x / 2)`` and
``exp(-kappa y)`` a pair needs no transcendental function but a logarithm, and ``D = (1 -
q)^2 + 4 q sin^2(kappa xi / 2)`` keeps its digits as ``r -> 0``; the top wall's 4 x 4 system
of a mode is inverted once for all sources. ``tests/reference_forms.py`` holds their numpy
array forms.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .._validate import positive, positive_int
from ..accel import kernel
from ..analytical import point_force_flux

#: the top wall's series is summed, for each pair of points, until its terms fall below
#: exp(-SERIES_DECAY) of the pair's first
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
        return _series_modes(self.kappa, 2 * (self.height - highest_height), self.height, SERIES_DECAY)

    def _bottom_wall(self, x: NDArray, x0: NDArray, out: NDArray) -> None:
        """Add ``G_0``, the bottom wall's part of ``G_walls`` in closed form (module docstring)."""
        _bottom_wall_pairs(x, x0, self.kappa, 1 / (2 * self.viscosity * self.width),
                           np.full(x.shape[0], -1, dtype=np.int64), np.full(x0.shape[0], -1, dtype=np.int64),
                           x0 is x, out)

    def _walls(self, x: NDArray, x0: NDArray, modes: int, out: NDArray) -> None:
        """Add ``G_walls`` for targets ``x`` (n, 2) and sources ``x0`` (m, 2) to ``out`` (n, m, 2, 2):
        the bottom wall's part in closed form, the top wall's by ``modes`` terms of its series."""
        self._bottom_wall(x, x0, out)
        self._top_wall(x, x0, modes, out)

    def _top_wall(self, x: NDArray, x0: NDArray, modes: int, out: NDArray) -> None:
        """Add the top wall's part of ``G_walls``, ``modes`` terms of its series (:func:`_top_wall_pairs`)."""
        _top_wall_pairs(x, x0, self.kappa, self.height, 2 / (self.viscosity * self.width), modes, SERIES_DECAY,
                        x0 is x, out)

    def _mean(self, x: NDArray, x0: NDArray, out: NDArray) -> None:
        y, y0 = x[:, 1][:, None], x0[:, 1][None, :]
        out[..., 0, 0] += np.minimum(y, y0) * (self.height - np.maximum(y, y0)) / (
            self.height * self.viscosity * self.width)

    def _row(self, x: NDArray, x0: NDArray, out: NDArray, labels: NDArray | None = None,
             tangent: NDArray | None = None, t: NDArray | None = None, speed: NDArray | None = None) -> None:
        """Add ``G_row`` for targets ``x`` (n, 2) and sources ``x0`` (m, 2). With ``labels`` (the
        arc of each point, one list for ``x`` and ``x0`` alike, which are then the same points)
        the logarithm ``-log r / (4 pi mu)`` of the pairs on one arc is taken out, and replaced
        by ``-log|t_i - t_j| / (4 pi mu)`` where the parameter ``t`` (n,) and the speed
        ``|dx/dt|`` (n,) are given; ``tangent`` (n, 2): the unit tangents, for the limit at
        ``r = 0`` (:func:`_row_pairs`)."""
        targets = np.full(x.shape[0], -1, dtype=np.int64) if labels is None else labels
        sources = np.full(x0.shape[0], -1, dtype=np.int64) if labels is None else labels
        by_parameter = t is not None
        t = np.zeros(x.shape[0]) if t is None else t
        speed = np.ones(x.shape[0]) if speed is None else speed
        tangent = np.zeros_like(x) if tangent is None else np.asarray(tangent, dtype=float)
        _row_pairs(x, x0, self.kappa, 1 / (2 * self.viscosity * self.width), targets, sources, t, t,
                   by_parameter, tangent, speed, x0 is x, out)

    def arcs_kernel(self, x: NDArray, x_t: NDArray, labels: NDArray, t: NDArray, own_image: bool = True,
                    out: NDArray | None = None) -> NDArray:
        """The smooth kernel (n, n, 2, 2) [m/(N s)] of the boundary integral on the nodes ``x``
        (n, 2) of one or more arcs (``labels`` (n,): the arc of each node; ``t`` (n,): its
        parameter; ``x_t`` (n, 2): ``dx/dt``): ``G + log|t_i - t_j| I / (4 pi mu)`` between
        nodes of one arc (its limit at ``i = j``), ``G`` between arcs. ``own_image = False``
        leaves out the bottom wall's part between nodes of one arc (integrated apart,
        :class:`~magcilia.fluid.ArcMobility`); ``out``: a zeroed array (n, n, 2, 2), or a
        view of one, to add the kernel to."""
        out = np.zeros((x.shape[0], x.shape[0], 2, 2)) if out is None else out
        self._mean(x, x, out)
        self._top_wall(x, x, self.modes(x[:, 1].max()), out)
        speed = np.linalg.norm(x_t, axis=1)
        self._row(x, x, out, labels=labels, tangent=x_t / speed[:, None], t=t, speed=speed)
        _bottom_wall_pairs(x, x, self.kappa, 1 / (2 * self.viscosity * self.width), *(
            (labels, labels) if not own_image else (np.full(x.shape[0], -1, dtype=np.int64),) * 2), True, out)
        return out

    def matrix(self, x: NDArray, x0: NDArray, modes: int | None = None) -> NDArray:
        """``G(x_i, x0_j)`` (n, m, 2, 2) [m/(N s)] for targets ``x`` (n, 2) and sources ``x0`` (m, 2),
        no two of them at the same point or its periodic image."""
        x, x0 = np.atleast_2d(x).astype(float), np.atleast_2d(x0).astype(float)
        out = np.zeros((x.shape[0], x0.shape[0], 2, 2))
        self._mean(x, x0, out)
        self._walls(x, x0, modes or self.modes(max(x[:, 1].max(), x0[:, 1].max())), out)
        self._row(x, x0, out)
        return out

    def regular_matrix(self, x: NDArray, tangent: NDArray, modes: int | None = None) -> NDArray:
        """``G(x_i, x_j) + log|x_i - x_j| I / (4 pi mu)`` (n, n, 2, 2) among the points ``x`` (n, 2)
        of an arc, with its limit on the diagonal (``tangent``: the arc's unit tangents)."""
        x = np.asarray(x, dtype=float)
        out = np.zeros((x.shape[0], x.shape[0], 2, 2))
        self._mean(x, x, out)
        self._walls(x, x, modes or self.modes(x[:, 1].max()), out)
        self._row(x, x, out, labels=np.zeros(x.shape[0], dtype=np.int64), tangent=tangent)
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
        K = self.arcs_kernel(x, x_t, np.zeros(n, dtype=np.int64), chebyshev_nodes(n))
        A = (np.pi / n) * K.transpose(0, 2, 1, 3)
        log = chebyshev_log_matrix(n) / (4 * np.pi * self.viscosity)
        for c in range(2):
            A[:, c, :, c] += log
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



@kernel(inline=True)
def _half_angles(x: NDArray, kappa: float) -> tuple[NDArray, NDArray, NDArray]:
    """Per point: ``cos``, ``sin`` of ``kappa x / 2`` and ``exp(-kappa y)``."""
    return np.cos(0.5 * kappa * x[:, 0]), np.sin(0.5 * kappa * x[:, 0]), np.exp(-kappa * x[:, 1])


@kernel
def _row_pairs(x: NDArray, x0: NDArray, kappa: float, scale: float, labels: NDArray, labels0: NDArray,
               t: NDArray, t0: NDArray, by_parameter: bool, tangent: NDArray, speed: NDArray, symmetric: bool,
               out: NDArray) -> None:
    """Add ``G_row`` (module docstring) for targets ``x`` (n, 2) and sources ``x0`` (m, 2) to
    ``out`` (n, m, 2, 2), ``scale = 1 / (2 mu W)``. ``symmetric``: ``x0`` is ``x`` (with
    its labels and parameters), and each pair is formed once, ``G(x_j, x_i) = G(x_i,
    x_j)^T`` (reciprocity).

    For a pair on one arc (``labels[i] == labels0[j] >= 0``) the logarithm ``-log r / (4 pi mu)``
    of the free-space Stokeslet is taken out: with ``by_parameter`` it is replaced by
    ``-log|t_i - t0_j| / (4 pi mu)`` (in the arc's parameter), else left out. At ``r = 0`` the
    limits: the log part ``-log(kappa) / kappa`` (``- log(speed_i) / kappa`` more with
    ``by_parameter``), ``S1 -> tau_y^2 / kappa``, ``T1 -> tau_x tau_y / kappa`` (``tangent``).
    Per pair ``D = (1 - q)^2 + 4 q sin^2(kappa xi / 2)`` from per-point half angles, free of
    cancellation as ``r -> 0``.
    """
    ch, sh, e = _half_angles(x, kappa)
    ch0, sh0, e0 = _half_angles(x0, kappa)
    for i in range(x.shape[0]):
        for j in range(i if symmetric else 0, x0.shape[0]):
            xi, s = x[i, 0] - x0[j, 0], x[i, 1] - x0[j, 1]
            own = labels[i] >= 0 and labels[i] == labels0[j]
            if own and xi == 0.0 and s == 0.0:
                log = -np.log(kappa) / kappa
                if by_parameter:
                    log -= np.log(speed[i]) / kappa
                s1 = tangent[i, 1] ** 2 / kappa
                t1 = tangent[i, 0] * tangent[i, 1] / kappa
            else:
                q = e[i] / e0[j] if s >= 0.0 else e0[j] / e[i]
                half_sin = sh[i] * ch0[j] - ch[i] * sh0[j]
                half_cos = ch[i] * ch0[j] + sh[i] * sh0[j]
                sin2 = half_sin * half_sin
                cos, sin = 1.0 - 2.0 * sin2, 2.0 * half_sin * half_cos
                D = (1.0 - q) ** 2 + 4.0 * q * sin2
                s1 = abs(s) * (q * cos - q * q) / D
                t1 = s * q * sin / D
                log = -0.5 * np.log(D) / kappa
                if own:
                    log += (np.log(abs(t[i] - t0[j])) if by_parameter else 0.5 * np.log(xi * xi + s * s)) / kappa
            out[i, j, 0, 0] += scale * (log - s1)
            out[i, j, 1, 1] += scale * (log + s1)
            out[i, j, 0, 1] += scale * t1
            out[i, j, 1, 0] += scale * t1
            if symmetric and j != i:
                out[j, i, 0, 0] += scale * (log - s1)
                out[j, i, 1, 1] += scale * (log + s1)
                out[j, i, 0, 1] += scale * t1
                out[j, i, 1, 0] += scale * t1


@kernel(inline=True)
def _series_modes(kappa: float, clearance: float, H: float, decay: float) -> int:
    """Modes of the top wall's series until its terms, which fall as ``exp(-k clearance)``
    (``clearance = 2H - y - y0`` for a pair), fall below ``exp(-decay)`` of its first; at
    least four."""
    return max(4, int(np.ceil(decay / (kappa * max(clearance, 1e-6 * H)))))


@kernel
def _top_wall_pairs(x: NDArray, x0: NDArray, kappa: float, H: float, scale: float, modes: int, decay: float,
                    symmetric: bool, out: NDArray) -> None:
    """Add the top wall's part of ``G_walls`` (``h - h_0``, module docstring), modes ``k = m kappa``
    for ``m = 1 .. modes`` at most, for targets ``x`` (n, 2) and sources ``x0`` (m, 2) to
    ``out`` (n, m, 2, 2), ``scale = 2 / (mu W)``: for each pair the modes until its terms
    fall below ``exp(-decay)`` of its first (:func:`_series_modes`; a pair low in the
    channel needs fewer than one near mid-height); ``symmetric``: ``x0`` is ``x``, each
    pair formed once (``h`` and ``h_0`` are each reciprocal, so their difference is).

    A mode's ``h = sum_p e_p(y) c_p(y0)`` with ``e = (e^{-ky}, y e^{-ky}, e^{-k(H-y)}, (H - y)
    e^{-k(H-y)})``; the four coefficients ``c`` (and their ``y0``-derivatives) make ``g_inf
    + h`` vanish with its ``y``-derivative on both walls: one 4 x 4 matrix a mode (it does
    not depend on ``y0``), inverted once; then ``h_0`` is taken out of ``c``. The velocity
    components: ``G_xx = scale sum h_{y y0} cos``, ``G_xy = -scale sum k h_y sin``,
    ``G_yx = scale sum k h_{y0} sin``, ``G_yy = scale sum k^2 h cos`` of ``k (x - x0)``.

    The per-point factors of the modes follow from those of the first by products
    (``e^{-(m + 1) kappa y} = e^{-m kappa y} e^{-kappa y}``, the angle addition for ``cos,
    sin(m kappa x)``). The sources are ordered from the highest, so that the pairs of a
    target that still need a mode are a leading run of them, and the modes are summed
    over that run, one contiguous slice of each factor (a loop the compiler vectorises).
    """
    n, m = x.shape[0], x0.shape[0]
    order0 = np.argsort(-x0[:, 1])  # the sources from the highest: a target's pairs need ever fewer modes
    order = order0 if symmetric else np.arange(n)
    A_inv = np.empty((modes, 4, 4))
    quarter = np.empty((modes, 3))  # 1 / (4 k), 1 / (4 k^2), 1 / (4 k^3)
    A = np.empty((4, 4))
    for mode in range(modes):
        k = (mode + 1) * kappa
        E = np.exp(-k * H)
        A[0, 0], A[0, 1], A[0, 2], A[0, 3] = 1.0, 0.0, E, H * E  # h(0), h_y(0), h(H), h_y(H) in (a, b, c, d)
        A[1, 0], A[1, 1], A[1, 2], A[1, 3] = -k, 1.0, k * E, (k * H - 1.0) * E
        A[2, 0], A[2, 1], A[2, 2], A[2, 3] = E, H * E, 1.0, 0.0
        A[3, 0], A[3, 1], A[3, 2], A[3, 3] = -k * E, (1.0 - k * H) * E, k, -1.0
        A_inv[mode] = np.linalg.inv(A)
        quarter[mode, 0], quarter[mode, 1], quarter[mode, 2] = 0.25 / k, 0.25 / (k * k), 0.25 / (k * k * k)
    c, c_y0 = np.empty((modes, 4, m)), np.empty((modes, 4, m))  # per mode and source (in order0)
    cos0, sin0 = np.empty((modes, m)), np.empty((modes, m))
    g, g_y0 = np.empty(4), np.empty(4)
    heights0 = np.empty(m)
    for jj in range(m):
        j = order0[jj]
        y0 = heights0[jj] = x0[j, 1]
        up = H - y0
        c1, s1, b1, a1 = np.cos(kappa * x0[j, 0]), np.sin(kappa * x0[j, 0]), np.exp(-kappa * y0), np.exp(-kappa * up)
        cm, sm, e0, eH = 1.0, 0.0, 1.0, 1.0
        for mode in range(modes):
            k = (mode + 1) * kappa
            r1, r2, r3 = quarter[mode, 0], quarter[mode, 1], quarter[mode, 2]
            cm, sm = cm * c1 - sm * s1, sm * c1 + cm * s1  # cos, sin of k x0
            e0, eH = e0 * b1, eH * a1  # exp(-k y0), exp(-k (H - y0))
            cos0[mode, jj], sin0[mode, jj] = cm, sm
            g[0], g[1] = (1.0 + k * y0) * e0 * r3, y0 * e0 * r1  # g_inf, g_inf_y on the walls
            g[2], g[3] = (1.0 + k * up) * eH * r3, -up * eH * r1
            g_y0[0], g_y0[1] = -y0 * e0 * r1, (1.0 - k * y0) * e0 * r1
            g_y0[2], g_y0[3] = up * eH * r1, (1.0 - k * up) * eH * r1
            M = A_inv[mode]
            for p in range(4):
                c[mode, p, jj] = -(M[p, 0] * g[0] + M[p, 1] * g[1] + M[p, 2] * g[2] + M[p, 3] * g[3])
                c_y0[mode, p, jj] = -(M[p, 0] * g_y0[0] + M[p, 1] * g_y0[1] + M[p, 2] * g_y0[2] + M[p, 3] * g_y0[3])
            # h_0 = -exp(-k (y + y0)) (1 + k (y + y0) + 2 k^2 y y0) / (4 k^3), the bottom wall's alone
            c[mode, 0, jj] += (1.0 + k * y0) * e0 * r3
            c[mode, 1, jj] += (1.0 + 2.0 * k * y0) * e0 * r2
            c_y0[mode, 0, jj] -= y0 * e0 * r1
            c_y0[mode, 1, jj] += (1.0 - 2.0 * k * y0) * e0 * r1
    e, e_y = np.empty((modes, 4, n)), np.empty((modes, 4, n))  # per mode and target (in order)
    cos, sin = np.empty((modes, n)), np.empty((modes, n))
    for ii in range(n):
        i = order[ii]
        y = x[i, 1]
        c1, s1, b1, a1 = np.cos(kappa * x[i, 0]), np.sin(kappa * x[i, 0]), np.exp(-kappa * y), np.exp(-kappa * (H - y))
        cm, sm, below, above = 1.0, 0.0, 1.0, 1.0
        for mode in range(modes):
            k = (mode + 1) * kappa
            cm, sm = cm * c1 - sm * s1, sm * c1 + cm * s1
            below, above = below * b1, above * a1
            e[mode, 0, ii], e[mode, 1, ii], e[mode, 2, ii], e[mode, 3, ii] = below, y * below, above, (H - y) * above
            e_y[mode, 0, ii], e_y[mode, 1, ii] = -k * below, (1.0 - k * y) * below
            e_y[mode, 2, ii], e_y[mode, 3, ii] = k * above, (k * (H - y) - 1.0) * above
            cos[mode, ii], sin[mode, ii] = cm, sm
    xx, xy, yx, yy = np.empty(m), np.empty(m), np.empty(m), np.empty(m)
    for ii in range(n):
        i = order[ii]
        y = x[i, 1]
        start = ii if symmetric else 0
        xx[start:], xy[start:], yx[start:], yy[start:] = 0.0, 0.0, 0.0, 0.0
        end = m
        for mode in range(modes):
            while end > start and _series_modes(kappa, 2.0 * H - y - heights0[end - 1], H, decay) <= mode:
                end -= 1  # that pair's series is summed
            if end == start:
                break
            k = (mode + 1) * kappa
            p0, p1, p2, p3 = e[mode, 0, ii], e[mode, 1, ii], e[mode, 2, ii], e[mode, 3, ii]
            q0, q1, q2, q3 = e_y[mode, 0, ii], e_y[mode, 1, ii], e_y[mode, 2, ii], e_y[mode, 3, ii]
            ci, si = cos[mode, ii], sin[mode, ii]
            # slices from 0: numba's loops vectorise over ranges that start at zero
            u0, u1, u2, u3 = c[mode, 0, start:end], c[mode, 1, start:end], c[mode, 2, start:end], c[mode, 3, start:end]
            v0, v1 = c_y0[mode, 0, start:end], c_y0[mode, 1, start:end]
            v2, v3 = c_y0[mode, 2, start:end], c_y0[mode, 3, start:end]
            cj, sj = cos0[mode, start:end], sin0[mode, start:end]
            sxx, sxy, syx, syy = xx[start:end], xy[start:end], yx[start:end], yy[start:end]
            for jj in range(end - start):
                h = p0 * u0[jj] + p1 * u1[jj] + p2 * u2[jj] + p3 * u3[jj]
                h_y = q0 * u0[jj] + q1 * u1[jj] + q2 * u2[jj] + q3 * u3[jj]
                h_y0 = p0 * v0[jj] + p1 * v1[jj] + p2 * v2[jj] + p3 * v3[jj]
                h_yy0 = q0 * v0[jj] + q1 * v1[jj] + q2 * v2[jj] + q3 * v3[jj]
                cos_d = ci * cj[jj] + si * sj[jj]
                sin_d = si * cj[jj] - ci * sj[jj]
                sxx[jj] += h_yy0 * cos_d
                sxy[jj] -= k * h_y * sin_d
                syx[jj] += k * h_y0 * sin_d
                syy[jj] += k * k * h * cos_d
        for jj in range(start, m):
            j = order0[jj]
            out[i, j, 0, 0] += scale * xx[jj]
            out[i, j, 0, 1] += scale * xy[jj]
            out[i, j, 1, 0] += scale * yx[jj]
            out[i, j, 1, 1] += scale * yy[jj]
            if symmetric and j != i:
                out[j, i, 0, 0] += scale * xx[jj]
                out[j, i, 1, 0] += scale * xy[jj]
                out[j, i, 0, 1] += scale * yx[jj]
                out[j, i, 1, 1] += scale * yy[jj]


@kernel
def _bottom_wall_pairs(x: NDArray, x0: NDArray, kappa: float, scale: float, labels: NDArray, labels0: NDArray,
                       symmetric: bool, out: NDArray) -> None:
    """Add ``G_0`` (module docstring) for targets ``x`` (n, 2) and sources ``x0`` (m, 2) to
    ``out`` (n, m, 2, 2), ``scale = 1 / (2 mu W)``, except the pairs on one arc
    (``labels[i] == labels0[j] >= 0``); ``symmetric``: ``x0`` is ``x`` (its labels too),
    each pair formed once (reciprocity). With ``z = q e^{i kappa xi}`` and ``w = 1 - z``:
    ``Re P_-1 = -log|w|``, ``P_0 = z / w``, ``P_1 = P_0 / w``, ``|w|^2 = (1 - q)^2 + 4 q
    sin^2(kappa xi / 2)``."""
    ch, sh, e = _half_angles(x, kappa)
    ch0, sh0, e0 = _half_angles(x0, kappa)
    for i in range(x.shape[0]):
        y = x[i, 1]
        for j in range(i if symmetric else 0, x0.shape[0]):
            if labels[i] >= 0 and labels[i] == labels0[j]:
                continue
            y0 = x0[j, 1]
            Y, yy0 = y + y0, y * y0
            q = e[i] * e0[j]
            half_sin = sh[i] * ch0[j] - ch[i] * sh0[j]
            half_cos = ch[i] * ch0[j] + sh[i] * sh0[j]
            sin2 = half_sin * half_sin
            zr, zi = q * (1.0 - 2.0 * sin2), q * 2.0 * half_sin * half_cos
            wr, wi = 1.0 - zr, -zi
            w2 = (1.0 - q) ** 2 + 4.0 * q * sin2
            p_1 = -0.5 * np.log(w2)
            p0r, p0i = (zr * wr + zi * wi) / w2, (zi * wr - zr * wi) / w2  # z / w
            p1r, p1i = (p0r * wr + p0i * wi) / w2, (p0i * wr - p0r * wi) / w2  # P_0 / w
            xx = -scale * (p_1 / kappa - Y * p0r + 2.0 * yy0 * kappa * p1r)
            yy = -scale * (p_1 / kappa + Y * p0r + 2.0 * yy0 * kappa * p1r)
            xy = scale * ((y0 - y) * p0i - 2.0 * yy0 * kappa * p1i)
            yx = scale * ((y0 - y) * p0i + 2.0 * yy0 * kappa * p1i)
            out[i, j, 0, 0] += xx
            out[i, j, 1, 1] += yy
            out[i, j, 0, 1] += xy
            out[i, j, 1, 0] += yx
            if symmetric and j != i:
                out[j, i, 0, 0] += xx
                out[j, i, 1, 1] += yy
                out[j, i, 1, 0] += xy
                out[j, i, 0, 1] += yx
