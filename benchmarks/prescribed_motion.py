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

``--points N ...`` holds the fluid at a level (``--fluid-factor F ...``) and varies the number of
constrained points instead, which separates the spacing of the constraint from the
fluid mesh. ``--constraint line`` replaces the point collocation by a line-distributed
(mortar-type) constraint: the force on the fluid is spread along the cilium with the
hat function of each node, ``f(s) = sum_i F_i phi_i(s)`` (``phi_i`` the hat normalised to
unit integral), and the hat-weighted mean of the fluid velocity, ``int phi_i u ds``, is
held at the node's velocity. Its mobility ``M_ij = int int phi_i G_h phi_j`` is the point
mobility at ``--gauss`` Gauss points per segment, weighted on both sides.
``--boundary-integral N ...`` adds the flux of the same motion by the boundary-integral method
(:class:`magcilia.fluid.green.ChannelGreen`, ``N`` Chebyshev nodes along the cilium, the
shapes a cubic spline in arc length): a second method, converged spectrally in ``N``, that
the finite-element levels converge to.
``--mesh-y-strength`` sets the grading of the fluid mesh towards the bottom wall
(``numerics.mesh_y_strength``) at the same numbers of elements.

Run:  python benchmarks/prescribed_motion.py RESULTS.nc [--factors 0.5 0.75 1 1.5 2]
      [--points 20 40 60 --fluid-factor 1 2 --constraint point line] [--gauss 3]
      [--mesh-y-strength 1.5 8] [--boundary-integral 32 64 96] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from magcilia.config import Case
from magcilia.fluid import ChannelGreen, PeriodicChannel, PointMobility
from magcilia.fluid.green import arc_at_nodes
from magcilia.resolution import level_case
from magcilia.validation.orders import extrapolate


def resample(nodes: np.ndarray, n: int) -> np.ndarray:
    """``nodes`` (m, 2) at ``n + 1`` points equally spaced in arc length (linear between nodes)."""
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(nodes, axis=0).T))])
    t = np.linspace(0.0, s[-1], n + 1)
    return np.column_stack([np.interp(t, s, nodes[:, 0]), np.interp(t, s, nodes[:, 1])])


def beat_flows(times: np.ndarray, flux: np.ndarray, length: float) -> dict:
    """``Q_p``, ``Q_n`` [m^2] and the net flow ``(Q_p - Q_n) / (pi L^2 / 2)`` of one beat of
    ``flux`` [m^2/s] (+x convention, the effective stroke towards -x), as a run counts them."""
    qp = np.trapezoid(np.maximum(-flux, 0.0), times)
    qn = np.trapezoid(np.maximum(flux, 0.0), times)
    return {"Q_p": qp, "Q_n": qn, "net_flow": (qp - qn) / (0.5 * np.pi * length**2)}


