"""Benchmark: the adaptive BDF2 step against the paper's fixed Newmark step on the reference
case, in one run.

The reference case with the paper's coupling (in phase, a/L = 1.67, point collocation at
the reference resolution) for ``--beats`` beats with the paper's Newmark step at fixed
dt = 1 us and 2 us, and with the adaptive BDF2 step at the given tolerances, one after the
other (BLAS on one thread, as in a run). Per run: accepted steps, coupled solves (accepted and
rejected), wall time, and the net flow of every cycle. Steps and wall times are compared
as ratios to the dt = 1 us run; ``--json`` writes the runs for the validation page.

Run:  python benchmarks/bench_adaptive.py [--beats 3] [--tolerances 4e-3 2e-3 1e-3]
          [--json docs/figures/validation/adaptive.json]
"""

import argparse
import json
import tempfile
import time
from pathlib import Path

import xarray as xr

import magcilia.simulation as simulation
from magcilia.config import Case
from magcilia.model import CiliaModel
from magcilia.simulation import run_case


class CountingModel(CiliaModel):
    """The model of a case, counting its coupled solves (rejected adaptive steps included)."""

    solves = 0

    def step(self, state, dt=None):
        CountingModel.solves += 1
        return super().step(state, dt)


def run(name: str, out: Path, beats: float, **numerics) -> dict:
    """One run of the reference case with the paper's coupling (points on the mesh) and ``numerics``."""
    case = Case(name=name, numerics={"coupling": "points", "adaptive": False, **numerics},
                run=dict(beats=beats, output_every=10**6, checkpoint_every=10**6, figures=False))
    simulation.CiliaModel, CountingModel.solves = CountingModel, 0
    try:
        t0 = time.perf_counter()
        summary = run_case(case, out / name, progress=False)
        wall = time.perf_counter() - t0
    finally:
        simulation.CiliaModel = CiliaModel
    with xr.open_dataset(out / name / "results.nc") as ds:
        net = [float(x) for x in ds.net_flow.values]
    return dict(name=name, steps=summary["steps"], solves=CountingModel.solves, wall_s=wall, net_flow=net)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--beats", type=float, default=3.0)
    parser.add_argument("--tolerances", type=float, nargs="+", default=[4e-3, 2e-3, 1e-3])
    parser.add_argument("--json", type=Path, default=None, help="write the runs to this file")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        runs = [run(f"Newmark, fixed dt = {dt * 1e6:g} μs", out, args.beats, dt=dt, scheme="newmark")
                for dt in (1e-6, 2e-6)]
        runs += [run(f"BDF2, adaptive, tolerance {tol:g}", out, args.beats, dt=1e-6, adaptive=True, tolerance=tol)
                 for tol in args.tolerances]
    ref = runs[0]
    print("| run | steps | solves | wall [s] | steps vs 1 us | wall vs 1 us | net flow per cycle "
          "| last cycle vs 1 us |")
    print("|---|---|---|---|---|---|---|---|")
    for r in runs:
        nets = ", ".join(f"{x:.5f}" for x in r["net_flow"])
        dev = r["net_flow"][-1] / ref["net_flow"][-1] - 1.0
        print(f"| {r['name']} | {r['steps']} | {r['solves']} | {r['wall_s']:.1f} | {ref['steps'] / r['steps']:.2f} x "
              f"| {ref['wall_s'] / r['wall_s']:.2f} x | {nets} | {dev:+.2%} |")
    if args.json is not None:
        args.json.write_text(json.dumps({"beats": args.beats, "runs": runs}, indent=2))


if __name__ == "__main__":
    main()
