"""The boundary-integral mobility of the cilia as arcs (:mod:`magcilia.fluid.arcs`) and the
compiled parts of the channel's Green's function it is built on (:mod:`magcilia.fluid.green`)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from magcilia.analytical import point_force_flux
from magcilia.config import Case
from magcilia.coupling import DivergenceError
from magcilia.fluid import ArcMobility, ChannelGreen
from magcilia.fluid.arcs import spline_matrices
from magcilia.fluid.green import chebyshev_nodes
from magcilia.model import CiliaModel

from reference_forms import channel_green

L, W, H, MU = 100e-6, 167e-6, 200e-6, 1e-3


def recovery_shape(s: np.ndarray, foot: float = 30e-6) -> np.ndarray:
    """Nodes of a cilium in its recovery stroke: along the wall a micrometre above it, its
    tip curled up, at reference arc lengths ``s``."""
    u = s / L
    return np.column_stack([foot + s * (1 - 0.2 * u**3), 1e-6 + 0.3e-6 * u + 25e-6 * u**5])


def nodal_velocities(s: np.ndarray) -> np.ndarray:
    """A sweep back along the wall with a lift growing to the tip [m/s], at the free nodes."""
    u = s[1:] / L
    return np.column_stack([-1e-3 * u, 2e-4 * u**2])


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_compiled_channel_green_is_its_numpy_form(seed):
    """The Green's function from the compiled pair kernels equals the numpy array form of
    its three parts (mean flow, walls, row) for random targets and sources."""
    rng = np.random.default_rng(seed)
    green = ChannelGreen(W, H, MU)
    x = np.column_stack([rng.uniform(0, W, 23), rng.uniform(0.2e-6, 0.6 * H, 23)])
    x0 = np.column_stack([rng.uniform(0, W, 17), rng.uniform(0.2e-6, 0.6 * H, 17)])
    modes = green.modes(0.6 * H)
    reference = channel_green(green, x, x0, modes)
    assert np.max(np.abs(green.matrix(x, x0, modes) - reference)) < 1e-11 * np.max(np.abs(reference))


def test_regular_part_on_one_arc_is_the_limit_of_the_green_function_less_its_logarithm():
    """``regular_matrix``: off the diagonal ``G + log(r) I / (4 pi mu)``; on it, the limit of
    that expression for a source approaching the target along the tangent."""
    green = ChannelGreen(W, H, MU)
    x = recovery_shape(np.linspace(0, L, 9))
    tangent = np.gradient(x, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1)[:, None]
    K = green.regular_matrix(x, tangent)
    r = np.linalg.norm(x[:, None] - x[None], axis=2)
    off = ~np.eye(len(x), dtype=bool)
    G = np.array([[green.matrix(x[i:i + 1], x[j:j + 1])[0, 0] if i != j else np.zeros((2, 2))
                   for j in range(len(x))] for i in range(len(x))])
    assert np.allclose(K[off], (G + (np.log(np.where(off, r, 1.0)) / (4 * np.pi * MU))[..., None, None]
                                * np.eye(2))[off], rtol=1e-10, atol=1e-12 * np.abs(K).max())
    errors = []
    for eps in (1e-9, 1e-10):
        near = x + eps * tangent
        limit = np.array([green.matrix(x[i:i + 1], near[i:i + 1])[0, 0] for i in range(len(x))])
        limit += np.log(eps) / (4 * np.pi * MU) * np.eye(2)
        errors.append(np.max(np.abs(limit - K[np.arange(len(x)), np.arange(len(x))])))
    assert errors[1] < 0.2 * errors[0] and errors[1] < 1e-5 * np.abs(K).max()  # an O(eps) approach


def arc_quantities(nodes: int, fine: int, n_elements: int = 20) -> np.ndarray:
    """Total x-force [N/m] and flux [m^2/s] of the recovery shape moving with the nodal
    velocities, from the arcs' mobility at ``nodes`` and ``fine`` nodes."""
    s = np.linspace(0, L, n_elements + 1)
    X = recovery_shape(s)
    mobility = ArcMobility(ChannelGreen(W, H, MU), X[:1], s, nodes, fine)
    M, w = mobility.matrix_and_flux_weights(X[1:])
    F = np.linalg.solve(M, nodal_velocities(s).ravel())
    return np.array([F[0::2].sum(), w @ F])


