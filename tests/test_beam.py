"""Co-rotational tapered beams, Newmark stepping and wall contact against independent references."""

import numpy as np
import pytest
import scipy.linalg as sla
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_bvp
from scipy.optimize import nnls

from magcilia.analytical import cantilever_frequencies, end_couple_arc
from magcilia.beam import (
    BeamState,
    BeamStepper,
    CiliaBeams,
    CiliumGeometry,
    ContactError,
    Newmark,
    ResponseColumns,
    active_set_multipliers,
    check_separation,
    closest_approach,
    static_equilibrium,
)

UNIFORM = CiliumGeometry(length=1.0, h0=0.02, h1=0.02, youngs_modulus=1.0, density=1.0)
TAPERED = CiliumGeometry()  # the reference cilium, SI units


def end_moment_load(beams, moment):
    def load(q):
        f = np.zeros((beams.n_cilia, beams.n_dofs))
        f[:, -1] = moment
        return f

    return load


def test_tangent_is_the_derivative_of_the_internal_force():
    b = CiliaBeams(TAPERED, 8, [[0.0, 0.0], [1e-4, 0.0]])
    rng = np.random.default_rng(0)
    q = b.q_rest.copy()
    q[:, 1:, :2] += rng.normal(size=q[:, 1:, :2].shape) * 2e-6
    q[:, :, 2] += np.linspace(0.0, 2.5, b.n_nodes)  # large rotations
    K = b.tangent_stiffness(q)
    K_fd = np.zeros_like(K)
    for k in range(b.n_dofs):
        node, comp = divmod(k, 3)
        h = 1e-7 * (b.l0 if comp < 2 else 1.0)
        qp, qm = q.copy(), q.copy()
        qp[:, node, comp] += h
        qm[:, node, comp] -= h
        K_fd[:, :, k] = (b.internal_force(qp) - b.internal_force(qm)) / (2 * h)
    assert np.max(np.abs(K - K_fd)) < 1e-6 * np.max(np.abs(K))


@pytest.mark.parametrize("turns", [0.25, 0.5, 0.75, 1.0])
def test_end_couple_bends_into_the_exact_circular_arc(turns):
    """u = L (sin t / t - 1), v = (L / t)(1 - cos t), t = M L / EI, up to a full circle."""
    b = CiliaBeams(UNIFORM, 40, [[0.0, 0.0]])
    EI = UNIFORM.bending_stiffness(0.0)
    t = 2 * np.pi * turns
    q, _ = static_equilibrium(b, end_moment_load(b, t * EI), load_steps=max(2, int(8 * turns)))
    u_exact, v_exact = end_couple_arc(t, 1.0)
    tip = b.tip(q)[0]
    assert tip[0] - 1.0 == pytest.approx(u_exact, abs=2e-4)
    assert tip[1] == pytest.approx(v_exact, abs=2e-4)
    assert q[0, -1, 2] == pytest.approx(t, abs=1e-9)


def test_end_couple_error_converges_at_second_order():
    EI = UNIFORM.bending_stiffness(0.0)
    errors = []
    ns = np.array([5, 10, 20, 40])
    for n in ns:
        b = CiliaBeams(UNIFORM, int(n), [[0.0, 0.0]])
        q, _ = static_equilibrium(b, end_moment_load(b, 1.5 * EI), load_steps=2)
        u, v = end_couple_arc(1.5, 1.0)
        errors.append(np.hypot(b.tip(q)[0, 0] - 1.0 - u, b.tip(q)[0, 1] - v))
    order = -np.polyfit(np.log(ns), np.log(errors), 1)[0]
    assert order == pytest.approx(2.0, abs=0.15)


