"""Every compiled kernel of magcilia against its plain numpy (or LAPACK) form.

The reference forms are written from the same formulas in the most direct way
(:mod:`reference_forms`, or numpy and scipy themselves); a kernel agrees with its form to
the last bit where the operations are the same, and to round-off where their order
differs. These tests pin the acceleration (:mod:`magcilia.accel`); the physics of each
model is tested against analytic references in its own test file.
"""

import numpy as np
import pytest
import scipy.linalg as sla
from hypothesis import given, settings
from hypothesis import strategies as st

from magcilia.beam import BeamState, CiliaBeams, CiliumGeometry, Newmark
from magcilia.fluid import MeshGrading, PeriodicChannel
from magcilia.magnetics import IntegralEquationMagnetization, MagneticMaterial, Strips

from reference_forms import (
    interaction_matrix,
    q2_weights,
    step_relation_dense,
)

L = 100e-6
H, MU = 2 * L, 1e-3
UNIFORM = CiliumGeometry(length=1.0, h0=0.02, h1=0.02, youngs_modulus=1.0, density=1.0)
TAPERED = CiliumGeometry()  # the reference cilium, SI units


def sample_points(width, height, n, rng):
    return np.column_stack([rng.uniform(0, width, n), rng.uniform(0.02 * height, height, n)])


# --- beams ------------------------------------------------------------------------------

@settings(max_examples=25, deadline=None)
@given(n=st.integers(1, 30), bandwidth=st.integers(0, 6), k=st.integers(1, 5), seed=st.integers(0, 2**16))
def test_banded_cholesky_solve_equals_lapack_banded_solve(n, bandwidth, k, seed):
    """The compiled banded Cholesky solve against LAPACK's (``scipy.linalg.solveh_banded``)
    for random symmetric positive definite band matrices, several at once."""
    from magcilia.beam.newmark import banded_cholesky_solve

    rng = np.random.default_rng(seed)
    b = min(bandwidth, n - 1)
    i, j = np.indices((n, n))
    X = rng.uniform(-1.0, 1.0, size=(3, n, n)) * (np.abs(i - j) <= b)
    S = X + np.swapaxes(X, 1, 2) + 4.0 * (b + 1) * np.eye(n)  # strictly diagonally dominant
    rhs = rng.normal(size=(3, n, k))
    x, definite = banded_cholesky_solve(S, rhs, b)
    assert definite
    for c in range(3):
        ab = np.zeros((b + 1, n))
        for d in range(b + 1):
            ab[b - d, d:] = np.diagonal(S[c], d)
        assert np.allclose(x[c], sla.solveh_banded(ab, rhs[c]), rtol=1e-12, atol=1e-12)


