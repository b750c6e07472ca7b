"""Stokes solver of the periodic channel against analytic references and identities."""

import meshio
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from skfem import Basis, ElementQuad1, ElementQuad2, ElementVector, Functional, asm

from magcilia.analytical import (
    ManufacturedStokes,
    point_force_flux,
    poiseuille_velocity,
)
from magcilia.fluid import MeshGrading, PeriodicChannel, PointMobility

L = 100e-6
H, MU = 2 * L, 1e-3


def sample_points(width, height, n, rng, y_max=None):
    y_max = height if y_max is None else y_max
    return np.column_stack([rng.uniform(0, width, n), rng.uniform(0.02 * height, y_max, n)])


@pytest.mark.parametrize("top", ["no-slip", "free-slip"])
def test_poiseuille_is_exact(top):
    """Poiseuille flow is quadratic in y, so it lies in Q2: exact to round-off."""
    G = 250.0
    ch = PeriodicChannel(3 * L, H, 2, MU, (6, 7), top=top, driving="pressure_gradient")
    sol = ch.solve_point_forces(np.zeros((0, 2)), np.zeros((0, 2)), drive=G)
    rng = np.random.default_rng(1)
    pts = sample_points(ch.width, H, 50, rng)
    exact = poiseuille_velocity(pts[:, 1], H, MU, G, top)
    u = sol.velocity(pts)
    scale = np.max(np.abs(exact))
    assert np.max(np.abs(u[:, 0] - exact)) < 1e-12 * scale
    assert np.max(np.abs(u[:, 1])) < 1e-12 * scale
    assert np.max(np.abs(sol.pressure(pts))) < 1e-9 * G * L  # periodic part vanishes


def test_imposed_flux_gives_poiseuille_and_its_gradient():
    """An imposed flux q needs the mean gradient G = 12 mu q / H^3 (no-slip walls)."""
    q = 3e-8
    ch = PeriodicChannel(2 * L, H, 1, MU, (5, 6), driving="flux")
    sol = ch.solve_point_forces(np.zeros((0, 2)), np.zeros((0, 2)), drive=q)
    assert sol.flux() == pytest.approx(q, rel=1e-12)
    G = 12 * MU * q / H**3
    y = np.linspace(0, H, 9)
    u = sol.velocity(np.column_stack([np.full(9, 0.3 * L), y]))[:, 0]
    assert np.allclose(u, poiseuille_velocity(y, H, MU, G), rtol=0, atol=1e-12 * np.max(u))


def _errors(n):
    ms = ManufacturedStokes(1.0, 1.0, 1.0)
    ch = PeriodicChannel(1.0, 1.0, 1, 1.0, (n, n), grading=MeshGrading.uniform())
    sol = ch.solve_body_force(ms.body_force)
    u_sk, p_sk = sol.to_skfem()
    ub = Basis(ch.skmesh, ElementVector(ElementQuad2()), intorder=8)
    pb = Basis(ch.skmesh, ElementQuad1(), intorder=8)

    @Functional
    def velocity_error(w):
        ux, uy = ms.velocity(w.x[0], w.x[1])
        return (w["u"][0] - ux) ** 2 + (w["u"][1] - uy) ** 2

    @Functional
    def pressure_error(w):
        return (w["p"] - ms.pressure(w.x[0], w.x[1])) ** 2

    eu = np.sqrt(asm(velocity_error, ub, u=ub.interpolate(u_sk)))
    ep = np.sqrt(asm(pressure_error, pb, p=pb.interpolate(p_sk)))
    return eu, ep


def test_manufactured_solution_convergence_orders():
    """Taylor-Hood Q2/Q1: L2 velocity error O(h^3), L2 pressure error O(h^2)."""
    ns = np.array([4, 8, 16])
    errs = np.array([_errors(n) for n in ns])
    hs = 1.0 / ns
    order_u = np.polyfit(np.log(hs), np.log(errs[:, 0]), 1)[0]
    order_p = np.polyfit(np.log(hs), np.log(errs[:, 1]), 1)[0]
    assert order_u == pytest.approx(3.0, abs=0.25)
    assert order_p == pytest.approx(2.0, abs=0.3)


