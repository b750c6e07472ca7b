"""Cost of a finer resolution, as ratios to the case's own: time per step, precompute, memory.

The levels are those of ``magcilia converge`` (:func:`magcilia.converge.level_case`). Each
level's model is built in this process (the precompute of its fluid timed), stepped
``--warm`` steps from rest, and then the levels' blocks of ``--steps`` steps alternate, so
that every ratio to the case's level comes from blocks timed at nearly the same moment.
The cost per beat is the time per step times the steps of a beat (the time step is the
same at every level), plus the precompute spread over the run's beats.

Run:  python benchmarks/bench_resolution.py [CASE.toml] [--factors 1 1.5 1.75 2] [--blocks 6]
      [--steps 200] [--warm 1000] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from magcilia.config import load_case
from magcilia.cost import case_info
from magcilia.model import CiliaModel
from magcilia.resolution import level_case


def measure(case, factors, blocks: int, steps: int, warm: int) -> list[dict]:
    levels, built = [], []
    for f in factors:
        c = level_case(case, f)
        t0 = time.perf_counter()
        model = CiliaModel(c)
        precompute = time.perf_counter() - t0
        state = model.initial_state()
        for _ in range(warm):
            state, _ = model.step(state)
        levels.append({"factor": f, "beam_elements": c.numerics.beam_elements,
                       "fluid_elements": list(c.numerics.fluid_elements), "precompute_s": precompute,
                       "memory_GiB": case_info(c)["estimated_memory_GiB"], "block_s": []})
        built.append([model, state])
    for k in range(blocks):
        order = range(len(built)) if k % 2 == 0 else reversed(range(len(built)))
        for i in order:
            model, state = built[i]
            t0 = time.perf_counter()
            for _ in range(steps):
                state, _ = model.step(state)
            levels[i]["block_s"].append(time.perf_counter() - t0)
            built[i][1] = state
    base = next(i for i, f in enumerate(factors) if f == 1.0)
    beats, steps_per_beat = case.run.beats, case.beat_period / case.numerics.dt
    for lv in levels:
        ratio = np.asarray(lv["block_s"]) / np.asarray(levels[base]["block_s"])
        lv["step_ratio_median"], lv["step_ratio_min"], lv["step_ratio_max"] = (
            float(np.median(ratio)), float(ratio.min()), float(ratio.max()))
        lv["ms_per_step"] = 1e3 * float(np.median(lv["block_s"])) / steps
        lv["s_per_beat"] = lv["ms_per_step"] * 1e-3 * steps_per_beat + lv["precompute_s"] / beats
    for lv in levels:
        lv["beat_ratio"] = lv["s_per_beat"] / levels[base]["s_per_beat"]
        lv["memory_ratio"] = lv["memory_GiB"] / levels[base]["memory_GiB"]
    return levels


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("case", nargs="?", type=Path, default=None)
    ap.add_argument("--factors", type=float, nargs="+", default=[1.0, 1.5, 1.75, 2.0])
    ap.add_argument("--blocks", type=int, default=6)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--warm", type=int, default=1000)
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    with threadpool_limits(limits=1):
        rows = measure(load_case(a.case), a.factors, a.blocks, a.steps, a.warm)
    for r in rows:
        print(f"{r['beam_elements']:4d} el. {r['fluid_elements']}: step x{r['step_ratio_median']:.2f} "
              f"({r['step_ratio_min']:.2f}-{r['step_ratio_max']:.2f}), precompute {r['precompute_s']:.1f} s, "
              f"per beat x{r['beat_ratio']:.2f}, memory x{r['memory_ratio']:.1f}")
    if a.json is not None:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(rows, indent=2))
