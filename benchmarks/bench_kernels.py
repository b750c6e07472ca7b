"""Benchmark: what each compiled kernel of the coupled step gains over its plain form.

For the state of a run (the reference case, one cilium, and n = 12, six cilia, each
``--warm`` steps from rest; with the point collocation, and with the boundary-integral
coupling for the kernels of the channel's Green's function), every kernel of the step is
timed against its plain numpy or scipy form (``tests/reference_forms.py``, or scipy itself) on the same arrays, and the
whole step is timed too. A kernel's gain on the whole step is ``(step + saved) / step``,
where ``saved`` is the plain form's time less the kernel's, times the calls a step
makes. ``--json`` writes the table for the performance page.

Run:  python benchmarks/bench_kernels.py [--warm 2000] [--json docs/figures/performance/kernels.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import timeit
from pathlib import Path

import numpy as np
import scipy.linalg as sla

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from magcilia.beam import check_separation, closest_approach, step_relation  # noqa: E402
from magcilia.beam.newmark import BANDWIDTH, banded_cholesky_factor, banded_factor_unit_columns  # noqa: E402
from magcilia.config import Case  # noqa: E402
from magcilia.coupling import MagneticCouple  # noqa: E402
from magcilia.magnetics import Strips, susceptibility_tensors  # noqa: E402
from magcilia.model import CiliaModel  # noqa: E402

from reference_forms import (  # noqa: E402
    channel_bottom_wall,
    channel_row,
    channel_top_wall,
    interaction_matrix,
    q2_weights,
    step_relation_dense,
)


def best(f, number: int = 20, repeat: int = 5) -> float:
    """Best time of one call of ``f`` [s]."""
    f()
    return min(timeit.repeat(f, number=number, repeat=repeat)) / number


def scipy_unit_response(S: np.ndarray, dofs: np.ndarray) -> np.ndarray:
    """``S^-1 E`` per cilium through scipy's banded Cholesky (``cholesky_banded``, ``cho_solve_banded``)."""
    nc, n, _ = S.shape
    b = min(BANDWIDTH, n - 1)
    E = np.zeros((n, dofs.size))
    E[dofs, np.arange(dofs.size)] = 1.0
    out = np.empty((nc, n, dofs.size))
    for c in range(nc):
        ab = np.zeros((b + 1, n))
        for d in range(b + 1):
            ab[b - d, d:] = np.diagonal(S[c], d)
        out[c] = sla.cho_solve_banded((sla.cholesky_banded(ab), False), E)
    return out


def numpy_mobility(rows, buffer: np.ndarray) -> np.ndarray:
    """``C B C^T`` by dense BLAS products, ``C`` (2k, slots) from the fixed-width rows."""
    k, width = rows.slots.shape
    C = np.zeros((k, rows.n_slots))
    np.add.at(C, (np.repeat(np.arange(k), width), rows.slots.ravel()), rows.weights.ravel())
    return C @ buffer[: rows.n_slots, : rows.n_slots] @ C.T


def measure(phase: str, warm: int) -> dict:
    """The kernels of the point collocation's step, the paper's method (``numerics.coupling =
    "points"``, the Newmark step at its fixed dt, whose step relation the dense form of
    ``tests/reference_forms.py`` restates)."""
    numerics = dict(coupling="points", scheme="newmark", adaptive=False)
    model = CiliaModel(Case(field=dict(phase=phase), numerics=numerics), green_cache="out/green-cache")
    state = model.initial_state()
    for _ in range(warm):
        state, _ = model.step(state)
    b, sc, t = model.beams, model.scheme, state.t + model.scheme.dt
    couple = next(load for load in model.loads if isinstance(load, MagneticCouple))
    external = couple.on_beams(state.q, t)
    rel = step_relation(b, sc, state, external)
    L, _ = banded_cholesky_factor(rel.S, min(BANDWIDTH, rel.S.shape[1] - 1))
    dofs = model.translations
    points = model.constrained_points(state.q)
    rows = model.mobility.prepare(points)
    strips = Strips.from_nodes(state.q[..., :2], b.element_thickness)
    mag = model.magnetics
    chi = susceptibility_tensors(strips, mag.chi_par, mag.chi_perp).reshape(-1, 2, 2)
    step = best(lambda: model.step(state), number=10)

    def reference_system_matrix():
        T = interaction_matrix(mag, strips)
        return np.eye(T.shape[0]) - np.matmul(chi, T.reshape(-1, 2, T.shape[1])).reshape(T.shape)

    pairs = {  # kernel: (compiled, plain form), once a step each
        "beam response S^-1 P^T (banded Cholesky)": (
            lambda: banded_factor_unit_columns(banded_cholesky_factor(rel.S, BANDWIDTH)[0], dofs),
            lambda: scipy_unit_response(rel.S, dofs)),
        "beam step relation (element pass)": (
            lambda: step_relation(b, sc, state, external),
            lambda: step_relation_dense(b, sc, state, external)),
        "magnetics system matrix I - chi T": (
            lambda: mag.system_matrix(strips, chi), reference_system_matrix),
        "mobility C G C^T": (
            lambda: model.mobility.upper_rows(rows, np.empty((points.size, points.size)), 0, points.size),
            lambda: numpy_mobility(rows, model.mobility._buffer)),
        "interpolation rows": (
            lambda: model.channel.interpolation_rows(points),
            lambda: q2_weights(model.channel.mesh, model.channel.wrap_points(points))),
        "separation of the cilia": (
            lambda: check_separation(state.q[..., :2], model.channel.width, model.min_separation, t),
            lambda: closest_approach(state.q[..., :2], model.channel.width)),
    }
    kernels = []
    for name, (fast, plain) in pairs.items():
        t_fast, t_plain = best(fast), best(plain)
        kernels.append({"kernel": name, "compiled_ms": 1e3 * t_fast, "plain_ms": 1e3 * t_plain,
                        "whole_step_gain": (step + t_plain - t_fast) / step})
    return {"case": phase, "coupling": "points", "n_cilia": b.n_cilia, "step_ms": 1e3 * step, "kernels": kernels}


