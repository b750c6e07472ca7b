"""Magnetization and couple against closed forms, numerical integration and shooting."""

import numpy as np
import pytest
from scipy.integrate import solve_bvp, solve_ivp

from magcilia.analytical import straight_strip_couple
from magcilia.beam import CiliumGeometry
from magcilia.magnetics import (
    MU0,
    FunctionField,
    IntegralEquationMagnetization,
    LocalMagnetization,
    MagneticMaterial,
    RotatingField,
    Strips,
    UniformField,
    magnetic_couple,
    rectangle_demagnetisation_factors,
)
from magcilia.statics import static_shape

from reference_forms import exact_pairs, interaction_matrix

L = 100e-6


def straight_strip(n, h, angle=0.0, origin=(0.0, 0.0), length=L):
    s = np.linspace(0.0, length, n + 1)
    nodes = np.stack([origin[0] + s * np.cos(angle), origin[1] + s * np.sin(angle)], axis=-1)[None]
    return Strips.from_nodes(nodes, np.full(n, h))


@pytest.mark.parametrize("psi", [0.3, 1.0, 2.2])
def test_local_model_couple_is_the_closed_form(psi):
    mat = MagneticMaterial(4.6, 0.8)
    strips = straight_strip(10, 2e-6, angle=0.4)
    B0 = 22.6e-3
    field = UniformField(B0, 0.4 + psi)(0.0)
    local = LocalMagnetization(mat)
    couple = magnetic_couple(local.magnetization(strips, field), field, strips) / strips.thickness
    chi_par, chi_perp = 4.6, 0.8 / 1.8  # thin-plate demagnetised values
    assert np.allclose(couple, straight_strip_couple(B0, chi_par, chi_perp, psi), rtol=1e-12)


@pytest.mark.parametrize("aspect", [1.0, 0.2, 0.02])
def test_rectangle_demagnetisation_factors_match_the_averaged_exact_field(aspect):
    """Closed form against the average, by 2-D Gauss quadrature, of the exact field of the
    side charges of a uniformly magnetized rectangle (the integral equation's kernel)."""
    ie = IntegralEquationMagnetization(MagneticMaterial(), None, np.inf)
    l, h = 1.0, aspect
    xg, wg = np.polynomial.legendre.leggauss(200)
    X, Y = np.meshgrid(xg * l / 2, xg * h / 2)
    z = (X + 1j * Y).ravel()
    blocks = exact_pairs(ie, z, np.ones(1, dtype=complex), np.full(1, l), np.full(1, h), np.zeros(z.size, dtype=int))
    average = np.tensordot(np.outer(wg, wg).ravel() / 4, blocks, axes=1)
    n_par, n_perp = rectangle_demagnetisation_factors(aspect)
    assert -average[0, 0] == pytest.approx(n_par, rel=1e-5)
    assert -average[1, 1] == pytest.approx(n_perp, rel=1e-5)
    assert abs(average[0, 1]) < 1e-12


def effective_factors(n, h):
    chi = 4.6
    ie = IntegralEquationMagnetization(MagneticMaterial(chi, chi), None, np.inf)
    strips = straight_strip(n, h)
    out = []
    for angle in (0.0, np.pi / 2):
        field = UniformField(0.01, angle)(0.0)
        m = ie.magnetization(strips, field)[0]
        mean = np.abs(np.sum(m * strips.lengths[0, :, None], axis=0) / L).max()
        out.append((chi * 0.01 / MU0 / mean - 1.0) / chi)
    return np.array(out)


def test_integral_equation_converges_under_refinement():
    """Elements shorter than the thickness resolve the end regions: the changes shrink."""
    factors = np.array([effective_factors(n, 2e-6) for n in (20, 40, 80, 160)])
    steps = np.abs(np.diff(factors, axis=0))
    assert np.all(steps[1:] < steps[:-1])
    assert np.all(factors[:, 0] > 0) and np.all(factors[:, 1] < 1)


def test_effective_demagnetisation_of_a_thin_strip_approaches_the_thin_plate_limits():
    previous = None
    for h in (2e-6, 5e-7, 1e-7):
        n_par, n_perp = effective_factors(40, h)
        assert n_par + n_perp == pytest.approx(1.0, abs=0.02)
        if previous is not None:
            assert n_par < previous[0] and n_perp > previous[1]
        previous = (n_par, n_perp)
    assert previous[0] < 3e-3 and previous[1] > 0.997


