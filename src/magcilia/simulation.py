"""Running one case: the time loop with progress, checkpoints, resume and result files."""

from __future__ import annotations

import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from . import __version__
from ._atomic import remove_interrupted
from .beam import BeamState, ContactError
from .config import Case, changed_keys
from .coupling import DivergenceError, StepOutput
from .model import CiliaModel
from .recording import (
    SIGN_CONVENTION,
    SNAPSHOT_DIR,
    CheckpointError,
    Recorder,
    cycle_metrics,
    load_checkpoint,
    periodic_cycles,
    periodicity,
    results_dataset,
    save_checkpoint,
    write_collection,
    write_json,
    write_results,
    write_snapshot,
)
from .timestepping import AdaptiveSteps, time_stepper
from .warm_start import source_cycle, start_state

CHECKPOINT = "checkpoint.npz"


#: What a run writes into its directory: all that ``overwrite`` clears.
RUN_FILES = ("results.nc", "summary.json", CHECKPOINT, "flux.png", "tips.png", "shapes.png", SNAPSHOT_DIR)
LOCK = ".magcilia-run.lock"


def _claim_directory(out: Path, resume: bool, overwrite: bool) -> None:
    """Refuse an ``out`` that holds another run's files (unless resuming it), or clear them."""
    import shutil

    present = [name for name in RUN_FILES if (out / name).exists()]
    if not present or resume:
        return
    if not overwrite:
        raise ValueError(f"--out {out} holds the files of another run ({', '.join(present)}): --resume to continue "
                         "it, --overwrite to replace them, or another --out")
    for name in present:
        target = out / name
        shutil.rmtree(target) if target.is_dir() else target.unlink()


class _run_lock:
    """A lock file in ``out`` with this process's id for the run's lifetime; a live holder
    refuses the run, a stale one (its process gone) is taken over."""

    def __init__(self, out: Path) -> None:
        self.path = out / LOCK

    def __enter__(self):
        import os

        self.path.parent.mkdir(parents=True, exist_ok=True)
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                holder = self._holder()
                if holder is not None and _alive(holder):
                    raise ValueError(f"another run (process {holder}) writes into {self.path.parent}: wait for it, "
                                     "or use another --out") from None
                self.path.unlink(missing_ok=True)  # stale: its process is gone
                continue
            with os.fdopen(fd, "w") as fh:
                fh.write(str(os.getpid()))
            return self
        raise ValueError(f"cannot take the lock {self.path}")

    def _holder(self) -> int | None:
        try:
            return int(self.path.read_text().strip())
        except (OSError, ValueError):
            return None

    def __exit__(self, *exc):
        self.path.unlink(missing_ok=True)
        return False


def _alive(pid: int) -> bool:
    """Whether process ``pid`` runs (a zombie, killed and not yet reaped, does not)."""
    import os

    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return True  # no /proc: the signal test is all there is
    return state not in ("Z", "X")


class RunStopped(RuntimeError):
    """The run stopped early (divergence, contact failure); finished work was written."""


class Terminated(Exception):
    """SIGTERM arrived (what a batch scheduler sends before it kills a job): the run writes
    a checkpoint and stops, as on Ctrl-C."""


class _stop_signals:
    """SIGINT and SIGTERM within the block (main thread only). Outside :meth:`between_steps`
    they stop the run at once (SIGTERM as :class:`Terminated`, SIGINT as
    ``KeyboardInterrupt``): before the time loop there is nothing to save. Within it they are
    noted, and :meth:`raise_if_requested`, called after each whole step and its recording,
    raises them, so that the checkpoint then written holds a consistent state (an exception
    raised anywhere in a step could leave the recorder or the stepper half-updated)."""

    def __enter__(self):
        import signal
        import threading

        self.signal, self.deferring, self.previous = None, False, {}
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self.previous[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame):
        self.signal = signum
        if not self.deferring:
            self.raise_if_requested()

    @contextmanager
    def between_steps(self):
        """Signals are acted on only by :meth:`raise_if_requested` within this block."""
        self.deferring = True
        try:
            yield self
        finally:
            self.deferring = False

    def raise_if_requested(self) -> None:
        import signal

        if self.signal == signal.SIGTERM:
            raise Terminated("terminated by SIGTERM")
        if self.signal is not None:
            raise KeyboardInterrupt

    def __exit__(self, *exc):
        import signal

        for sig, handler in self.previous.items():
            signal.signal(sig, handler)
        return False


