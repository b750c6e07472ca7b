"""The flexible cantilever in a pulsating channel flow (after Baaijens 2001).

Dimensionless units. The periodic cell is ``W = 4 H`` wide and ``H = 1`` high, no slip
on the bottom wall and zero normal velocity (free slip) on the top; a cantilever of
length ``0.8 H`` and thickness ``0.0212 H`` (``E = 1e7``) is clamped upright on the
bottom wall at mid-width; the fluid (``mu = 10``) is driven by the prescribed flux
``q(t) = 10 sin(2 pi t / T)`` through the cell. ``T`` is long against the cantilever's
inertia (``rho = 1``: the first dry natural period is about 0.06 against ``T = 1``), so
the motion is a balance of elasticity and viscous drag.

The same fictitious-domain step as the cilia (:class:`magcilia.coupling.CoupledStep`)
with the pulsating flow as the channel's drive: ``u_d(t) = q(t) u_1``, ``u_1`` the flow of unit
flux without the beam; the mobility is that of the channel with its flux held fixed, so
the beam's point forces redistribute the flow without changing ``q``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..beam import CiliaBeams, CiliumGeometry, Newmark
from ..coupling import ChannelDrive, CoupledStep
from ..fluid import MeshGrading, PeriodicChannel, PointMobility
from .orders import observed_order, order_from_differences


@dataclass(frozen=True)
class CantileverProblem:
    """Parameters of the validation case (dimensionless); ``beam_elements`` sets the fluid
    mesh in proportion: ``(4/3, 2/3) x beam_elements`` elements in (x, y)."""

    beam_elements: int = 24
    width: float = 4.0
    height: float = 1.0
    length: float = 0.8
    thickness: float = 0.0212
    youngs_modulus: float = 1e7
    density: float = 1.0
    viscosity: float = 10.0
    flux_amplitude: float = 10.0
    period: float = 1.0
    steps_per_period: int = 800
    periods: float = 2.0

    @property
    def fluid_elements(self) -> tuple[int, int]:
        return (int(round(4 * self.beam_elements / 3)), int(round(2 * self.beam_elements / 3)))

    def flux(self, t: float) -> float:
        """Prescribed flux ``q(t) = q0 sin(2 pi t / T)``."""
        return self.flux_amplitude * np.sin(2 * np.pi * t / self.period)


class PulsatingCantilever(CoupledStep):
    """The cantilever problem built on the generic coupled step: no load on the beam, the
    prescribed pulsating flux through the channel (:class:`~magcilia.coupling.ChannelDrive`)."""

    def __init__(self, problem: CantileverProblem) -> None:
        self.problem = p = problem
        geometry = CiliumGeometry(p.length, p.thickness, p.thickness, p.youngs_modulus, p.density)
        beams = CiliaBeams(geometry, p.beam_elements, [[0.5 * p.width, 0.0]], clamp_angle=0.5 * np.pi)
        # refined around the cantilever (|x - W/2| < W/4 holds its sweep) and towards the bottom
        grading = MeshGrading(x_center=0.5, x_width=0.25, x_strength=3.0, y_width=0.8, y_strength=1.0)
        channel = PeriodicChannel(p.width, p.height, 1, p.viscosity, p.fluid_elements, top="free-slip",
                                  grading=grading, driving="flux")
        super().__init__(beams, Newmark(p.period / p.steps_per_period), PointMobility(channel, 0.9 * p.height),
                         channel, [ChannelDrive(channel, p.flux)])


@dataclass(frozen=True)
class CantileverResult:
    """Times (m,), tip positions (m, 2), flux check (m,) and the velocity on a common grid of
    points at the end (g, 2), for one resolution."""

    beam_elements: int
    times: NDArray
    tip: NDArray
    flux: NDArray
    grid_velocity: NDArray
    wall_time: float


def probe_grid(problem: CantileverProblem, n: tuple[int, int] = (81, 21)) -> NDArray:
    """Points (g, 2) on which the velocity fields of different resolutions are compared."""
    x = np.linspace(0.0, problem.width, n[0], endpoint=False)
    y = np.linspace(0.02, 0.98, n[1]) * problem.height
    X, Y = np.meshgrid(x, y)
    return np.column_stack([X.ravel(), Y.ravel()])


def run_cantilever(problem: CantileverProblem) -> CantileverResult:
    """Run the cantilever over ``problem.periods`` periods; the velocity field is sampled at
    the end (a quarter past the last flux maximum when ``periods`` is a whole number)."""
    import time

    wall = time.perf_counter()
    model = PulsatingCantilever(problem)
    state = model.initial_state()
    n = int(round(problem.periods * problem.steps_per_period))
    times, tips, fluxes = [0.0], [state.q[0, -1, :2].copy()], [0.0]
    out = None
    for _ in range(n):
        state, out = model.step(state)
        times.append(state.t)
        tips.append(state.q[0, -1, :2].copy())
        fluxes.append(out.flux)
    grid = model.flow_field(out).velocity(probe_grid(problem))
    return CantileverResult(problem.beam_elements, np.asarray(times), np.asarray(tips), np.asarray(fluxes), grid,
                            time.perf_counter() - wall)


def release_time(result: CantileverResult, problem: CantileverProblem) -> float | None:
    """First time (in periods T) after the flux reverses (``t > T/2``) that the tip passes back
    over the clamp (``x_tip = x_clamp``), linearly interpolated; ``None`` if it does not.

    At large amplitude the cantilever lies blown flat downstream and is released late by
    the reversed flow: this time is what the levels differ in most.
    """
    x = result.tip[:, 0] - 0.5 * problem.width
    t = result.times / problem.period
    after = np.flatnonzero((t[1:] > 0.5) & (x[:-1] >= 0.0) & (x[1:] < 0.0))
    if after.size == 0:
        return None
    i = after[0]
    return float(t[i] + (t[i + 1] - t[i]) * x[i] / (x[i] - x[i + 1]))


def cantilever_study(out: str | Path, levels: tuple[int, ...] = (12, 24, 48), periods: float = 2.0,
                     amplitude: float = 10.0, steps_per_period: int = CantileverProblem.steps_per_period) -> dict:
    """Run the levels at ``steps_per_period`` time steps a period, write
    ``cantilever_q<amplitude>.json`` and the figures, return the summary dict.

    The default, 800 steps a period, holds the time-step error of the release time to
    about 0.003 T at 12 and 24 elements, well below the differences
    between the levels; 200 steps a period does not (0.02 T).
    """
    import json

    from .._atomic import atomic_path
    from ..post.figures import pyplot, save

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    problems = [CantileverProblem(beam_elements=n, periods=periods, flux_amplitude=amplitude,
                                  steps_per_period=steps_per_period) for n in levels]
    results = [run_cantilever(problem) for problem in problems]
    p = problems[0]
    fine = results[-1]
    summary = {"flux_amplitude": amplitude, "steps_per_period": steps_per_period, "levels": list(levels),
               "wall_time_s": [r.wall_time for r in results],
               "release_time_T": [release_time(r, p) for r in results],
               "flux_error": [float(np.max(np.abs(r.flux[1:] - [p.flux(t) for t in r.times[1:]]))) for r in results],
               "max_tip_x_displacement": [float(np.max(r.tip[:, 0] - 0.5 * p.width)) for r in results],
               "min_tip_x_displacement": [float(np.min(r.tip[:, 0] - 0.5 * p.width)) for r in results]}
    # differences between successive levels: tip path (max over time) and velocity field (RMS)
    tip_diff = [float(np.max(np.linalg.norm(a.tip - b.tip, axis=1))) for a, b in zip(results, results[1:])]
    vel_diff = [float(np.sqrt(np.mean(np.sum((a.grid_velocity - b.grid_velocity) ** 2, axis=1))))
                for a, b in zip(results, results[1:])]
    summary["tip_difference_between_levels"] = tip_diff
    summary["velocity_rms_difference_between_levels"] = vel_diff
    summary["velocity_rms"] = float(np.sqrt(np.mean(np.sum(fine.grid_velocity**2, axis=1))))
    if len(results) >= 3:  # levels refined by 2
        summary["tip_order"] = order_from_differences(tip_diff[-2], tip_diff[-1])
        summary["velocity_order"] = order_from_differences(vel_diff[-2], vel_diff[-1])
    release = summary["release_time_T"]
    if len(results) >= 3 and None not in release[-3:]:
        summary["release_time_order"] = observed_order(*release[-3:])
    with atomic_path(out / f"cantilever_q{amplitude:g}.json") as tmp:
        tmp.write_text(json.dumps(summary, indent=2))
    plt = pyplot()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.8))
    for r in results:
        fluid = CantileverProblem(beam_elements=r.beam_elements).fluid_elements
        label = f"{r.beam_elements} beam elements, fluid {fluid}, {steps_per_period} steps/T"
        a1.plot(r.tip[:, 0] - 0.5 * p.width, r.tip[:, 1], lw=1, label=label)
        a2.plot(r.times / p.period, r.tip[:, 0] - 0.5 * p.width, lw=1, label=label)
    a1.set_xlabel("tip x - x_clamp [H]")
    a1.set_ylabel("tip y [H]")
    a1.set_aspect("equal")
    a1.set_title("trajectory of the free end")
    a2.set_xlabel("t / T")
    a2.set_ylabel("tip x-displacement [H]")
    a2.legend(fontsize=7)
    fig.tight_layout()
    save(fig, out / f"cantilever_tip_q{amplitude:g}.png")
    plt.close(fig)
    return summary