def elastica_tip(geometry, force):
    """Tip of a tapered, extensible cantilever under a dead tip force, by scipy's BVP solver.

    Units of L and EI(0); stretch ``1 + eps``, ``eps = (F . t) / (E A)``:
    theta' = m / e(s), m' = (1 + eps)(fx sin theta - fy cos theta), r' = (1 + eps) t,
    theta(0) = 0, m(1) = 0, r(0) = 0.
    """
    L, EI0 = geometry.length, geometry.bending_stiffness(0.0)
    fx, fy = np.asarray(force) * L**2 / EI0

    def rhs(s, y):
        theta, m = y[0], y[1]
        e = geometry.bending_stiffness(s * L) / EI0
        ea = geometry.youngs_modulus * geometry.thickness(s * L) * L**2 / EI0
        stretch = 1.0 + (fx * np.cos(theta) + fy * np.sin(theta)) / ea
        return np.vstack([m / e, stretch * (fx * np.sin(theta) - fy * np.cos(theta)),
                          stretch * np.cos(theta), stretch * np.sin(theta)])

    def bc(ya, yb):
        return np.array([ya[0], yb[1], ya[2], ya[3]])

    s = np.linspace(0, 1, 200)
    guess = np.vstack([np.zeros_like(s), np.zeros_like(s), s, np.zeros_like(s)])
    sol = solve_bvp(rhs, bc, s, guess, tol=1e-10, max_nodes=100000)
    assert sol.success
    return sol.sol(1.0)[2:] * L


@pytest.mark.parametrize("force_factor", [1.0, 5.0])
def test_tip_force_large_deflection_matches_elastica(force_factor):
    """Tapered reference cilium, dead tip force: error vs the elastica falls at second order."""
    g = TAPERED
    F = force_factor * g.bending_stiffness(0.0) / g.length**2  # N/m per unit depth
    ref = elastica_tip(g, (0.0, F))
    errors = []
    for n in (20, 40):
        b = CiliaBeams(g, n, [[0.0, 0.0]])

        def load(q, b=b):
            f = np.zeros((1, b.n_dofs))
            f[0, -2] = F
            return f

        q, _ = static_equilibrium(b, load, load_steps=5)
        errors.append(np.hypot(*(b.tip(q)[0] - ref)))
    assert errors[1] < 5e-4 * g.length
    assert np.log2(errors[0] / errors[1]) == pytest.approx(2.0, abs=0.3)
    assert ref[1] > 0.3 * g.length  # genuinely large deflection


def test_natural_frequencies_of_a_uniform_cantilever_converge():
    errors = []
    exact = cantilever_frequencies(UNIFORM, 3)
    for n in (5, 10, 20):
        b = CiliaBeams(UNIFORM, n, [[0.0, 0.0]])
        K = b.free_matrix(b.tangent_stiffness(b.q_rest))[0]
        M = b.free_matrix(b.mass_matrix(b.q_rest))[0]
        bending = np.sqrt(sla.eigh(K, M, eigvals_only=True)[:3])  # axial modes are far higher
        errors.append(np.abs(bending - exact) / exact)
    errors = np.array(errors)
    assert np.all(errors[-1] < 1e-4)
    assert np.all(errors[1:] < errors[:-1])


def first_mode(b):
    K = b.free_matrix(b.tangent_stiffness(b.q_rest))[0]
    M = b.free_matrix(b.mass_matrix(b.q_rest))[0]
    w2, V = sla.eigh(K, M)
    return np.sqrt(w2[0]), V[:, 0], M


def strain_energy(b, q):
    ul, t1, t2 = b.local_deformation(q)
    th = np.stack([t1, t2], axis=-1)
    return float(np.sum(0.5 * b.axial_stiffness * ul**2) + 0.5 * np.einsum("cei,eij,cej->", th, b.bending_matrix, th))


def vibrate(gamma, beta, steps_per_period, periods, iterations):
    b = CiliaBeams(UNIFORM, 10, [[0.0, 0.0]])
    w, phi, M = first_mode(b)
    dt = 2 * np.pi / w / steps_per_period
    stepper = BeamStepper(b, Newmark(dt, gamma, beta), lambda t, q: np.zeros((1, b.n_dofs)),
                          newton_iterations=iterations, tolerance=1e-13)
    amplitude = 1e-4 / np.max(np.abs(phi[1::3]))
    q0 = b.q_rest.copy()
    q0[0, 1:, :] += (amplitude * phi).reshape(-1, 3)
    state = BeamState(q0, np.zeros((1, b.n_free)), np.zeros((1, b.n_free)))
    # consistent initial acceleration: M a = -f_int
    state.a[0] = np.linalg.solve(M, -b.free(b.internal_force(q0))[0])
    energies = []
    for _ in range(steps_per_period * periods):
        state = stepper.step(state)
        kinetic = 0.5 * state.v[0] @ b.free_matrix(b.mass_matrix(state.q))[0] @ state.v[0]
        energies.append(kinetic + strain_energy(b, state.q))
    return np.array(energies), strain_energy(b, q0), w * dt