def memory_available() -> float:
    """Memory available to a new run [bytes] (psutil's ``available``)."""
    import psutil

    return float(psutil.virtual_memory().available)


def check_memory(case: Case, limit_gib: float | None = None) -> None:
    """Refuse, before any work, a case whose fluid matrices would not fit in memory:
    ``limit_gib`` [GiB] (default: the memory available now, :func:`memory_available`)."""
    need = case_info(case)["estimated_memory_GiB"]
    limit = memory_available() / 2**30 if limit_gib is None else float(limit_gib)
    if need > limit:
        what = (f"the fluid's Green's function of {case.unit_cell.n_cilia} cilia per cell at numerics.fluid_elements = "
                f"{list(case.numerics.fluid_elements)}" if case.numerics.coupling == "points" else
                f"the boundary integral's matrices of {case.unit_cell.n_cilia} cilia per cell at numerics.arc_nodes = "
                f"{case.arc_nodes[0]}")
        raise ValueError(
            f"the case needs about {need:.3g} GiB ({what}), more than the {limit:.3g} GiB available: use fewer cilia "
            "per cell (field.phase) or a coarser resolution, or --max-memory GIB to run anyway"
        )


def run_case(case: Case, out: str | Path, resume: bool = False, progress: bool = True, max_steps: int | None = None,
             green_cache: str | Path | None = None, max_memory_gib: float | None = None, overwrite: bool = False):
    """Run ``case`` into directory ``out`` and return the summary dict.

    Writes ``results.nc``, ``summary.json`` and, every ``run.checkpoint_every`` steps,
    ``checkpoint.npz``. With ``resume`` the run continues from the checkpoint in ``out``
    (the case must be the same). ``max_steps`` stops after that many steps of this call
    (for tests of interruption). ``green_cache``: a directory where the fluid's precomputed Green's function is kept
    and, for a case with the same channel, loaded instead of recomputed (the same
    numbers; :class:`~magcilia.fluid.PointMobility`). A diverging run raises
    :class:`RunStopped` after writing everything up to the last good step.

    ``out`` must not hold the files of another run unless the run resumes it or
    ``overwrite`` clears them first (:data:`RUN_FILES`, nothing else); while the run
    lasts, a lock file in ``out`` holds its process id, and a second run into ``out`` is
    refused naming it.
    """
    wall0 = time.perf_counter()
    if case.run.start_from is not None and not resume:
        source_cycle(case.run.start_from)  # refused before any work where it holds no beat
    check_memory(case, max_memory_gib)
    out = Path(out)
    with _run_lock(out):
        _claim_directory(out, resume, overwrite)
        return _run_locked(case, out, resume, progress, max_steps, green_cache, wall0)


def _run_locked(case, out, resume, progress, max_steps, green_cache, wall0):
    from threadpoolctl import threadpool_limits

    # The dense matrices of one step are small (at most a few hundred rows): one BLAS
    # thread is faster than two at that size, and a sweep runs one case per core.
    with threadpool_limits(limits=1), _stop_signals() as stops:
        model = CiliaModel(case, green_cache=green_cache)
        return _run_case(case, model, out, resume, progress, max_steps, wall0, stops)


