"""Benchmark: the wall time of a whole sweep (default: the documented reference study).

Runs the sweep from nothing into ``--out`` (which must not hold cases of an earlier run:
a resumed sweep would time only its rest) and writes ``OUT/bench_study.json`` with the
elapsed time, the number of cases and workers, and each case's own wall time from its
summary. A wall time is a property of the machine that ran it; compare two versions
of the code by running both on one machine, one after the other, or by the step ratios
of ``compare_step.py``.

Run:  python benchmarks/bench_study.py [SWEEP.toml] --out DIR [--workers 2]
"""

import argparse
import json
import time
from pathlib import Path


def main(sweep_file: Path, out: Path, workers: int | None) -> dict:
    from magcilia.study import CASES_DIR, Sweep, run_sweep

    cases = out / CASES_DIR
    if cases.is_dir() and any(cases.iterdir()):
        raise SystemExit(f"{cases} holds cases of an earlier run: use a new --out to time the whole sweep")
    sweep = Sweep.load(sweep_file)
    t0 = time.perf_counter()
    run_sweep(sweep, out, workers=workers, progress=True)
    result = summarise(sweep_file, out, workers, time.perf_counter() - t0)
    (out / "bench_study.json").write_text(json.dumps(result, indent=2))
    return result


def summarise(sweep_file: Path, out: Path, workers: int | None, wall: float) -> dict:
    """The sweep's elapsed time ``wall`` [s] and each case's wall time, steps, cycles and
    net flow, from the cases' summaries in ``out``."""
    from magcilia.study import Sweep, collect_results

    sweep = Sweep.load(sweep_file)
    results = collect_results(sweep, out)
    per_case = {cid: r.get("wall_time_s") for cid, r in results.items()}
    cases = {cid: {key: r.get(key) for key in ("wall_time_s", "steps", "cycles_completed", "net_flow_normalised",
                                               "status")} for cid, r in results.items()}
    return {"sweep": str(sweep_file), "cases": len(sweep.cases), "workers": workers,
            "wall_time_min": wall / 60.0, "case_wall_time_s": per_case, "per_case": cases,
            "case_wall_time_sum_min": sum(v for v in per_case.values() if v) / 60.0}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweep", nargs="?", type=Path,
                    default=Path(__file__).resolve().parents[1] / "examples/study/reference_study_default.toml")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--workers", type=int, default=None)
    a = ap.parse_args()
    print(json.dumps(main(a.sweep, a.out, a.workers), indent=2))