@settings(max_examples=20, deadline=None)
@given(n=st.integers(2, 30), bandwidth=st.integers(1, 5), seed=st.integers(0, 2**16))
def test_unit_response_is_the_solve_of_the_unit_columns(n, bandwidth, seed):
    """``StepRelation.unit_response`` (forward sweeps that skip each unit column's leading
    zeros, from the relation's one band factor) equals ``solve`` of the unit columns to the
    last bit, and the columns of the dense inverse; unordered columns and a matrix that is
    not positive definite take the general routes, with the same result. (Band matrices
    of the half-bandwidth of the beams' ``S``, ``BANDWIDTH`` = 5, or less.)"""
    from magcilia.beam.newmark import StepRelation

    rng = np.random.default_rng(seed)
    b = min(bandwidth, n - 1)
    i, j = np.indices((n, n))
    X = rng.uniform(-1.0, 1.0, size=(2, n, n)) * (np.abs(i - j) <= b)
    S = X + np.swapaxes(X, 1, 2) + 4.0 * (b + 1) * np.eye(n)
    dofs = np.sort(rng.choice(n, size=max(1, n // 2), replace=False))
    E = np.zeros((2, n, dofs.size))
    E[:, dofs, np.arange(dofs.size)] = 1.0
    rel = StepRelation(np.zeros((2, n)), S, np.zeros((2, n)))
    response = rel.unit_response(dofs)
    assert np.array_equal(response, rel.solve(E))
    assert np.allclose(response, np.linalg.inv(S)[:, :, dofs], rtol=0, atol=1e-13)
    assert np.allclose(rel.unit_response(dofs[::-1]), response[:, :, ::-1], rtol=0, atol=1e-13)
    with pytest.raises(IndexError):  # a DOF out of range: refused, not read past the band factor
        rel.unit_response(np.array([0, n]))
    indefinite = StepRelation(np.zeros((2, n)), S - 8.0 * (b + 1) * np.eye(n), np.zeros((2, n)))
    assert np.allclose(indefinite.unit_response(dofs), np.linalg.inv(indefinite.S)[:, :, dofs], rtol=1e-10, atol=1e-12)


@settings(max_examples=15, deadline=None)
@given(n_elements=st.integers(1, 14), n_cilia=st.integers(1, 3), seed=st.integers(0, 2**16))
def test_compiled_step_relation_equals_the_numpy_assembly(n_elements, n_cilia, seed):
    """The compiled pass over the elements (CiliaBeams.step_system) gives the S and r that
    the dense mass and tangent assemble: bent, stretched, moving states of tapered beams,
    with drag and a Newmark step of either kind."""
    from magcilia.beam.newmark import step_relation

    rng = np.random.default_rng(seed)
    b = CiliaBeams(TAPERED, n_elements, [[2e-4 * c, 0.0] for c in range(n_cilia)], clamp_angle=0.3)
    q = b.q_rest.copy()
    q[:, :, 2] += rng.normal(size=(n_cilia, b.n_nodes)) * 0.5
    q[:, 1:, :2] += rng.normal(size=(n_cilia, b.n_nodes - 1, 2)) * 0.05 * b.l0
    state = BeamState(q, rng.normal(size=(n_cilia, b.n_free)) * 1e-3, rng.normal(size=(n_cilia, b.n_free)), 0.0)
    external = rng.normal(size=(n_cilia, b.n_free)) * 1e-6
    for scheme in (Newmark(1e-6), Newmark(3e-6, 0.6, 0.3)):
        fast = step_relation(b, scheme, state, external, drag=2e-3)
        v_star, S, r = step_relation_dense(b, scheme, state, external, drag=2e-3)
        assert np.allclose(fast.S, S, rtol=1e-12, atol=1e-12 * np.abs(S).max())
        assert np.allclose(fast.r, r, rtol=1e-12, atol=1e-12 * np.abs(r).max())
        assert np.array_equal(fast.v_star, v_star)


# --- fluid ------------------------------------------------------------------------------

def test_congruence_kernel_matches_dense_products():
    """The compiled ``C B C^T`` from the rows of ``C`` (fixed width, repeated columns and
    zero weights included, as the padded wall nodes of the interpolation; rows ``i`` and
    ``i + 2`` with the same columns, as two points in one element, which the kernel
    combines in one pass) equals the dense product, and is exactly symmetric."""
    from magcilia.fluid.mobility import congruence

    rng = np.random.default_rng(7)
    n = 60
    A = rng.normal(size=(n + 15, n + 15))
    B = A + A.T  # with 15 columns no row of C touches: slots beyond the ones in use
    # Q2 rows (width 9: the unrolled path) and any other width; row counts that leave a
    # partial block of four, and one that does not
    for k, width in ((25, 9), (24, 9), (23, 4), (3, 9)):
        cols = rng.integers(0, n, size=(k, width))
        for i in range(0, k - 7, 8):  # points sharing an element: x rows in one block, y rows in the next
            cols[i + 2] = cols[i]
            cols[i + 7] = cols[i + 5]
        vals = rng.normal(size=(k, width)) * (rng.random((k, width)) > 0.3)
        vals[1] = 0.0  # a row of wall nodes only
        C = np.zeros((k, n + 15))
        np.add.at(C, (np.repeat(np.arange(k), width), cols.ravel()), vals.ravel())
        M = congruence(cols, vals, B, int(cols.max()) + 1)
        reference = C @ B @ C.T
        assert np.max(np.abs(M - reference)) <= 1e-13 * np.max(np.abs(reference)), (k, width)
        assert np.array_equal(M, M.T)
        assert np.all(M[1] == 0.0)
    with pytest.raises(ValueError, match="exceeds the columns"):
        congruence(cols, vals, B, B.shape[1] + 1)


def test_congruence_kernel_result_does_not_depend_on_the_slot_layout():
    """The kernel forms ``h`` for the rows from ``i`` on only from the lowest slot they
    touch: the same matrix to the last bit for the same buffer entries laid out in any
    order (a wrong lowest slot would read entries of ``h`` it never formed)."""
    from magcilia.fluid.mobility import congruence

    rng = np.random.default_rng(11)
    n, k = 80, 26
    A = rng.normal(size=(n, n))
    B = A + A.T
    # rows of neighbouring "elements": slots that grow with the row, as in the step's layout
    base = np.sort(rng.integers(0, n - 9, size=k))
    cols = base[:, None] + rng.integers(0, 9, size=(k, 9))
    vals = rng.normal(size=(k, 9))
    reference = congruence(cols, vals, B, n)
    for _ in range(3):
        perm = rng.permutation(n)  # slot s of the reference holds what slot perm[s] holds here
        where = np.argsort(perm)
        M = congruence(where[cols], vals, B[np.ix_(perm, perm)], n)
        assert np.array_equal(M, reference)
    C = np.zeros((k, n))
    np.add.at(C, (np.repeat(np.arange(k), 9), cols.ravel()), vals.ravel())
    assert np.max(np.abs(reference - C @ B @ C.T)) <= 1e-13 * np.max(np.abs(reference))


def test_compiled_interpolation_rows_equal_the_vectorised_q2_weights():
    """The compiled rows against the vectorised Q2 weights with the wall nodes
    dropped, on a graded mesh, for points on the wall, on vertex lines, and outside
    ``[0, W)`` in x (wrapped)."""
    ch = PeriodicChannel(2 * L, H, 2, MU, (5, 6), grading=MeshGrading(x_strength=2.0, y_strength=3.0))
    rng = np.random.default_rng(9)
    m = ch.mesh
    pts = np.vstack([
        sample_points(ch.width, H, 40, rng),
        [[0.3 * L, 0.0], [m.x_vertices[3], m.y_vertices[2]], [ch.width, 0.5 * H], [-0.25 * L, 0.1 * H],
         [ch.width + 0.7 * L, H]],
    ])
    cols, vals = ch.interpolation_rows(pts)
    nodes, weights = q2_weights(m, ch.wrap_points(pts))
    expected = ch.velocity_to_free[2 * nodes[:, None, :] + np.arange(2)[None, :, None]].reshape(-1, 9)
    assert np.array_equal(cols, expected)
    expected_vals = np.where(expected >= 0, np.repeat(weights, 2, axis=0), 0.0)
    assert np.allclose(vals, expected_vals, rtol=0, atol=1e-14)
    assert np.any(cols < 0)  # the wall points touch wall nodes


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-5.0, 5.0), min_size=1, max_size=40), st.integers(0, 2**31))
def test_points_are_wrapped_and_checked_as_numpy_does(xs, seed):
    """The compiled wrap of :meth:`PeriodicChannel.wrap_points` is ``np.mod`` to the last
    bit (0 where it rounds up to ``W``)."""
    ch = PeriodicChannel(1.7e-4, H, 1, MU, (3, 3))
    rng = np.random.default_rng(seed)
    x = np.array(xs) * ch.width
    x[rng.random(x.size) < 0.2] = ch.width * rng.integers(-3, 4)  # whole multiples of W
    x[0] = -1e-30 * ch.width  # its modulo rounds up to W: wrapped to 0
    pts = np.column_stack([x, rng.uniform(0.0, H, x.size)])
    expected = np.mod(pts[:, 0], ch.width)
    expected[expected >= ch.width] = 0.0
    wrapped = ch.wrap_points(pts)
    assert np.array_equal(wrapped[:, 0], expected) and np.array_equal(wrapped[:, 1], pts[:, 1])
    assert wrapped[0, 0] == 0.0 and (wrapped[:, 0] < ch.width).all()