def _run_case(case: Case, model: CiliaModel, out: Path, resume: bool, progress: bool, max_steps: int | None,
              wall0: float, stops: _stop_signals):
    out.mkdir(parents=True, exist_ok=True)
    stepper = time_stepper(case, model.mobility.kinked_nodes)
    state, step, recorder, last_output = _start(case, model, stepper, out, resume)
    t_end = case.run.most_beats * case.beat_period
    limit = None if max_steps is None else step + max_steps

    def checkpoint():
        save_checkpoint(out / CHECKPOINT, step, state, recorder, case.model_dump_json(),
                        {**stepper.arrays(), "contact_set": model.contact_state(), **_output_arrays(last_output)})

    error = None
    periodic_now = case.run.periodic and _last_cycle_periodic(case, recorder)
    snapshots = sorted(t for t in case.run.snapshots if t > state.t * (1 + 1e-12))
    with _progress(progress, t_end, step, state.t) as advance, stops.between_steps() as stop:
        try:
            while not (stepper.finished(step, state.t) or periodic_now) and (limit is None or step < limit):
                previous = state
                state, output = stepper.step(model, state)
                step += 1
                recorder.record_step(step, state.t, output, state.q, model.flux_checks)
                boundary = recorder.record_phases(previous.t, previous.q, state.t, state.q, case.beat_period)
                if boundary and case.run.periodic:
                    periodic_now = _last_cycle_periodic(case, recorder)
                while snapshots and snapshots[0] <= state.t * (1 + 1e-12):
                    when = snapshots.pop(0)
                    field, q = _between(model, previous, last_output, state, output, when)
                    write_snapshot(out / SNAPSHOT_DIR, when, field, q)
                last_output = output
                if case.run.snapshot_every and step % case.run.snapshot_every == 0:
                    write_snapshot(out / SNAPSHOT_DIR, state.t, model.flow_field(output), state.q)
                if step % case.run.checkpoint_every == 0:
                    checkpoint()
                advance(step, state.t)
                stop.raise_if_requested()
        except (DivergenceError, ContactError) as err:
            error = str(err)
        except (KeyboardInterrupt, Terminated):
            checkpoint()
            raise
    finished = error is None and (stepper.finished(step, state.t) or periodic_now)
    if finished and (not recorder.shape_t or recorder.shape_t[-1] < state.t):
        recorder.record_shape(state.t, state.q)  # the final shape is always in the results
    checkpoint()
    summary = _write_outputs(case, recorder, out, step, time.perf_counter() - wall0, error)
    if (out / SNAPSHOT_DIR).is_dir():
        write_collection(out / SNAPSHOT_DIR)
    if case.run.figures:
        from .post.run_figures import plot_run

        plot_run(out / "results.nc")
    if error is not None:
        raise RunStopped(f"run stopped: {error}; results up to t = {state.t:.6e} s are in {out}")
    return summary


def _output_arrays(output: StepOutput | None) -> dict:
    """What a checkpoint keeps of the last step's output, for the snapshots interpolated in
    the next step: its forces on the fluid, their points and the imposed flow's drive."""
    if output is None:
        return {"last_forces": np.zeros((0, 2)), "last_points": np.zeros((0, 2)), "last_drive": np.float64(0.0)}
    return {"last_forces": output.forces, "last_points": output.points, "last_drive": np.float64(output.drive)}


def _output_from(data) -> StepOutput | None:
    """The last step's output as :func:`_output_arrays` kept it (None where it kept none)."""
    if "last_forces" not in data or data["last_forces"].size == 0:
        return None
    return StepOutput(0.0, 0.0, data["last_forces"], data["last_points"], 0.0, drive=float(data["last_drive"]))


def _between(model: CiliaModel, s0: BeamState, out0, s1: BeamState, out1, t: float):
    """The flow field and the beams' configuration at ``t`` [s] between the accepted states
    ``s0`` and ``s1`` with the steps' outputs ``out0`` (None: taken as ``out1``) and ``out1``,
    linearly interpolated: the Stokes field is linear in the forces on the fluid, so the
    field of the forces of both steps, weighted, is the interpolated field (the same at
    ``s1``'s own time as that step's). Output times do not steer the steps."""
    w = 1.0 if s1.t == s0.t else min(max((t - s0.t) / (s1.t - s0.t), 0.0), 1.0)
    if out0 is None or w == 1.0:
        return model.flow_field(out1), s1.q if w == 1.0 else (1.0 - w) * s0.q + w * s1.q
    mixed = StepOutput(0.0, 0.0, np.concatenate([(1.0 - w) * out0.forces, w * out1.forces]),
                       np.concatenate([out0.points, out1.points]), 0.0,
                       drive=(1.0 - w) * out0.drive + w * out1.drive)
    return model.flow_field(mixed), (1.0 - w) * s0.q + w * s1.q