def test_trapezoidal_newmark_conserves_energy():
    energies, e0, _ = vibrate(0.5, 0.25, 40, 3, iterations=20)
    assert np.max(np.abs(energies - e0)) < 1e-6 * e0


def test_reference_newmark_damps_at_the_theoretical_rate():
    """gamma = 1, beta = 1/2: amplitude decays by the spectral radius of the amplification
    matrix of  a1 = (v1 - v0)/dt,  x1 = x0 + dt (v0 + v1)/2,  a1 = -w^2 x1  per step."""
    steps, periods = 40, 3
    energies, e0, h = vibrate(1.0, 0.5, steps, periods, iterations=20)
    A = np.array([[1.0, h], [-h, 1.0 - h * h / 2]]) / (1 + h * h / 2)  # on (w x, v)
    rho = np.max(np.abs(np.linalg.eigvals(A)))
    n = steps * periods
    # energy of the decaying oscillation, averaged over the last period vs the theory
    measured = np.mean(energies[-steps:]) / e0
    expected = np.mean(rho ** (2 * np.arange(n - steps + 1, n + 1)))
    assert measured == pytest.approx(expected, rel=0.02)
    assert measured < 0.9  # the damping is real, not round-off


def test_wall_contact_holds_nodes_at_the_gap_and_balances_the_load():
    gap = 0.1 * TAPERED.h0
    b = CiliaBeams(TAPERED, 20, [[0.0, gap]])
    push = -1e-7  # N/m per node, downwards

    def load(q):
        f = np.zeros((1, b.n_nodes, 3))
        f[0, 1:, 1] = push
        return f.reshape(1, -1)

    q, mu = static_equilibrium(b, load, load_steps=1, gap=gap)
    assert np.min(q[0, :, 1]) >= gap - 1e-15
    assert np.allclose(mu[0], -push, rtol=1e-9)  # each node's contact force carries its load


def test_dynamic_contact_never_lets_a_node_below_the_gap():
    """A field at -40 degrees pulls the cilium (lying on the wall) into the wall."""
    gap = 0.1 * TAPERED.h0
    b = CiliaBeams(TAPERED, 20, [[0.0, gap]])
    EI = TAPERED.bending_stiffness(0.0)
    c = 8 * EI / TAPERED.length**2  # couple per length, strong enough to bend well down

    def load(t, q):
        beta = b.tangent_angles(q)
        return b.couple_load(c * np.sin(2 * (-np.deg2rad(40) - beta)))

    stepper = BeamStepper(b, Newmark(2e-6), load, drag=5e-3, gap=gap)
    state = BeamState.at_rest(b)
    lowest = np.inf
    for _ in range(300):
        state = stepper.step(state)
        lowest = min(lowest, np.min(state.q[0, :, 1]))
    assert lowest >= gap - 1e-12 * TAPERED.length
    assert np.max(stepper.contact_forces) > 0  # contact was active


def test_static_equilibrium_on_the_wall_is_where_damped_motion_comes_to_rest():
    """A couple that presses the clamped cilium onto the wall (a follower load, so the
    static tangent is not symmetric): the static solve with contact must give the shape and
    the contact forces that a heavily damped dynamic run (the time stepper's own contact
    solve) comes to rest at."""
    gap = 0.5 * TAPERED.h0
    b = CiliaBeams(TAPERED, 20, [[0.0, gap]])
    c = 8 * TAPERED.bending_stiffness(0.0) / TAPERED.length**2

    def load(q):
        return b.couple_load(c * np.sin(2 * (-np.deg2rad(40) - b.tangent_angles(q))))

    q, mu = static_equilibrium(b, load, gap=gap)
    assert np.min(q[0, :, 1]) >= gap - 1e-12 * TAPERED.length and np.max(mu) > 0
    stepper = BeamStepper(b, Newmark(2e-6), lambda t, q: load(q), drag=5e-3, gap=gap)
    state = BeamState.at_rest(b)
    for _ in range(5000):
        state = stepper.step(state)
    assert np.max(np.abs(state.q[..., :2] - q[..., :2])) < 1e-3 * TAPERED.length
    assert np.max(np.abs(stepper.contact_forces - mu)) < 1e-2 * np.max(mu)