def test_arc_mobility_converges_spectrally_in_its_nodes():
    """A cilium a micrometre above the wall: force and flux at 34, 48 and 96 Chebyshev
    nodes (the wall image on eight times as many) against 256: the error falls by orders
    of magnitude with the nodes (spectral, not algebraic, convergence)."""
    reference = arc_quantities(256, 2048)
    errors = [np.max(np.abs(arc_quantities(n, 8 * n) / reference - 1)) for n in (34, 48, 96)]
    assert errors[0] < 1e-3 and errors[1] < 1e-4 * 0.5 and errors[2] < 2e-6
    assert errors[2] < 0.05 * errors[0]


def test_the_wall_image_of_an_arc_near_the_wall_needs_the_fine_quadrature():
    """On the arc's own nodes the image of an arc a micrometre above the wall is not
    integrated (the flux is percents off at 96 nodes); on four times as many it is."""
    reference = arc_quantities(256, 2048)
    own = np.max(np.abs(arc_quantities(96, 96) / reference - 1))
    fine = np.max(np.abs(arc_quantities(96, 384) / reference - 1))
    assert own > 1e-2 and fine < 1e-5


def test_under_resolved_wall_image_is_refused_with_the_key_to_raise():
    with pytest.raises(np.linalg.LinAlgError, match="arc_fine_nodes"):
        arc_quantities(34, 34)


def test_arc_mobility_is_symmetric_positive_definite_and_its_flux_is_the_point_force_flux():
    """Two cilia in a cell: ``M`` symmetric positive definite, and the flux of nodal forces
    by the weights ``w . F`` equals the reciprocal identity for the forces on the fluid at
    the quadrature nodes (:func:`~magcilia.analytical.point_force_flux`)."""
    s = np.linspace(0, L, 16)
    feet = (20e-6, 20e-6 + W / 2)
    shapes = [recovery_shape(s, foot) for foot in feet]
    shapes[1][:, 1] += 10e-6 * (s / L) ** 2  # the second one lifted off the wall
    green = ChannelGreen(W, H, MU)
    mobility = ArcMobility(green, np.array([x[0] for x in shapes]), s, 48, 192)
    M, w = mobility.matrix_and_flux_weights(np.concatenate([x[1:] for x in shapes]))
    assert np.allclose(M, M.T) and np.linalg.eigvalsh(M).min() > 0
    forces = np.random.default_rng(3).normal(size=M.shape[0]) * 1e-6
    at, on_fluid = mobility.quadrature_forces(forces)
    assert w @ forces == pytest.approx(point_force_flux(at, on_fluid, W, H, MU), rel=1e-10)


def test_one_arc_with_the_image_on_its_own_nodes_is_the_arc_solver_of_the_green_function():
    """With ``fine = nodes`` the mobility's force density is the one the channel's own arc
    solver (:meth:`ChannelGreen.arc_forces`) gives for the spline's velocity."""
    s = np.linspace(0, L, 11)
    X = recovery_shape(s)
    X[:, 1] += 8e-6  # clear of the wall: the image is smooth on the nodes
    green = ChannelGreen(W, H, MU)
    mobility = ArcMobility(green, X[:1], s, 40, 40)
    v = nodal_velocities(s)
    S, S_t = spline_matrices(s, chebyshev_nodes(40))
    phi = green.arc_forces(S @ X, S_t @ X, S[:, 1:] @ v)
    M, _ = mobility.matrix_and_flux_weights(X[1:])
    _, on_fluid = mobility.quadrature_forces(np.linalg.solve(M, v.ravel()))
    assert np.allclose(on_fluid.ravel(), (np.pi / 40) * phi.ravel(), rtol=1e-9, atol=1e-9 * np.abs(phi).max())


@pytest.mark.parametrize("gradient", [0.0, 200.0])
def test_coupled_steps_with_the_arcs_keep_the_flux_identity_and_the_field(gradient):
    """Sixty coupled steps of the boundary-integral coupling, with and without a back
    pressure: the step's flux, the flux of the flow field reconstructed on the mesh and the
    reciprocal identity (plus the imposed Poiseuille flux) agree."""
    case = Case(numerics=dict(beam_elements=10, fluid_elements=(12, 12), dt=5e-6, coupling="boundary-integral"),
                fluid=dict(pressure_gradient=gradient))
    model = CiliaModel(case)
    state = model.initial_state()
    for _ in range(60):
        state, out = model.step(state)
    field, identity = model.flux_checks(out)
    assert out.flux == pytest.approx(identity, rel=1e-9) and field == pytest.approx(identity, rel=1e-9)
    assert abs(out.flux) > 0


