"""Error bars on a case's results: the case at several resolutions and the extrapolation.

``magcilia converge CASE`` runs the case at four or more resolutions, the beam and the
fluid refined together (``beam_elements = n``, ``fluid_elements`` scaled by ``n / n_case``,
rounded up: :func:`level_elements`; the arcs' nodes of the boundary integral follow
``n``, by their default or, where the case sets them, scaled alike), with the time step
of the case held (or, for an adaptive case, its tolerance). Each level is an ordinary
run in ``out/cases/<id>`` (resumable, skipped once finished), run through the same
local or dask machinery as a sweep (:func:`magcilia.study.run_cases`). Each of the net flow, effectiveness, ``Q_p`` and
``Q_n`` of the last complete cycle is fitted with ``Q(h) = Q_inf + C h^p``, ``h = n_case / n``
(:func:`magcilia.validation.orders.extrapolate`), and the results are written as
``converge.csv``, ``converge.nc``, ``converge.json`` and ``converge.png``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .config import Case
from .fluid.arcs import least_arc_nodes
from .study import METRICS, SweepCase, summary_value
from .validation.orders import Extrapolation, extrapolate

# the refinement factors of the levels, relative to the case's own resolution: two coarser,
# the case itself, two finer
DEFAULT_FACTORS = (0.5, 0.75, 1.0, 1.25, 1.5)
QUANTITIES = ("net_flow", "effectiveness", "Q_p", "Q_n")


def level_elements(case: Case, factor: float) -> tuple[int, tuple[int, int]]:
    """Beam elements and fluid elements ``(x, y)`` of the level refined by ``factor``: each
    count of the case times ``factor``, rounded up (to within 1e-9, so that exact products
    stay exact)."""
    nm = case.numerics

    def scaled(k: int) -> int:
        return max(2, math.ceil(k * factor - 1e-9))

    return scaled(nm.beam_elements), (scaled(nm.fluid_elements[0]), scaled(nm.fluid_elements[1]))


def level_id(beam_elements: int) -> str:
    return f"beam_elements-{beam_elements:03d}"


def level_case(case: Case, factor: float) -> Case:
    """The case at the resolution refined by ``factor`` (figures off: the levels are read,
    not looked at)."""
    n, mesh = level_elements(case, factor)
    data = case.model_dump()
    data["name"] = f"{case.name}:{level_id(n)}"
    data["numerics"].update(beam_elements=n, fluid_elements=mesh)
    nm = case.numerics
    if nm.arc_nodes is not None:  # the boundary integral's nodes set by the case: refined with the beam
        nodes = max(math.ceil(nm.arc_nodes * n / nm.beam_elements - 1e-9), least_arc_nodes(n))
        data["numerics"]["arc_nodes"] = nodes
        if nm.arc_fine_nodes is not None:
            data["numerics"]["arc_fine_nodes"] = max(math.ceil(nm.arc_fine_nodes * n / nm.beam_elements - 1e-9),
                                                     nodes)
    data["run"]["figures"] = False
    return Case(**data)


def levels(case: Case, factors: tuple[float, ...] = DEFAULT_FACTORS) -> list[SweepCase]:
    """The level cases of ``case``, coarse to fine, as cases of a sweep (id ``beam_elements-NNN``).
    ``factors``: at least four, in (0, 8], one of them 1 (the case's own resolution, whose
    error the extrapolation estimates)."""
    if len(factors) < 4:
        raise ValueError(f"factors: at least four levels are needed for an order and a band, got {len(factors)}")
    if any(not (0.0 < f <= 8.0) for f in factors) or 1.0 not in factors:
        raise ValueError(f"factors must lie in (0, 8] and include 1 (the case itself), got {list(factors)}")
    from pydantic import ValidationError

    from .config import describe_validation_error

    cases = []
    for f in sorted(factors):
        try:
            cases.append(level_case(case, f))
        except ValidationError as err:
            raise ValueError(f"the level at factor {f:g} ({level_elements(case, f)[0]} beam elements) is not a valid "
                             f"case:\n{describe_validation_error(err)}") from err
    ns = [c.numerics.beam_elements for c in cases]
    if len(set(ns)) != len(ns):
        raise ValueError(f"factors {sorted(factors)} give repeated levels (beam elements {ns}); spread them wider")
    return [SweepCase(level_id(n), (i,), (n,), c) for i, (n, c) in enumerate(zip(ns, cases))]


@dataclass(frozen=True)
class Convergence:
    """The levels' values and, per quantity, the :class:`~magcilia.validation.orders.Extrapolation`."""

    case: Case
    beam_elements: tuple[int, ...]
    fluid_elements: tuple[tuple[int, int], ...]
    values: dict[str, tuple[float, ...]]
    fits: dict[str, Extrapolation]
    wall_times: tuple[float, ...]
    memory_gib: tuple[float, ...]
    #: the beam elements of the levels whose last cycle was not periodic to run.periodic_tolerance
    not_periodic: tuple[int, ...] = ()

    @property
    def h(self) -> NDArray:
        """Mesh size of each level relative to the case's, ``n_case / n``."""
        return self.case.numerics.beam_elements / np.asarray(self.beam_elements, dtype=float)

    def case_value(self, quantity: str) -> float:
        """The quantity at the case's own resolution (the level with ``h = 1``)."""
        return self.values[quantity][self.beam_elements.index(self.case.numerics.beam_elements)]

    def rows(self) -> list[dict]:
        """One row per quantity: the case's value, the limit with its band, the order, and the
        case's estimated error and its bound (relative)."""
        out = []
        for q, fit in self.fits.items():
            value = self.case_value(q)
            error, bound = fit.relative_error(value)
            out.append({"quantity": q, "case_value": value, "extrapolated": fit.value, "band": fit.band,
                        "order": fit.order, "asymptotic": fit.asymptotic, "case_error": error,
                        "case_error_bound": bound})
        return out