def hat_averages(nodes: np.ndarray, gauss: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss points along the straight segments of ``nodes`` (m + 1, 2) and the weights ``Q``
    (m, m * gauss) of the normalised hats of nodes 1 ... m at them (``int phi_i u ds = Q[i] . u``)."""
    x, w = np.polynomial.legendre.leggauss(gauss)
    x, w = 0.5 * (x + 1.0), 0.5 * w
    a, b = nodes[:-1], nodes[1:]
    points = (a[:, None, :] * (1.0 - x)[None, :, None] + b[:, None, :] * x[None, :, None]).reshape(-1, 2)
    ds = np.hypot(*(b - a).T)
    m = ds.size
    Q = np.zeros((m + 1, m * gauss))
    for e in range(m):
        Q[e, e * gauss:(e + 1) * gauss] += ds[e] * w * (1.0 - x)
        Q[e + 1, e * gauss:(e + 1) * gauss] += ds[e] * w * x
    Q = Q[1:]  # the clamped node carries no force
    return points, Q / Q.sum(axis=1, keepdims=True)


_MOBILITIES: dict[str, PointMobility] = {}


def level_mobility(level: Case) -> PointMobility:
    """The point mobility of one cilium's cell at the level's fluid mesh (kept for the next call)."""
    g, nm = level.geometry, level.numerics
    key = repr((nm.fluid_elements, level.mesh_grading()))
    if key not in _MOBILITIES:
        channel = PeriodicChannel(level.unit_cell.width, g.height, 1, level.fluid.viscosity, nm.fluid_elements,
                                  grading=level.mesh_grading())
        _MOBILITIES[key] = PointMobility(channel, min(1.1 * g.length + nm.contact_gap, 0.5 * (g.length + g.height)))
    return _MOBILITIES[key]


def beat_flux(case: Case, times: np.ndarray, shapes: np.ndarray, factor: float, points: int | None = None,
              constraint: str = "point", gauss: int = 3) -> dict:
    """Flux of the prescribed shapes (n_times, m, 2) on the fluid of level ``factor`` of
    ``case``, constrained at the level's nodes or at ``points`` + 1 nodes (module docstring)."""
    level = level_case(case, factor)
    g, nm = level.geometry, level.numerics
    mobility = level_mobility(level)
    n = nm.beam_elements if points is None else points
    positions = np.stack([resample(s, n) for s in shapes])  # (n_times, n + 1, 2)
    velocities = np.gradient(positions, times, axis=0)
    flux = np.empty(times.size)
    for i in range(times.size):
        if constraint == "point":
            M, w = mobility.matrix_and_flux_weights(positions[i, 1:])
        else:
            at, Q = hat_averages(positions[i], gauss)
            Q2 = np.kron(Q, np.eye(2))  # both components of each node
            Mq, wq = mobility.matrix_and_flux_weights(at)
            M, w = Q2 @ Mq @ Q2.T, Q2 @ wq
        flux[i] = w @ np.linalg.solve(M, velocities[i, 1:].ravel())
    return {"factor": factor, "beam_elements": n, "fluid_elements": list(nm.fluid_elements), "constraint": constraint,
            "mesh_y_strength": nm.mesh_y_strength, **beat_flows(times, flux, g.length)}


def boundary_integral_flux(case: Case, times: np.ndarray, shapes: np.ndarray, nodes: int) -> dict:
    """Flux of the prescribed shapes by the boundary integral at ``nodes`` Chebyshev nodes."""
    g = case.geometry
    green = ChannelGreen(case.unit_cell.width, g.height, case.fluid.viscosity)
    arcs = [arc_at_nodes(s, nodes) for s in shapes]
    positions = np.stack([x for x, _ in arcs])
    velocities = np.gradient(positions, times, axis=0)
    flux = np.array([green.arc_flux(x, x_t, v) for (x, x_t), v in zip(arcs, velocities, strict=True)])
    return {"nodes": nodes, **beat_flows(times, flux, g.length)}


def main(results: Path, factors: list[float], points: list[int] | None = None, fluid_factors=(1.0,),
         constraints=("point",), gauss: int = 3, y_strengths=(None,), boundary_integral=()) -> dict:
    import xarray as xr

    with xr.open_dataset(results) as ds:
        run = Case.model_validate_json(ds.attrs["config_json"])
        t = ds.shape_time.values
        last = t >= t[-1] - run.beat_period - 1e-12
        times, shapes = t[last], ds.nodes.values[last, 0]
    n0 = run.numerics.beam_elements
    default = Case().numerics  # the levels are relative to the default resolution
    numerics = {**run.numerics.model_dump(), "beam_elements": default.beam_elements,
                "fluid_elements": default.fluid_elements}

    def base(y_strength: float | None) -> Case:
        grading = {} if y_strength is None else {"mesh_y_strength": y_strength}
        return Case(**{**run.model_dump(), "numerics": {**numerics, **grading}})

    out = {"motion_of": str(results), "motion_beam_elements": n0,
           "boundary_integral": [boundary_integral_flux(run, times, shapes, n) for n in boundary_integral]}
    if points:
        out["levels"] = [beat_flux(base(y), times, shapes, f, p, c, gauss)
                         for y in y_strengths for f in fluid_factors for c in constraints for p in points]
        return out
    rows = [beat_flux(base(y_strengths[0]), times, shapes, f, None, constraints[0], gauss) for f in factors]
    h = 1.0 / np.asarray(factors)
    fits = {q: extrapolate(h, [r[q] for r in rows]) for q in ("net_flow", "Q_p", "Q_n")}
    out["levels"] = rows
    out["fits"] = {q: {"value": f.value, "band": f.band, "order": f.order, "asymptotic": f.asymptotic,
                       "error_at_1": f.relative_error(rows[factors.index(1.0)][q])[0]} for q, f in fits.items()}
    if out["boundary_integral"]:
        exact = out["boundary_integral"][-1]
        for r in rows:
            r["error"] = {q: (r[q] - exact[q]) / exact[q] for q in ("net_flow", "Q_p", "Q_n")}
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", type=Path)
    ap.add_argument("--factors", type=float, nargs="+", default=[0.5, 0.75, 1.0, 1.5, 2.0])
    ap.add_argument("--points", type=int, nargs="+", default=None)
    ap.add_argument("--fluid-factor", type=float, nargs="+", default=[1.0])
    ap.add_argument("--constraint", choices=("point", "line"), nargs="+", default=["point"])
    ap.add_argument("--gauss", type=int, default=3)
    ap.add_argument("--mesh-y-strength", type=float, nargs="+", default=[None])
    ap.add_argument("--boundary-integral", type=int, nargs="+", default=[])
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    out = main(a.results, a.factors, a.points, a.fluid_factor, a.constraint, a.gauss, a.mesh_y_strength,
               a.boundary_integral)
    for r in out["boundary_integral"]:
        print(f"boundary integral, {r['nodes']} nodes: net flow {r['net_flow']:.5f}, Q_p {r['Q_p']:.5e}, "
              f"Q_n {r['Q_n']:.5e}")
    for r in out["levels"]:
        print(f"{r['constraint']:5s} {r['beam_elements']:4d} el. {r['fluid_elements']} (y grading "
              f"{r['mesh_y_strength']:g}): net flow {r['net_flow']:.5f}, "
              f"Q_p {r['Q_p']:.5e}, Q_n {r['Q_n']:.5e}")
    for q, f in out.get("fits", {}).items():
        print(f"{q}: extrapolated {f['value']:.5g} ± {f['band']:.2g}, order {f['order']:.2f}, "
              f"asymptotic {f['asymptotic']}, error at the case's resolution {100 * f['error_at_1']:.2f} %")
    if a.json is not None:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(out, indent=2))
