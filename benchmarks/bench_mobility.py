"""Benchmark: per-step mobility + flux against re-factorising the augmented system.

The per-step task of the coupling: given the velocities of k points (cilia nodes),
find the point forces and the flux. Naive route: assemble and factorise the augmented
saddle-point matrix [[A, -C^T], [-C, 0]] every step and solve. Fast route: the
precomputed mobility M = C A^-1 C^T and flux weights, then a small dense Cholesky solve.
Both give the same forces; the ratio of their times is printed.

Run:  python benchmarks/bench_mobility.py [--cells 6] [--steps 200]
"""

import argparse
import resource
import time

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from magcilia.fluid import MeshGrading, PeriodicChannel, PointMobility

L = 100e-6


def cilia_points(channel, t, n_per_cilium=41):
    """41 nodes per cilium, bending in time like a beating cilium (1 us steps)."""
    s = np.linspace(0.0, L, n_per_cilium)[1:]  # the clamped node on the wall is not constrained
    pts = []
    for c in range(channel.n_cells):
        phase = 2 * np.pi * t / 0.01 - 0.6 * c
        curvature = (0.5 + 1.2 * np.sin(phase)) / L
        theta = 0.2 + curvature * s
        x = np.cumsum(np.cos(theta)) * L / (n_per_cilium - 1)
        y = np.cumsum(np.sin(theta)) * L / (n_per_cilium - 1)
        pts.append(np.column_stack([(c + 0.5) * channel.mesh.pitch + x, 1e-6 + np.abs(y)]))
    return np.vstack(pts)


def refactorised_solve(channel, pts, v):
    C = channel.interpolation_matrix(pts)
    Cz = sp.hstack([C, sp.csr_matrix((C.shape[0], channel.n_unknowns - C.shape[1]))])
    aug = sp.bmat([[channel.matrix, -Cz.T], [-Cz, None]], format="csc")
    lu = spla.splu(aug, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    rhs = np.concatenate([np.zeros(channel.n_unknowns), -v])
    z = lu.solve(rhs)
    forces = z[channel.n_unknowns :]
    return forces, channel.flux_functional @ z[: channel.n_free_velocity]


def fast_solve(mobility, pts, v):
    M, w = mobility.matrix_and_flux_weights(pts)
    forces = sla.cho_solve(sla.cho_factor(M), v)
    return forces, w @ forces


def main(cells=6, steps=200, baseline_steps=3):
    t0 = time.perf_counter()
    ch = PeriodicChannel(cells * 1.67 * L, 2 * L, cells, 1e-3, (28, 30), grading=MeshGrading.uniform())
    t_factor = time.perf_counter() - t0
    t0 = time.perf_counter()
    mob = PointMobility(ch, reach_height=1.1 * L)
    t_pre = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    pts0 = cilia_points(ch, 0.0)
    # consistent point velocities (those of a real flow): 40 nodes of 2.5 um in 6 um
    # elements make arbitrary prescribed velocities an ill-posed problem for both routes
    v = mob.direct_matrix_and_flux_weights(pts0)[0] @ (rng.normal(size=pts0.size) * 1e-7)

    t0 = time.perf_counter()
    for k in range(baseline_steps):
        f_ref, q_ref = refactorised_solve(ch, cilia_points(ch, k * 1e-6), v)
    t_base = (time.perf_counter() - t0) / baseline_steps

    f0, q0 = fast_solve(mob, pts0, v)  # first call fills the gather cache
    f0_ref, q0_ref = refactorised_solve(ch, pts0, v)
    shapes = [cilia_points(ch, k * 1e-6) for k in range(steps)]
    t0 = time.perf_counter()
    for pts in shapes:
        f, q = fast_solve(mob, pts, v)
    t_fast = (time.perf_counter() - t0) / steps
    t0 = time.perf_counter()
    for pts in shapes:
        mob.matrix_and_flux_weights(pts)
    t_mobility = (time.perf_counter() - t0) / steps

    print(f"cells {cells}, points {pts0.shape[0]}, unknowns {ch.n_unknowns}")
    print(f"assemble + factorise Stokes matrix : {t_factor:8.2f} s")
    print(f"mobility precompute                : {t_pre:8.2f} s, {mob.nbytes / 2**30:.2f} GiB")
    for n in (6, 12):
        est = PointMobility.estimate_nbytes(
            PeriodicChannel(n * 1.67 * L, 2 * L, n, 1e-3, (28, 30), grading=MeshGrading.uniform()), 1.1 * L
        )
        print(f"  Green's function memory, {n:2d} cells : {est / 2**30:8.2f} GiB")
    print(f"re-factorised augmented solve      : {t_base * 1e3:8.1f} ms per step")
    print(f"mobility + flux weights            : {t_mobility * 1e3:8.2f} ms per step")
    print(f"mobility + flux + dense solve      : {t_fast * 1e3:8.2f} ms per step")
    print(f"speed-up                           : {t_base / t_fast:8.0f} x")
    resid = np.max(np.abs(mob.direct_matrix_and_flux_weights(pts0)[0] @ f0 - v)) / np.max(np.abs(v))
    print(f"flux relative difference (routes)  : {abs(q0 - q0_ref) / abs(q0_ref):.1e}")
    print(f"point-velocity residual, fast route: {resid:.1e}")
    print(f"peak resident memory               : {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20:.2f} GiB")


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--cells", type=int, default=6)
    ap.add_argument("--steps", type=int, default=200)
    a = ap.parse_args()
    main(a.cells, a.steps)