def test_point_force_flux_identity():
    """Bulk flux equals the reciprocal-theorem identity to round-off; the flux through a
    single cross-section converges to it under refinement."""
    rng = np.random.default_rng(2)
    W = 2 * 1.67 * L
    pts = sample_points(W, H, 12, rng)
    forces = rng.normal(size=(12, 2)) * 1e-6
    exact = point_force_flux(pts, forces, W, H, MU)
    line_errors = []
    for n in (4, 8, 16):
        ch = PeriodicChannel(W, H, 2, MU, (n, n), grading=MeshGrading.uniform())
        sol = ch.solve_point_forces(pts, forces)
        assert sol.flux() == pytest.approx(exact, rel=1e-10)
        line_errors.append(abs(sol.flux_through(0.37 * W) - exact))
    assert line_errors[0] > line_errors[1] > line_errors[2]
    assert line_errors[2] < 0.25 * line_errors[0]


@pytest.fixture(scope="module")
def small_mobility():
    ch = PeriodicChannel(2 * 1.67 * L, H, 2, MU, (8, 9))
    return ch, PointMobility(ch, reach_height=1.05 * L)


def cilium_like_points(ch, n_per_cell, cell_shift=0):
    s = np.linspace(0.0, L, n_per_cell)
    pts = []
    for c in range(ch.n_cells):
        angle = 0.4 + 0.7 * c
        x0 = (c + cell_shift + 0.5) * ch.mesh.pitch
        pts.append(np.column_stack([x0 + s * np.cos(angle), 1e-6 + s * np.sin(angle)]))
    return np.vstack(pts)


def test_mobility_is_spd_and_matches_direct_solve(small_mobility):
    ch, mob = small_mobility
    pts = cilium_like_points(ch, 9)
    M, w = mob.matrix_and_flux_weights(pts)
    Md, wd = mob.direct_matrix_and_flux_weights(pts)
    assert np.max(np.abs(M - Md)) <= 1e-10 * np.max(np.abs(Md))
    assert np.allclose(w, wd, rtol=0, atol=1e-12 * np.max(np.abs(wd)))
    assert np.allclose(M, M.T, rtol=0, atol=1e-12 * np.max(np.abs(M)))
    assert np.min(np.linalg.eigvalsh(M)) > 0.0
    # the point velocities and flux of the fast route are those of a full solve
    rng = np.random.default_rng(3)
    F = rng.normal(size=pts.shape) * 1e-6
    sol = ch.solve_point_forces(pts, F)
    assert np.allclose(M @ F.ravel(), sol.velocity(pts).ravel(), rtol=0, atol=1e-10 * np.max(np.abs(M @ F.ravel())))
    assert w @ F.ravel() == pytest.approx(point_force_flux(pts, F, ch.width, H, MU), rel=1e-10)


