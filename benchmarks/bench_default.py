"""Benchmark: the cost of a beat of the default case against the paper's method, as a ratio.

The default numerics (the boundary-integral coupling, the adaptive BDF2 step) and the paper's
(point collocation on the 28 x 30 fluid mesh with its precomputed Green's function, a
fixed Newmark step of 1 us, ``examples/cases/reference_in_phase.toml``) run the same case whole,
build and precompute included, one after the other in this process (``magcilia run``'s
runner, one thread), ``--pairs`` times alternating. The ratio of each pair is the wall
time of the default over that of the paper's method; its median is the figure.

``--phase`` runs a metachronal cell instead (``"12/1"``: six cilia a cell) and ``--beats``
shortens the runs. ``--json`` writes the runs and the ratios.

Run:  python benchmarks/bench_default.py [--pairs 2] [--beats 3] [--phase in-phase] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from magcilia.config import Case, load_case
from magcilia.simulation import run_case

PAPER = Path(__file__).resolve().parents[1] / "examples" / "cases" / "reference_in_phase.toml"


def cases(beats: float, phase: str) -> dict[str, Case]:
    """The default case and the paper's method for it, ``beats`` long, at ``phase``."""
    run = {"beats": beats, "figures": False}
    paper = load_case(PAPER).model_dump()
    paper.update(run={**paper["run"], **run}, field={**paper["field"], "phase": phase})
    return {"default": Case(run=run, field={"phase": phase}), "paper": Case(**paper)}


def timed_run(case: Case) -> dict:
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        summary = run_case(case, out, progress=False)
        wall = time.perf_counter() - t0
    return {"wall_s": wall, "steps": summary["steps"], "net_flow": summary["net_flow_normalised"],
            "effectiveness": summary["effectiveness"]}


def measure(pairs: int, beats: float, phase: str) -> dict:
    runs = {name: [] for name in ("default", "paper")}
    for k in range(pairs):
        for name in (("paper", "default") if k % 2 == 0 else ("default", "paper")):
            runs[name].append(timed_run(cases(beats, phase)[name]))
    ratios = [d["wall_s"] / p["wall_s"] for d, p in zip(runs["default"], runs["paper"])]
    return {"phase": phase, "beats": beats, "runs": runs, "ratios": ratios, "ratio_median": float(np.median(ratios))}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=2)
    ap.add_argument("--beats", type=float, default=3.0)
    ap.add_argument("--phase", default="in-phase")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    result = measure(a.pairs, a.beats, a.phase)
    for name, rs in result["runs"].items():
        for r in rs:
            print(f"{name:8s} {r['wall_s']:7.1f} s  {r['steps']:6d} steps  net flow {r['net_flow']:.5f}")
    print(f"cost of the default over the paper's method: {result['ratio_median']:.2f} x "
          f"(pairs: {', '.join(f'{x:.2f}' for x in result['ratios'])})")
    if a.json is not None:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(result, indent=2))
