"""Figures of a parameter study, read from ``study.nc`` and the cases' ``results.nc``
(never re-running anything). Every figure is written as PNG and as PDF (vector)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..study import CASES_DIR, STUDY_FILE
from .figures import pyplot, save


def _save_both(fig, out: Path, stem: str) -> list[Path]:
    return [save(fig, out / f"{stem}.png"), save(fig, out / f"{stem}.pdf")]


def _by_spacing(ds):
    """(label, 1-D sub-dataset over phase sorted by phase difference) for every combination
    of the other axes (typically the spacing, labelled by a / L, from the closest; a sweep
    may run its spacings in another order, for its warm starts)."""
    import itertools

    if "spacing" in ds.dims:
        ds = ds.sortby("spacing")
    others = [d for d in ds.dims if d != "phase"]
    if not others:  # a sweep over the phase alone: one group, labelled by its spacing
        label = f"a/L = {float(np.ravel(ds.a_over_L.values)[0]):.3g}" if "a_over_L" in ds else "all cases"
        return [(label, ds.sortby(ds.phase_difference))]
    groups = []
    for idx in itertools.product(*(range(ds.sizes[d]) for d in others)):
        g = ds.isel(dict(zip(others, idx)))
        parts = []
        for d in others:
            if d == "spacing":
                parts.append(f"a/L = {float(g.a_over_L):.3g}")
            else:
                parts.append(f"{d} = {g[d].item()}")
        groups.append((", ".join(parts), g.sortby(g.phase_difference)))
    return groups


def _mark_regions(ax) -> None:
    """Shade the AM (0 < dphi < pi/2) and SM (pi/2 < dphi < pi) regions, x in units of pi."""
    ax.axvspan(0.0, 0.5, color="tab:blue", alpha=0.06, lw=0)
    ax.axvspan(0.5, 1.0, color="tab:red", alpha=0.06, lw=0)
    ax.axvline(0.5, color="0.5", lw=0.6, ls=":")
    ymax = ax.get_ylim()[1]
    ax.text(0.25, ymax, "AM", ha="center", va="top", fontsize=8, color="tab:blue")
    ax.text(0.75, ymax, "SM", ha="center", va="top", fontsize=8, color="tab:red")


def plot_study(directory: str | Path, out: str | Path | None = None) -> list[Path]:
    """All study figures of ``directory`` (which holds ``study.nc``) into ``out`` (default: same)."""
    import xarray as xr

    directory = Path(directory)
    out = directory if out is None else Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with xr.open_dataset(directory / STUDY_FILE) as ds:
        ds = ds.load()
    if "phase" not in ds.dims:
        return _plot_against_axes(ds, out)
    first = _first_case_config(directory)
    omega = 2 * np.pi / first["field"]["period"]
    t_beat = 0.5 * first["field"]["period"]
    paths = _plot_net_flow(ds, out, omega, t_beat)
    paths += _plot_flows(ds, out)
    paths += _plot_flux_in_time(ds, directory, out)
    paths.append(_write_table(ds, out / "table.md"))
    return paths


def _plot_against_axes(ds, out: Path) -> list[Path]:
    """A sweep without a ``field.phase`` axis: net flow and effectiveness against its first
    axis, one line per value of a second; ``ValueError`` for more than two axes."""
    dims = [d for d in ds.dims]
    if len(dims) > 2:
        raise ValueError(f"a study over {len(dims)} axes other than field.phase ({', '.join(dims)}) has no figure "
                         "here: read study.nc or study.csv")
    x = dims[0]
    plt = pyplot()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(6.4, 6.4), sharex=True)
    groups = [("", ds)] if len(dims) == 1 else [(f"{dims[1]} = {ds[dims[1]].values[k]}", ds.isel({dims[1]: k}))
                                                for k in range(ds.sizes[dims[1]])]
    numeric = np.issubdtype(ds[x].dtype, np.number)
    for label, g in groups:
        xs = g[x].values if numeric else np.arange(g.sizes[x])
        a1.plot(xs, g.net_flow.values, "o-", ms=4, label=label or None)
        a2.plot(xs, g.effectiveness.values, "o-", ms=4, label=label or None)
    if not numeric:
        a2.set_xticks(np.arange(ds.sizes[x]), [str(v) for v in ds[x].values])
    a1.set_ylabel(r"net flow $(Q_p - Q_n) / (\pi L^2 / 2)$")
    a2.set_ylabel(r"effectiveness $(Q_p - Q_n)/(Q_p + Q_n)$")
    a2.set_xlabel(ds[x].attrs.get("long_name", x))
    if len(groups) > 1:
        a1.legend(fontsize=8)
    a1.axhline(0, color="k", lw=0.5)
    fig.tight_layout()
    paths = _save_both(fig, out, "net_flow_effectiveness")
    plt.close(fig)
    return paths


#: The study's axis over the fluid coupling, whose values get a table each
COUPLING_AXIS = "coupling"
COUPLING_NAMES = {"boundary-integral": "the boundary integral (the default)",
                  "points": "point collocation on the finite-element mesh (the paper's coupling)"}


def study_table(ds) -> str:
    """The study as Markdown: net flow and effectiveness per spacing and phase, each with the
    bound of its discretisation error where the sweep ran error bars; one table per fluid
    coupling where the study runs both (:data:`COUPLING_AXIS`)."""
    if COUPLING_AXIS not in ds.dims:
        return _one_table(ds)
    parts = []
    for value in ds[COUPLING_AXIS].values:
        name = COUPLING_NAMES.get(str(value), str(value))
        parts.append(f"**`numerics.coupling = \"{value}\"`**: {name}\n\n"
                     + _one_table(ds.sel({COUPLING_AXIS: value})))
    return "\n".join(parts)


def _one_table(ds) -> str:
    """:func:`study_table` of a study over the phase and the spacing: net flow and
    effectiveness, with the error bounds where run, and, where the cases report them, the
    beats each ran (until its last beat repeated the one before, or its most) and its
    accepted and rejected steps."""
    flows = _phase_table(ds, "net flow, effectiveness", _flow_cell, wave=True)
    return flows if "beats" not in ds else flows + "\n" + _phase_table(ds, "beats, steps (rejected)", _cost_cell)


def _flow_cell(g, k: int) -> str:
    return (f"{float(g.net_flow.values[k]):.4f}{_bound(g, 'net_flow', k)}, "
            f"{float(g.effectiveness.values[k]):.3f}{_bound(g, 'effectiveness', k)}")


def _cost_cell(g, k: int) -> str:
    rejected = float(g.rejected.values[k]) if "rejected" in g else np.nan
    return f"{float(g.beats.values[k]):.2f}, {int(g.steps.values[k])}" + (
        f" ({int(rejected)})" if np.isfinite(rejected) else "")


def _phase_table(ds, what: str, cell, wave: bool = False) -> str:
    """A Markdown table of the cases, a row a phase and a column a spacing (and the other
    axes): ``cell(group, k)`` for each case that finished, its status for the others."""
    groups = _by_spacing(ds)
    head = ("| Δφ / π | n | " + ("wave | " if wave else "")
            + " | ".join(f"{label}: {what}" for label, _ in groups) + " |")
    rule = "|---|---|" + ("---|" if wave else "") + "---|" * len(groups)
    first = groups[0][1]
    rows = []
    for k in range(first.sizes["phase"]):
        cells = [cell(g, k) if str(g.status.values[k]) == "ok" else str(g.status.values[k]).split(":")[0]
                 for _, g in groups]
        rows.append(f"| {float(first.phase_difference.values[k]) / np.pi:.3f} | {first.phase.values[k]} | "
                    + (f"{first.wave_type.values[k]} | " if wave else "") + " | ".join(cells) + " |")
    return "\n".join([head, rule, *rows]) + "\n"


def _bound(g, quantity: str, k: int) -> str:
    """`` (≤ x %)``: the bound of the case's discretisation error, where the sweep ran its error bars."""
    name = f"{quantity}_error_bound"
    if name not in g or not np.isfinite(float(g[name].values[k])):
        return ""
    return f" (≤ {100 * float(g[name].values[k]):.1f} %)"