def test_mobility_buffer_follows_the_rows_and_regroups_without_changing_the_matrix(small_mobility):
    """The buffer's slots follow the order in which the rows first touch their DOFs; the
    kernel's work that :func:`_row_slots` reports is the count of the ``h`` entries its
    first loop forms; regrouping moves the entries and leaves the matrix as it was."""
    from magcilia.fluid.mobility import _row_slots

    ch, _ = small_mobility
    mob = PointMobility(ch, reach_height=1.05 * L)  # a buffer of its own
    pts = cilium_like_points(ch, 9)
    M0, _ = mob.matrix_and_flux_weights(pts)
    cols, _ = mob._region_rows(pts)
    slots, work, n_slots, first = _row_slots(cols, mob._slot_of)
    assert n_slots == slots.max() + 1 and np.array_equal(first, np.minimum.accumulate(slots.min(axis=1)[::-1])[::-1])
    # first touch, row by row: every row's new DOFs take the next slots
    first_seen = list(dict.fromkeys(slots[cols >= 0].tolist()))
    assert first_seen == list(range(len(first_seen)))
    # the work: entries lo .. n-1 for each block of four rows, lo the lowest slot from the block on
    n = slots.max() + 1
    expected = sum((n - slots[i:].min()) * min(4, len(slots) - i) for i in range(0, len(slots), 4))
    assert work == expected < 0.8 * len(slots) * n
    # move the points: the new DOFs go above the held ones; then regroup
    moved = pts + np.array([0.2 * L, 0.0])
    M1, _ = mob.matrix_and_flux_weights(moved)
    mob._regroup(np.flatnonzero(mob._slot_of >= 0)[::-1])  # the held DOFs, in another order
    M1_regrouped, _ = mob.matrix_and_flux_weights(moved)
    assert np.array_equal(M1_regrouped, M1)
    Md, _ = mob.direct_matrix_and_flux_weights(moved)
    assert np.max(np.abs(M1 - Md)) <= 1e-10 * np.max(np.abs(Md))
    # the matrix at the first points, through the regrouped buffer, is the first one to round-off
    M0_again, _ = mob.matrix_and_flux_weights(pts)
    assert np.max(np.abs(M0_again - M0)) <= 1e-14 * np.max(np.abs(M0))
    # moving on, the buffer regroups before the work grows by more than REGROUP_AFTER
    for t in np.linspace(0.0, 1.0, 12):
        p = pts + np.array([t * 0.6 * L, 0.1 * t * L])
        mob.matrix_and_flux_weights(p)
        _, work, _, _ = _row_slots(mob._region_rows(p)[0], mob._slot_of)
        assert work <= (1.0 + mob.REGROUP_AFTER) * mob._grouped_work


def test_upper_rows_make_the_upper_triangle_of_the_matrix(small_mobility):
    """The coupled step forms only the upper triangle of ``M``, in row ranges: the same
    entries as the whole matrix, to the last bit, whatever the ranges (multiples of four;
    another start is refused) and nothing below the diagonal. The entries equal the direct
    sparse solves' (the independent reference), also for a row count that does not end on
    a block of four."""
    from magcilia.fluid.mobility import _lowest_from

    ch, mob = small_mobility
    pts = cilium_like_points(ch, 13)
    rows = mob.prepare(pts)
    assert np.array_equal(rows.first, _lowest_from(rows.slots)) and rows.n_slots == rows.slots.max() + 1
    M = mob.matrix(rows)
    k = M.shape[0]
    upper = np.triu(np.ones((k, k), dtype=bool))
    for split in (0, 8, 20, k):
        out = np.full((k, k), np.nan)
        for r0, r1 in ((split, k), (0, split)):
            mob.upper_rows(rows, out, r0, r1)
        assert np.array_equal(out[upper], M[upper])
        assert np.all(np.isnan(out[~upper]))  # nothing below the diagonal written
    Md, _ = mob.direct_matrix_and_flux_weights(pts)
    assert np.max(np.abs(M[upper] - Md[upper])) <= 1e-10 * np.max(np.abs(Md))
    with pytest.raises(ValueError, match="multiples of 4"):
        mob.upper_rows(rows, np.empty((k, k)), 2, k)
    odd = pts[:-1]  # 2 (2 * 13 - 1) = 50 rows: the last block has two
    rows = mob.prepare(odd)
    k = 2 * len(odd)
    out = np.full((k, k), np.nan)
    mob.upper_rows(rows, out, k, k)  # an empty range
    assert np.all(np.isnan(out))
    mob.upper_rows(rows, out, 0, k)
    Md, _ = mob.direct_matrix_and_flux_weights(odd)
    upper = np.triu(np.ones((k, k), dtype=bool))
    assert np.max(np.abs(out[upper] - Md[upper])) <= 1e-10 * np.max(np.abs(Md))


