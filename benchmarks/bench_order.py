"""Benchmark: the observed order in time of the coupled step, BDF2 against Newmark.

A case (default: the default case; ``--phase 12/1`` a six-cilium cell) from rest, or
from the beat of a finished run (``--start-from DIR``: each cilium in that run's shape at
its phase, ``run.start_from``), for ``--time`` seconds at fixed steps halving from ``--dt``, with each scheme (BDF2, the
default, and the paper's Newmark, gamma = 1, beta = 1/2), everything else the case's. Per
run: the tips of all cilia and the flow ``int q dt`` (trapezoidal). The observed order of
each three successive steps is ``log2(d_coarse / d_fine)`` of the differences between
successive runs. ``--json`` writes the runs and the orders for the accuracy page.

Run:  python benchmarks/bench_order.py [--phase in-phase] [--time 2e-3] [--dt 8e-6] [--levels 4] [--start-from DIR]
          [--json docs/figures/accuracy/order_in_phase.json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from magcilia.config import Case
from magcilia.model import CiliaModel
from magcilia.validation.orders import fixed_steps_from_rest


def orders(values: list[np.ndarray]) -> list[float]:
    """``log2`` of the ratios of successive differences (steps halving)."""
    d = [float(np.linalg.norm(np.ravel(a - b))) for a, b in zip(values, values[1:])]
    return [float(np.log2(a / b)) for a, b in zip(d, d[1:])]


def main(phase: str, T: float, dt: float, levels: int, start_from: str | None = None) -> dict:
    from magcilia.warm_start import start_state

    steps = [dt / 2**k for k in range(levels)]
    result = {"phase": phase, "time_s": T, "steps_s": steps, "start": "the beat of a run" if start_from else "rest",
              "schemes": {}}
    for scheme in ("bdf2", "newmark"):
        case = Case(name=f"order-{scheme}", field={"phase": phase},
                    numerics={"scheme": scheme, "adaptive": False, "dt": dt}, run={"start_from": start_from})
        model = CiliaModel(case)
        start = start_state(case, model.beams) if start_from else None
        runs = [fixed_steps_from_rest(model, T, h, start) for h in steps]
        result["schemes"][scheme] = {
            "n_cilia": model.cell.n_cilia,
            "flow_m2": [r[1] for r in runs],
            "tip_order": orders([r[0] for r in runs]),
            "flow_order": orders([np.array([r[1]]) for r in runs]),
        }
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--phase", default="in-phase")
    parser.add_argument("--time", type=float, default=2e-3)
    parser.add_argument("--dt", type=float, default=8e-6)
    parser.add_argument("--levels", type=int, default=4)
    parser.add_argument("--start-from", default=None)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    result = main(args.phase, args.time, args.dt, args.levels, args.start_from)
    for scheme, r in result["schemes"].items():
        print(f"{scheme} ({r['n_cilia']} cilia, {args.time:g} s from {result['start']}, dt = {args.dt:g} s halving): "
              f"tip orders {np.round(r['tip_order'], 2).tolist()}, flow orders {np.round(r['flow_order'], 2).tolist()}")
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
