"""Benchmark: wall time per coupled step at the reference resolution, against a
straightforward monolithic solve that re-factorises the augmented sparse system every step.

Reference resolution: dt = 1 us, 40 beam elements, 28 x 30 fluid elements per cell,
integral-equation magnetics. Cases: in phase (1 cilium) and n = 12 (6 cilia).
The baseline assembles [[A, -C^T, 0], [-C, 0, P], [0, P^T, S]] (fluid, multipliers,
beam velocities) and factorises it with SuperLU every step; it must give the same
beam velocities as the fast step with the wall contact switched off for that comparison.

By default each case is timed 50 steps after the start from rest, where the cilia still
lie on the wall (about 110 of the 240 nodes of six cilia in contact). ``--state`` times
the steps from a run's checkpoint instead, e.g. the end of a finished study case: there
the beat is periodic, no node touches the wall (the contact of the start-up ends in the
second beat in every case of the reference study), and the cilia spread over the channel
height, so that the mobility touches about twice the fluid DOFs (docs/performance.md).

Run:  python benchmarks/bench_coupled.py [--cilia 1 6] [--steps 300] [--threads 2]   (BLAS on one thread, as in a run;
      --threads 2 forms the mobility and the Cholesky in a second thread, as magcilia run --threads 2)
      python benchmarks/bench_coupled.py --state RUN/checkpoint.npz   (from a run's saved state, its own case)
      python benchmarks/bench_coupled.py --parts [--state ...]          (where a step's time goes)
      ... --green-cache DIR   (the fluid precompute kept on disk between runs of the same channel)
      ... --repeat R           (R blocks of --steps steps, each after the machine-speed calibration
                                of bench_study.py: a 480-row Cholesky, 2.1 ms on 2026-12-15)
"""

import argparse
import time

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from magcilia.beam import BeamState, step_relation
from magcilia.config import Case
from magcilia.coupling import CoupledModel, factor_with_blocks
from magcilia.recording import load_checkpoint

from bench_study import REFERENCE_CHOLESKY_MS, cholesky_ms, two_core_cholesky_ms  # machine-speed calibrations


def phase_of(n_cilia: int) -> str:
    """The benchmark's case with ``n_cilia`` per cell: in phase, or n = 2 n_cilia (AM)."""
    return "in-phase" if n_cilia == 1 else f"{2 * n_cilia}/1"