def test_mobility_slot_cache_follows_moving_points(small_mobility):
    """Reusing gathered Green's function entries between calls gives the direct result."""
    ch, mob = small_mobility
    for t in np.linspace(0.0, 1.0, 5):
        pts = cilium_like_points(ch, 9) + np.array([t * 0.3 * L, 0.0])
        M, _ = mob.matrix_and_flux_weights(pts)
        Md, _ = mob.direct_matrix_and_flux_weights(pts)
        assert np.max(np.abs(M - Md)) <= 1e-10 * np.max(np.abs(Md))


def test_green_cache_is_reused_only_for_the_same_channel(tmp_path, small_mobility):
    """A mobility built with a ``green_cache`` stores its Green's function; one for the same
    channel loads it (the same matrix to the last bit, and the direct solve's); one for a
    different channel (here twice the viscosity) does not: it computes its own, whose
    mobility is exactly half (Stokes flow is linear in 1/mu); a corrupt file is recomputed."""
    ch, reference = small_mobility
    pts = cilium_like_points(ch, 9)
    first = PointMobility(ch, reach_height=1.05 * L, green_cache=tmp_path)
    assert first.source == "computed" and first.cache_path(tmp_path).exists()
    again = PointMobility(PeriodicChannel(2 * 1.67 * L, H, 2, MU, (8, 9)), reach_height=1.05 * L, green_cache=tmp_path)
    assert again.source == "loaded" and again.cache_path(tmp_path) == first.cache_path(tmp_path)
    assert np.array_equal(again.gt, first.gt) and np.array_equal(again.g, first.g)
    M, w = again.matrix_and_flux_weights(pts)
    M_ref, w_ref = first.matrix_and_flux_weights(pts)  # the same history of points: the same buffer
    assert np.array_equal(M, M_ref) and np.array_equal(w, w_ref)
    M_direct, _ = reference.direct_matrix_and_flux_weights(pts)
    assert np.max(np.abs(M - M_direct)) <= 1e-10 * np.max(np.abs(M_direct))

    thicker = PeriodicChannel(2 * 1.67 * L, H, 2, 2 * MU, (8, 9))
    thick = PointMobility(thicker, reach_height=1.05 * L, green_cache=tmp_path)
    assert thick.source == "computed" and thick.cache_path(tmp_path) != first.cache_path(tmp_path)
    assert np.allclose(thick.matrix_and_flux_weights(pts)[0], 0.5 * M, rtol=1e-12, atol=0)
    assert len(list(tmp_path.glob("green-*.npz"))) == 2

    first.cache_path(tmp_path).write_bytes(b"not a zip file")
    healed = PointMobility(ch, reach_height=1.05 * L, green_cache=tmp_path)
    assert healed.source == "computed" and np.array_equal(healed.matrix_and_flux_weights(pts)[0], M)
    assert PointMobility(ch, reach_height=1.05 * L, green_cache=tmp_path).source == "loaded"


def test_shifting_forces_by_one_cell_shifts_the_solution(small_mobility):
    ch, mob = small_mobility
    pts = cilium_like_points(ch, 7)
    shifted = pts + np.array([ch.mesh.pitch, 0.0])
    M0, w0 = mob.matrix_and_flux_weights(pts)
    M1, w1 = mob.matrix_and_flux_weights(shifted)
    assert np.allclose(M0, M1, rtol=0, atol=1e-12 * np.max(np.abs(M0)))
    rng = np.random.default_rng(4)
    F = rng.normal(size=pts.shape) * 1e-6
    probe = sample_points(ch.width, H, 20, rng)
    v0 = ch.solve_point_forces(pts, F).velocity(probe)
    v1 = ch.solve_point_forces(shifted, F).velocity(probe + np.array([ch.mesh.pitch, 0.0]))
    assert np.allclose(v0, v1, rtol=0, atol=1e-10 * np.max(np.abs(v0)))