def test_crossed_cilia_are_reported_with_the_time():
    b = CiliaBeams(TAPERED, 10, [[0.0, 0.0], [50e-6, 0.0]])
    q = b.q_rest
    with pytest.raises(ContactError, match=r"cilia 0 and 1 .* at t = 1\.5"):
        check_separation(q[..., :2], 167e-6, 1e-6, 1.5e-3)
    check_separation(q[..., :2] * [1, 1] + [[[0, 0]], [[0, 5e-6]]], 1e-3, 1e-6, 0.0)


@pytest.mark.parametrize("seed", range(10))
def test_separation_check_of_close_boxes_agrees_with_all_node_pairs(seed):
    """The check computes node distances only where bounding boxes come close; it must
    refuse exactly the shapes whose closest approach over all node pairs and images
    (:func:`closest_approach`) is below the minimum, and name that pair."""
    rng = np.random.default_rng(seed)
    width, n_cilia = 6 * 167e-6, 6
    base = (np.arange(n_cilia) + 0.5) * width / n_cilia
    # random bent shapes that lean over their neighbours: curvature random per cilium
    s = np.linspace(0.0, 100e-6, 21)
    bend = rng.uniform(-3.0, 3.0, size=(n_cilia, 1)) / 100e-6
    angle = np.pi / 2 + bend * s
    ds = np.diff(s)[None, :]
    x = np.concatenate([np.zeros((n_cilia, 1)), np.cumsum(np.cos(angle[:, :-1]) * ds, axis=1)], axis=1)
    y = np.concatenate([np.zeros((n_cilia, 1)), np.cumsum(np.sin(angle[:, :-1]) * ds, axis=1)], axis=1)
    nodes = np.stack([x + base[:, None], y], axis=-1)
    d, i, j = closest_approach(nodes, width)
    for limit in (0.5 * d, 2.0 * d):
        if d < limit:
            with pytest.raises(ContactError, match=rf"cilia ({i} and {j}|{j} and {i}) came within {d:.3e} m"):
                check_separation(nodes, width, limit, 0.0)
        else:
            check_separation(nodes, width, limit, 0.0)


@pytest.mark.parametrize("seed", range(5))
def test_active_set_solves_the_complementarity_problem_as_nnls_does(seed):
    """For SPD ``W`` the LCP is ``min 1/2 mu W mu - (b - z0) mu, mu >= 0``: compare with
    Lawson-Hanson NNLS on the Cholesky factor; the on-demand columns give the same answer."""
    rng = np.random.default_rng(seed)
    m = 30
    X = rng.normal(size=(m, m))
    W = X @ X.T + 0.5 * m * np.eye(m)
    z0, bounds = rng.normal(size=m), rng.normal(size=m)
    mu = active_set_multipliers(z0, W, bounds)
    R = sla.cholesky(W)
    mu_ref, _ = nnls(R, sla.solve_triangular(R, bounds - z0, trans="T"))
    assert np.allclose(mu, mu_ref, atol=1e-10)
    z = z0 + W @ mu
    assert np.all(mu >= 0) and np.all(z >= bounds - 1e-12) and abs(mu @ (z - bounds)) < 1e-10
    lazy = ResponseColumns(m, lambda idx: W[:, idx], symmetric=True)
    assert np.allclose(active_set_multipliers(z0, lazy, bounds), mu, atol=1e-12)


