"""Benchmark: the wall time of a whole sweep (default: the reference study), with the
machine's speed measured before and after it, so that a run on a slow day still says
something about the target (issue 5: the reference study in <= 60 min on the 2-core machine).

The machines here vary from day to day: on 2026-12-16 the same code ran 3.5x slower than
on 2026-12-15 (docs/performance.md). The calibration is the one-cilium coupled step of
``bench_coupled.py`` (the reference in-phase case, BLAS on one thread, best of 3 x 100
steps after 50 from rest), which took 1.87 ms on 2026-12-15, the day the study's
estimate of 57 min was made. The JSON written holds the measured wall time, the two
calibrations, and the wall time scaled to that day's machine by their ratio (an estimate,
labelled as such; the measured time is what the target is about).

Run:  python benchmarks/bench_study.py [SWEEP.toml] --out DIR [--workers 2]
      (DIR must not hold cases of an earlier run: a resumed sweep would time only its rest)
"""

import argparse
import json
import time
from pathlib import Path

REFERENCE_STEP_MS = 1.87  # the calibration on 2026-12-15 (docs/performance.md)


def calibration_ms() -> float:
    """Best time of 100 one-cilium coupled steps [ms a step], one BLAS thread."""
    from threadpoolctl import threadpool_limits

    from magcilia.config import Case
    from magcilia.coupling import CoupledModel

    with threadpool_limits(limits=1):
        model = CoupledModel(Case())
        state = model.initial_state()
        for _ in range(50):
            state, _ = model.step(state)
        best = float("inf")
        for _ in range(3):
            s, t0 = state, time.perf_counter()
            for _ in range(100):
                s, _ = model.step(s)
            best = min(best, (time.perf_counter() - t0) / 100 * 1e3)
    return best


def main(sweep_file: Path, out: Path, workers: int | None) -> dict:
    from magcilia.study import CASES_DIR, Sweep, run_sweep

    cases = out / CASES_DIR
    if cases.is_dir() and any(cases.iterdir()):
        raise SystemExit(f"{cases} holds cases of an earlier run: use a new --out to time the whole sweep")
    sweep = Sweep.load(sweep_file)
    before = calibration_ms()
    t0 = time.perf_counter()
    run_sweep(sweep, out, workers=workers, progress=True)
    wall = time.perf_counter() - t0
    after = calibration_ms()
    mean = 0.5 * (before + after)
    result = {
        "sweep": str(sweep_file), "cases": len(sweep.cases), "workers": workers,
        "wall_time_s": wall, "wall_time_min": wall / 60.0,
        "calibration_ms_before": before, "calibration_ms_after": after,
        "reference_calibration_ms": REFERENCE_STEP_MS,
        "estimate_on_reference_machine_min": wall / 60.0 * REFERENCE_STEP_MS / mean,
        "date": time.strftime("%Y-%m-%d %H:%M"),
    }
    (out / "bench_study.json").write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("sweep", nargs="?", type=Path,
                    default=Path(__file__).resolve().parents[1] / "examples/study/reference_study_adaptive.toml")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--workers", type=int, default=None)
    a = ap.parse_args()
    print(json.dumps(main(a.sweep, a.out, a.workers), indent=2))