def _last_cycle_periodic(case: Case, recorder: Recorder) -> bool:
    """Whether the last complete cycle recorded repeats the one before within
    ``run.periodic_tolerance`` (:func:`~magcilia.recording.periodic_cycles`)."""
    metrics = cycle_metrics(np.asarray(recorder.t), np.asarray(recorder.flux), case.beat_period, case.geometry.length)
    if metrics["Q_p"].size < 2:
        return False
    changes = periodicity(metrics, recorder.cycle_shapes, case.geometry.length)
    return bool(periodic_cycles(changes, case.run.periodic_tolerance)[-1])


def _start(case: Case, model: CiliaModel, stepper, out: Path, resume: bool):
    """State, step count and recorder: at rest, or as the checkpoint in ``out`` left them
    (the stepper and the model's contact set restored too), and the last step's output
    as the checkpoint kept it (None at the start)."""
    recorder = Recorder(case.run.output_every)
    path = out / CHECKPOINT
    interrupted = remove_interrupted(path)
    if resume and path.exists():
        data = load_checkpoint(path)
        if str(data["config"]) != case.model_dump_json():
            saved = Case.model_validate_json(str(data["config"]))
            raise ValueError(f"--resume: the checkpoint in {out} belongs to a different case "
                             f"(these keys differ: {', '.join(changed_keys(saved, case)) or 'none'})")
        state = BeamState(data["q"], data["v"], data["a"], float(data["t"]))
        start = model.initial_state()
        for name, saved, fresh in (("q", state.q, start.q), ("v", state.v, start.v), ("a", state.a, start.a)):
            if saved.shape != fresh.shape or not np.all(np.isfinite(saved)):
                raise CheckpointError(f"the checkpoint {path} holds {name} of shape {saved.shape} (or not finite), "
                                      f"where this case has {fresh.shape}: it is not this case's")
        recorder = Recorder.from_arrays(case.run.output_every, data)
        if isinstance(stepper, AdaptiveSteps):
            stepper.restore(data, state)
        if "contact_set" in data:
            model.restore_contact_state(data["contact_set"])
        return state, int(data["step"]), recorder, _output_from(data)
    if resume:
        why = " (a checkpoint write was interrupted before it finished)" if interrupted else ""
        raise ValueError(f"--resume: no complete checkpoint in {out}{why}; run the case without --resume to start "
                         "it again")
    state = model.initial_state() if case.run.start_from is None else start_state(case, model.beams)
    recorder.record_shape(0.0, state.q)
    recorder.record_phases(0.0, state.q, 0.0, state.q, case.beat_period)
    return state, 0, recorder, None


def _write_outputs(case: Case, recorder: Recorder, out: Path, steps: int, wall: float, error: str | None) -> dict:
    groups = case.dimensionless_groups()
    ds, metrics = results_dataset(case, recorder, groups, __version__, wall)
    write_results(out, ds)
    n = metrics["Q_p"].size
    def last(key):  # null: no complete cycle, or a metric undefined (flows at round-off)
        return float(metrics[key][-1]) if n and np.isfinite(metrics[key][-1]) else None

    summary = {
        "case": case.name,
        "net_flow_normalised": last("net_flow"),
        "effectiveness": last("effectiveness"),
        "Q_p_m2": last("Q_p"),
        "Q_n_m2": last("Q_n"),
        "cycles_completed": n,
        "metrics_of_cycle": n if n else None,  # the cycle (from 1) that the figures above are of
        "steps": steps,
        "simulated_time_s": float(recorder.t[-1]),
        "wall_time_s": wall,
        "dimensionless": groups,
        "sign_convention": SIGN_CONVENTION,
        "status": "ok" if error is None else f"stopped: {error}",
        "periodicity": periodicity_report(case, metrics, ds),
    }
    if n and metrics["at_round_off"][-1]:
        summary["warning"] = (f"the last cycle moved Q_p + Q_n = {metrics['Q_p'][-1] + metrics['Q_n'][-1]:.3g} m^2, "
                              "below 1e-10 of pi L^2 / 2: round-off, no pumping; its net flow and effectiveness are "
                              "undefined (null)")
    write_json(out / "summary.json", summary)
    return summary