# --- magnetics ---------------------------------------------------------------------------

def test_complex_sin_cos_and_log_from_real_functions_match_numpy():
    """The hot-loop kernels: equal to numpy's complex sin/cos/log to round-off, including
    ratios near 1 (the far sides of a strip, through log1p) and far from it."""
    from magcilia.magnetics.magnetization import complex_log, complex_sin_cos

    rng = np.random.default_rng(0)
    z = rng.normal(size=2000) + 1j * rng.normal(size=2000)
    sin, cos = complex_sin_cos(z)
    assert np.allclose(sin, np.sin(z), rtol=1e-14, atol=0)
    assert np.allclose(cos, np.cos(z), rtol=1e-14, atol=0)
    q = np.concatenate([z, 1.0 + 1e-7 * z, 1e-5 * z, 1e5 * z])
    ref = np.log(q)
    assert np.max(np.abs(complex_log(q) - ref) / np.abs(ref)) < 1e-13


@pytest.mark.parametrize("period, near_factor", [(5.01 * L, 8.0), (5.01 * L, 1.5), (5.01 * L, np.inf), (None, 8.0)])
def test_compiled_system_matrix_is_identity_minus_chi_times_the_interaction_matrix(period, near_factor):
    """The one-pass ``I - chi T`` (far dipoles in compiled code, near pairs exact) against
    the same assembled from the numpy interaction matrix, periodic and alone in space, with
    few, some and only exact pairs."""
    from magcilia.magnetics.magnetization import susceptibility_tensors

    s = np.linspace(0.0, L, 21)
    nodes = np.stack([np.stack([a + 0.6 * s * np.cos(0.8 * s / L), 0.6 * s * np.sin(0.8 * s / L) + 1e-6], -1)
                      for a in (0.0, 1.67 * L, 3.34 * L)])
    strips = Strips.from_nodes(nodes, np.linspace(2e-6, 1e-6, 20))
    model = IntegralEquationMagnetization(MagneticMaterial(4.6, 0.8), period=period, near_factor=near_factor)
    chi = susceptibility_tensors(strips, 4.6, 0.8).reshape(-1, 2, 2)
    T = interaction_matrix(model, strips)
    reference = np.eye(T.shape[0]) - np.matmul(chi, T.reshape(-1, 2, T.shape[1])).reshape(T.shape)
    A = model.system_matrix(strips, chi)
    assert np.max(np.abs(A - reference)) <= 1e-14 * np.max(np.abs(reference))


