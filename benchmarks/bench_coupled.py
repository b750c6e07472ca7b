"""Benchmark: the coupled step against the straightforward monolithic solve, as a ratio.

The monolithic route assembles the whole coupled system of one step,
``[[A, -C^T, 0], [-C, 0, P], [0, P^T, S]]`` (fluid velocity and pressure, multipliers,
beam velocities), and factorises it with SuperLU every step. The step of magcilia uses
the precomputed Green's function of the fluid and one small dense Cholesky solve. Both
are timed in the same process on the same state, and the beam velocities they give
are compared (wall contact off for that comparison: the monolithic route has none).

Cases: the in-phase reference case (one cilium) and n = 12 (six cilia), the paper's
resolution with the point collocation, the state ``--warm`` steps after rest. The
boundary-integral coupling's step is timed too (``--arcs``: cilia and beam elements of
each case), against the point collocation's step on the same states, and fitted for the
cost estimate of ``magcilia info``. ``--json`` writes the
results (the boundary integral's beside, ``*_arcs.json``).

Run:  python benchmarks/bench_coupled.py [--cilia 1 6] [--steps 300] [--warm 2000] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from magcilia.config import Case
from magcilia.model import CiliaModel


def monolithic_velocities(model: CiliaModel, state) -> np.ndarray:
    """The beam velocities of one step from one sparse LU of the whole coupled system."""
    b = model.beams
    sc, unloaded, shape = model.step_geometry(state)  # the step's scheme, and where it couples
    rel = unloaded.with_load(model._beam_loads(shape, state.t + sc.dt))
    ch = model.channel
    C = ch.interpolation_matrix(model.constrained_points(shape))
    C = sp.hstack([C, sp.csr_matrix((C.shape[0], ch.n_unknowns - C.shape[1]))])
    per = model.translations
    nv = b.n_cilia * b.n_free
    P = sp.csr_matrix((np.ones(per.size * b.n_cilia), (np.arange(per.size * b.n_cilia),
                      (np.arange(b.n_cilia)[:, None] * b.n_free + per[None, :]).ravel())), shape=(C.shape[0], nv))
    S = sp.csr_matrix(sla.block_diag(*rel.S))
    K = sp.bmat([[ch.matrix, -C.T, None], [-C, None, P], [None, P.T, S]], format="csc")
    rhs = np.concatenate([np.zeros(ch.n_unknowns), np.zeros(C.shape[0]),
                          (np.einsum("cij,cj->ci", rel.S, rel.v_star) + rel.r).ravel()])
    lu = spla.splu(K, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    return lu.solve(rhs)[-nv:].reshape(b.n_cilia, b.n_free)


def measure(n_cilia: int, steps: int, warm: int, monolithic_steps: int = 3) -> dict:
    phase = "in-phase" if n_cilia == 1 else f"{2 * n_cilia}/1"
    model = CiliaModel(Case(field=dict(phase=phase), numerics=dict(coupling="points")), green_cache="out/green-cache")
    state = model.initial_state()
    for _ in range(warm):
        state, _ = model.step(state)
    t0 = time.perf_counter()
    s = state
    for _ in range(steps):
        s, _ = model.step(s)
    fast = (time.perf_counter() - t0) / steps
    t0 = time.perf_counter()
    for _ in range(monolithic_steps):
        reference = monolithic_velocities(model, state)
    slow = (time.perf_counter() - t0) / monolithic_steps
    gap, model.gap = model.gap, -np.inf
    model.contact_set = None
    fast_next, _ = model.step(state)
    model.gap = gap
    return {"cilia": n_cilia, "case": phase, "step_ms": 1e3 * fast, "monolithic_ms": 1e3 * slow,
            "speed_up": slow / fast,
            "velocity_difference": float(np.max(np.abs(fast_next.v - reference)) / np.max(np.abs(reference)))}


def measure_arcs(n_cilia: int, beam_elements: int, steps: int, warm: int) -> dict:
    """The boundary-integral coupling's step (no monolithic counterpart: its fluid has no
    mesh), and the point collocation's step of the same case on the same states, alternating."""
    phase = "in-phase" if n_cilia == 1 else f"{2 * n_cilia}/1"
    case = Case(field=dict(phase=phase), numerics=dict(beam_elements=beam_elements))
    model = CiliaModel(case)
    points = CiliaModel(case.model_copy(update={"numerics": case.numerics.model_copy(update={"coupling": "points"})}),
                        green_cache="out/green-cache")
    state = model.initial_state()
    for _ in range(warm):
        state, _ = model.step(state)
    states = [state]
    for _ in range(steps - 1):
        states.append(model.step(states[-1])[0])
    times = {"arcs": 0.0, "points": 0.0}
    for s in states:  # the same states, each method in turn
        for name, m in (("arcs", model), ("points", points)):
            contact = m.contact_set
            t0 = time.perf_counter()
            m.step(s)
            times[name] += time.perf_counter() - t0
            m.contact_set = contact
    return {"cilia": n_cilia, "case": phase, "beam_elements": beam_elements, "arc_nodes": case.arc_nodes[0],
            "step_ms": 1e3 * times["arcs"] / steps, "points_step_ms": 1e3 * times["points"] / steps,
            "ratio_to_points": times["arcs"] / times["points"]}


if __name__ == "__main__":
    from threadpoolctl import threadpool_limits

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cilia", type=int, nargs="+", default=[1, 6])
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--warm", type=int, default=2000)
    ap.add_argument("--arcs", default="1:20,1:40,1:80,2:40,3:40,6:40",
                    help="boundary-integral steps timed, cilia:elements")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    with threadpool_limits(limits=1):  # as magcilia run does: one BLAS thread per case
        results = [measure(n, a.steps, a.warm) for n in a.cilia]
        arcs = [measure_arcs(*map(int, spec.split(":")), a.steps, a.warm) for spec in a.arcs.split(",") if spec]
    for r in results:
        print(f"{r['cilia']} cilia ({r['case']}): step {r['step_ms']:.2f} ms, monolithic {r['monolithic_ms']:.0f} ms, "
              f"speed-up {r['speed_up']:.0f} x, velocity difference {r['velocity_difference']:.1e}")
    for r in arcs:
        print(f"{r['cilia']} cilia ({r['case']}), boundary integral, {r['beam_elements']} elements, "
              f"{r['arc_nodes']} nodes: step {r['step_ms']:.2f} ms, {r['ratio_to_points']:.2f} x the point "
              f"collocation's on the same states ({r['points_step_ms']:.2f} ms)")
    if arcs:  # the fit of magcilia.cost.ARC_STEP: t = a + b n^2 + c n^3 over n = cilia x nodes, a, b, c >= 0
        from scipy.optimize import nnls

        n = np.array([r["cilia"] * r["arc_nodes"] for r in arcs], dtype=float)
        fit = nnls(np.column_stack([np.ones_like(n), n**2, n**3]), 1e-3 * np.array([r["step_ms"] for r in arcs]))[0]
        print(f"ARC_STEP = ({fit[0]:.3g}, {fit[1]:.3g}, {fit[2]:.3g})")
    if a.json is not None:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(results, indent=2))
        a.json.with_name(a.json.stem + "_arcs.json").write_text(json.dumps(arcs, indent=2))