def test_interpolation_matches_scikit_fem_probes():
    ch = PeriodicChannel(2 * L, H, 2, MU, (5, 6))
    rng = np.random.default_rng(5)
    pts = sample_points(ch.width, H, 30, rng)
    u = np.zeros(ch.mesh.n_velocity)
    u[ch.free_velocity] = rng.normal(size=ch.n_free_velocity)
    C = ch.interpolation_matrix(pts)
    probes = ch.velocity_basis.probes(pts.T) @ (ch.Pu @ u)
    assert np.allclose(C @ u[ch.free_velocity], probes.reshape(2, -1).T.ravel(), atol=1e-13)


def test_write_roundtrip(tmp_path):
    ch = PeriodicChannel(2 * L, H, 1, MU, (4, 4), driving="pressure_gradient")
    sol = ch.solve_point_forces(np.zeros((0, 2)), np.zeros((0, 2)), drive=100.0)
    for suffix in (".vtu", ".xdmf"):
        path = sol.write(tmp_path / f"field{suffix}")
        back = meshio.read(path)
        y = back.points[:, 1]
        assert np.allclose(back.point_data["velocity"][:, 0], poiseuille_velocity(y, H, MU, 100.0), atol=1e-15)
    assert not list(tmp_path.glob(".*"))  # no temporary file left behind


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(width=-1.0), "width"),
        (dict(height=0.0), "height"),
        (dict(viscosity=-1e-3), "viscosity"),
        (dict(n_cells=0), "n_cells"),
        (dict(elements_per_cell=(0, 4)), "nx"),
        (dict(top="slippery"), "top"),
        (dict(driving="wind"), "driving"),
    ],
)
def test_bad_construction_is_refused(kwargs, match):
    args = dict(width=L, height=H, n_cells=1, viscosity=MU, elements_per_cell=(3, 3)) | kwargs
    with pytest.raises(ValueError, match=match):
        PeriodicChannel(**args)


def test_bad_points_and_forces_are_refused(small_mobility):
    ch, mob = small_mobility
    with pytest.raises(ValueError, match=r"points\[1\].*outside the channel"):
        ch.solve_point_forces([[0.0, 1e-6], [0.0, 1.1 * H]], np.zeros((2, 2)))
    with pytest.raises(ValueError, match="forces must have the shape"):
        ch.solve_point_forces([[0.0, 1e-6]], np.zeros((2, 2)))
    with pytest.raises(ValueError, match=r"points must have shape \(k, 2\)"):
        ch.interpolation_matrix(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="reach_height"):
        mob.matrix_and_flux_weights([[0.0, 1.5 * L]])
    with pytest.raises(ValueError, match="drive must be 0"):
        ch.solve_point_forces([[0.0, 1e-6]], [[1.0, 0.0]], drive=1.0)



@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-5.0, 5.0), min_size=1, max_size=40), st.integers(0, 2**31))
def test_points_are_wrapped_into_the_cell(xs, seed):
    """The channel is periodic in x: every point is wrapped into ``[0, W)`` by a whole
    number of cells (whole multiples of W and a point just left of 0 included), y unchanged."""
    ch = PeriodicChannel(1.7e-4, H, 1, MU, (3, 3))
    rng = np.random.default_rng(seed)
    x = np.array(xs) * ch.width
    x[rng.random(x.size) < 0.2] = ch.width * rng.integers(-3, 4)  # whole multiples of W
    x[0] = -1e-30 * ch.width  # its modulo rounds up to W
    pts = np.column_stack([x, rng.uniform(0.0, H, x.size)])
    wrapped = ch.wrap_points(pts)
    assert np.all((wrapped[:, 0] >= 0.0) & (wrapped[:, 0] < ch.width))
    cells = (pts[:, 0] - wrapped[:, 0]) / ch.width
    assert np.allclose(cells, np.round(cells), rtol=0, atol=1e-9)
    assert np.array_equal(wrapped[:, 1], pts[:, 1])