def test_contact_fallback_accepts_a_solution_when_every_bound_is_zero():
    """Regression: the acceptance tolerance was relative to max |bounds| alone, so with all
    bounds zero (nodes exactly at the gap) a round-off violation of 1e-17 was refused."""
    from magcilia.beam.contact import _nonnegative_least_squares

    rng = np.random.default_rng(3)
    X = rng.normal(size=(40, 12))
    W = X @ X.T  # rank 12: singular, as when several wall nodes share a fluid element
    mu_true = np.where(rng.random(40) < 0.5, np.abs(rng.normal(size=40)), 0.0)
    slack = np.where(mu_true > 0, 0.0, np.abs(rng.normal(size=40)))
    z0 = slack - W @ mu_true  # a consistent problem: z = slack >= 0 at mu = mu_true
    mu = _nonnegative_least_squares(z0, W, np.zeros(40))
    z = z0 + W @ mu
    assert np.all(mu >= 0) and np.min(z) > -1e-9 * np.max(np.abs(z0))


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-3e-4, 3e-4), min_size=4, max_size=4), st.floats(1e-4, 1e-3), st.sampled_from([0.5, 0.97]))
def test_bounding_boxes_never_hide_the_closest_approach(offsets, width, second):
    """The separation check looks at node pairs only where bounding boxes come close: for
    any limit above the closest approach over all node pairs (:func:`closest_approach`) it
    finds that approach, to the last bit, and the pair; below it, it finds none closer. The
    second cilium stands mid-cell or at the cell's edge, where the closest approach is
    often to the first one's periodic image."""
    from magcilia.beam.contact import _closest_within_boxes

    b = CiliaBeams(TAPERED, 8, [[0.0, 1e-6], [second * width, 1e-6]])
    q = b.q_rest[..., :2].copy()
    q[0, :, 1] += np.linspace(0, offsets[0], b.n_nodes)
    q[1, :, 0] += np.linspace(0, offsets[1], b.n_nodes)
    q[1, :, 1] += np.linspace(0, offsets[2], b.n_nodes) + offsets[3]
    d, i, j = closest_approach(q, width)
    found, fi, fj = _closest_within_boxes(q, width, d * (1.0 + 1e-12) + 1e-18)
    assert found == d and {fi, fj} == {i, j}
    assert _closest_within_boxes(q, width, d)[0] >= d


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(h0=0.0), "h0"),
        (dict(h1=-1e-6), "h1"),
        (dict(length=-1.0), "length"),
        (dict(youngs_modulus=0.0), "youngs_modulus"),
        (dict(density=-1.0), "density"),
    ],
)
def test_bad_geometry_is_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        CiliumGeometry(**kwargs)


def test_bad_discretisation_and_scheme_are_refused():
    with pytest.raises(ValueError, match="n_elements"):
        CiliaBeams(TAPERED, 0, [[0.0, 0.0]])
    with pytest.raises(ValueError, match="bases"):
        CiliaBeams(TAPERED, 4, [[0.0, 0.0, 1.0]])
    with pytest.raises(ValueError, match="gamma"):
        Newmark(1e-6, gamma=0.3)
    with pytest.raises(ValueError, match="dt"):
        Newmark(0.0)


def test_thicker_tip_is_allowed():
    g = CiliumGeometry(h0=1e-6, h1=2e-6)
    assert g.thickness(g.length) == pytest.approx(2e-6)


def test_step_relation_is_banded_and_its_banded_solve_is_the_dense_solve():
    """S couples the DOFs of neighbouring nodes only (|i - j| <= 5): the banded Cholesky
    solve equals the dense LU for a bent, moving state, and an indefinite S (a step far too
    large for the geometric stiffness) falls back to the LU."""
    from magcilia.beam.newmark import BANDWIDTH, StepRelation, step_relation

    b = CiliaBeams(TAPERED, 12, [[0.0, 0.0], [2e-4, 0.0]])
    rng = np.random.default_rng(4)
    q = b.q_rest.copy()
    q[:, :, 2] += np.linspace(0.0, 1.5, b.n_nodes)
    state = BeamState(q, rng.normal(size=(2, b.n_free)) * 1e-3, rng.normal(size=(2, b.n_free)), 0.0)
    rel = step_relation(b, Newmark(1e-6), state, np.zeros((2, b.n_free)))
    i, j = np.indices(rel.S.shape[1:])
    assert np.all(rel.S[:, np.abs(i - j) > BANDWIDTH] == 0.0)
    rhs = rng.normal(size=(2, b.n_free, 7))
    assert np.allclose(rel.solve(rhs), np.linalg.solve(rel.S, rhs), rtol=1e-10, atol=0)
    X = rng.normal(size=(2, b.n_free, b.n_free))
    indefinite = StepRelation(rel.v_star, X + np.swapaxes(X, 1, 2), rel.r)
    assert np.allclose(indefinite.solve(rhs), np.linalg.solve(indefinite.S, rhs), rtol=1e-8, atol=0)


def test_active_set_started_from_another_set_reaches_the_same_multipliers():
    rng = np.random.default_rng(7)
    m = 25
    X = rng.normal(size=(m, m))
    W = X @ X.T + 0.5 * m * np.eye(m)
    z0, bounds = rng.normal(size=m), rng.normal(size=m)
    cold = active_set_multipliers(z0, W, bounds)
    for start in (cold > 0, np.ones(m, bool), rng.random(m) < 0.5):
        assert np.allclose(active_set_multipliers(z0, W, bounds, start=start), cold, atol=1e-12)


