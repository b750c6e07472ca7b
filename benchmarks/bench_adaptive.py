"""Benchmark: the adaptive step against fixed steps on the default case, in one run.

The default case (in phase, a/L = 1.67, reference resolution) for ``--beats`` beats at
fixed dt = 1 us and 2 us and adaptive at the given tolerances, one after the other on one
core (BLAS on one thread, as in a run). Prints, per run: accepted steps, coupled solves
(accepted + rejected), wall time, the net flow per cycle and the last cycle's deviation
from the dt = 1 us run. The steps and wall times are compared as ratios to the dt = 1 us run.

Run:  python benchmarks/bench_adaptive.py [--beats 3] [--tolerances 1e-2 5e-3] [--out /tmp/bench_adaptive]
"""

import argparse
import time
from pathlib import Path

import xarray as xr

from magcilia.config import Case
from magcilia.coupling import CoupledModel
from magcilia.simulation import run_case


class CountingModel(CoupledModel):
    """The coupled model, counting its steps (rejected adaptive steps included)."""

    solves = 0

    def step(self, state, dt=None):
        CountingModel.solves += 1
        return super().step(state, dt)


def run(name: str, out: Path, beats: float, **numerics) -> dict:
    import magcilia.simulation as simulation

    case = Case(name=name, numerics=numerics,
                run=dict(beats=beats, output_every=10**6, checkpoint_every=10**6, figures=False))
    simulation.CoupledModel, CountingModel.solves = CountingModel, 0
    t0 = time.perf_counter()
    summary = run_case(case, out / name, progress=False)
    wall = time.perf_counter() - t0
    simulation.CoupledModel = CoupledModel
    net = xr.open_dataset(out / name / "results.nc").net_flow.values
    return dict(name=name, steps=summary["steps"], solves=CountingModel.solves, wall=wall, net=net)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--beats", type=float, default=3.0)
    parser.add_argument("--tolerances", type=float, nargs="+", default=[1e-2, 5e-3])
    parser.add_argument("--out", type=Path, default=Path("/tmp/bench_adaptive"))
    args = parser.parse_args()
    runs = [run("fixed-1us", args.out, args.beats, dt=1e-6), run("fixed-2us", args.out, args.beats, dt=2e-6)]
    runs += [run(f"adaptive-{tol:g}", args.out, args.beats, dt=1e-6, adaptive=True, tolerance=tol)
             for tol in args.tolerances]
    ref = runs[0]
    print("| run | steps | solves | wall [s] | steps vs 1 us | wall vs 1 us | net flow per cycle | last cycle vs 1 us |")
    print("|---|---|---|---|---|---|---|---|")
    for r in runs:
        nets = ", ".join(f"{x:.5f}" for x in r["net"])
        dev = r["net"][-1] / ref["net"][-1] - 1.0
        print(f"| {r['name']} | {r['steps']} | {r['solves']} | {r['wall']:.1f} | {ref['steps'] / r['steps']:.2f} x "
              f"| {ref['wall'] / r['wall']:.2f} x | {nets} | {dev:+.2%} |")


if __name__ == "__main__":
    main()