def convergence_of(case: Case, cases: list[SweepCase], results: dict[str, dict]) -> Convergence:
    """The extrapolation of the finished levels; raises ``RuntimeError`` naming the levels
    that did not finish ok."""
    failed = [c.id for c in cases if results.get(c.id, {}).get("status") != "ok"]
    if failed:
        raise RuntimeError(f"levels {', '.join(failed)} did not finish ok; run the command again to retry them")
    ns = tuple(c.case.numerics.beam_elements for c in cases)
    values = {}
    for q in QUANTITIES:
        key = METRICS[q][0]
        v = [results[c.id].get(key) for c in cases]
        if any(x is None for x in v):
            raise RuntimeError(f"{q}: a level completed no beat cycle; run more beats (run.beats)")
        values[q] = tuple(float(x) for x in v)
    from .simulation import case_info

    h = case.numerics.beam_elements / np.asarray(ns, dtype=float)
    transient = tuple(n for n, c in zip(ns, cases) if not summary_value(results[c.id], "periodicity.periodic"))
    return Convergence(case, ns, tuple(c.case.numerics.fluid_elements for c in cases), values,
                       {q: extrapolate(h, values[q]) for q in QUANTITIES},
                       tuple(float(results[c.id].get("wall_time_s", np.nan)) for c in cases),
                       tuple(float(case_info(c.case)["estimated_memory_GiB"]) for c in cases), transient)


def run_converge(case: Case, out: str | Path, factors: tuple[float, ...] = DEFAULT_FACTORS,
                 address: str | None = None, workers: int | None = None, progress: bool = True) -> Convergence:
    """Run the levels of ``case`` into ``out/cases`` (as a sweep runs its cases, see
    :func:`magcilia.study.run_cases`) and write ``converge.{csv,nc,json,png}`` into ``out``."""
    from .study import run_cases

    out = Path(out)
    cases = levels(case, factors)
    results = run_cases(cases, out, address, workers, progress, green_cache=False)
    result = convergence_of(case, cases, results)
    write_convergence(result, out)
    return result


def convergence_dataset(result: Convergence):
    """The levels and the extrapolation as an xarray Dataset (dimension ``level``)."""
    import xarray as xr

    variables = {}
    for q, fit in result.fits.items():
        _, text, units = METRICS[q]
        v = np.asarray(result.values[q])
        error = np.abs(v - fit.value) / abs(fit.value)
        variables[q] = ("level", v, {"long_name": text, "units": units})
        variables[f"{q}_error"] = ("level", error, {"long_name": f"|{q} - {q}_extrapolated| / |{q}_extrapolated|",
                                                    "units": "1"})
        variables[f"{q}_error_bound"] = ("level", error + fit.band / abs(fit.value),
                                         {"long_name": f"{q}_error + {q}_band / |{q}_extrapolated|", "units": "1"})
        variables[f"{q}_extrapolated"] = ((), fit.value, {"long_name": f"{q} at h -> 0", "units": units})
        variables[f"{q}_band"] = ((), fit.band, {"long_name": f"half-width of the band on {q}_extrapolated",
                                                 "units": units})
        variables[f"{q}_order"] = ((), fit.order, {"long_name": f"fitted order of {q} in h", "units": "1"})
        variables[f"{q}_asymptotic"] = ((), int(fit.asymptotic), {"long_name": "1: the levels fit the model"})
    variables["wall_time"] = ("level", np.asarray(result.wall_times), {"long_name": "wall time of the level's run",
                                                                     "units": "s"})
    variables["memory"] = ("level", np.asarray(result.memory_gib), {"long_name": "estimated memory of the run",
                                                                   "units": "GiB"})
    fluid = result.fluid_elements
    coords = {"level": ("level", np.arange(len(result.beam_elements))),
              "beam_elements": ("level", np.asarray(result.beam_elements)),
              "fluid_elements_x": ("level", np.asarray([f[0] for f in fluid])),
              "fluid_elements_y": ("level", np.asarray([f[1] for f in fluid])),
              "h": ("level", result.h, {"long_name": "mesh size relative to the case's, n_case / n"})}
    return xr.Dataset(variables, coords=coords, attrs={
        "title": f"magcilia convergence: {result.case.name}",
        "config_json": result.case.model_dump_json(),
        "model": "q(h) = q_inf + C h^p, least squares; band = (F_s - 1) |q_finest - q_inf| + 2 s "
                 "(F_s = 1.25 asymptotic, 3 otherwise)",
    })