def periodicity_report(case: Case, metrics: dict, ds) -> dict:
    """Whether the run's last cycle repeats the one before within ``run.periodic_tolerance``:
    ``periodic``, the ``tolerance``, the last cycle's ``flow_change`` and ``shape_change``
    (:func:`~magcilia.recording.periodicity`), the ``first_periodic_cycle`` (from 1; null
    for none) and a plain ``verdict``."""
    tol = case.run.periodic_tolerance
    n = metrics["Q_p"].size
    flow = ds["flow_change"].values if n else np.zeros(0)
    shape = ds["shape_change"].values if n else np.zeros(0)
    repeats = periodic_cycles({"flow_change": flow, "shape_change": shape}, tol)
    first = int(np.argmax(repeats)) + 1 if repeats.any() else None
    periodic = bool(n >= 2 and repeats[-1])
    last_flow = float(flow[-1]) if n >= 2 else None
    last_shape = float(shape[-1]) if n else None
    if periodic:
        verdict = (f"periodic: cycle {n} repeats cycle {n - 1} within {tol:g} (flows {last_flow:.1e}, "
                   f"shape {last_shape:.1e} L)")
    elif n < 2:
        verdict = (f"NOT SHOWN PERIODIC: {n} complete cycle(s), two are needed to compare; the results may be a "
                   "start-up transient (run.beats = \"periodic\" runs until they repeat)")
    else:
        verdict = (f"NOT PERIODIC: cycle {n} differs from cycle {n - 1} by {last_flow:.1e} in its flows and "
                   f"{last_shape:.1e} L in its shape, more than run.periodic_tolerance = {tol:g}; the results "
                   "are still a transient (run more beats, or run.beats = \"periodic\")")
    return {"periodic": periodic, "tolerance": tol, "cycles": n, "flow_change": last_flow,
            "shape_change": last_shape, "first_periodic_cycle": first, "verdict": verdict}


class _progress:
    """A rich progress bar over simulated time (simulated time, steps per second, time left)."""

    def __init__(self, enabled: bool, t_end: float, done: int, t0: float):
        self.enabled, self.t_end, self.done, self.t_start = enabled, t_end, done, t0

    def __enter__(self):
        if not self.enabled:
            return lambda step, t: None
        from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

        self.bar = Progress(TextColumn("{task.description}"), BarColumn(),
                            TextColumn("{task.fields[rate]:.0f} steps/s"), TimeRemainingColumn())
        self.bar.__enter__()
        self.task = self.bar.add_task("t = 0 s", total=self.t_end, completed=self.t_start, rate=0.0)
        self.clock, self.s0 = time.perf_counter(), self.done

        def advance(step, t):
            if step % 50 == 0:
                rate = (step - self.s0) / max(time.perf_counter() - self.clock, 1e-9)
                self.bar.update(self.task, completed=t, description=f"t = {t:.4e} s, step {step}", rate=rate)

        return advance

    def __exit__(self, *exc):
        if self.enabled:
            self.bar.__exit__(*exc)
        return False


def case_info(case: Case) -> dict:
    """What ``magcilia info`` prints: the case, its groups, cell, phase, wave, mesh, cost estimate."""
    cell = case.unit_cell
    velocity, kind = case.wave()
    nx, ny = case.numerics.fluid_elements
    dofs = 2 * (2 * nx * cell.n_cilia) * (2 * ny + 1) + nx * cell.n_cilia * (ny + 1)
    g, f = case.geometry, case.field
    return {
        "case": case.name,
        "parameters": {"L_m": g.length, "h0_m": g.h0, "h1_m": g.h1, "a_over_L": g.spacing / g.length,
                       "H_over_L": g.height / g.length, "E_Pa": case.material.youngs_modulus,
                       "B0_T": f.amplitude, "t_ref_s": f.period, "mu_Pa_s": case.fluid.viscosity},
        "dimensionless": case.dimensionless_groups(),
        "n_cilia": cell.n_cilia,
        "cell_width_m": cell.width,
        "phase_difference_rad": cell.phase_difference,
        "wave_velocity_cilia_per_s": velocity,
        "wave_velocity_cilia_per_beat": velocity * case.beat_period,
        "wave_type": kind,
        "coupling": case.numerics.coupling,
        "arc_nodes": list(case.arc_nodes) if case.numerics.coupling == "boundary-integral" else None,
        "fluid_unknowns": dofs,
        "beats": case.run.beats,
        "most_beats": case.run.most_beats,
        "periodic_tolerance": case.run.periodic_tolerance,
        "steps": case.n_steps,
        "adaptive": case.numerics.adaptive,
        "estimated_memory_GiB": _memory_bytes(case, dofs) / 2**30,
        "estimated_wall_time_s": case.n_steps * _step_seconds(case),
    }