def _write_table(ds, path: Path) -> Path:
    from .._atomic import atomic_path

    with atomic_path(path) as tmp:
        tmp.write_text(study_table(ds))
    return path


def _first_case_config(directory: Path) -> dict:
    for p in sorted((directory / CASES_DIR).glob("*/summary.json")):
        data = json.loads(p.read_text())
        if "config_json" in data:
            return json.loads(data["config_json"])
    raise FileNotFoundError(f"no case summaries under {directory / CASES_DIR}: run the sweep first")


def _plot_net_flow(ds, out: Path, omega: float, t_beat: float) -> list[Path]:
    plt = pyplot()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(6.4, 6.4), sharex=True)
    for label, g in _by_spacing(ds):
        x = g.phase_difference.values / np.pi
        a1.plot(x, g.net_flow.values, "o-", ms=4, label=label)
        a2.plot(x, g.effectiveness.values, "o-", ms=4, label=label)
    a1.set_ylabel(r"net flow $(Q_p - Q_n) / (\pi L^2 / 2)$")
    a2.set_ylabel(r"effectiveness $(Q_p - Q_n)/(Q_p + Q_n)$")
    a2.set_xlabel(r"phase difference $\Delta\phi / \pi$")
    a1.legend(fontsize=8, loc="lower left")
    a1.axhline(0, color="k", lw=0.5)
    # wave velocity on a second axis: +w/dphi (AM), -w/(pi - dphi) (SM), in cilia per t_beat
    grid = np.linspace(0.02, 0.98, 200)
    speed = np.where(grid < 0.5, omega / (grid * np.pi), -omega / ((1 - grid) * np.pi)) * t_beat
    twin = a1.twinx()
    twin.plot(grid, speed, color="0.55", lw=0.8, ls="--")
    twin.set_ylim(-15, 15)
    twin.set_ylabel(r"wave velocity [cilia / $t_{beat}$] (dashed)", color="0.4")
    for ax in (a1, a2):
        ax.set_xlim(0, 1)
        _mark_regions(ax)
    fig.tight_layout()
    paths = _save_both(fig, out, "net_flow_effectiveness")
    plt.close(fig)
    return paths


