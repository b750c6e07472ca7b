"""Benchmark: the wall time of a whole sweep (default: the reference study), with the
machine's speed measured before and after it, so that a run on a slow day still says
something about the target (issue 5: the reference study in <= 60 min on the 2-core machine).

The machines here vary from day to day: on 2026-12-16 the same code ran 3.3-3.5x slower
than on 2026-12-15 (docs/performance.md). Two calibrations are recorded, before and after
the sweep, one BLAS thread each:

* the library one, which no change of ours moves: the Cholesky factorisation of a fixed
  480-row SPD matrix by ``scipy.linalg.cho_factor`` (the size of a six-cilium coupled
  matrix), best of 5 x 20. It took 2.1 ms on 2026-12-15, the day the study's estimate of
  57 min was made, and 6.6 ms on 2026-12-16. The wall time scaled by its ratio is written
  as an estimate, and a rough one: the slowdown of 2026-12-16 was 3.1x for this workload
  and 3.5x for the one-cilium step, so the scaling is good to about 15 %;
* the one-cilium coupled step of ``bench_coupled.py`` with the code as it is (best of
  3 x 100 steps after 50 from rest), for comparing runs of the same commit.

The measured time is what the target is about.

Run:  python benchmarks/bench_study.py [SWEEP.toml] --out DIR [--workers 2]
      (DIR must not hold cases of an earlier run: a resumed sweep would time only its rest)
"""

import argparse
import json
import time
from pathlib import Path

REFERENCE_CHOLESKY_MS = 2.1  # the library calibration on 2026-12-15 (docs/performance.md)


def cholesky_ms() -> float:
    """Best time of ``scipy.linalg.cho_factor`` of a fixed 480-row SPD matrix [ms], one BLAS thread."""
    import numpy as np
    import scipy.linalg as sla
    from threadpoolctl import threadpool_limits

    X = np.random.default_rng(0).normal(size=(480, 480))
    A = X @ X.T + 480.0 * np.eye(480)
    best = float("inf")
    with threadpool_limits(limits=1):
        for _ in range(5):
            t0 = time.perf_counter()
            for _ in range(20):
                sla.cho_factor(A, check_finite=False)
            best = min(best, (time.perf_counter() - t0) / 20 * 1e3)
    return best


def two_core_cholesky_ms() -> float:
    """Best time [ms] of two 480-row Cholesky factorisations at once, one in each of two
    threads (``magcilia._lapack.dpotrf_lower``, which releases the interpreter lock), the
    SPD matrix of :func:`cholesky_ms`: about the time of one such call alone (0.6 of
    :func:`cholesky_ms`, which goes through ``scipy.linalg.cho_factor``; 3.1 against 5.1
    ms on 2026-12-17) where the process gets two full cores, up to twice that where the
    second is taken. For two-thread timings."""
    from concurrent.futures import ThreadPoolExecutor

    import numpy as np
    from threadpoolctl import threadpool_limits

    from magcilia._lapack import dpotrf_lower

    X = np.random.default_rng(0).normal(size=(480, 480))
    A = np.asfortranarray(X @ X.T + 480.0 * np.eye(480))
    work = [A.copy(order="F"), A.copy(order="F")]

    def twenty(i: int) -> None:
        for _ in range(20):
            work[i][...] = A
            dpotrf_lower(work[i])

    best = float("inf")
    with threadpool_limits(limits=1), ThreadPoolExecutor(max_workers=1) as other:
        for _ in range(5):
            t0 = time.perf_counter()
            done = other.submit(twenty, 1)
            twenty(0)
            done.result()
            best = min(best, (time.perf_counter() - t0) / 20 * 1e3)
    return best


def step_ms() -> float:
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
    before = cholesky_ms(), step_ms()
    t0 = time.perf_counter()
    run_sweep(sweep, out, workers=workers, progress=True)
    wall = time.perf_counter() - t0
    after = cholesky_ms(), step_ms()
    mean = 0.5 * (before[0] + after[0])
    result = {
        "sweep": str(sweep_file), "cases": len(sweep.cases), "workers": workers,
        "wall_time_s": wall, "wall_time_min": wall / 60.0,
        "cholesky_480_ms_before": before[0], "cholesky_480_ms_after": after[0],
        "one_cilium_step_ms_before": before[1], "one_cilium_step_ms_after": after[1],
        "reference_cholesky_480_ms": REFERENCE_CHOLESKY_MS,
        "rough_estimate_on_reference_machine_min": wall / 60.0 * REFERENCE_CHOLESKY_MS / mean,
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