def write_convergence(result: Convergence, out: Path) -> None:
    """``converge.nc`` (levels and fits), ``converge.csv`` (one row per level),
    ``converge.json`` (one row per quantity) and ``converge.png``, each written atomically."""
    from ._atomic import atomic_path

    ds = convergence_dataset(result)
    with atomic_path(out / "converge.nc") as tmp:
        ds.to_netcdf(tmp)
    columns = [*QUANTITIES, *(f"{q}_error" for q in QUANTITIES), "wall_time", "memory"]
    table = ds[columns].to_dataframe().reset_index()
    with atomic_path(out / "converge.csv") as tmp:
        table.to_csv(tmp, index=False, float_format="%.8g")
    with atomic_path(out / "converge.json") as tmp:
        tmp.write_text(json.dumps({"case": result.case.name, "levels": ds[["beam_elements", "fluid_elements_x",
                                   "fluid_elements_y", *columns]].to_dataframe().to_dict("records"),
                                   "rows": result.rows()}, indent=2))
    plot_convergence(result, out / "converge.png")


def plot_convergence(result: Convergence, path: Path) -> Path:
    """Each quantity against ``h = n_case / n``: the levels, the fit ``q_inf + C h^p`` and the
    band on ``q_inf`` at ``h = 0``."""
    from .post.figures import pyplot, save

    plt = pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(8.0, 6.0), sharex=True)
    h = result.h
    hh = np.linspace(0.0, 1.05 * h.max(), 200)
    for ax, q in zip(axes.flat, QUANTITIES):
        fit = result.fits[q]
        ax.plot(h, result.values[q], "o", color="C0", label="levels")
        ax.plot(hh, fit.at(hh), "-", lw=1, color="C0", label=f"fit, order {fit.order:.2f}")
        ax.errorbar([0.0], [fit.value], yerr=[fit.band], fmt="s", color="C3", capsize=4,
                    label="extrapolated" + ("" if fit.asymptotic else " (not asymptotic)"))
        ax.axvline(1.0, color="0.6", lw=0.8, ls=":")
        ax.set_ylabel(f"{q} [{METRICS[q][2]}]")
        ax.legend(fontsize=7)
    for ax in axes[1]:
        ax.set_xlabel(r"$h = n_{case} / n$ (beam and fluid refined together)")
    fig.suptitle(result.case.name, fontsize=9)
    fig.tight_layout()
    target = save(fig, path)
    plt.close(fig)
    return target


def format_convergence(result: Convergence):
    """The table that ``magcilia converge`` prints (a rich Table)."""
    from rich.table import Table

    n = result.case.numerics.beam_elements
    table = Table(title=f"{result.case.name}: levels {list(result.beam_elements)} beam elements")
    for name in ("quantity", f"at {n} el.", "extrapolated", "± band", "order", "error", "bound", "asymptotic"):
        table.add_column(name, justify="left" if name in ("quantity", "asymptotic") else "right")
    for r in result.rows():
        table.add_row(r["quantity"], f"{r['case_value']:.6g}", f"{r['extrapolated']:.6g}", f"{r['band']:.2g}",
                      f"{r['order']:.2f}", f"{100 * r['case_error']:.2f} %", f"{100 * r['case_error_bound']:.2f} %",
                      "yes" if r["asymptotic"] else "no")
    table.caption = ("error: |value - extrapolated| / |extrapolated|; bound: error + band / |extrapolated|; "
                     "asymptotic 'no': the levels scatter about the fit, or their order drifts or is at a limit; "
                     "the band is widened threefold and reaches the limit of the lowest order")
    return table