def _plot_flows(ds, out: Path) -> list[Path]:
    plt = pyplot()
    L = float(ds.attrs["base_length_m"])
    area = np.pi * L**2 / 2
    fig, ax = plt.subplots(figsize=(8.0, 4))
    for k, (label, g) in enumerate(_by_spacing(ds)):
        x = g.phase_difference.values / np.pi
        color = f"C{k}"
        ax.plot(x, g.Q_p.values / area, "o-", ms=4, color=color, label=rf"$Q_p$ {label}")
        ax.plot(x, g.Q_n.values / area, "s--", ms=4, color=color, label=rf"$Q_n$ {label}")
    ax.set_xlabel(r"phase difference $\Delta\phi / \pi$")
    ax.set_ylabel(r"flow per cycle $/ (\pi L^2 / 2)$")
    ax.set_xlim(0, 1)
    _mark_regions(ax)
    ax.legend(fontsize=7, ncol=2, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    fig.tight_layout()
    paths = _save_both(fig, out, "flows_Qp_Qn")
    plt.close(fig)
    return paths


def _case_series(directory: Path, case_id: str):
    import xarray as xr

    path = directory / CASES_DIR / case_id / "results.nc"
    if not path.exists():
        return None
    with xr.open_dataset(path) as r:
        return r.time.values, r.flux.values, r.accumulated_flow.values


def _group_with_series(ds, directory: Path):
    """The first group (spacing) all of whose cases have their time series saved under
    ``directory`` (a study table can hold rows run elsewhere); the first group if none has."""
    groups = _by_spacing(ds)
    for label, g in groups:
        if all((directory / CASES_DIR / str(cid) / "results.nc").exists() for cid in g.case_id.values):
            return label, g
    return groups[0]


def _plot_flux_in_time(ds, directory: Path, out: Path) -> list[Path]:
    """Flux and accumulated flow versus t/t_beat for in-phase, standing and AM at the first
    spacing whose cases have saved time series; flux versus t/t_1 for AM against SM at
    equal wave speed."""
    plt = pyplot()
    first = _first_case_config(directory)
    L, t_beat = first["geometry"]["length"], 0.5 * first["field"]["period"]
    label, g = _group_with_series(ds, directory)
    paths = []
    picks = []
    kinds = g.wave_type.values
    for kind in ("in-phase", "standing", "AM"):
        where = np.flatnonzero(kinds == kind)
        if where.size:
            k = where[len(where) // 2] if kind == "AM" else where[0]
            picks.append((kind, k))
    if picks:
        fig, (a1, a2) = plt.subplots(2, 1, figsize=(6.4, 5.5), sharex=True)
        for kind, k in picks:
            series = _case_series(directory, str(g.case_id.values[k]))
            if series is None:
                continue
            t, q, acc = series
            name = f"{kind}, $\\Delta\\phi = {g.phase_difference.values[k] / np.pi:.3g}\\pi$"
            a1.plot(t / t_beat, q * t_beat / L**2, lw=1, label=name)
            a2.plot(t / t_beat, acc / (np.pi * L**2 / 2), lw=1, label=name)
        a1.set_ylabel(r"flux $q\, t_{beat} / L^2$ (+x)")
        a2.set_ylabel(r"$Q / (\pi L^2 / 2)$ (+x)")
        a2.set_xlabel(r"$t / t_{beat}$")
        a1.legend(fontsize=8)
        a1.set_title(f"{label}: the effective stroke is towards -x".strip(": "))
        fig.tight_layout()
        paths += _save_both(fig, out, "flux_in_phase_standing_AM")
        plt.close(fig)
    # AM against SM at equal wave speed: dphi_SM = pi - dphi_AM
    d = g.phase_difference.values
    pairs = [(i, j) for i in range(d.size) for j in range(d.size)
             if kinds[i] == "AM" and kinds[j] == "SM" and abs(d[i] + d[j] - np.pi) < 1e-9]
    if pairs:
        fig, axes = plt.subplots(len(pairs), 1, figsize=(6.4, 1.9 * len(pairs) + 0.8), sharex=True, squeeze=False)
        for ax, (i, j) in zip(axes[:, 0], pairs):
            t1 = 1.0 / abs(float(g.wave_velocity.values[i]))  # equal for the pair
            for k in (i, j):
                series = _case_series(directory, str(g.case_id.values[k]))
                if series is None:
                    continue
                t, q, _ = series
                last = t >= t[-1] - t_beat  # the last beat, from its start
                ax.plot((t[last] - t[last][0]) / t1, q[last] * t_beat / L**2, lw=1,
                        label=f"{kinds[k]}, $\\Delta\\phi = {d[k] / np.pi:.3g}\\pi$")
            ax.set_ylabel(r"$q\, t_{beat} / L^2$")
            ax.set_title(f"wave speed {t_beat / t1:.3g} cilia per $t_{{beat}}$ ($t_1$ = {t1 * 1e3:.3g} ms)", fontsize=9)
            ax.legend(fontsize=7, loc="lower right")
        axes[-1, 0].set_xlabel(r"$t / t_1$ over the last beat ($t_1$: the couple's travel time to the next cilium)")
        fig.tight_layout()
        paths += _save_both(fig, out, "flux_AM_vs_SM")
        plt.close(fig)
    return paths
