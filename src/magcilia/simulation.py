"""Running one case: the time loop, its progress, the signals that stop it, and the result
files it ends with. The run's directory, its lock and the checkpoint it resumes from are
:mod:`magcilia.rundir`; the cost refused before a run starts, :mod:`magcilia.cost`."""

from __future__ import annotations

import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from . import __version__
from .beam import BeamState, ContactError
from .config import Case
from .cost import MAX_HOURS, check_cost
from .coupling import DivergenceError, StepOutput
from .model import CiliaModel
from .recording import (
    SIGN_CONVENTION,
    SNAPSHOT_DIR,
    Recorder,
    results_dataset,
    write_collection,
    write_json,
    write_results,
    write_snapshot,
)
from .rundir import claim_directory, run_lock, write_checkpoint
from .rundir import resume as resume_from
from .timestepping import time_stepper
from .warm_start import source_cycle, start_state


class RunStopped(RuntimeError):
    """The run stopped early (divergence, contact failure); finished work was written."""


class Terminated(Exception):
    """SIGTERM arrived (what a batch scheduler sends before it kills a job): the run writes
    a checkpoint and stops, as on Ctrl-C. ``checkpoint``: the checkpoint the run left (None
    where it stopped before its first step, in setup, with nothing to save)."""

    def __init__(self, message: str, checkpoint: Path | None = None) -> None:
        super().__init__(message)
        self.checkpoint = checkpoint


class Interrupted(KeyboardInterrupt):
    """Ctrl-C (SIGINT) stopped the run; ``checkpoint`` as for :class:`Terminated`."""

    def __init__(self, checkpoint: Path | None = None) -> None:
        super().__init__("interrupted")
        self.checkpoint = checkpoint


