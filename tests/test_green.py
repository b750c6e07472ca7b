"""The Green's function of the periodic channel and the boundary-integral arc against the
finite elements, identities of the Stokes flow, and spectral convergence."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from magcilia.analytical import point_force_flux
from magcilia.fluid import MeshGrading, PeriodicChannel
from magcilia.fluid.green import ChannelGreen, arc_at_nodes, chebyshev_log_matrix, chebyshev_nodes
from magcilia.validation.plate import boundary_integral_plate_flux, plate_flux

L = 100e-6
W, H, MU = 167e-6, 2 * L, 1e-3


def test_finite_element_point_force_field_converges_to_the_green_function_at_third_order_or_better():
    green = ChannelGreen(W, H, MU)
    source = np.array([[0.4 * W, 0.3 * H]])
    targets = np.array([[0.9 * W, 0.5 * H], [0.1 * W, 0.8 * H], [0.45 * W, 0.05 * H], [0.7 * W, 0.3 * H]])
    exact = green.matrix(targets, source)[:, 0]  # (targets, 2, 2)
    for force in ([1e-6, 0.0], [0.0, 1e-6]):
        errors = []
        for n in (8, 16, 32):
            channel = PeriodicChannel(W, H, 1, MU, (n, n), grading=MeshGrading.uniform())
            fe = channel.solve_point_forces(source, [force]).velocity(targets)
            errors.append(np.abs(fe - exact @ force).max() / np.abs(exact @ force).max())
        order = -np.polyfit(np.log([8, 16, 32]), np.log(errors), 1)[0]
        assert errors[-1] < 5e-4
        assert order >= 3.0, errors


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(0.0, 1.0), min_size=4, max_size=4))
def test_green_function_is_reciprocal(u):
    """Lorentz reciprocity: G_ij(x, x0) = G_ji(x0, x)."""
    green = ChannelGreen(W, H, MU)
    x = np.array([[u[0] * W, (0.01 + 0.98 * u[1]) * H]])
    x0 = np.array([[u[2] * W, (0.01 + 0.98 * u[3]) * H]])
    dx = abs(x[0, 0] - x0[0, 0]) % W
    if np.hypot(min(dx, W - dx), x[0, 1] - x0[0, 1]) < 1e-3 * H:  # the same point, or a periodic image
        return
    scale = 1 / (4 * np.pi * MU)
    assert np.allclose(green.matrix(x, x0)[0, 0], green.matrix(x0, x)[0, 0].T, rtol=0, atol=1e-12 * scale)


def test_the_kernel_of_arcs_formed_once_a_pair_is_the_kernel_of_every_pair():
    """The kernel of three arcs (nodes on one set of points: each pair formed once and
    mirrored by reciprocity) against the same sums with the sources a copy of the targets
    (every pair formed on its own, which is reciprocal in itself): the same to round-off."""
    from magcilia.fluid.green import chebyshev_nodes

    green = ChannelGreen(W, H, MU)
    rng = np.random.default_rng(7)
    n = 12
    t = np.tile(chebyshev_nodes(n), 3)
    labels = np.repeat(np.arange(3), n)
    x = np.stack([rng.uniform(0, W, 3 * n), rng.uniform(0.01 * H, 0.6 * H, 3 * n)], axis=1)
    x_t = rng.normal(size=(3 * n, 2)) * 1e-5
    once = green.arcs_kernel(x, x_t, labels, t)
    every = np.zeros_like(once)
    copy = x.copy()
    green._mean(x, copy, every)
    green._top_wall(x, copy, green.modes(x[:, 1].max()), every)
    speed = np.linalg.norm(x_t, axis=1)
    from magcilia.fluid.green import _bottom_wall_pairs, _row_pairs

    scale = 1 / (2 * MU * W)
    _row_pairs(x, copy, green.kappa, scale, labels, labels, t, t, True, x_t / speed[:, None], speed, False, every)
    _bottom_wall_pairs(x, copy, green.kappa, scale, np.full(3 * n, -1), np.full(3 * n, -1), False, every)
    assert np.allclose(once, every, rtol=0, atol=1e-12 * np.abs(every).max())
    assert np.allclose(every, every.transpose(1, 0, 3, 2), rtol=0, atol=1e-12 * np.abs(every).max())


@pytest.mark.parametrize("y0", [0.02 * H, 0.3 * H, 0.9 * H])
def test_flux_through_a_cross_section_is_that_of_the_reciprocal_theorem(y0):
    """int_0^H u_x dy at x - x0 = W/2 of the Green's function equals F_x y0 (H - y0) / (2 mu W)
    for either component of the force: the wall series must cancel the row's flux mode by mode."""
    green = ChannelGreen(W, H, MU)
    t, w = np.polynomial.legendre.leggauss(48)
    y = 0.5 * H * (t + 1)
    section = np.column_stack([np.full(y.size, 0.75 * W), y])
    G = green.matrix(section, np.array([[0.25 * W, y0]]))[:, 0]
    flux = 0.5 * H * (w @ G[:, 0, :])  # flux of a unit F_x and of a unit F_y
    expected = point_force_flux([[0.0, y0]], [[1.0, 0.0]], W, H, MU)
    assert flux[0] == pytest.approx(expected, rel=1e-10)
    assert abs(flux[1]) < 1e-10 * expected


