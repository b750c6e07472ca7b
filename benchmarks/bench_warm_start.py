"""Benchmark: the start-up transient of a case from rest and from the beats of related cases.

Cells of two and three cilia (``4/1``, ``6/1``) at ``a/L = 1.67`` with the default
numerics, each run until its last beat repeats the one before (``run.beats =
"periodic"``), started three ways: from rest; from the beat of the in-phase case at the
same spacing (what a sweep does by itself, ``warm_start``); and from the beat of the
same phase at ``a/L = 2.5`` (a sweep with ``warm_start_along = "geometry.spacing"``). The
sources run first, to periodicity, from rest. Per run: the beats run, the steps, the net
flow and the net flow of each complete cycle. ``--json`` writes them for the sweeps
tutorial.

Run:  python benchmarks/bench_warm_start.py [--phases 4/1 6/1] [--json docs/figures/performance/warm_start.json]
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import xarray as xr

from magcilia.config import Case
from magcilia.simulation import run_case

CLOSE, WIDER = 167e-6, 250e-6


def periodic_run(phase: str, spacing: float, out: Path, start_from: Path | None = None) -> dict:
    """The case ``phase`` at ``spacing`` [m], default numerics, to periodicity, into ``out``."""
    case = Case(name=f"{phase}-{spacing:g}", field={"phase": phase}, geometry={"spacing": spacing},
                run={"figures": False, "start_from": None if start_from is None else str(start_from)})
    s = run_case(case, out, progress=False)
    with xr.open_dataset(out / "results.nc") as ds:
        per_cycle = [float(x) for x in ds.net_flow.values]
    return {"beats": s["beats_run"], "steps": s["steps"], "net_flow": s["net_flow_normalised"],
            "net_flow_per_cycle": per_cycle, "periodic": s["periodicity"]["periodic"]}


def main(phases: list[str]) -> list[dict]:
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        periodic_run("in-phase", CLOSE, root / "in-phase")
        for phase in phases:
            neighbour = root / f"{phase.replace('/', '-')}-wider"
            periodic_run(phase, WIDER, neighbour)
            starts = {"rest": None, "in-phase beat": root / "in-phase", "neighbouring spacing": neighbour}
            row = {"phase": phase}
            for name, source in starts.items():
                row[name] = periodic_run(phase, CLOSE, root / f"{phase.replace('/', '-')}-{name}", source)
            results.append(row)
    return results


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--phases", nargs="+", default=["4/1", "6/1"])
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    rows = main(args.phases)
    for row in rows:
        for name in ("rest", "in-phase beat", "neighbouring spacing"):
            r = row[name]
            print(f"{row['phase']} from {name}: {r['beats']:.2f} beats, {r['steps']} steps, net flow "
                  f"{r['net_flow']:.5f}, per cycle {[round(x, 4) for x in r['net_flow_per_cycle']]}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))