def test_periodic_images_in_closed_form_equal_explicit_copies():
    """The periodic kernels sum all images; compare with 41 explicit copies of the cell."""
    W = 1.67 * L
    strips = straight_strip(12, 2e-6, angle=0.6, origin=(0.2 * L, 1e-6))
    field = UniformField(22.6e-3, 1.2)(0.0)
    periodic = IntegralEquationMagnetization(MagneticMaterial(), W, np.inf).magnetization(strips, field)[0]
    copies = 20
    shifted = [np.stack([strips.centers[0] + [k * W, 0.0]]) for k in range(-copies, copies + 1)]
    big = Strips(
        np.concatenate(shifted),
        np.repeat(strips.tangents, 2 * copies + 1, axis=0),
        np.repeat(strips.lengths, 2 * copies + 1, axis=0),
        np.repeat(strips.thickness, 2 * copies + 1, axis=0),
    )
    explicit = IntegralEquationMagnetization(MagneticMaterial(), None, np.inf).magnetization(
        big, np.repeat(field, 2 * copies + 1, axis=0)
    )[copies]
    assert np.max(np.abs(periodic - explicit)) < 2e-3 * np.max(np.abs(periodic))


def test_far_field_dipoles_agree_with_exact_interactions():
    rng = np.random.default_rng(1)
    nodes = []
    for c in range(3):
        theta = 0.3 + np.cumsum(rng.normal(size=20) * 0.05)
        x = np.concatenate([[0], np.cumsum(np.cos(theta))]) * L / 20 + c * 1.67 * L
        y = np.concatenate([[0], np.cumsum(np.sin(theta))]) * L / 20 + 1e-6
        nodes.append(np.stack([x, y], axis=-1))
    strips = Strips.from_nodes(np.array(nodes), np.linspace(2e-6, 1e-6, 20))
    field = RotatingField.metachronal(22.6e-3, 0.02, 3, 0.5)(0.003)
    fast = IntegralEquationMagnetization(MagneticMaterial(), 3 * 1.67 * L, 8.0)
    exact = IntegralEquationMagnetization(MagneticMaterial(), 3 * 1.67 * L, np.inf)
    c_fast = magnetic_couple(fast.magnetization(strips, field), field, strips)
    c_exact = magnetic_couple(exact.magnetization(strips, field), field, strips)
    assert np.max(np.abs(c_fast - c_exact)) < 1e-3 * np.max(np.abs(c_exact))


def shooting_tip(geometry, c0, alpha, continuation_steps=12):
    """Shooting for (EI theta')' + c(s) sin 2(alpha - theta) = 0, theta(0) = 0, theta'(L) = 0,
    c(s) = c0 h(s) / h0, in units of L and EI(0): the root m(0) of m(L) = 0 is followed by
    secant iterations from a weak field up to c0 (the branch that grows from the straight shape)."""
    from scipy.optimize import newton

    Lc, EI0 = geometry.length, geometry.bending_stiffness(0.0)

    def tip_state(m0, c_amp):
        def rhs(s, y):
            e = geometry.bending_stiffness(s * Lc) / EI0
            c = c_amp * geometry.thickness(s * Lc) / geometry.h0
            return [y[1] / e, -c * np.sin(2 * (alpha - y[0])), np.cos(y[0]), np.sin(y[0])]

        return solve_ivp(rhs, (0, 1), [0, m0, 0, 0], rtol=1e-11, atol=1e-13).y[:, -1]

    m0 = 0.0
    for c_amp in np.linspace(0.0, c0 * Lc**2 / EI0, continuation_steps + 1)[1:]:
        first = c_amp * np.sin(2 * alpha) if m0 == 0.0 else m0
        m0 = newton(lambda m, c=c_amp: tip_state(m, c)[1], first, tol=1e-12, maxiter=100)
    return tip_state(m0, c0 * Lc**2 / EI0)[2:] * Lc


def collocation_tip(geometry, c0, alpha, continuation_steps=10):
    """The same boundary-value problem by scipy's collocation solver (solve_bvp), continued
    in the field strength: robust where shooting is ill-conditioned (strong fields)."""
    Lc, EI0 = geometry.length, geometry.bending_stiffness(0.0)
    s = np.linspace(0, 1, 400)
    y = np.vstack([np.zeros_like(s), np.zeros_like(s), s, np.zeros_like(s)])
    for c_amp in np.linspace(0.0, c0 * Lc**2 / EI0, continuation_steps + 1)[1:]:
        def rhs(x, yy, c_amp=c_amp):
            e = geometry.bending_stiffness(x * Lc) / EI0
            c = c_amp * geometry.thickness(x * Lc) / geometry.h0
            return np.vstack([yy[1] / e, -c * np.sin(2 * (alpha - yy[0])), np.cos(yy[0]), np.sin(yy[0])])

        sol = solve_bvp(rhs, lambda a, b: np.array([a[0], b[1], a[2], a[3]]), s, y, tol=1e-9, max_nodes=200000)
        assert sol.success
        s, y = sol.x, sol.y
    return sol.sol(1.0)[2:] * Lc


