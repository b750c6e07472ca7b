"""The fluid coupling alone: the flux of a prescribed cilium motion at several resolutions.

The motion is that of a finished run (its recorded node positions over the last beat,
e.g. the finest level of ``magcilia converge``). At each fluid level (the default
resolution scaled by ``factor``, as ``magcilia converge`` scales a case) the shapes are
resampled along their arc length to the level's ``n + 1`` nodes (``n`` the default beam
elements times ``factor``), the node velocities
are the central differences of the recorded positions, and the point forces that give
the fluid these velocities at the nodes but the clamped one solve ``M F = V``
(:class:`magcilia.fluid.PointMobility`, as the coupled step uses it); the flux is
``w . F``. ``Q_p``, ``Q_n`` and the net flow of the beat follow as in a run. With the
motion prescribed, what changes between the levels is the discretisation of the fluid and
of the constraint only, not the dynamics.

Run:  python benchmarks/prescribed_motion.py RESULTS.nc [--factors 0.5 0.75 1 1.5 2] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from magcilia.config import Case
from magcilia.converge import level_case
from magcilia.fluid import PeriodicChannel, PointMobility
from magcilia.validation.orders import extrapolate


def resample(nodes: np.ndarray, n: int) -> np.ndarray:
    """``nodes`` (m, 2) at ``n + 1`` points equally spaced in arc length (linear between nodes)."""
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(nodes, axis=0).T))])
    t = np.linspace(0.0, s[-1], n + 1)
    return np.column_stack([np.interp(t, s, nodes[:, 0]), np.interp(t, s, nodes[:, 1])])


def beat_flux(case: Case, times: np.ndarray, shapes: np.ndarray, factor: float) -> dict:
    """Flux of the prescribed shapes (n_times, m, 2) on the level ``factor`` of ``case``."""
    level = level_case(case, factor)
    g, nm = level.geometry, level.numerics
    channel = PeriodicChannel(level.unit_cell.width, g.height, 1, level.fluid.viscosity, nm.fluid_elements,
                              grading=level.mesh_grading())
    mobility = PointMobility(channel, min(1.1 * g.length + nm.contact_gap, 0.5 * (g.length + g.height)))
    n = nm.beam_elements
    positions = np.stack([resample(s, n) for s in shapes])  # (n_times, n + 1, 2)
    velocities = np.gradient(positions, times, axis=0)
    flux = np.empty(times.size)
    for i in range(times.size):
        M, w = mobility.matrix_and_flux_weights(positions[i, 1:])
        flux[i] = w @ np.linalg.solve(M, velocities[i, 1:].ravel())
    qp = np.trapezoid(np.maximum(-flux, 0.0), times)
    qn = np.trapezoid(np.maximum(flux, 0.0), times)
    return {"factor": factor, "beam_elements": n, "fluid_elements": list(nm.fluid_elements), "Q_p": qp, "Q_n": qn,
            "net_flow": (qp - qn) / (0.5 * np.pi * g.length**2)}


def main(results: Path, factors: list[float]) -> dict:
    import xarray as xr

    with xr.open_dataset(results) as ds:
        run = Case.model_validate_json(ds.attrs["config_json"])
        t = ds.shape_time.values
        last = t >= t[-1] - run.beat_period - 1e-12
        times, shapes = t[last], ds.nodes.values[last, 0]
    n0 = run.numerics.beam_elements
    default = Case().numerics  # the levels are relative to the default resolution
    base = Case(**{**run.model_dump(), "numerics": {**run.numerics.model_dump(), "beam_elements": default.beam_elements,
                                                    "fluid_elements": default.fluid_elements}})
    rows = [beat_flux(base, times, shapes, f) for f in factors]
    h = 1.0 / np.asarray(factors)
    fits = {q: extrapolate(h, [r[q] for r in rows]) for q in ("net_flow", "Q_p", "Q_n")}
    return {"motion_of": str(results), "motion_beam_elements": n0, "levels": rows,
            "fits": {q: {"value": f.value, "band": f.band, "order": f.order, "asymptotic": f.asymptotic,
                         "error_at_1": f.relative_error(rows[factors.index(1.0)][q])[0]} for q, f in fits.items()}}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", type=Path)
    ap.add_argument("--factors", type=float, nargs="+", default=[0.5, 0.75, 1.0, 1.5, 2.0])
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    out = main(a.results, a.factors)
    for r in out["levels"]:
        print(f"{r['beam_elements']:4d} el. {r['fluid_elements']}: net flow {r['net_flow']:.5f}, "
              f"Q_p {r['Q_p']:.5e}, Q_n {r['Q_n']:.5e}")
    for q, f in out["fits"].items():
        print(f"{q}: extrapolated {f['value']:.5g} ± {f['band']:.2g}, order {f['order']:.2f}, "
              f"asymptotic {f['asymptotic']}, error at the case's resolution {100 * f['error_at_1']:.2f} %")
    if a.json is not None:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(out, indent=2))