def test_exact_near_pairs_keep_full_precision_against_an_extended_precision_evaluation():
    """The near-pair blocks through the addition formula (sines per strip and per corner
    offset) against the defining formula ``log(sin(pi (z - c_k)/W) / sin(pi (z - c_k+1)/W))``
    evaluated in numpy's extended precision (long double), for the numpy route
    (the numpy interaction matrix) and the compiled one (:meth:`system_matrix`): equal to double round-off,
    including neighbouring strips, whose corner distances are a small difference of
    positions 100 strip lengths from the origin."""
    if np.finfo(np.longdouble).eps > 1e-18:
        pytest.skip("no extended precision long double on this platform")
    s = np.linspace(0.0, L, 41)
    nodes = np.stack([np.stack([x0 + 0.6 * s * np.cos(0.8 * s / L), 0.6 * s * np.sin(0.8 * s / L) + 1e-6], -1)
                      for x0 in (0.3 * L, 1.97 * L, 3.64 * L)])
    strips = Strips.from_nodes(nodes, np.linspace(2e-6, 1e-6, 40))
    W = 5.01 * L
    model = IntegralEquationMagnetization(MagneticMaterial(), period=W, near_factor=8.0)
    T = interaction_matrix(model, strips).reshape(120, 2, 120, 2)
    # the compiled route's blocks: with chi = I the system matrix is I - T
    compiled = (np.eye(240) - model.system_matrix(strips, np.broadcast_to(np.eye(2), (120, 2, 2)).copy()))
    compiled = compiled.reshape(120, 2, 120, 2)
    c = strips.centers.reshape(-1, 2).astype(np.longdouble)
    t = strips.tangents.reshape(-1, 2).astype(np.longdouble)
    l = strips.lengths.reshape(-1).astype(np.longdouble)
    h = strips.thickness.reshape(-1).astype(np.longdouble)
    pi = np.longdouble(np.pi)  # the double pi: the same function of the same inputs
    worst = worst_compiled = 0.0
    for e, j in [(e, j) for e in (0, 5, 39, 45, 80, 119) for j in range(120) if abs(j - e) <= 3 and j // 40 == e // 40]:
        z = c[e, 0] + 1j * c[e, 1]
        zc, tau = c[j, 0] + 1j * c[j, 1], t[j, 0] + 1j * t[j, 1]
        hl, hh = 0.5 * l[j] * tau, 0.5 * h[j] * 1j * tau
        corners = np.array([zc + hl - hh, zc + hl + hh, zc - hl + hh, zc - hl - hh])
        normals = np.array([1, 1j, -1, -1j]) * tau
        sines = np.sin(pi * (z - corners) / np.longdouble(W))
        g = np.conj(1j * normals) * np.log(sines / np.roll(sines, -1)) / (2 * pi)
        ref = np.einsum("ik,jk->ij", np.stack([g.real, -g.imag]), np.stack([normals.real, normals.imag]))
        worst = max(worst, float(np.max(np.abs(T[e, :, j, :] - ref)) / np.max(np.abs(ref))))
        worst_compiled = max(worst_compiled, float(np.max(np.abs(compiled[e, :, j, :] - ref)) / np.max(np.abs(ref))))
    assert worst < 2e-14  # the direct evaluation in double precision: 4.5e-14
    assert worst_compiled < 2e-14


def test_compiled_strip_sines_are_their_numpy_forms():
    """The strips' compiled sines ``sin, cos (pi z / W)`` of centres and corners agree with
    numpy's :func:`complex_sin_cos` to an ulp; alone in space they are the points."""
    from magcilia.magnetics.magnetization import _strip_geometry, complex_sin_cos

    rng = np.random.default_rng(8)
    nodes = np.cumsum(rng.uniform(0.0, 1.0, (2, 11, 2)) * 5e-6, axis=1)
    strips = Strips.from_nodes(nodes, np.linspace(2e-6, 1e-6, 10))
    period = 1.67 * 5e-5
    points, sines, cosines, *_ = _strip_geometry(strips.centers.reshape(-1, 2), strips.tangents.reshape(-1, 2),
                                                 strips.lengths.reshape(-1), strips.thickness.reshape(-1), 8.0, period)
    s, c = complex_sin_cos((np.pi / period) * points)
    for compiled, reference in ((sines, s), (cosines, c)):
        assert np.allclose(compiled, reference, rtol=3e-16, atol=3e-16 * np.abs(reference).max())
    alone, alone_s, alone_c, *_ = _strip_geometry(strips.centers.reshape(-1, 2), strips.tangents.reshape(-1, 2),
                                                  strips.lengths.reshape(-1), strips.thickness.reshape(-1), 8.0, 0.0)
    assert all(np.array_equal(x, points) for x in (alone, alone_s, alone_c))  # alone in space: the points


# --- the switch ---------------------------------------------------------------------------

_FIVE_STEPS = """
import json
from magcilia.config import Case
from magcilia.model import CiliaModel
case = Case(numerics=dict(beam_elements=10, fluid_elements=(10, 10), dt=5e-6, coupling="points"),
            field=dict(phase="6/1"))
model = CiliaModel(case)
state = model.initial_state()
for _ in range(5):
    state, out = model.step(state)
arcs = CiliaModel(Case(numerics=dict(beam_elements=8, fluid_elements=(8, 8), dt=5e-6, coupling="boundary-integral")))
arc_state = arcs.initial_state()
for _ in range(2):
    arc_state, arc_out = arcs.step(arc_state)
print(json.dumps([state.q.ravel().tolist(), state.v.ravel().tolist(), out.flux,
                  arc_state.q.ravel().tolist(), arc_out.forces.ravel().tolist(), arc_out.flux]))
"""


def test_the_kernels_interpreted_give_the_steps_of_the_compiled_ones():
    """With ``MAGCILIA_JIT=0`` every kernel runs as plain Python: five coupled steps of
    three cilia (integral magnetics, the fluid thread on) and two of one cilium with the
    boundary-integral coupling (the channel's Green's function) give the compiled run's
    shapes, velocities, forces and flux to round-off."""
    import json
    import os
    import subprocess
    import sys

    runs = {}
    for jit in ("0", "1"):
        env = dict(os.environ, MAGCILIA_JIT=jit)
        done = subprocess.run([sys.executable, "-c", _FIVE_STEPS], env=env, capture_output=True, text=True, check=True)
        runs[jit] = [np.asarray(x) for x in json.loads(done.stdout)]
    for interpreted, compiled in zip(runs["0"], runs["1"]):
        assert np.allclose(interpreted, compiled, rtol=1e-10, atol=1e-12 * np.max(np.abs(compiled)))
