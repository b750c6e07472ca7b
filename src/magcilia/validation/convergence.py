"""Convergence of the cilia model with the paper's method (point collocation on the fluid
mesh, a fixed step): the in-phase case at ``a / L = 1.67``.

Two families, each run as ordinary cases (``cases/<label>``, resumable, skipped when
finished):

* time step: dt = 0.5, 1, 2, 4 us at 40 beam elements and 28 x 30 fluid elements;
* resolution: 30 / 40 / 60 beam elements with fluid meshes 21 x 23 / 28 x 30 / 42 x 45
  at dt = 1 us.

Reported: tip position and flux versus time, the differences between successive
levels, the observed order and the normalised net flow and effectiveness per level.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..config import Case
from .orders import observed_order, observed_order_uneven, order_from_differences

TIME_STEPS = {"dt4": 4e-6, "dt2": 2e-6, "dt1": 1e-6, "dt0.5": 0.5e-6}
RESOLUTIONS = {"el30": (30, (21, 23)), "dt1": (40, (28, 30)), "el60": (60, (42, 45))}


def convergence_case(label: str, beats: float = 3.0) -> Case:
    """The case of one level (``dt4`` ... ``dt0.5``, ``el30``, ``el60``; ``dt1`` is the reference)."""
    if label in TIME_STEPS:
        elements, mesh, dt = 40, (28, 30), TIME_STEPS[label]
    elif label in RESOLUTIONS:
        (elements, mesh), dt = RESOLUTIONS[label], 1e-6
    else:
        levels = sorted(set(TIME_STEPS) | set(RESOLUTIONS))
        raise ValueError(f"convergence level must be one of {levels}, got {label!r}")
    # mesh_x_strength has no effect here (at a / L = 1.67 the cell is uniform in x); it is
    # kept at the value of the documented runs, so that their case files are reused
    return Case(name=f"convergence-{label}",
                numerics={"coupling": "points", "adaptive": False, "beam_elements": elements, "fluid_elements": mesh,
                          "dt": dt, "mesh_x_strength": 10.0},
                run={"beats": beats, "output_every": max(1, int(round(1e-4 / dt))), "figures": False})


def _load(directory: Path) -> dict:
    import xarray as xr

    with xr.open_dataset(directory / "results.nc") as ds:
        case = json.loads(ds.attrs["config_json"])
        return {"t": ds.time.values, "flux": ds.flux.values, "shape_t": ds.shape_time.values,
                "tip": np.stack([ds.tip_x.values[:, 0], ds.tip_y.values[:, 0]], axis=-1),
                "net_flow": float(ds.net_flow.values[-1]), "effectiveness": float(ds.effectiveness.values[-1]),
                "L": case["geometry"]["length"], "t_beat": 0.5 * case["field"]["period"],
                "x_base": 0.5 * case["geometry"]["spacing"]}


def _common_tip(a: dict, b: dict) -> float:
    """Largest distance between the tips of two runs at their common output times, / L."""
    ta, tb = np.round(a["shape_t"] / 1e-7).astype(np.int64), np.round(b["shape_t"] / 1e-7).astype(np.int64)
    _, ia, ib = np.intersect1d(ta, tb, return_indices=True)
    return float(np.max(np.linalg.norm(a["tip"][ia] - b["tip"][ib], axis=1)) / a["L"])


def run_convergence(out: str | Path, beats: float = 3.0, run: bool = True) -> dict:
    """Run (or reuse) every level into ``out/cases``, then write ``convergence.json`` and the
    figures into ``out``; returns the summary."""
    from .._atomic import atomic_path
    from ..study import run_sweep_case

    out = Path(out)
    labels = list(TIME_STEPS) + ["el30", "el60"]
    if run:
        for label in labels:
            status = run_sweep_case(convergence_case(label, beats).model_dump_json(), str(out / "cases" / label))
            if status["status"] != "ok":
                raise RuntimeError(f"convergence case {label} failed: {status['status']}")
    data = {label: _load(out / "cases" / label) for label in labels}
    summary = {"net_flow": {k: v["net_flow"] for k, v in data.items()},
               "effectiveness": {k: v["effectiveness"] for k, v in data.items()}}
    dts = list(TIME_STEPS)  # coarse to fine
    summary["dt_tip_difference"] = {f"{a}-{b}": _common_tip(data[a], data[b]) for a, b in zip(dts, dts[1:])}
    d = [data[k]["net_flow"] for k in dts]
    summary["dt_net_flow_order"] = [observed_order(d[i], d[i + 1], d[i + 2]) for i in range(len(d) - 2)]
    tips = list(summary["dt_tip_difference"].values())
    summary["dt_tip_order"] = [order_from_differences(tips[i], tips[i + 1]) for i in range(len(tips) - 1)]
    summary["dt_net_flow_extrapolated"] = 2 * d[-1] - d[-2]  # first order: Richardson
    res = ["el30", "dt1", "el60"]
    n = (30.0, 40.0, 60.0)
    e = tuple(data[k]["net_flow"] for k in res)
    summary["resolution_net_flow_order"] = observed_order_uneven(e, n)
    summary["resolution_tip_difference"] = {f"{a}-{b}": _common_tip(data[a], data[b]) for a, b in zip(res, res[1:])}
    q = [data[k]["flux"] for k in res]
    last = data["dt1"]["t"] >= data["dt1"]["t"][-1] - data["dt1"]["t_beat"]
    scale = np.sqrt(np.mean(q[-1][last] ** 2))
    summary["resolution_flux_rms_difference"] = {
        f"{a}-{b}": float(np.sqrt(np.mean((q[i][last] - q[i + 1][last]) ** 2)) / scale)
        for i, (a, b) in enumerate(zip(res, res[1:]))}
    with atomic_path(out / "convergence.json") as tmp:
        tmp.write_text(json.dumps(summary, indent=2))
    _figures(data, out)
    return summary


def _figures(data: dict, out: Path) -> None:
    from ..post.figures import pyplot, save

    plt = pyplot()
    ref = data["dt1"]
    L, tb = ref["L"], ref["t_beat"]
    names = {"dt4": "dt = 4 us", "dt2": "dt = 2 us", "dt1": "dt = 1 us, 40 el., 28x30", "dt0.5": "dt = 0.5 us",
             "el30": "30 el., 21x23", "el60": "60 el., 42x45"}
    styles = ("-", "--", "-.", ":")
    for family, labels in (("dt", list(TIME_STEPS)), ("elements", ["el30", "dt1", "el60"])):
        # the levels' paths coincide to the eye: above, the path; below, each level's distance
        # from the finest, which shows the convergence
        fig, (a1, a2) = plt.subplots(2, 1, figsize=(6.4, 5.8), sharex=True)
        finest = data[labels[-1]]
        for k, style in zip(labels, styles):
            r = data[k]
            a1.plot(r["shape_t"] / tb, r["tip"][:, 1] / L, lw=1.2, ls=style, label=names[k])
            if k != labels[-1]:
                ta, tf = (np.round(x["shape_t"] / 1e-7).astype(np.int64) for x in (r, finest))
                _, ia, ib = np.intersect1d(ta, tf, return_indices=True)
                gap = np.linalg.norm(r["tip"][ia] - finest["tip"][ib], axis=1) / L
                a2.semilogy(r["shape_t"][ia] / tb, np.maximum(gap, 1e-12), lw=1, ls=style, label=names[k])
        a1.set_ylabel("tip y / L")
        a2.set_ylabel(f"|tip - tip ({names[labels[-1]]})| / L")
        a2.set_xlabel(r"$t / t_{beat}$")
        a1.legend(fontsize=7, ncol=len(labels), loc="lower center", bbox_to_anchor=(0.5, 1.0), frameon=False)
        fig.tight_layout()
        save(fig, out / f"tip_{family}.png")
        plt.close(fig)
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    for k in ("el30", "dt1", "el60"):
        r = data[k]
        ax.plot(r["t"] / tb, r["flux"] * tb / L**2, lw=0.8, label=names[k])
    ax.set_xlabel(r"$t / t_{beat}$")
    ax.set_ylabel(r"flux $q\, t_{beat} / L^2$ (+x)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    save(fig, out / "flux_elements.png")
    plt.close(fig)