def _memory_bytes(case: Case, dofs: int) -> float:
    """The largest arrays of a run [bytes]: the point mobility's precomputed Green's
    function (half the velocity DOFs of all cells in reach, per those of one), or the
    boundary integral's dense matrices (the kernel and the collocation matrix of the
    ``c N`` nodes of a cell, and each arc's image on its fine nodes)."""
    c = case.unit_cell.n_cilia
    if case.numerics.coupling == "points":
        return 8 * (dofs * 0.5) * (dofs * 0.5 / c)
    nodes, fine = case.arc_nodes
    return 8 * (8 * (c * nodes) ** 2 + 4 * nodes * fine)


def _step_seconds(case: Case) -> float:
    """A rough wall time of one coupled step [s] at one thread: a fixed part and the dense
    solves and products. Point collocation: they grow with the square of the beam nodes of
    the cell; the boundary integral: with the square of its ``c N`` nodes (the kernel) and
    the cube (the collocation solve). Fitted to ``benchmarks/bench_coupled.py`` on a 2-core
    machine; other machines differ by their speed."""
    c, nm = case.unit_cell.n_cilia, case.numerics
    if nm.coupling == "points":
        return 0.906e-3 + 1.75e-7 * (c * (nm.beam_elements + 1)) ** 2
    n = c * case.arc_nodes[0]
    return ARC_STEP[0] + ARC_STEP[1] * n**2 + ARC_STEP[2] * n**3


#: the fit of :func:`_step_seconds` for the boundary integral: fixed [s], per node^2, per node^3
ARC_STEP = (6.43e-4, 1.2e-7, 1.23e-10)


def format_info(info: dict) -> str:
    d, p = info["dimensionless"], info["parameters"]
    n = info["n_cilia"]
    if info["wave_type"] == "in-phase":
        wave = "none (all cilia in phase)"
    else:
        wave = (f"{info['wave_type']}, {info['wave_velocity_cilia_per_beat']:+.4g} cilia per beat "
                f"({info['wave_velocity_cilia_per_s']:+.4g} cilia/s; + is towards +x)")
    return "\n".join([
        f"case {info['case']}: L = {p['L_m']:.4g} m, h = {p['h0_m']:.3g} -> {p['h1_m']:.3g} m, "
        f"a/L = {p['a_over_L']:.3g}, H/L = {p['H_over_L']:.3g}, E = {p['E_Pa']:.4g} Pa, B0 = {p['B0_T']:.4g} T, "
        f"t_ref = {p['t_ref_s']:.4g} s, mu = {p['mu_Pa_s']:.4g} Pa s",
        f"Mn = {d['Mn']:.4g}   Fn = {d['Fn']:.4g}   In = {d['In']:.4g}",
        f"unit cell: {n} {'cilium' if n == 1 else 'cilia'}, width {info['cell_width_m']:.4e} m, "
        f"phase difference {np.degrees(info['phase_difference_rad']):.2f} deg",
        f"metachronal wave: {wave}",
        "coupling: " + ("point collocation on the fluid mesh" if info["coupling"] == "points" else
                        f"boundary integral, {info['arc_nodes'][0]} nodes a cilium (wall image on "
                        f"{info['arc_nodes'][1]})"),
        ("beats: until a cycle repeats the one before to "
         f"{info['periodic_tolerance']:g}, at most {info['most_beats']:g} (run.beats = \"periodic\")"
         if info["beats"] == "periodic" else f"beats: {info['beats']:g}"),
        f"fluid unknowns ~ {info['fluid_unknowns']}, steps {info['steps']}"
        + (" at the first dt (the adaptive step takes fewer)" if info["adaptive"] else "")
        + (", over the most beats" if info["beats"] == "periodic" else ""),
        f"estimate: ~{info['estimated_memory_GiB']:.2f} GiB, ~{info['estimated_wall_time_s']:.0f} s"
        + (" at the first dt" if info["adaptive"] else ""),
        "discretisation error: not estimated by one run; magcilia converge runs the case at more resolutions "
        "for error bars",
    ])