def test_couple_load_lumps_half_of_each_element_couple_on_its_nodes():
    """``couple_load`` (compiled) against the lumping by numpy slices it replaced, to the
    last bit; the load sums to the total couple ``sum m_e l0`` on the rotations only."""
    beams = CiliaBeams(UNIFORM, 9, [[0.0, 0.0], [2.0, 0.0]])
    m = np.random.default_rng(4).normal(size=(2, 9))
    expected = np.zeros((2, beams.n_dofs))
    expected[:, 2 : 3 * 9 : 3] += m * (0.5 * beams.l0)
    expected[:, 5::3] += m * (0.5 * beams.l0)
    load = beams.couple_load(m)
    assert np.array_equal(load, expected)
    assert np.allclose(load[:, 2::3].sum(axis=1), m.sum(axis=1) * beams.l0, rtol=1e-14, atol=0)
    assert not load[:, 0::3].any() and not load[:, 1::3].any()


@settings(max_examples=40, deadline=None)
@given(st.floats(1e-8, 1e-3), st.floats(0.5, 1.0), st.floats(0.05, 1.0), st.integers(1, 3), st.integers(0, 2**31))
def test_newmark_update_leaves_the_clamp_and_the_trial_velocity_makes_no_increment(dt, gamma, beta, n_cilia, seed):
    """``end_of_step`` moves the free nodes by the Newmark increment and never the clamped
    node; at the zero-increment velocity of ``trial`` the configuration does not move."""
    beams = CiliaBeams(UNIFORM, 7, [[float(i), 0.0] for i in range(n_cilia)])
    sc = Newmark(dt, gamma, beta)
    rng = np.random.default_rng(seed)
    q = beams.q_rest + rng.normal(size=beams.q_rest.shape)
    v, a, v_new = (rng.normal(size=(n_cilia, beams.n_free)) * s for s in (1.0, 1.0 / dt, 1.0))
    q_new, _ = sc.end_of_step(q, v, a, v_new)
    assert np.array_equal(q_new[:, 0], q[:, 0])
    _, q_star, _ = sc.trial(q, v, a)
    assert np.allclose(q_star, q, rtol=0, atol=1e-12 * np.abs(q).max())


def _pull_in(b, strength, distance):
    """A tip force towards a point ``distance`` below the wall, ``strength / (d + y)^2`` [N/m]:
    an attraction that grows as the tip nears it (electrostatic or magnetic pull-in)."""
    def load(q):
        f = np.zeros((1, b.n_nodes, 3))
        f[0, -1, 1] = -strength / (distance + q[0, -1, 1]) ** 2
        return f.reshape(1, -1)
    return load


def test_a_pull_in_snap_is_found_beyond_the_limit_point_and_said():
    """A cantilever raised 0.2 rad above its wall, its tip pulled down by an attraction that
    grows as it nears: past the pull-in load the path from the unloaded shape ends (a limit
    point); without ``snap`` that is an error, with it the shape beyond, lying on the wall,
    is returned with the load factor of the snap; below pull-in the path is continuous."""
    from magcilia.beam import static_path

    gap = 0.5 * TAPERED.h0
    b = CiliaBeams(TAPERED, 20, [[0.0, gap]], clamp_angle=0.2)
    L = TAPERED.length
    stiffness = 3 * TAPERED.bending_stiffness(0.5 * L) / L**3  # a tip load's stiffness, roughly
    strength = 2.0 * stiffness * (0.2 * L) ** 3  # pulls in before the full load
    with pytest.raises(ContactError, match="load factor"):
        static_path(b, _pull_in(b, strength, 0.05 * L), gap=gap, load_steps=8)
    snapped = static_path(b, _pull_in(b, strength, 0.05 * L), gap=gap, load_steps=8, snap=True)
    assert snapped.snapped_at is not None and 0.0 < snapped.snapped_at < 1.0
    assert np.count_nonzero(snapped.contact_forces[0] > 0.0) > 0  # it lies on the wall
    assert abs(snapped.q[0, -1, 1] - gap) < 1e-9 * L
    gentle = static_path(b, _pull_in(b, 0.2 * snapped.snapped_at * strength, 0.05 * L), gap=gap, snap=True)
    assert gentle.snapped_at is None and gentle.q[0, -1, 1] > gap + 0.05 * L