def monolithic_step(model, state):
    """The naive route: one sparse LU of the whole coupled system per step."""
    b, sc = model.beams, model.scheme
    external, _ = model.magnetic_load(state.q, state.t + sc.dt)
    rel = step_relation(b, sc, state, external)
    points = model.constrained_points(state.q)
    ch = model.channel
    C = ch.interpolation_matrix(points)
    C = sp.hstack([C, sp.csr_matrix((C.shape[0], ch.n_unknowns - C.shape[1]))])
    nv = b.n_cilia * b.n_free
    P = sp.csr_matrix((np.ones(model._per.size * b.n_cilia),
                       (np.arange(model._per.size * b.n_cilia),
                        (np.arange(b.n_cilia)[:, None] * b.n_free + model._per[None, :]).ravel())),
                      shape=(C.shape[0], nv))
    S = sp.csr_matrix(sla.block_diag(*rel.S))
    K = sp.bmat([[ch.matrix, -C.T, None], [-C, None, P], [None, P.T, S]], format="csc")
    rhs = np.concatenate([np.zeros(ch.n_unknowns), np.zeros(C.shape[0]),
                          (np.einsum("cij,cj->ci", rel.S, rel.v_star) + rel.r).ravel()])
    lu = spla.splu(K, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    return lu.solve(rhs)[-nv:].reshape(b.n_cilia, b.n_free)


def starts(cilia, state_path=None):
    """``(label, case, state or None)`` to time: the benchmark's case per entry of ``cilia``
    (``None``: :func:`first_state` starts it from rest), or the case and state saved in the
    checkpoint ``state_path``."""
    if state_path is None:
        return [(phase_of(n), Case(field=dict(phase=phase_of(n))), None) for n in cilia]
    data = load_checkpoint(state_path)
    case = Case.model_validate_json(str(data["config"]))
    state = BeamState(data["q"], data["v"], data["a"], float(data["t"]))
    return [(f"{case.field.phase}, t = {state.t / case.beat_period:.2f} t_beat", case, state)]


def first_state(model, state, warm=50):
    """The state ``warm`` steps after ``state`` (from rest when it is ``None``): past the rest
    state, and with the mobility's buffer filled for the points of the saved state."""
    state = model.initial_state() if state is None else state
    for _ in range(warm):
        state, _ = model.step(state, model.case.numerics.dt)
    return state


def main(cilia=(1, 6), steps=300, baseline_steps=3, threads=1, state_path=None, green_cache=None, repeat=1):
    for phase, case, saved in starts(cilia, state_path):
        n = case.unit_cell.n_cilia
        t0 = time.perf_counter()
        model = CoupledModel(case, threads=threads, green_cache=green_cache)
        t_build = time.perf_counter() - t0
        state = first_state(model, saved)
        blocks = []
        for _ in range(repeat):  # each block of steps after a calibration of the machine's speed
            calibration = cholesky_ms()
            two_cores = two_core_cholesky_ms() if threads == 2 else float("nan")
            t0 = time.perf_counter()
            s = state
            for _ in range(steps):
                s, _ = model.step(s, case.numerics.dt)
            blocks.append(((time.perf_counter() - t0) / steps, calibration))
            if repeat > 1:
                print(f"  {steps} steps: {blocks[-1][0] * 1e3:6.2f} ms a step; calibration before them {calibration:.2f} ms"
                      + (f", on two cores at once {two_cores:.2f} ms" if threads == 2 else ""))
        t_fast = float(np.median([b[0] for b in blocks]))
        t0 = time.perf_counter()
        for _ in range(baseline_steps):
            v_ref = monolithic_step(model, state)
        t_base = (time.perf_counter() - t0) / baseline_steps
        gap, model.gap = model.gap, -np.inf  # the baseline has no wall contact: compare without it
        fast_next, _ = model.step(state, case.numerics.dt)
        model.gap = gap
        diff = np.max(np.abs(fast_next.v - v_ref)) / np.max(np.abs(v_ref))
        per_beat = t_fast * case.beat_period / case.numerics.dt
        model.close()
        on_wall = int(model.contact_nodes(s.q).sum())
        print(f"{n} cilia ({phase}, {on_wall} nodes on the wall, {threads} thread(s)): build + precompute {t_build:6.1f} s; "
              f"fast step {t_fast * 1e3:6.2f} ms (median of {repeat}; calibration {np.median([b[1] for b in blocks]):.2f} ms, "
              f"{REFERENCE_CHOLESKY_MS} ms on 2026-12-15) "
              f"({per_beat:6.1f} s per beat); monolithic re-factorised {t_base * 1e3:8.1f} ms; "
              f"speed-up {t_base / t_fast:5.0f} x; velocity difference {diff:.1e}")


def parts(cilia=(1, 6), warm=300, repeat=200, state_path=None, green_cache=None):
    """Where a step's time goes: each part of :meth:`FictitiousDomainModel.step` timed alone
    (best of 5 x ``repeat`` calls) on the state ``warm`` steps from rest, or on the saved
    state of ``state_path``."""
    import timeit

    from magcilia.magnetics import Strips
    from magcilia.magnetics.magnetization import susceptibility_tensors

    for _, case, saved in starts(cilia, state_path):
        n = case.unit_cell.n_cilia
        model = CoupledModel(case, green_cache=green_cache)
        s = first_state(model, saved, warm)
        sc, t = model.scheme, s.t + model.scheme.dt
        external, _ = model.loads(s.q, t)
        rel = step_relation(model.beams, sc, s, external)
        points = model.constrained_points(s.q)
        M, _ = model.mobility.matrix_and_flux_weights(points)
        Sinv_Pt = model._beam_response(rel)
        T_blocks = Sinv_Pt[:, model._per, :]
        L = factor_with_blocks(M.copy(), T_blocks)
        rows = model.mobility.prepare(points)
        u = np.zeros(points.size)
        strips = Strips.from_nodes(s.q[..., :2], model.beams.element_thickness)
        mag = model.magnetics
        chi = susceptibility_tensors(strips, mag.chi_par, mag.chi_perp).reshape(-1, 2, 2)
        timed = {
            "magnetics (all)": lambda: model.loads(s.q, t),
            "  system matrix I - chi T": lambda: model.magnetics.system_matrix(strips, chi),
            "beam step relation": lambda: step_relation(model.beams, sc, s, external),
            "beam response S^-1 P^T": lambda: model._beam_response(rel),
            "mobility: rows and flux weights": lambda: model.mobility.prepare(points),
            "mobility: upper triangle of C G C^T": lambda: model.mobility.upper_rows(rows, np.empty_like(M), 0, M.shape[0]),
            "Cholesky of M + T (with a copy of M)": lambda: factor_with_blocks(M.copy(), T_blocks),
            "coupled solve (right-hand side, contact)": lambda: model._coupled_solve(
                s, L, Sinv_Pt, T_blocks, rel.velocities(), u, model._contact_bounds(rel, s, sc), sc),
            "whole step": lambda: model.step(s),
        }
        where = f"{warm} steps from rest" if saved is None else f"t = {s.t / case.beat_period:.2f} t_beat"
        print(f"{n} cilia, {int(model.contact_nodes(s.q).sum())} nodes on the wall at {where}, "
              f"{model.mobility.held_dofs} fluid DOFs held for the mobility:")
        for name, f in timed.items():
            ms = min(timeit.repeat(f, number=repeat, repeat=5)) / repeat * 1e3
            print(f"  {name:48s} {ms:7.3f} ms")


if __name__ == "__main__":
    from threadpoolctl import threadpool_limits

    ap = argparse.ArgumentParser()
    ap.add_argument("--cilia", type=int, nargs="+", default=[1, 6])
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--threads", type=int, default=1, choices=(1, 2), help="threads of the coupled step")
    ap.add_argument("--repeat", type=int, default=1, help="blocks of --steps steps, each after a calibration")
    ap.add_argument("--parts", action="store_true", help="time each part of the step instead")
    ap.add_argument("--state", default=None, help="a run's checkpoint.npz: time its case from its saved state")
    ap.add_argument("--green-cache", default=None, help="keep the fluid precompute in this folder (the build time then "
                    "counts its loading, after the first run)")
    a = ap.parse_args()
    with threadpool_limits(limits=1):  # as magcilia run does: one BLAS thread per case
        if a.parts:
            parts(tuple(a.cilia), state_path=a.state, green_cache=a.green_cache)
        else:
            main(tuple(a.cilia), a.steps, threads=a.threads, state_path=a.state, green_cache=a.green_cache, repeat=a.repeat)
