"""Seeing the flow: saved field snapshots, fluid particle paths, snapshot figures, animations.

Everything here reads what a run wrote (``fields/field_*.vtu``, ``fields/beams_*.vtu``,
``results.nc``); nothing re-runs the simulation. Velocities are drawn normalised by
``L / t_beat``.

Particle paths: ``dx/dt = u(x, t)`` integrated with the classical fourth-order
Runge-Kutta method; ``u`` is interpolated bilinearly in space on the Q2 node grid
(periodic in x) and linearly in time between snapshots. Take snapshots often enough
(``run.snapshot_every``) for the time interpolation to resolve the beat: e.g. 100 steps
of 1 us give 100 per beat.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._atomic import atomic_path
from ..recording import SNAPSHOT_DIR, snapshot_stem, snapshot_time


@dataclass(frozen=True)
class FieldSeries:
    """The snapshots of one run: times (nt,) [s], node grid ``x`` (nx,), ``y`` (ny,) [m]
    (``x`` from 0 to the cell width W inclusive), velocity (nt, ny, nx, 2) [m/s], beam
    nodes (nt, n_cilia, n_nodes, 2) [m], and the case (as a dict)."""

    times: NDArray
    x: NDArray
    y: NDArray
    velocity: NDArray
    beams: NDArray
    case: dict

    @classmethod
    def load(cls, run_directory: str | Path) -> FieldSeries:
        import meshio
        import xarray as xr

        run = Path(run_directory)
        fields = sorted((run / SNAPSHOT_DIR).glob("field_*.vtu"))
        if len(fields) == 0:
            raise FileNotFoundError(
                f"no field snapshots in {run / SNAPSHOT_DIR}: run with run.snapshot_every or run.snapshots"
            )
        with xr.open_dataset(run / "results.nc") as ds:
            case = json.loads(ds.attrs["config_json"])
            n_cilia, n_nodes = ds.sizes["cilium"], ds.sizes["node"]
        times, vel, beams = [], [], []
        x = y = None
        for path in fields:
            m = meshio.read(path)
            if x is None:
                x, y = np.unique(m.points[:, 0]), np.unique(m.points[:, 1])
            times.append(snapshot_time(path))
            vel.append(m.point_data["velocity"][:, :2].reshape(y.size, x.size, 2))
            b = meshio.read(path.with_name(path.name.replace("field_", "beams_")))
            beams.append(b.points[:, :2].reshape(n_cilia, n_nodes, 2))
        order = np.argsort(times)
        return cls(np.asarray(times)[order], x, y, np.asarray(vel)[order], np.asarray(beams)[order], case)

    @property
    def width(self) -> float:
        return float(self.x[-1] - self.x[0])

    @property
    def length(self) -> float:
        return float(self.case["geometry"]["length"])

    @property
    def beat_period(self) -> float:
        return 0.5 * float(self.case["field"]["period"])

    def speed_scale(self, percentile: float = 99.0) -> float:
        """The colour scale of the snapshots: the ``percentile`` of ``|u|`` over all nodes of
        all snapshots, in units of L / t_beat. One colour scale for all frames, set by the
        flow most frames show rather than by one peak (the fast flip of a beat); faster
        regions are drawn in the top colour."""
        speed = np.hypot(self.velocity[..., 0], self.velocity[..., 1]) / (self.length / self.beat_period)
        return float(np.percentile(speed, percentile))

    def velocity_at(self, t: float, points: ArrayLike) -> NDArray:
        """``u(points, t)`` (k, 2) [m/s]: bilinear on the node grid (periodic in x), linear in
        time between snapshots (held constant outside their time range)."""
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        k = int(np.clip(np.searchsorted(self.times, t) - 1, 0, max(self.times.size - 2, 0)))
        if self.times.size == 1:
            return self._bilinear(self.velocity[0], pts)
        t0, t1 = self.times[k], self.times[k + 1]
        w = float(np.clip((t - t0) / (t1 - t0), 0.0, 1.0))
        return (1 - w) * self._bilinear(self.velocity[k], pts) + w * self._bilinear(self.velocity[k + 1], pts)

    def _bilinear(self, u: NDArray, pts: NDArray) -> NDArray:
        x = np.mod(pts[:, 0] - self.x[0], self.width) + self.x[0]
        y = np.clip(pts[:, 1], self.y[0], self.y[-1])
        i = np.clip(np.searchsorted(self.x, x) - 1, 0, self.x.size - 2)
        j = np.clip(np.searchsorted(self.y, y) - 1, 0, self.y.size - 2)
        sx = ((x - self.x[i]) / (self.x[i + 1] - self.x[i]))[:, None]
        sy = ((y - self.y[j]) / (self.y[j + 1] - self.y[j]))[:, None]
        return ((1 - sx) * (1 - sy) * u[j, i] + sx * (1 - sy) * u[j, i + 1]
                + (1 - sx) * sy * u[j + 1, i] + sx * sy * u[j + 1, i + 1])


def default_seeds(series: FieldSeries, n: int = 24) -> NDArray:
    """Particles on two horizontal lines at heights L/2 and 1.3 L across the cell (k, 2) [m]."""
    L = series.length
    x = np.linspace(series.x[0], series.x[-1], n // 2, endpoint=False)
    return np.concatenate([np.column_stack([x, np.full_like(x, h)]) for h in (0.5 * L, 1.3 * L)])


def particle_paths(series: FieldSeries, seeds: ArrayLike, t_start: float | None = None,
                   t_end: float | None = None, steps_per_snapshot: int = 4) -> tuple[NDArray, NDArray]:
    """Paths of passive particles from ``seeds`` (k, 2) [m]: times (m,) and positions (m, k, 2),
    x unwrapped (net transport visible), by classical RK4 with ``steps_per_snapshot``
    steps per snapshot interval."""
    p = np.array(seeds, dtype=float).reshape(-1, 2)
    t0 = series.times[0] if t_start is None else float(t_start)
    t1 = series.times[-1] if t_end is None else float(t_end)
    gap = np.median(np.diff(series.times)) if series.times.size > 1 else (t1 - t0)
    n = max(1, int(np.ceil((t1 - t0) / gap * steps_per_snapshot)))
    h = (t1 - t0) / n
    times, out = [t0], [p.copy()]
    t = t0
    u = series.velocity_at
    for _ in range(n):
        k1 = u(t, p)
        k2 = u(t + h / 2, p + h / 2 * k1)
        k3 = u(t + h / 2, p + h / 2 * k2)
        k4 = u(t + h, p + h * k3)
        p = p + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += h
        times.append(t)
        out.append(p.copy())
    return np.asarray(times), np.asarray(out)


def _field_angles(series: FieldSeries, t: float) -> NDArray:
    """Direction of the applied field at each cilium [rad] ."""
    from ..config import Case

    case = Case(**{k: v for k, v in series.case.items()})
    phases = np.asarray(case.unit_cell.phases)
    return 2 * np.pi * t / case.field.period - phases


#: The streamline density of animation frames: the streamlines are half the time of a
#: frame, and a moving picture needs fewer of them than a still one (1.2).
ANIMATION_STREAMLINES = 0.8


def draw_snapshot(ax, series: FieldSeries, k: int, paths: tuple[NDArray, NDArray] | None = None,
                  vmax: float | None = None, streamline_density: float = 1.2):
    """Velocity magnitude / (L / t_beat) contours, streamlines, the cilia, an arrow for the
    field at each cilium, and particle paths up to the snapshot time; returns the contour set."""
    L, tb = series.length, series.beat_period
    scale = L / tb
    u = series.velocity[k]
    speed = np.hypot(u[..., 0], u[..., 1]) / scale
    vmax = float(np.max(speed)) if vmax is None else vmax
    X, Y = np.meshgrid(series.x / L, series.y / L)
    cs = ax.contourf(X, Y, speed, levels=np.linspace(0, max(vmax, 1e-12), 21), cmap="viridis", extend="max")
    xs = np.linspace(series.x[0], series.x[-1], 80)
    ys = np.linspace(series.y[0], series.y[-1], 60)
    grid = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    ug = series._bilinear(u, grid).reshape(ys.size, xs.size, 2)
    ax.streamplot(xs / L, ys / L, ug[..., 0], ug[..., 1], color="w", linewidth=0.5, density=streamline_density,
                  arrowsize=0.6)
    for nodes in series.beams[k]:
        ax.plot(nodes[:, 0] / L, nodes[:, 1] / L, color="tab:orange", lw=2.0)
    angles = _field_angles(series, series.times[k])
    bases = series.beams[k][:, 0, :] / L
    top = series.y[-1] / L - 0.2  # the arrows stand above each cilium's base, near the top wall
    ax.quiver(bases[:, 0], np.full(len(bases), top), np.cos(angles), np.sin(angles), color="tab:red",
              angles="xy", scale_units="xy", scale=1 / 0.25, pivot="middle", width=0.006)
    if paths is not None:
        times, pos = paths
        upto = times <= series.times[k] + 1e-15
        W = series.width
        for j in range(pos.shape[1]):
            x = np.mod(pos[upto, j, 0], W) / L
            y = pos[upto, j, 1] / L
            jumps = np.flatnonzero(np.abs(np.diff(x)) > 0.5 * W / L)  # break lines at the periodic seam
            for seg in np.split(np.arange(x.size), jumps + 1):
                ax.plot(x[seg], y[seg], color="k", lw=0.6)
            if np.any(upto):
                ax.plot(x[-1], y[-1], "o", color="k", ms=2)
    ax.set_xlim(series.x[0] / L, series.x[-1] / L)
    ax.set_ylim(0.0, series.y[-1] / L)
    ax.set_aspect("equal")
    ax.set_xlabel("x / L")
    ax.set_ylabel("y / L")
    ax.set_title(f"t / t_beat = {series.times[k] / tb:.3f}   (red: applied field)")
    return cs


def plot_snapshots(run_directory: str | Path, times: list[float] | None = None, particles: bool = True,
                   out: str | Path | None = None) -> list[Path]:
    """One PNG per chosen snapshot time [s] (default: every snapshot of the last beat, at most 8)."""
    from .figures import pyplot, save

    plt = pyplot()
    series = FieldSeries.load(run_directory)
    out = Path(run_directory) / "figures" if out is None else Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = particle_paths(series, default_seeds(series)) if particles and series.times.size > 1 else None
    if times is None:
        last = np.flatnonzero(series.times >= series.times[-1] - series.beat_period)
        picks = last[:: max(1, int(np.ceil(last.size / 8)))]
    else:
        picks = [int(np.argmin(np.abs(series.times - t))) for t in times]
    vmax = series.speed_scale()
    files = []
    for k in picks:
        fig, ax = plt.subplots(figsize=(7, 7 * series.y[-1] / series.width + 0.8))
        cs = draw_snapshot(ax, series, int(k), paths, vmax)
        fig.colorbar(cs, ax=ax, label=r"$|u| / (L / t_{beat})$", shrink=0.8)
        files.append(save(fig, out / f"snapshot_{snapshot_stem(series.times[k])}.png"))
        plt.close(fig)
    return files


def animate(run_directory: str | Path, path: str | Path | None = None, particles: bool = True, fps: int = 12,
            vmax: float | None = None, percentile: float = 99.0, progress=None) -> Path:
    """Animation of the cilia and the flow over the saved snapshots, with a time stamp:
    GIF (Pillow) or MP4 (ffmpeg from imageio-ffmpeg), by the suffix of ``path``. The colour
    scale is ``vmax`` [L / t_beat], or the ``percentile`` of the speed over all snapshots
    (:meth:`FieldSeries.speed_scale`). ``progress(done, total)`` is called after each frame."""
    from matplotlib import animation

    from .figures import pyplot

    plt = pyplot()
    series = FieldSeries.load(run_directory)
    if series.times.size < 2:
        raise ValueError("an animation needs at least two snapshots: set run.snapshot_every")
    path = Path(run_directory) / "flow.gif" if path is None else Path(path)
    if path.suffix not in (".gif", ".mp4"):
        raise ValueError(f"animation path must end in .gif or .mp4, got {path.name!r}")
    if vmax is not None and not (np.isfinite(vmax) and vmax > 0):
        raise ValueError(f"--vmax must be a finite number > 0, got {vmax!r}")
    if not 0.0 < percentile <= 100.0:
        raise ValueError(f"--percentile must lie in (0, 100], got {percentile!r}")
    paths = particle_paths(series, default_seeds(series)) if particles else None
    vmax = series.speed_scale(percentile) if vmax is None else float(vmax)
    fig, ax = plt.subplots(figsize=(7, 7 * series.y[-1] / series.width + 0.8))
    cs = draw_snapshot(ax, series, 0, paths, vmax, streamline_density=ANIMATION_STREAMLINES)
    fig.colorbar(cs, ax=ax, label=r"$|u| / (L / t_{beat})$", shrink=0.8)

    if path.suffix == ".gif":
        writer = animation.PillowWriter(fps=fps)
    else:
        import imageio_ffmpeg
        import matplotlib

        matplotlib.rcParams["animation.ffmpeg_path"] = imageio_ffmpeg.get_ffmpeg_exe()
        writer = animation.FFMpegWriter(fps=fps, codec="libx264",  # H.264 needs even frame sizes: pad
                                        extra_args=["-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-pix_fmt", "yuv420p"])
    n = series.times.size
    with atomic_path(path) as tmp, writer.saving(fig, str(tmp), dpi=90):
        for k in range(n):  # each frame drawn once, by the writer's grab (FuncAnimation draws it twice)
            if k:
                ax.clear()
                draw_snapshot(ax, series, k, paths, vmax, streamline_density=ANIMATION_STREAMLINES)
            writer.grab_frame()
            if progress is not None:
                progress(k + 1, n)
    plt.close(fig)
    return path