def magnetoelastic_c0(b0, material, geometry):
    chi_par, chi_perp = material.apparent()
    return b0**2 / (2 * MU0) * (chi_par - chi_perp) * geometry.h0


@pytest.mark.parametrize("b0, alpha", [(5e-3, np.pi / 6), (5e-3, 2 * np.pi / 3), (7e-3, np.pi / 4)])
def test_static_magnetoelastic_equilibrium_matches_shooting(b0, alpha):
    geometry, mat = CiliumGeometry(), MagneticMaterial(4.6, 0.8)
    shape = static_shape(geometry, b0, alpha, n_elements=40, material=mat, model="local", wall=False)
    ref = shooting_tip(geometry, magnetoelastic_c0(b0, mat, geometry), alpha)
    assert np.hypot(*(shape.tip - ref)) < 1e-4 * geometry.length


@pytest.mark.parametrize("alpha", [np.pi / 3, 3 * np.pi / 4])
def test_strong_field_equilibrium_matches_collocation(alpha):
    geometry, mat = CiliumGeometry(), MagneticMaterial(4.6, 0.8)
    shape = static_shape(geometry, 22.6e-3, alpha, n_elements=40, material=mat, model="local", wall=False)
    ref = collocation_tip(geometry, magnetoelastic_c0(22.6e-3, mat, geometry), alpha)
    assert np.hypot(*(shape.tip - ref)) < 1e-3 * geometry.length
    assert np.hypot(*shape.tip) > 0.3 * geometry.length


def test_field_protocols():
    rot = RotatingField.metachronal(0.02, 0.02, 3, np.pi / 3)
    b = rot(0.005)  # a quarter turn: cilium 0 sees +y
    assert np.allclose(b[0], [0.0, 0.02], atol=1e-15)
    assert np.allclose(np.hypot(b[:, 0], b[:, 1]), 0.02)
    assert np.allclose(rot.angle(0.005) - rot.angle(0.0), np.pi / 2)  # counter-clockwise
    assert np.allclose(np.diff(rot.angle(0.0)), -np.pi / 3)
    f = FunctionField(lambda t, i: (t, float(i)), n_cilia=2)
    assert np.allclose(f(0.5), [[0.5, 0.0], [0.5, 1.0]])
    with pytest.raises(ValueError, match="two finite numbers"):
        FunctionField(lambda t, i: (np.nan, 0.0))(0.0)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(chi_parallel=-1.0), "chi_parallel"),
        (dict(chi_perpendicular=-0.1), "chi_perpendicular"),
        (dict(reading="guess"), "reading"),
        (dict(chi_perpendicular=1.2, reading="apparent"), "apparent"),
    ],
)
def test_bad_material_is_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        MagneticMaterial(**kwargs)


def test_bad_field_and_model_are_refused():
    with pytest.raises(ValueError, match="period"):
        RotatingField(0.02, 0.0)
    with pytest.raises(ValueError, match="amplitude"):
        UniformField(-1.0)
    with pytest.raises(ValueError, match="magnetic model"):
        static_shape(model="dipolar")


@pytest.mark.parametrize("nb", [4, 1])
def test_block_jacobi_solve_is_the_dense_solve_and_falls_back_when_blocks_couple_strongly(nb):
    """Several blocks (cilia) and one: the solution of the dense solve, from fresh, kept
    (a nearby matrix's) and unfitting block inverses; the dense LU where the iteration
    diverges (one block never does: its fresh inverse is the direct solve)."""
    from magcilia.magnetics.magnetization import block_jacobi_solve

    rng = np.random.default_rng(1)
    k = 12
    D = rng.normal(size=(nb, k, k)) + 4 * np.eye(k)
    A = 1e-2 * rng.normal(size=(nb * k, nb * k))
    for c in range(nb):
        A[c * k:(c + 1) * k, c * k:(c + 1) * k] = D[c]
    b = rng.normal(size=nb * k)
    exact = np.linalg.solve(A, b)
    x, inverse, sweeps = block_jacobi_solve(A, b, nb)
    assert np.allclose(x, exact, rtol=1e-12, atol=0)
    # the inverses of a nearby matrix (the last time step's) and a start: the same solution
    moved = A + 1e-3 * rng.normal(size=A.shape)
    x_moved, _, sweeps_moved = block_jacobi_solve(moved, b, nb, inverse=inverse, start=x)
    assert np.allclose(x_moved, np.linalg.solve(moved, b), rtol=1e-12, atol=0)
    assert sweeps_moved >= 1
    # inverses that do not fit at all: refreshed, still the solution
    wrong = np.repeat(np.eye(k)[None] * 50.0, nb, axis=0)
    x_wrong, refreshed, _ = block_jacobi_solve(A, b, nb, max_iterations=20, inverse=wrong)
    assert np.allclose(x_wrong, exact, rtol=1e-12, atol=0)
    assert not np.allclose(refreshed, wrong)
    strong = A + 3.0 * rng.normal(size=A.shape)  # iteration diverges: the dense LU answers
    assert np.allclose(block_jacobi_solve(strong, b, nb)[0], np.linalg.solve(strong, b), rtol=1e-10, atol=0)


