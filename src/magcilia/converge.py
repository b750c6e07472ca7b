"""Error bars on a case's results: ``magcilia converge CASE`` runs the case's resolution
levels (:mod:`magcilia.resolution`) and writes the extrapolation.

Each level is an ordinary run in ``out/cases/<id>`` (resumable, skipped once finished),
run through the same local or dask machinery as a sweep (:func:`magcilia.study.run_cases`);
the results are written as ``converge.csv``, ``converge.nc``, ``converge.json`` and
``converge.png``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .config import Case
from .resolution import DEFAULT_FACTORS, QUANTITIES, Convergence, convergence_of, levels
from .study import run_cases
from .summaries import METRICS


def run_converge(case: Case, out: str | Path, factors: tuple[float, ...] = DEFAULT_FACTORS,
                 address: str | None = None, workers: int | None = None, progress: bool = True) -> Convergence:
    """Run the levels of ``case`` into ``out/cases`` (as a sweep runs its cases, see
    :func:`magcilia.study.run_cases`) and write ``converge.{csv,nc,json,png}`` into ``out``."""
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