def test_log_matrix_integrates_the_logarithm_of_a_chebyshev_polynomial():
    """int -log|t - t'| T_3(t') / sqrt(1 - t'^2) dt' = (pi / 3) T_3(t), applied to nodal values."""
    t = chebyshev_nodes(12)
    T3 = np.cos(3 * np.arccos(t))
    assert np.allclose(chebyshev_log_matrix(12) @ T3, np.pi / 3 * T3, atol=1e-12)
    assert np.allclose(chebyshev_log_matrix(12) @ np.ones(12), np.pi * np.log(2.0), atol=1e-12)


def test_arc_flux_converges_spectrally_and_the_collocation_converges_to_it():
    """A plate held clear of the wall: the boundary integral converges to ten digits by 16
    nodes; the finite-element collocation (a second method) approaches it."""
    gap = 1 / 16
    bim = [boundary_integral_plate_flux(gap, n) for n in (8, 16, 32)]
    assert abs(bim[1] - bim[2]) < 1e-9 and abs(bim[0] - bim[2]) < 1e-6
    fe = [plate_flux(n, gap=gap) for n in (16, 32)]
    errors = [abs(q - bim[2]) / bim[2] for q in fe]
    assert errors[1] < errors[0] < 2e-3
    assert errors[1] < 3e-4


def _bent(t):
    """A circular arc of length L rising from 0.02 L above the wall, and dx/dt, at t in [-1, 1]."""
    radius, turn = L / 1.2, 1.2 * 0.5 * (t + 1)
    x = np.column_stack([0.5 * W + radius * np.sin(turn), 0.02 * L + radius * (1 - np.cos(turn))])
    return x, 0.6 * radius * np.column_stack([np.cos(turn), np.sin(turn)])


def _sweep(x):
    return np.column_stack([1e-3 * (x[:, 1] - 0.02 * L) / L, -2e-4 * (x[:, 0] - 0.5 * W) / L])


def test_a_curved_arc_converges_spectrally_and_its_density_gives_the_velocity_between_the_nodes():
    green = ChannelGreen(W, H, MU)
    fluxes = [green.arc_flux(*_bent(chebyshev_nodes(n)), _sweep(_bent(chebyshev_nodes(n))[0])) for n in (32, 64, 96)]
    assert abs(fluxes[1] - fluxes[2]) < 1e-8 * abs(fluxes[2])  # the foot along the wall needs the most nodes
    assert abs(fluxes[0] - fluxes[2]) < 1e-3 * abs(fluxes[2])
    # the field of the density, by fine Gauss-Chebyshev quadrature, at arc points between the nodes
    from scipy.interpolate import BarycentricInterpolator

    t = chebyshev_nodes(64)
    x, x_t = _bent(t)
    phi = green.arc_forces(x, x_t, _sweep(x))
    quad_t, quad_w = np.polynomial.chebyshev.chebgauss(2000)  # int h / sqrt(1 - t^2) dt = sum w h(t_q)
    density = BarycentricInterpolator(t, phi)(quad_t) * quad_w[:, None]
    probe = _bent(0.5 * (t[20:24] + t[21:25]))[0]
    u = np.einsum("iqab,qb->ia", green.matrix(probe, _bent(quad_t)[0]), density)
    assert np.allclose(u, _sweep(probe), rtol=0, atol=3e-3 * np.abs(_sweep(probe)).max())


def test_arc_at_nodes_follows_a_polyline_of_the_arc_to_its_interpolation_error():
    t = chebyshev_nodes(24)
    exact, exact_t = _bent(t)
    x, x_t = arc_at_nodes(_bent(np.linspace(-1, 1, 101))[0], 24)
    assert np.abs(x - exact).max() < 1e-6 * L
    assert np.abs(x_t - exact_t).max() < 1e-4 * L