def test_integral_magnetization_of_several_cilia_solves_the_assembled_system():
    """Three bent cilia in a periodic cell: the block-Jacobi magnetization satisfies the
    collocated equation ``(I - chi T) M = chi H0`` assembled independently."""
    from magcilia.magnetics.magnetization import susceptibility_tensors

    s = np.linspace(0.0, L, 21)
    nodes = np.stack([np.stack([a + 0.6 * s * np.cos(0.8 * s / L), 0.6 * s * np.sin(0.8 * s / L) + 1e-6], -1)
                      for a in (0.0, 1.67 * L, 3.34 * L)])
    strips = Strips.from_nodes(nodes, np.full(20, 2e-6))
    model = IntegralEquationMagnetization(MagneticMaterial(4.6, 0.8), period=5.01 * L)
    B = np.array([[3e-3, 20e-3], [-10e-3, 15e-3], [12e-3, -5e-3]])
    M = model.magnetization(strips, B).reshape(-1)
    chi = susceptibility_tensors(strips, 4.6, 0.8).reshape(-1, 2, 2)
    T = interaction_matrix(model, strips)
    lhs = M - np.einsum("eij,ejk->eik", chi, T.reshape(-1, 2, T.shape[1])).reshape(T.shape) @ M
    rhs = np.einsum("eij,ej->ei", chi, np.repeat(B, 20, axis=0) / MU0).reshape(-1)
    assert np.allclose(lhs, rhs, rtol=0, atol=1e-12 * np.abs(rhs).max())


def test_strips_and_susceptibility_tensors_are_the_chords_and_their_frame():
    """The compiled chords of :meth:`Strips.from_nodes` rebuild the nodes (``x_e + l_e t_e =
    x_{e+1}``, centres halfway, unit tangents), and ``chi = chi_par t t^T + chi_perp n n^T``
    has ``t`` and ``n`` as eigenvectors with eigenvalues ``chi_par`` and ``chi_perp``;
    coincident nodes are refused."""
    from magcilia.magnetics.magnetization import susceptibility_tensors

    rng = np.random.default_rng(3)
    nodes = np.cumsum(rng.uniform(-1.0, 1.0, (3, 13, 2)) * 5e-6, axis=1)
    q = np.concatenate([nodes, np.zeros((3, 13, 1))], axis=-1)  # a strided view, as the coupled step passes
    strips = Strips.from_nodes(q[..., :2], np.full(12, 2e-6))
    t = strips.tangents
    assert np.allclose(np.linalg.norm(t, axis=-1), 1.0, rtol=0, atol=4e-16)
    assert np.allclose(nodes[:, :-1] + strips.lengths[..., None] * t, nodes[:, 1:], rtol=0, atol=1e-20)
    assert np.allclose(strips.centers, 0.5 * (nodes[:, 1:] + nodes[:, :-1]), rtol=0, atol=1e-21)
    chi = susceptibility_tensors(strips, 4.6, 0.8)
    n = strips.normals
    assert np.allclose(np.einsum("ceij,cej->cei", chi, t), 4.6 * t, rtol=0, atol=5e-15)
    assert np.allclose(np.einsum("ceij,cej->cei", chi, n), 0.8 * n, rtol=0, atol=5e-15)
    assert np.allclose(chi, np.swapaxes(chi, -1, -2), rtol=0, atol=2e-15)
    nodes[1, 5] = nodes[1, 4]
    with pytest.raises(ValueError, match="positive length"):
        Strips.from_nodes(nodes, np.full(12, 2e-6))

