"""The reference study's combined table: three rows run in two sessions, one table.

The `a/L = 2.5` and `5` rows were run by `examples/study/reference_study_adaptive.toml`
(restricted to those spacings) into RUN_DIR on 2026-12-15; the `a/L = 1.67` row of the
same file was run on 2026-12-14 (3 or 6 beats: docs/study.md), its case files are not
kept, its table is `docs/study/reference_row_a1.67.csv`. This writes RUN_DIR/study.nc and
RUN_DIR/study.csv over all three spacings (the 1.67 row from that CSV, the others from
the case summaries under RUN_DIR/cases), so that `magcilia plot RUN_DIR` draws the whole
study (its flux-in-time figures come from the first spacing whose cases are on disk).

Run:  python docs/study/merge_reference_rows.py RUN_DIR && magcilia plot RUN_DIR
"""

import csv
import sys
from pathlib import Path

from magcilia.study import Sweep, collect_results, write_study

HERE = Path(__file__).resolve().parent
SWEEP = HERE.parents[1] / "examples" / "study" / "reference_study_adaptive.toml"
ROW = HERE / "reference_row_a1.67.csv"
ROW_SPACING = 167e-6


def row_results(sweep: Sweep) -> dict[str, dict]:
    """The 2026-12-14 row as case summaries (the keys `write_study` reads)."""
    by_phase = {r["phase"]: r for r in csv.DictReader(ROW.open())}
    out = {}
    for c in sweep.cases:
        if abs(c.case.geometry.spacing - ROW_SPACING) > 1e-12:
            continue
        r = by_phase[c.case.field.phase]
        out[c.id] = {"net_flow_normalised": float(r["net_flow"]), "effectiveness": float(r["effectiveness"]),
                     "Q_p_m2": float(r["Q_p"]), "Q_n_m2": float(r["Q_n"]), "cycles_completed": int(r["cycles"]),
                     "wall_time_s": float(r["wall_time_s"]), "status": "ok"}
    return out


def main(run_dir: Path) -> None:
    sweep = Sweep.load(SWEEP)
    results = collect_results(sweep, run_dir)
    results.update(row_results(sweep))
    missing = [c.id for c in sweep.cases if c.id not in results]
    if missing:
        print(f"not run: {', '.join(missing)}")
    print(write_study(sweep, run_dir, results))


if __name__ == "__main__":
    main(Path(sys.argv[1]))