class _stop_signals:
    """SIGINT and SIGTERM within the block (main thread only). Outside :meth:`between_steps`
    they stop the run at once (SIGTERM as :class:`Terminated`, SIGINT as
    :class:`Interrupted`, both without a checkpoint): before the time loop there is nothing
    to save. Within it they are noted, and :meth:`raise_if_requested`, called after each whole step and its recording,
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
            raise Interrupted()

    def __exit__(self, *exc):
        import signal

        for sig, handler in self.previous.items():
            signal.signal(sig, handler)
        return False


def run_case(case: Case, out: str | Path, resume: bool = False, progress: bool = True, max_steps: int | None = None,
             green_cache: str | Path | None = None, max_memory_gib: float | None = None, overwrite: bool = False,
             max_hours: float | None = MAX_HOURS):
    """Run ``case`` into directory ``out`` and return the summary dict.

    Writes ``results.nc``, ``summary.json`` and, every ``run.checkpoint_every`` steps,
    ``checkpoint.npz``. With ``resume`` the run continues from the checkpoint in ``out``
    (the case must be the same). ``max_steps`` stops after that many steps of this call
    (for tests of interruption). ``green_cache``: a directory where the fluid's precomputed Green's function is kept
    and, for a case with the same channel, loaded instead of recomputed (the same
    numbers; :class:`~magcilia.fluid.PointMobility`). A diverging run raises
    :class:`RunStopped` after writing everything up to the last good step.

    Refused before any work (``ValueError``): a case estimated to need more memory than
    ``max_memory_gib`` [GiB] (default: what is available) or more wall time than
    ``max_hours`` [h] (None: no limit), :func:`magcilia.cost.check_cost`; an ``out`` that
    holds the files of another run unless the run resumes it or ``overwrite`` clears them
    first (:func:`magcilia.rundir.claim_directory`). While the run lasts, a lock file in
    ``out`` holds its process id, and a second run into ``out`` is refused naming it.
    SIGTERM and Ctrl-C stop it with :class:`Terminated` and :class:`Interrupted`, after a
    checkpoint once it has taken a step.
    """
    wall0 = time.perf_counter()
    if case.run.start_from is not None and not resume:
        source_cycle(case.run.start_from)  # refused before any work where it holds no beat
    check_cost(case, max_memory_gib, max_hours)
    out = Path(out)
    with run_lock(out):
        claim_directory(out, resume, overwrite)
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
    state, step, recorder, last_output = resume_from(out, case, model, stepper) if resume else \
        _fresh_start(case, model)
    beat = case.beat_period  # derived from the field protocol: once, not every step
    t_end = case.run.most_beats * beat
    limit = None if max_steps is None else step + max_steps

    def checkpoint():
        return write_checkpoint(out, case, step, state, recorder, stepper, model, last_output)

    error = None
    periodic_now = case.run.periodic and _beat_repeats(case, recorder)
    snapshots = sorted(t for t in case.run.snapshots if t > state.t * (1 + 1e-12))
    with _progress(progress, t_end, step, state.t) as advance, stops.between_steps() as stop:
        try:
            while not (stepper.finished(step, state.t) or periodic_now) and (limit is None or step < limit):
                previous = state
                state, output = stepper.step(model, state)
                step += 1
                recorder.record_step(step, state.t, output, state.q, model.flux_checks)
                sampled = recorder.record_phases(previous.t, previous.q, model.beams.node_rates(previous.v),
                                                 state.t, state.q, model.beams.node_rates(state.v), beat)
                if sampled and case.run.periodic:
                    periodic_now = _beat_repeats(case, recorder)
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
        except Terminated as err:
            raise Terminated(str(err), checkpoint()) from None
        except KeyboardInterrupt:
            raise Interrupted(checkpoint()) from None
    finished = error is None and (stepper.finished(step, state.t) or periodic_now)
    if finished and (not recorder.shape_t or recorder.shape_t[-1] < state.t):
        recorder.record_shape(state.t, state.q)  # the final shape is always in the results
    checkpoint()
    summary = _write_outputs(case, recorder, out, step, stepper.rejected, time.perf_counter() - wall0, error)
    if (out / SNAPSHOT_DIR).is_dir():
        write_collection(out / SNAPSHOT_DIR)
    if error is not None:
        raise RunStopped(f"run stopped: {error}; results up to t = {state.t:.6e} s are in {out}")
    return summary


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


def _beat_repeats(case: Case, recorder: Recorder) -> bool:
    """Whether the beat that ends at the latest phase sample repeats the beat before it
    within ``run.periodic_tolerance``, in its flows and in its shape
    (:meth:`~magcilia.recording.Recorder.last_beat`). Checked at every phase sample, not
    only at the beat boundaries: the start-up transient of a warm start dies out within
    part of a beat, and any beat of a periodic motion has the flows of every other."""
    beat = recorder.last_beat(case.beat_period, case.geometry.length)
    return beat is not None and _repeats(beat, case.run.periodic_tolerance)


def _repeats(beat: dict, tolerance: float) -> bool:
    return beat["flow_change"] is not None and beat["shape_change"] is not None and \
        beat["flow_change"] < tolerance and beat["shape_change"] < tolerance


def _fresh_start(case: Case, model: CiliaModel):
    """State, step count, recorder and last output of a run from its start: at rest, or
    near the periodic beat of ``run.start_from`` (:mod:`magcilia.warm_start`)."""
    recorder = Recorder(case.run.output_every)
    state = model.initial_state() if case.run.start_from is None else start_state(case, model.beams)
    recorder.record_shape(0.0, state.q)
    rates = model.beams.node_rates(state.v)
    recorder.record_phases(0.0, state.q, rates, 0.0, state.q, rates, case.beat_period)
    return state, 0, recorder, None


def _write_outputs(case: Case, recorder: Recorder, out: Path, steps: int, rejected: int, wall: float,
                   error: str | None) -> dict:
    groups = case.dimensionless_groups()
    ds, metrics = results_dataset(case, recorder, groups, __version__, wall)
    write_results(out, ds)
    beat = recorder.last_beat(case.beat_period, case.geometry.length)
    def last(key):  # null: no whole beat, or a metric undefined (flows at round-off)
        return float(beat[key]) if beat is not None and np.isfinite(beat[key]) else None

    t_beat = case.beat_period
    summary = {
        "case": case.name,
        "net_flow_normalised": last("net_flow"),
        "effectiveness": last("effectiveness"),
        "Q_p_m2": last("Q_p"),
        "Q_n_m2": last("Q_n"),
        # the beat (in beats from the start) that the figures above are of: the last one run
        "metrics_of_beats": None if beat is None else [beat["end"] / t_beat - 1.0, beat["end"] / t_beat],
        "cycles_completed": int(metrics["Q_p"].size),
        "beats_run": float(recorder.t[-1]) / t_beat,
        "steps": steps,
        "rejected_steps": rejected,
        "simulated_time_s": float(recorder.t[-1]),
        "wall_time_s": wall,
        "dimensionless": groups,
        "sign_convention": SIGN_CONVENTION,
        "status": "ok" if error is None else f"stopped: {error}",
        "periodicity": periodicity_report(case, beat),
    }
    if beat is not None and beat["at_round_off"]:
        summary["warning"] = (f"the last beat moved Q_p + Q_n = {beat['Q_p'] + beat['Q_n']:.3g} m^2, "
                              "below 1e-10 of pi L^2 / 2: round-off, no pumping; its net flow and effectiveness are "
                              "undefined (null)")
    write_json(out / "summary.json", summary)
    return summary


def periodicity_report(case: Case, beat: dict | None) -> dict:
    """Whether the run's last beat (:meth:`~magcilia.recording.Recorder.last_beat`, None
    for a run shorter than a beat) repeats the beat before it within
    ``run.periodic_tolerance``: ``periodic``, the ``tolerance``, its ``flow_change`` and
    ``shape_change`` (:func:`~magcilia.recording.last_beat`), ``ends_at_beat`` (the end of
    that beat, in beats from the start) and a plain ``verdict``."""
    tol = case.run.periodic_tolerance
    flow = None if beat is None else beat["flow_change"]
    shape = None if beat is None else beat["shape_change"]
    end = None if beat is None else beat["end"] / case.beat_period
    periodic = beat is not None and _repeats(beat, tol)
    if periodic:
        verdict = (f"periodic: the beat ending at {end:.3g} beats repeats the one before within {tol:g} (flows "
                   f"{flow:.1e}, shape {shape:.1e} L)")
    elif flow is None:
        verdict = ("NOT SHOWN PERIODIC: less than two whole beats, two are needed to compare; the results may be a "
                   "start-up transient (run.beats = \"periodic\" runs until they repeat)")
    else:
        verdict = (f"NOT PERIODIC: the beat ending at {end:.3g} beats differs from the one before by {flow:.1e} in its "
                   f"flows and {shape:.1e} L in its shape, more than run.periodic_tolerance = {tol:g}; the results "
                   "are still a transient (run more beats, or run.beats = \"periodic\")")
    return {"periodic": periodic, "tolerance": tol, "flow_change": flow, "shape_change": shape,
            "ends_at_beat": end, "verdict": verdict}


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
