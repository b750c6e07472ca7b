"""What a case will cost before it runs: its size, steps, memory and wall time, and the
refusal of a case beyond the limits (``magcilia info``, the run header, sweep ordering).

The estimates are fits to measured runs, not bounds:

* the wall time of one coupled step, fitted to ``benchmarks/bench_coupled.py``
  (:func:`step_seconds`);
* the steps of an adaptive run, from the steps per beat that the reference study took
  (``docs/study/study.csv``), linear in the cilia per cell and scaled with the tolerance
  by the exponent that the default case's tolerance sweep measured
  (``docs/accuracy/tolerance``; :func:`adaptive_steps_per_beat`). Cases far from those (another field, stiffness or
  viscosity) may take a few times more or fewer;
* a periodic run's steps and time over ``run.max_beats``: at most that; such a run
  usually ends after three or four beats from rest, about 2.5 from a neighbour's beat.
"""

from __future__ import annotations

import numpy as np

from .config import Case

#: the fit of :func:`step_seconds` for the boundary integral: fixed [s], per node^2, per node^3
ARC_STEP = (6.66e-4, 1.63e-7, 0.0)
#: the fit of :func:`step_seconds` for point collocation: fixed [s], per (beam node of the cell)^2
POINT_STEP = (0.906e-3, 1.75e-7)
#: steps per beat of the adaptive step: ``(a, b, tolerance)`` of ``a + b c`` at that tolerance,
#: ``c`` the cilia per cell (least squares over the reference study's 30 cases per coupling,
#: their steps over their beats in ``docs/study/study.csv``)
ADAPTIVE_STEPS = {"boundary-integral": (433.4, 467.6, 1e-3), "points": (1558.8, 1189.2, 1e-3)}
#: steps per beat grow as tolerance^-TOLERANCE_EXPONENT (the default case at the tolerances
#: 2e-3 to 2.5e-4 of ``docs/accuracy/tolerance``; 1/2 is BDF2's, the error ~ dt^2)
TOLERANCE_EXPONENT = 0.49
#: the default refusal limit of a run's estimated wall time [h] (``--max-hours``)
MAX_HOURS = 24.0


def fluid_unknowns(case: Case) -> int:
    """Unknowns of the fluid in one step: the velocity and pressure DOFs of the finite-element
    cell (point collocation), or the ``2 c N`` force densities of the arcs (boundary integral)."""
    c = case.unit_cell.n_cilia
    if case.numerics.coupling == "points":
        nx, ny = case.numerics.fluid_elements
        return 2 * (2 * nx * c) * (2 * ny + 1) + nx * c * (ny + 1)
    return 2 * c * case.arc_nodes[0]


def memory_bytes(case: Case) -> float:
    """The largest arrays of a run [bytes]: the point mobility's precomputed Green's
    function (half the velocity DOFs of all cells in reach, per those of one), or the
    boundary integral's dense matrices (the kernel and the collocation matrix of the
    ``c N`` nodes of a cell, and each arc's image on its fine nodes)."""
    c = case.unit_cell.n_cilia
    if case.numerics.coupling == "points":
        half = 0.5 * fluid_unknowns(case)
        return 8 * half * (half / c)
    nodes, fine = case.arc_nodes
    return 8 * (8 * (c * nodes) ** 2 + 4 * nodes * fine)


def step_seconds(case: Case) -> float:
    """A rough wall time of one coupled step [s] at one thread: a fixed part and the dense
    solves and products. Point collocation: they grow with the square of the beam nodes of
    the cell; the boundary integral: with the square of its ``c N`` nodes (the kernel) and
    the cube (the collocation solve). Fitted on a 2-core machine; others differ by their speed."""
    c, nm = case.unit_cell.n_cilia, case.numerics
    if nm.coupling == "points":
        return POINT_STEP[0] + POINT_STEP[1] * (c * (nm.beam_elements + 1)) ** 2
    n = c * case.arc_nodes[0]
    return ARC_STEP[0] + ARC_STEP[1] * n**2 + ARC_STEP[2] * n**3


def adaptive_steps_per_beat(case: Case) -> float:
    """Steps a beat of the adaptive step, ``(a + b c) (tol / tol_fit)^-TOLERANCE_EXPONENT``
    (:data:`ADAPTIVE_STEPS`), held within what ``dt_min`` and ``dt_max`` allow."""
    a, b, tol_fit = ADAPTIVE_STEPS[case.numerics.coupling]
    nm = case.numerics
    steps = (a + b * case.unit_cell.n_cilia) * (nm.tolerance / tol_fit) ** -TOLERANCE_EXPONENT
    return float(np.clip(steps, case.beat_period / nm.dt_max, case.beat_period / nm.dt_min))


