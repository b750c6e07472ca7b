"""Benchmark: how far round-off moves the default case's result through the adaptive step.

The default case (``magcilia run`` with no case file: in phase, a/L = 1.67, the boundary
integral, the adaptive BDF2 step, run until a beat repeats) with its first step
``numerics.dt`` changed by the relative amounts ``--perturbations``: a change far below
any error of the method, which reaches the result only through the steps the controller
then takes. Per run: the steps, the beats, the net flow and effectiveness, and their
change from the unperturbed run, relative. ``--json`` writes them for the accuracy page.

Run:  python benchmarks/bench_roundoff.py [--perturbations 1e-7 -1e-7 4e-7 -4e-7 1e-6]
          [--json docs/figures/accuracy/roundoff.json]
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from magcilia.config import Case
from magcilia.simulation import run_case


def run(relative: float) -> dict:
    """The default case with ``numerics.dt`` times ``1 + relative``: its summary's figures."""
    base = Case()
    case = Case.model_validate({**base.model_dump(), "name": f"dt{relative:+g}",
                                "numerics": {**base.numerics.model_dump(), "dt": base.numerics.dt * (1 + relative)},
                                "run": {**base.run.model_dump(), "figures": False}})
    with tempfile.TemporaryDirectory() as out:
        s = run_case(case, Path(out), progress=False)
    return {"relative_change_of_dt": relative, "steps": s["steps"], "beats": s["beats_run"],
            "net_flow": s["net_flow_normalised"], "effectiveness": s["effectiveness"]}


def main(perturbations: list[float]) -> dict:
    reference = run(0.0)
    runs = [run(p) for p in perturbations]
    for r in runs:
        for q in ("net_flow", "effectiveness"):
            r[f"{q}_change"] = abs(r[q] - reference[q]) / abs(reference[q])
    worst = max(r["net_flow_change"] for r in runs)
    return {"reference": reference, "runs": runs, "largest_net_flow_change": worst}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--perturbations", type=float, nargs="+", default=[1e-7, -1e-7, 4e-7, -4e-7, 1e-6])
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    result = main(args.perturbations)
    ref = result["reference"]
    print(f"unperturbed: net flow {ref['net_flow']:.6f}, {ref['steps']} steps, {ref['beats']:.3f} beats")
    for r in result["runs"]:
        print(f"dt x (1 {r['relative_change_of_dt']:+.1e}): net flow {r['net_flow']:.6f} "
              f"({100 * r['net_flow_change']:.3f} %), {r['steps']} steps, {r['beats']:.3f} beats")
    print(f"largest change of the net flow: {100 * result['largest_net_flow_change']:.3f} %")
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
