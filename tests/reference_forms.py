"""Reference forms kept for the tests: plain numpy (and plain Python) versions of what the
package computes in compiled kernels, written from the same formulas in the most direct
way. :mod:`test_kernels` checks each kernel against its form here."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from magcilia.magnetics import Strips
from magcilia.magnetics.magnetization import (
    _side_geometry,
    complex_log,
    complex_sin_cos,
)

# --- magnetics: the interaction matrix T of the integral equation (complex notation
# z = x + i y, fields as H_x - i H_y); ``model`` an IntegralEquationMagnetization.

def _sines(model, z: NDArray) -> tuple[NDArray, NDArray]:
    """``sin(pi z / W)`` and ``cos(pi z / W)`` (periodic cell of width W)."""
    return complex_sin_cos((np.pi / model.period) * z)

def _dipole_kernels(model, zc: NDArray, sin_c: NDArray | None, cos_c: NDArray | None) -> NDArray:
    """The line-dipole kernel ``K(z_e - z_j)`` for all pairs (n, n) of centres ``zc``
    (the diagonal is left finite, for the self terms to replace).

    Periodic: ``(pi/W)^2 / (2 pi sin^2(u_e - u_j))`` with ``u = pi z / W``, the pair sines
    from the centres' own (``sin_c``, ``cos_c``) by ``sin(u_e - u_j) = sin u_e cos u_j -
    cos u_e sin u_j``: 2n transcendental evaluations instead of n^2, and ``sin^2`` needs
    no nearest image. Far pairs have ``|u_e - u_j| >= pi near_factor l / W``, so the
    cancellation in the difference costs at most a factor ``W / (near_factor l)`` of
    round-off (about 1e-14). Alone in space: ``1 / (2 pi (z_e - z_j)^2)``.
    """
    n = zc.size
    if model.period is None:
        pair = np.subtract.outer(zc, zc)
        pair *= pair
        pair[np.diag_indices(n)] = 1.0
        return 1.0 / (2.0 * np.pi) / pair
    pair = np.multiply.outer(sin_c, cos_c)
    pair -= np.multiply.outer(cos_c, sin_c)
    pair *= pair
    pair[np.diag_indices(n)] = 1.0
    return (np.pi / model.period) ** 2 / (2.0 * np.pi) / pair

def _near_pairs(model, centers: NDArray, reach: NDArray) -> tuple[NDArray, NDArray]:
    """Pairs ``(e, j)`` (targets, sources) whose centres lie closer than ``reach[j]``
    (nearest image when periodic), self pairs included."""
    dx = np.subtract.outer(centers[:, 0], centers[:, 0])
    if model.period is not None:
        dx -= model.period * np.rint(dx / model.period)
    dy = np.subtract.outer(centers[:, 1], centers[:, 1])
    dx *= dx
    dy *= dy
    dx += dy
    return np.nonzero(dx < (reach * reach)[None, :])

def interaction_matrix(model, strips: Strips) -> NDArray:
    """``T`` as a (2n, 2n) matrix, rows (target e, component i), columns (source j, component l),
    for the n = nc * ne strips, flattened cilium-major."""
    c = strips.centers.reshape(-1, 2)
    t = strips.tangents.reshape(-1, 2)
    l = strips.lengths.reshape(-1)
    h = strips.thickness.reshape(-1)
    n = c.shape[0]
    zc = c[:, 0] + 1j * c[:, 1]
    tau = t[:, 0] + 1j * t[:, 1]
    sin_c, cos_c = (None, None) if model.period is None else _sines(model, zc)
    # far field: line dipoles, H_x - i H_y = K(z_e - z_j) l_j h_j (M_x + i M_y)_j
    K = _dipole_kernels(model, zc, sin_c, cos_c)
    K *= (l * h)[None, :]
    T = np.empty((n, 2, n, 2))  # [target, i, source, l]
    T[:, 0, :, 0] = K.real
    T[:, 0, :, 1] = -K.imag
    T[:, 1, :, 0] = -K.imag
    T[:, 1, :, 1] = -K.real
    # near pairs and self terms: exact side charges (all images when periodic). The
    # self term is the strip's own field at its centre, consistent with the point
    # collocation of the neighbours, so that the end charges of neighbouring strips
    # with equal magnetization cancel exactly.
    ie, ij = _near_pairs(model, c, model.near_factor * np.maximum(l, h))
    T[ie, :, ij, :] = exact_pairs(model, zc[ie] - zc[ij], tau, l, h, ij)
    return T.reshape(2 * n, 2 * n)


def exact_pairs(model, dz: NDArray, tau: NDArray, l: NDArray, h: NDArray, source: NDArray) -> NDArray:
    """Exact 2x2 blocks (pairs, 2, 2) of the source strips ``source`` (indices into the
    strips' directions ``tau``, lengths ``l`` and thicknesses ``h``) at targets ``dz``
    from their centres (pairs,).

    Side k runs from corner k to corner k+1 with unit direction ``d_k``; the field
    (``H_x - i H_y``) of a unit-charge side at ``z`` (all images when periodic) is
    ``conj(d_k) log(s(z - c_k) / s(z - c_{k+1})) / (2 pi)`` with ``s(u) = sin(pi u / W)``
    (``u`` alone without a period). With the corners ``c_k = z_j + o_k`` at the offsets
    ``o_k = (+-l tau +- i h tau) / 2`` from the source centre and ``a = pi dz / W``,
    ``b_k = pi o_k / W``: ``s(z - c_k) = sin a cos b_k - cos a sin b_k``, so that the pairs
    need two transcendental functions each (not four corners' worth) and the small
    differences ``a - b_k`` of neighbouring strips keep full relative precision (the
    offsets are formed exactly, not as differences of positions). Each ``s(z - c_k)``
    is shared by the two sides meeting at corner k; all sides and pairs in one array.
    """
    offsets, normals = _side_geometry(tau, l, h)
    normals = normals[:, source]
    if model.period is None:
        s = dz - offsets[:, source]  # (4, pairs)
    else:
        sin_a, cos_a = _sines(model, dz)
        sin_b, cos_b = _sines(model, offsets)
        s = sin_a * cos_b[:, source]
        s -= cos_a * sin_b[:, source]
    g = np.conj(1j * normals) * complex_log(s / np.roll(s, -1, axis=0)) / (2.0 * np.pi)
    h_xy = np.stack([g.real, -g.imag])  # (2, 4, pairs): field components of each side
    nu = np.stack([normals.real, normals.imag])  # (2, 4, pairs)
    return np.einsum("iks,jks->sij", h_xy, nu)


# --- beams: the step relation assembled from the dense matrices


def step_relation_dense(beams, scheme, state, external, drag=0.0):
    """``S`` and ``r`` of the step relation from the dense free-DOF mass matrix and tangent:
    ``S = M / (gamma dt) + (beta dt / gamma) K_t(q*) + D``,
    ``r = f_ext - M a* - f_int(q*) - D v*``, at the zero-increment trial ``v*``."""
    from magcilia.beam.newmark import configuration_update

    v_star = scheme.zero_increment_velocity(state.v, state.a)
    q_star = configuration_update(beams, state.q, scheme.increment(v_star, state.v, state.a))
    acceleration = scheme.acceleration(v_star, state.v, state.a)
    M = beams.free_matrix(beams.mass_matrix(state.q))
    f_full, K_full = beams.internal_force_and_tangent(q_star)
    S = M / (scheme.gamma * scheme.dt) + scheme.gain * beams.free_matrix(K_full)
    D = np.broadcast_to(np.asarray(drag, dtype=float), (beams.n_free,))
    S[:, np.arange(beams.n_free), np.arange(beams.n_free)] += D
    r = external - np.einsum("cij,cj->ci", M, acceleration) - beams.free(f_full) - D * v_star
    return v_star, S, r


# --- fluid: the Q2 interpolation weights, vectorised


def q2_weights(mesh, points: NDArray) -> tuple[NDArray, NDArray]:
    """The structured Q2 node indices ``j * nxp + i`` (k, 9) and the tensor-product
    quadratic Lagrange weights ``N_a(eta) N_b(xi)`` (k, 9) at ``points`` (wrapped, inside the
    channel), ``N_{-1} = t (t - 1) / 2``, ``N_0 = 1 - t^2``, ``N_{+1} = t (t + 1) / 2``."""

    def lagrange(t):
        return np.stack([0.5 * t * (t - 1.0), 1.0 - t * t, 0.5 * t * (t + 1.0)], axis=1)

    ex, ey, xi, eta = mesh.locate(points)
    i = (2 * ex[:, None] + np.arange(3)[None, :]) % mesh.nxp
    j = 2 * ey[:, None] + np.arange(3)[None, :]
    nodes = (j[:, :, None] * mesh.nxp + i[:, None, :]).reshape(-1, 9)
    weights = (lagrange(eta)[:, :, None] * lagrange(xi)[:, None, :]).reshape(-1, 9)
    return nodes, weights


# --- fluid: the Green's function of the periodic channel (magcilia.fluid.green), its three
# parts as numpy array expressions over all pairs; ``green`` a ChannelGreen.

def channel_bottom_wall(green, x: NDArray, x0: NDArray) -> NDArray:
    """``G_0``, the bottom wall's part (n, m, 2, 2), from the complex series' closed forms:
    ``z = exp(-kappa (y + y0) + i kappa (x - x0))``, ``P_-1 = -log(1 - z)``, ``P_0 = z / (1 - z)``,
    ``P_1 = z / (1 - z)^2``."""
    kap, scale = green.kappa, 1 / (2 * green.viscosity * green.width)
    y, y0 = x[:, 1][:, None], x0[:, 1][None, :]
    Y, yy0 = y + y0, y * y0
    z = np.exp(-kap * Y + 1j * kap * (x[:, 0][:, None] - x0[:, 0][None, :]))
    p_1, p0, p1 = -np.log1p(-z), z / (1 - z), z / (1 - z) ** 2
    out = np.zeros((x.shape[0], x0.shape[0], 2, 2))
    out[..., 0, 0] = -scale * (p_1.real / kap - Y * p0.real + 2 * yy0 * kap * p1.real)
    out[..., 1, 1] = -scale * (p_1.real / kap + Y * p0.real + 2 * yy0 * kap * p1.real)
    out[..., 0, 1] = scale * ((y0 - y) * p0.imag - 2 * yy0 * kap * p1.imag)
    out[..., 1, 0] = scale * ((y0 - y) * p0.imag + 2 * yy0 * kap * p1.imag)
    return out


def channel_top_wall(green, x: NDArray, x0: NDArray, modes: int) -> NDArray:
    """The top wall's part (n, m, 2, 2): per mode ``k``, the coefficients ``(a, b, c, d)`` of
    ``h = (a + b y) e^{-ky} + (c + d (H - y)) e^{-k(H - y)}`` from one 4 x 4 solve per source
    (``g_inf + h`` and its ``y``-derivative zero on both walls), less the bottom wall's ``h_0``."""
    H, scale = green.height, 2 / (green.viscosity * green.width)
    out = np.zeros((x.shape[0], x0.shape[0], 2, 2))
    xi = x[:, 0][:, None] - x0[:, 0][None, :]
    y, y0 = x[:, 1][None, :, None], x0[:, 1][None, :]
    k = green.kappa * np.arange(1, modes + 1)[:, None]
    E = np.exp(-k * H) * np.ones_like(y0)
    one, zero, kk = np.ones_like(E), np.zeros_like(E), k * np.ones_like(E)
    rows = [[one, zero, E, H * E], [-kk, one, kk * E, (kk * H - 1) * E],
            [E, H * E, one, zero], [-kk * E, (1 - kk * H) * E, kk, -one]]
    A = np.stack([np.stack(r, -1) for r in rows], -2)
    e0, eH, up = np.exp(-k * y0), np.exp(-k * (H - y0)), H - y0
    g_inf = [(1 + k * y0) * e0 / (4 * k**3), y0 * e0 / (4 * k), (1 + k * up) * eH / (4 * k**3), -up * eH / (4 * k)]
    g_inf_y0 = [-y0 * e0 / (4 * k), (1 - k * y0) * e0 / (4 * k), up * eH / (4 * k), (1 - k * up) * eH / (4 * k)]
    solved = np.linalg.solve(A, -np.stack([np.stack(g_inf, -1), np.stack(g_inf_y0, -1)], -1))
    h0 = np.stack([-(1 + k * y0) * e0 / (4 * k**3), -(1 + 2 * k * y0) * e0 / (4 * k**2), 0 * e0, 0 * e0], -1)
    h0_y0 = np.stack([y0 * e0 / (4 * k), -(1 - 2 * k * y0) * e0 / (4 * k), 0 * e0, 0 * e0], -1)
    c, c_y0 = solved[..., 0] - h0, solved[..., 1] - h0_y0

    def homogeneous(coefficients):
        a, b, c_, d = (coefficients[:, None, :, i] for i in range(4))
        kk3 = k[:, :, None]
        below, above = np.exp(-kk3 * y), np.exp(-kk3 * (H - y))
        return ((a + b * y) * below + (c_ + d * (H - y)) * above,
                (b - kk3 * (a + b * y)) * below + (kk3 * (c_ + d * (H - y)) - d) * above)

    (h, h_y), (h_y0, h_yy0) = homogeneous(c), homogeneous(c_y0)
    k3 = k[:, :, None]
    cos, sin = np.cos(k3 * xi[None]), np.sin(k3 * xi[None])
    out[..., 0, 0] = scale * np.einsum("kij,kij->ij", h_yy0, cos)
    out[..., 0, 1] = -scale * np.einsum("kij,kij->ij", k3 * h_y, sin)
    out[..., 1, 0] = scale * np.einsum("kij,kij->ij", k3 * h_y0, sin)
    out[..., 1, 1] = scale * np.einsum("kij,kij->ij", k3**2 * h, cos)
    return out


def channel_row(green, x: NDArray, x0: NDArray) -> NDArray:
    """``G_row``, the row of point forces in free space summed in closed form:
    ``D = 1 - 2 q cos(kappa xi) + q^2``, ``q = exp(-kappa |s|)`` (no coincident pairs)."""
    kap, scale = green.kappa, 1 / (2 * green.viscosity * green.width)
    xi, s = x[:, 0][:, None] - x0[:, 0][None, :], x[:, 1][:, None] - x0[:, 1][None, :]
    q = np.exp(-kap * np.abs(s))
    cos, sin = np.cos(kap * xi), np.sin(kap * xi)
    D = 1 - 2 * q * cos + q**2
    s1, t1, log = np.abs(s) * (q * cos - q**2) / D, s * q * sin / D, -np.log(D) / (2 * kap)
    out = np.zeros((x.shape[0], x0.shape[0], 2, 2))
    out[..., 0, 0], out[..., 1, 1] = scale * (log - s1), scale * (log + s1)
    out[..., 0, 1] = out[..., 1, 0] = scale * t1
    return out


def channel_green(green, x: NDArray, x0: NDArray, modes: int) -> NDArray:
    """``G(x_i, x0_j)`` (n, m, 2, 2): the mean flow, the two walls and the row."""
    y, y0 = x[:, 1][:, None], x0[:, 1][None, :]
    out = channel_bottom_wall(green, x, x0) + channel_top_wall(green, x, x0, modes) + channel_row(green, x, x0)
    out[..., 0, 0] += np.minimum(y, y0) * (green.height - np.maximum(y, y0)) / (
        green.height * green.viscosity * green.width)
    return out