def estimated_steps(case: Case) -> int:
    """Steps of the run over ``run.most_beats``: ``beats t_beat / dt`` at a fixed step, or
    :func:`adaptive_steps_per_beat` times the beats."""
    if not case.numerics.adaptive:
        return case.n_steps
    return int(round(adaptive_steps_per_beat(case) * case.run.most_beats))


def case_info(case: Case) -> dict:
    """What ``magcilia info`` prints: the case, its groups, cell, phase, wave, size, cost estimate."""
    cell = case.unit_cell
    velocity, kind = case.wave()
    g, f = case.geometry, case.field
    steps = estimated_steps(case)
    return {
        "case": case.name,
        "parameters": {"L_m": g.length, "h0_m": g.h0, "h1_m": g.h1, "a_over_L": g.spacing / g.length,
                       "H_over_L": g.height / g.length, "E_Pa": case.material.youngs_modulus,
                       "B0_T": f.amplitude, "t_ref_s": f.period, "mu_Pa_s": case.fluid.viscosity},
        "dimensionless": case.dimensionless_groups(),
        "field": _field_text(case),
        "beat_period_s": case.beat_period,
        "remanent_A_per_m": case.material.remanence,
        "n_cilia": cell.n_cilia,
        "cell_width_m": cell.width,
        "phase_difference_rad": cell.phase_difference,
        "magnet_offset_rad": cell.magnet_offset,
        "wave_velocity_cilia_per_s": velocity,
        "wave_velocity_cilia_per_beat": velocity * case.beat_period,
        "wave_type": kind,
        "coupling": case.numerics.coupling,
        "arc_nodes": list(case.arc_nodes) if case.numerics.coupling == "boundary-integral" else None,
        "fluid_unknowns": fluid_unknowns(case),
        "beats": case.run.beats,
        "most_beats": case.run.most_beats,
        "periodic_tolerance": case.run.periodic_tolerance,
        "steps": steps,
        "adaptive": case.numerics.adaptive,
        "time_scheme": _scheme_text(case),
        "estimated_memory_GiB": memory_bytes(case) / 2**30,
        "estimated_wall_time_s": steps * step_seconds(case),
    }


def _scheme_text(case: Case) -> str:
    """The time scheme and its step in words."""
    nm = case.numerics
    if nm.scheme == "bdf2":
        scheme = "BDF2 (second order)"
    else:
        gamma, beta = nm.newmark_parameters
        scheme = f"Newmark gamma = {gamma:g}, beta = {beta:g} (first order)"
    if nm.adaptive:
        return f"{scheme}, adaptive steps at tolerance {nm.tolerance:g} in [{nm.dt_min:g}, {nm.dt_max:g}] s"
    return f"{scheme}, fixed step {nm.dt:g} s"


def _field_text(case: Case) -> str:
    """The protocol in words, and why the beat lasts what it does."""
    f = case.field
    kind = {"rotating": "rotating counter-clockwise",
            "oscillating": f"oscillating along {np.degrees(f.direction):.4g} deg",
            "elliptical": f"elliptical, axis ratio {f.axis_ratio:.4g}",
            "table": f"a table of {len(f.table or ())} rows"}[f.protocol]
    why = ("the couple is even in B and B(t + t_ref/2) = -B(t): two beats a period" if case.even_couple else
           "a remanent couple is linear in B: one beat a period" if case.material.remanence > 0 else
           "the table has no half-period symmetry: one beat a period")
    return f"{kind}, B0 = {case.field_peak:.4g} T, t_ref = {f.period:.4g} s ({why})"


def _cilia(n: int) -> str:
    return f"{n} {'cilium' if n == 1 else 'cilia'}"


def _size(gib: float) -> str:
    """A memory size in the unit that shows it: ``12 MiB``, ``3.4 GiB``."""
    return f"{gib:.3g} GiB" if gib >= 0.1 else f"{gib * 1024:.3g} MiB"


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    return f"{seconds / 60:.0f} min" if seconds < 7200 else f"{seconds / 3600:.3g} h"