def test_an_under_resolved_wall_image_stops_the_coupled_step_with_its_time():
    case = Case(numerics=dict(beam_elements=10, fluid_elements=(12, 12), dt=5e-6, coupling="boundary-integral",
                              arc_nodes=18, arc_fine_nodes=18))
    model = CiliaModel(case)
    state = model.initial_state()
    state = type(state)(state.q.copy(), state.v, state.a, state.t)
    state.q[..., 1] = 1.02e-6  # every node at the wall
    with pytest.raises(DivergenceError, match=r"arc_fine_nodes \(at t = "):
        for _ in range(3):
            state, _ = model.step(state)


def test_an_indefinite_contact_response_of_the_arcs_names_the_fine_nodes():
    """At the default 41 arc nodes, 123 fine nodes of the wall image (about 3N; 82, 100 and
    140 to 328 run) make the contact response of the default case's first step indefinite
    though the collocation factorises: the step stops naming numerics.arc_fine_nodes and
    the default 4N."""
    model = CiliaModel(Case(numerics=dict(arc_fine_nodes=123)))
    with pytest.raises(DivergenceError, match=r"not positive definite at t = .*numerics.arc_fine_nodes = 123 .*= 164"):
        model.step(model.initial_state())


def test_a_resumed_run_of_the_default_numerics_gives_the_uninterrupted_result(tmp_path):
    """The boundary integral with the adaptive step, cut after 25 steps and resumed: the
    same steps, times and shapes to the last bit."""
    import xarray as xr

    from magcilia.simulation import run_case

    case = Case(name="arcs", numerics=dict(beam_elements=10, fluid_elements=(10, 10), magnetics="local",
                                           tolerance=1e-3),
                run=dict(beats=0.1, output_every=10, checkpoint_every=7, figures=False))
    assert case.numerics.coupling == "boundary-integral" and case.numerics.adaptive
    full = run_case(case, tmp_path / "full", progress=False)
    run_case(case, tmp_path / "cut", progress=False, max_steps=25)
    resumed = run_case(case, tmp_path / "cut", resume=True, progress=False)
    a, b = (xr.open_dataset(tmp_path / d / "results.nc") for d in ("full", "cut"))
    assert resumed["steps"] == full["steps"] > 25
    assert np.array_equal(a.time.values, b.time.values) and np.array_equal(a.flux.values, b.flux.values)
    assert np.array_equal(a.nodes.values, b.nodes.values)


def prescribed_flux(fluid, X: np.ndarray, velocities: np.ndarray) -> float:
    """The flux [m^2/s] of the free nodes of ``X`` (n + 1, 2) moving at ``velocities``
    (n, 2), through the fluid method's factor alone (``T = 0``: the nodes' motion is
    prescribed) and the coupled solve of the step."""
    from magcilia.coupling import coupled_solve

    n = velocities.shape[0]
    factor = fluid.factor(X[1:], np.zeros((1, 2 * n, 2 * n)))
    v_prime = np.zeros((1, 3 * n))
    translations = np.stack([3 * np.arange(n), 3 * np.arange(n) + 1], axis=1).reshape(-1)
    v_prime[0, translations] = velocities.reshape(-1)
    _, _, forces, _ = coupled_solve(factor, np.zeros((1, 3 * n, 2 * n)), v_prime, np.zeros(2 * n),
                                    np.full(n, -np.inf), translations)
    return float(factor.flux_weights @ forces)


def test_the_two_fluid_methods_give_one_flux_for_a_prescribed_motion_up_to_the_points_error():
    """The recovery shape sweeping back, at the paper's resolution (40 elements, the 28 x 30
    graded mesh), through each fluid method's factor: lifted 10 um off the wall the point
    collocation's flux lies within 1 % of the boundary integral's; a micrometre above the
    wall it is about a tenth low, the error of the point constraint under the fluid's
    elements there (the accuracy page: where the error comes from)."""
    from magcilia.fluid import MeshGrading, PeriodicChannel, PointMobility

    s = np.linspace(0, L, 41)
    v = nodal_velocities(s)
    differences = []
    for lift in (10e-6, 0.0):
        X = recovery_shape(s)
        X[:, 1] += lift
        arcs = ArcMobility(ChannelGreen(W, H, MU), X[:1], s, 56, 224)
        channel = PeriodicChannel(W, H, 1, MU, (28, 30), grading=MeshGrading(x_center=X[0, 0] / W))
        points = PointMobility(channel, 1.1 * L)
        differences.append(prescribed_flux(points, X, v) / prescribed_flux(arcs, X, v) - 1)
        assert not arcs.kinked_nodes(np.zeros((4, 1, 40, 2))).any()  # no mesh: no kink in the arcs' paths
    assert abs(differences[0]) < 0.01 and -0.15 < differences[1] < -0.05
