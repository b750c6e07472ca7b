"""Speed of the coupled step against another installation of magcilia, as a ratio.

Two worker processes, one per Python environment (this one and ``--baseline``), each build
the same case and step it from the same state; their blocks of steps alternate, so that
both see the same machine at nearly the same moment, and the ratio of each pair of
blocks is a measurement that the machine's drift does not bias. The result: the median
and range of ``time(this) / time(baseline)`` over the pairs, and whether the two stepped
to the same state.

Run:
    python benchmarks/compare_step.py --baseline OTHER_VENV/bin/python [--cilia 1 6]
           [--blocks 12] [--steps 300] [--warm 3000] [--json FILE]
    python benchmarks/compare_step.py --baseline OTHER_VENV/bin/python --cilia 6 --baseline-threads 2
           (an older installation with its fluid thread)

Cases: the in-phase reference case (one cilium) and n = 12 (six cilia), with the point
collocation (which the second thread serves; an older installation: its default) at the reference
resolution, from the state ``--warm`` steps after rest. ``--baseline-threads``: the
threads of an older installation that had a fluid thread (its own default otherwise).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np


def worker(phase: str, threads: int | None, warm: int) -> None:
    """Build the case, step ``warm`` steps, then answer ``N`` on stdin with the seconds of
    ``N`` more steps (from where the last block ended) and ``state`` with a checksum."""
    from threadpoolctl import threadpool_limits

    from magcilia.config import Case

    try:
        from magcilia.model import CiliaModel as Model
    except ImportError:  # an installation with the layout before magcilia.model
        from magcilia.coupling import CoupledModel as Model

    with threadpool_limits(limits=1):
        try:  # the point collocation, which the second thread serves
            case = Case(field=dict(phase=phase), numerics=dict(coupling="points"))
        except ValueError:  # an installation that has only the point collocation
            case = Case(field=dict(phase=phase))
        model = Model(case, green_cache="out/green-cache", **({} if threads is None else {"threads": threads}))
        state = model.initial_state()
        for _ in range(warm):
            state, _ = model.step(state)
        print("ready", flush=True)
        for line in sys.stdin:
            word = line.strip()
            if word == "state":
                print(json.dumps([float(np.sum(state.q)), float(np.sum(np.abs(state.v)))]), flush=True)
                continue
            n = int(word)
            t0 = time.perf_counter()
            for _ in range(n):
                state, _ = model.step(state)
            print(time.perf_counter() - t0, flush=True)


def start(python: str, phase: str, threads: int | None, warm: int) -> subprocess.Popen:
    code = f"import sys; sys.path.insert(0, {sys.path[0]!r}); import compare_step; " \
           f"compare_step.worker({phase!r}, {threads}, {warm})"
    p = subprocess.Popen([python, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    if p.stdout.readline().strip() != "ready":
        raise RuntimeError(f"the worker of {python} did not start")
    return p


def ask(p: subprocess.Popen, what: str) -> str:
    p.stdin.write(what + "\n")
    p.stdin.flush()
    return p.stdout.readline().strip()


def compare(baseline: str, n_cilia: int, blocks: int, steps: int, warm: int,
            baseline_threads: int | None = None) -> dict:
    phase = "in-phase" if n_cilia == 1 else f"{2 * n_cilia}/1"
    this, base = start(sys.executable, phase, None, warm), start(baseline, phase, baseline_threads, warm)
    ratios, times = [], []
    for k in range(blocks):
        order = (this, base) if k % 2 == 0 else (base, this)
        t = {id(p): float(ask(p, str(steps))) for p in order}
        ratios.append(t[id(this)] / t[id(base)])
        times.append((t[id(this)] / steps, t[id(base)] / steps))
    same = ask(this, "state") == ask(base, "state")
    for p in (this, base):
        p.stdin.close()
        p.wait()
    r = np.array(ratios)
    return {"cilia": n_cilia, "baseline_threads": baseline_threads, "baseline": baseline,
            "blocks": blocks, "steps_per_block": steps,
            "ratio_median": float(np.median(r)), "ratio_min": float(r.min()), "ratio_max": float(r.max()),
            "ms_per_step_this_median": 1e3 * float(np.median([a for a, _ in times])),
            "ms_per_step_baseline_median": 1e3 * float(np.median([b for _, b in times])),
            "same_state": same}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", default=sys.executable, help="the Python of the other installation "
                    "(default: this one)")
    ap.add_argument("--baseline-threads", type=int, default=None, choices=(1, 2))
    ap.add_argument("--json", type=Path, default=None, help="write the results to this file")
    ap.add_argument("--cilia", type=int, nargs="+", default=[1, 6])
    ap.add_argument("--blocks", type=int, default=12)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--warm", type=int, default=3000)
    a = ap.parse_args()
    results = []
    for n in a.cilia:
        results.append(compare(a.baseline, n, a.blocks, a.steps, a.warm, a.baseline_threads))
        print(json.dumps(results[-1]), flush=True)
    if a.json is not None:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(results, indent=2))