def format_info(info: dict) -> str:
    """The text of ``magcilia info`` and of the run header."""
    d, p = info["dimensionless"], info["parameters"]
    n = info["n_cilia"]
    if info["wave_type"] == "in-phase":
        wave = "none (all cilia in phase)"
    else:
        wave = (f"{info['wave_type']}, {info['wave_velocity_cilia_per_beat']:+.4g} cilia per beat "
                f"({info['wave_velocity_cilia_per_s']:+.4g} cilia/s; + is towards +x)")
    periodic = info["beats"] == "periodic"
    if info["coupling"] == "points":
        coupling = f"point collocation on the fluid mesh, {info['fluid_unknowns']} fluid unknowns"
    else:
        coupling = (f"boundary integral, {info['arc_nodes'][0]} nodes a cilium (wall image on "
                    f"{info['arc_nodes'][1]}), {info['fluid_unknowns']} fluid unknowns")
    steps = (f"steps ~{info['steps']}" + (" (estimated from measured adaptive runs)" if info["adaptive"] else "")
             + (f" over the most beats, {info['most_beats']:g}; a periodic run usually stops at 2.5 to 3.5" if periodic
                else ""))
    return "\n".join([
        f"case {info['case']}: L = {p['L_m']:.4g} m, h = {p['h0_m']:.3g} -> {p['h1_m']:.3g} m, "
        f"a/L = {p['a_over_L']:.3g}, H/L = {p['H_over_L']:.3g}, E = {p['E_Pa']:.4g} Pa, B0 = {p['B0_T']:.4g} T, "
        f"t_ref = {p['t_ref_s']:.4g} s, mu = {p['mu_Pa_s']:.4g} Pa s",
        f"Mn = {d['Mn']:.4g}   " + (f"Mr = {d['Mr']:.4g}   " if info["remanent_A_per_m"] > 0 else "")
        + f"Fn = {d['Fn']:.4g}   In = {d['In']:.4g}",
        f"field: {info['field']}; beat t_beat = {info['beat_period_s']:.4g} s",
        f"unit cell: {_cilia(n)}, width {info['cell_width_m']:.4e} m, "
        f"phase difference {np.degrees(info['phase_difference_rad']):.2f} deg"
        + (f", remanent magnetization turned {np.degrees(info['magnet_offset_rad']):.2f} deg from cilium to cilium"
           if info["magnet_offset_rad"] else ""),
        f"metachronal wave: {wave}",
        f"coupling: {coupling}",
        f"time: {info['time_scheme']}",
        ("beats: until a beat repeats the one before to "
         f"{info['periodic_tolerance']:g}, at most {info['most_beats']:g} (run.beats = \"periodic\")"
         if periodic else f"beats: {info['beats']:g}"),
        steps,
        f"estimate: ~{_size(info['estimated_memory_GiB'])}, ~{_duration(info['estimated_wall_time_s'])}"
        + (" at most" if periodic else ""),
        "discretisation error: not estimated by one run; magcilia converge runs the case at more resolutions "
        "for error bars",
    ])


def memory_available() -> float:
    """Memory available to a new run [bytes] (psutil's ``available``)."""
    import psutil

    return float(psutil.virtual_memory().available)


def check_cost(case: Case, limit_gib: float | None = None, limit_hours: float | None = MAX_HOURS) -> None:
    """Refuse, before any work, a case whose fluid matrices would not fit in memory
    (``limit_gib`` [GiB], default: the memory available now, :func:`memory_available`) or
    whose estimated wall time exceeds ``limit_hours`` [h] (None: no limit)."""
    info = case_info(case)
    need = info["estimated_memory_GiB"]
    limit = memory_available() / 2**30 if limit_gib is None else float(limit_gib)
    c = case.unit_cell.n_cilia
    if need > limit:
        what = (f"the fluid's Green's function of {_cilia(c)} per cell at numerics.fluid_elements = "
                f"{list(case.numerics.fluid_elements)}" if case.numerics.coupling == "points" else
                f"the boundary integral's matrices of {_cilia(c)} per cell at numerics.arc_nodes = "
                f"{case.arc_nodes[0]}")
        raise ValueError(
            f"the case needs about {need:.3g} GiB ({what}), more than the {limit:.3g} GiB available: use fewer cilia "
            "per cell (field.phase) or a coarser resolution, or --max-memory GIB to run anyway"
        )
    hours = info["estimated_wall_time_s"] / 3600
    if limit_hours is not None and hours > limit_hours:
        raise ValueError(
            f"the case is estimated to run about {hours:.3g} h ({_cilia(c)} per cell, ~{info['steps']} steps of "
            f"~{1e3 * step_seconds(case):.3g} ms), more than --max-hours = {limit_hours:g}: use fewer cilia per cell "
            "(field.phase), fewer beats or a coarser resolution, or --max-hours HOURS to run anyway"
        )
