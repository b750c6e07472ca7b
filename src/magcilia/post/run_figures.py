"""Figures of one run (from its ``results.nc``) and of a static shape."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .figures import pyplot, save


def plot_static_shape(shape, field_strength: float, field_angle: float, length: float, path: str | Path) -> Path:
    """The equilibrium shape with the field direction, axes in units of the cilium length."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5, 4))
    x, y = shape.nodes[:, 0] / length, shape.nodes[:, 1] / length
    ax.plot(x, y, "-", lw=2, color="C0", label="cilium")
    ax.plot(x[-1:], y[-1:], "o", color="C0")
    ax.annotate(
        "", xy=(0.25 * np.cos(field_angle), 0.25 * np.sin(field_angle)), xytext=(0, 0),
        arrowprops=dict(arrowstyle="->", color="C3"),
    )
    ax.text(0.27 * np.cos(field_angle), 0.27 * np.sin(field_angle), f"B = {field_strength * 1e3:.1f} mT", color="C3")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("x / L")
    ax.set_ylabel("y / L")
    ax.set_aspect("equal")
    ax.legend(loc="best")
    target = save(fig, path)
    plt.close(fig)
    return target


def plot_run(results: str | Path, out: str | Path | None = None) -> list[Path]:
    """Figures of one run read from its ``results.nc``: flux and accumulated flow versus
    ``t / t_beat``, tip trajectories, cilium shapes over the last recorded beat."""
    import json

    import xarray as xr

    plt = pyplot()
    results = Path(results)
    out = results.parent if out is None else Path(out)
    with xr.open_dataset(results) as ds:
        case = json.loads(ds.attrs["config_json"])
        L = case["geometry"]["length"]
        t_beat = 0.5 * case["field"]["period"]
        t = ds.time.values / t_beat
        flux = ds.flux.values
        acc = ds.accumulated_flow.values
        nodes = ds.nodes.values
        shape_t = ds.shape_time.values / t_beat
    scale_q = L**2 / t_beat  # velocities by L / t_beat, times L
    paths = []
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
    a1.plot(t, flux / scale_q)
    a1.set_ylabel(r"$q\, t_{beat} / L^2$")
    a1.axhline(0, color="k", lw=0.6)
    a2.plot(t, acc / (np.pi * L**2 / 2))
    a2.set_ylabel(r"$Q / (\pi L^2 / 2)$")
    a2.set_xlabel(r"$t / t_{beat}$")
    fig.suptitle("flux (+x convention; the effective stroke is towards -x)")
    paths.append(save(fig, out / "flux.png"))
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 3.5))
    for c in range(nodes.shape[1]):  # each from its own base: the cilia of a cell overlay, whatever their number
        base = nodes[0, c, 0, 0]
        ax.plot((nodes[:, c, -1, 0] - base) / L, nodes[:, c, -1, 1] / L, lw=1, label=f"cilium {c}")
    ax.set_xlabel("(x - x_base) / L")
    ax.set_ylabel("y / L")
    ax.set_aspect("equal")
    ax.set_title("tip trajectories" + (", each from its own base" if nodes.shape[1] > 1 else ""))
    if nodes.shape[1] <= 8:
        ax.legend(fontsize=7)
    paths.append(save(fig, out / "tips.png"))
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 3.5))
    last = shape_t >= max(shape_t[-1] - 1.0, 0.0)
    idx = np.flatnonzero(last)[:: max(1, np.count_nonzero(last) // 12)]
    colors = plt.cm.viridis(np.linspace(0, 1, idx.size))
    for color, k in zip(colors, idx):
        ax.plot(nodes[k, 0, :, 0] / L, nodes[k, 0, :, 1] / L, color=color, lw=1)
    ax.set_xlabel("x / L")
    ax.set_ylabel("y / L")
    ax.set_aspect("equal")
    ax.set_title("cilium 0 over the last beat (dark: early)")
    paths.append(save(fig, out / "shapes.png"))
    plt.close(fig)
    return paths