def measure_arcs(phase: str, warm: int) -> dict:
    """The kernels of the channel's Green's function in the boundary-integral step: the
    row, the bottom wall (between arcs, and each arc's own image on its fine nodes) and
    the top wall, against their numpy array forms on the same nodes."""
    model = CiliaModel(Case(field=dict(phase=phase), numerics=dict(coupling="boundary-integral")))
    state = model.initial_state()
    for _ in range(warm):
        state, _ = model.step(state)
    arcs, green = model.mobility, model.mobility.green
    X, x, x_t = arcs.arcs(model.constrained_points(state.q))
    xf = arcs.fine_spline @ X
    nodes, tangent = x.reshape(-1, 2), x_t.reshape(-1, 2)
    labels, t = arcs._labels, arcs._t
    modes = green.modes(nodes[:, 1].max())
    n = nodes.shape[0]
    step = best(lambda: model.step(state), number=10)

    def compiled_bottom():
        green._bottom_wall(nodes, nodes, np.zeros((n, n, 2, 2)))
        for a in range(x.shape[0]):
            green._bottom_wall(x[a], xf[a], np.zeros((x.shape[1], xf.shape[1], 2, 2)))

    def plain_bottom():
        channel_bottom_wall(green, nodes, nodes)
        for a in range(x.shape[0]):
            channel_bottom_wall(green, x[a], xf[a])

    def plain_row():
        with np.errstate(all="ignore"):  # the coincident pairs: left out by the kernel
            channel_row(green, nodes, nodes)

    pairs = {
        "channel Green's function: row": (
            lambda: green._row(nodes, nodes, np.zeros((n, n, 2, 2)), labels=labels,
                               tangent=tangent / np.linalg.norm(tangent, axis=1)[:, None], t=t,
                               speed=np.linalg.norm(tangent, axis=1)), plain_row),
        "channel Green's function: bottom wall": (compiled_bottom, plain_bottom),
        "channel Green's function: top wall": (
            lambda: green._top_wall(nodes, nodes, modes, np.zeros((n, n, 2, 2))),
            lambda: channel_top_wall(green, nodes, nodes, modes)),
    }
    kernels = []
    for name, (fast, plain) in pairs.items():
        t_fast, t_plain = best(fast, number=5), best(plain, number=5)
        kernels.append({"kernel": name, "compiled_ms": 1e3 * t_fast, "plain_ms": 1e3 * t_plain,
                        "whole_step_gain": (step + t_plain - t_fast) / step})
    compiled, plain = (sum(k[key] for k in kernels) for key in ("compiled_ms", "plain_ms"))
    kernels.append({"kernel": "channel Green's function: all three", "compiled_ms": compiled, "plain_ms": plain,
                    "whole_step_gain": (1e3 * step + plain - compiled) / (1e3 * step)})
    return {"case": phase, "coupling": "boundary-integral", "n_cilia": model.beams.n_cilia, "step_ms": 1e3 * step,
            "kernels": kernels}


if __name__ == "__main__":
    from threadpoolctl import threadpool_limits

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--warm", type=int, default=2000)
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    with threadpool_limits(limits=1):
        results = [measure(phase, a.warm) for phase in ("in-phase", "12/1")]
        results += [measure_arcs(phase, a.warm) for phase in ("in-phase", "12/1")]
    for r in results:
        print(f"{r['n_cilia']} cilia ({r['case']}, {r['coupling']}): step {r['step_ms']:.3f} ms")
        for k in r["kernels"]:
            print(f"  {k['kernel']:44s} {k['compiled_ms']:8.3f} ms against {k['plain_ms']:8.3f} ms: "
                  f"whole step {k['whole_step_gain']:.2f} x")
    if a.json is not None:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(results, indent=2))
