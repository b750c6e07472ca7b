"""Running one case: the time loop with progress, checkpoints, resume and result files."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from . import __version__
from .beam import BeamState, ContactError
from .config import Case
from .coupling import CoupledModel, DivergenceError
from .flow import write_collection
from .recording import (
    SIGN_CONVENTION,
    Recorder,
    load_checkpoint,
    results_dataset,
    save_checkpoint,
    write_json,
    write_results,
)

CHECKPOINT = "checkpoint.npz"
# Step-size control: a safety factor, the largest growth and the least growth worth a
# change of the step (each change restarts the window of equal steps the estimate needs).
# SETTLE: the accepted steps at one dt before its estimate counts (at least two, when the
# window of four equal states is full). Waiting for six, past most of the transient that a change of dt
# excites, halved the steps on the default case but let the net flow drift by 1-2 %.
SAFETY, GROWTH, MIN_GROWTH, SETTLE = 0.8, 2.0, 1.25, 2
# CONTACT_CUT: the factor on dt after a step with a contact switch (not below the first
# step, numerics.dt, and never raising dt). The estimate cannot see across a switch; while
# nodes land on and leave the wall every few steps it sees nothing, and a dt kept through
# that ran a whole first beat from rest at 41 us with its net flow 15 % low
# (docs/coupling.md, "Contact switches").
CONTACT_CUT = 0.5


def default_threads(case: Case) -> int:
    """The threads ``magcilia run`` gives one case: 2 for a cell of several cilia where
    this process may use two CPUs (the fluid thread takes the mobility and the Cholesky,
    0.65-0.82x the step time of one thread for six cilia, docs/performance.md), else 1. The
    results are the same either way (bit for bit, tested); a sweep runs one case per core
    at one thread."""
    import os

    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return 2 if case.unit_cell.n_cilia > 1 and cpus >= 2 else 1


class RunStopped(RuntimeError):
    """The run stopped early (divergence, contact failure); finished work was written."""


def run_case(case: Case, out: str | Path, resume: bool = False, progress: bool = True, max_steps: int | None = None,
             threads: int = 1, green_cache: str | Path | None = None):
    """Run ``case`` into directory ``out`` and return the summary dict.

    Writes ``results.nc``, ``summary.json`` and, every ``run.checkpoint_every`` steps,
    ``checkpoint.npz``. With ``resume`` the run continues from the checkpoint in ``out``
    (the case must be the same). ``max_steps`` stops after that many steps of this call
    (for tests of interruption). ``threads = 2`` forms the fluid mobility and the
    Cholesky factor of the coupled matrix in a second thread
    (:class:`~magcilia.coupling.FictitiousDomainModel`: the same results; six cilia a step
    in 0.65-0.82x the time, docs/performance.md; :func:`default_threads` is the CLI's choice).
    ``green_cache``: a directory where the fluid's precomputed Green's function is kept
    and, for a case with the same channel, loaded instead of recomputed (the same
    numbers; :class:`~magcilia.fluid.PointMobility`). A diverging run raises
    :class:`RunStopped` after writing everything up to the last good step.
    """
    from threadpoolctl import threadpool_limits

    wall0 = time.perf_counter()

    # The dense matrices of one step are small (at most a few hundred rows): one BLAS
    # thread is faster than two (docs/performance.md), and a sweep runs one case per core.
    with threadpool_limits(limits=1):
        model = CoupledModel(case, threads=threads, green_cache=green_cache)
        try:
            return _run_case(case, model, Path(out), resume, progress, max_steps, wall0)
        finally:
            model.close()


def _run_case(case: Case, model: CoupledModel, out: Path, resume: bool, progress: bool, max_steps: int | None,
              wall0: float):
    out.mkdir(parents=True, exist_ok=True)
    state, step, recorder, saved = _start(case, model, out, resume)
    t_end = case.run.beats * case.beat_period
    fixed_steps = case.n_steps
    limit = None if max_steps is None else step + max_steps
    controller = StepController(case) if case.numerics.adaptive else None
    if controller is not None and saved is not None:
        controller.restore(saved, state)

    def checkpoint():
        extra = {} if controller is None else controller.arrays()
        save_checkpoint(out / CHECKPOINT, step, state, recorder, case.model_dump_json(), extra)

    error = None
    snapshots = sorted(t for t in case.run.snapshots if t > state.t + 0.5 * case.numerics.dt)
    with _progress(progress, t_end, step, state.t) as advance:
        try:
            while _more(controller, step, fixed_steps, state.t, t_end) and (limit is None or step < limit):
                if controller is None:
                    state, output = model.step(state)
                else:
                    state, output = controller.step(model, state, t_end)
                step += 1
                recorder.record_step(step, state.t, output, state.q, model.flux_checks)
                if snapshots and state.t >= snapshots[0] - 0.5 * case.numerics.dt:
                    model.write_snapshot(out / "fields", snapshots.pop(0), state, output)
                elif case.run.snapshot_every and step % case.run.snapshot_every == 0:
                    model.write_snapshot(out / "fields", state.t, state, output)
                if step % case.run.checkpoint_every == 0:
                    checkpoint()
                advance(step, state.t)
        except (DivergenceError, ContactError) as err:
            error = str(err)
        except KeyboardInterrupt:
            checkpoint()
            raise
    finished = error is None and not _more(controller, step, fixed_steps, state.t, t_end)
    if finished and (not recorder.shape_t or recorder.shape_t[-1] < state.t):
        recorder.record_shape(state.t, state.q)  # the final shape is always in the results
    checkpoint()
    summary = _write_outputs(case, recorder, out, step, time.perf_counter() - wall0, error)
    if (out / "fields").is_dir():
        write_collection(out / "fields")
    if case.run.figures:
        from .plots import plot_run

        plot_run(out / "results.nc")
    if error is not None:
        raise RunStopped(f"run stopped: {error}; results up to t = {state.t:.6e} s are in {out}")
    return summary


def _more(controller, step: int, fixed_steps: int, t: float, t_end: float) -> bool:
    if controller is None:
        return step < fixed_steps
    return t < t_end * (1.0 - 1e-12)


class StepController:
    """Adaptive step size from the local error of the Newmark velocity update.

    The error estimate (:meth:`~magcilia.coupling.FictitiousDomainModel.local_errors`) is
    ``|gamma - 1/2| dt^2 |d^3x/dt^3|`` in units of ``L / t_beat``, second order in dt, from
    the node positions of the last four states; its maximum over the nodes off the wall is
    compared with ``numerics.tolerance``. The four states must lie at equal steps with no
    contact switch between them: a change of dt moves the first-order velocity error of the
    scheme (and a node landing on or leaving the wall moves every node's velocity) at once,
    a kink in the paths that a divided difference across it reads as a large error
    (measured from a state reached with 1 us steps: three 2 us steps estimate 40x, three
    0.5 us steps 20x what three more 1 us steps do). So:

    * the first two steps after a change of dt, a contact switch or a start are taken
      without an estimate (the third step's estimate covers them);
    * a step above ``numerics.tolerance`` is redone with ``dt <- dt max(0.2, SAFETY
      (tol / err)^(1/2))``, at least ``dt_min``; a step with a contact switch is accepted at
      any estimate (the jump is the constraint, not an error), and the next dt is
      ``CONTACT_CUT dt``, but not below the first step ``numerics.dt`` (a dt already below
      it is kept): no estimate sees across the switch, and while nodes land on and leave
      the wall every few steps a kept dt would run unchecked;
    * after an accepted step dt grows to ``dt min(GROWTH, SAFETY (tol / err)^(1/2))`` (at
      most ``dt_max``) only where that is at least ``MIN_GROWTH``, and only where the
      estimate covered at least one node of every cilium (an estimate that sees none of a
      cilium, all on the wall, is no ground for growth), so that dt changes seldom.

    Steps land on every beat boundary (the cycle integrals need no interpolation), on the
    snapshot times and on the end time.
    """

    def __init__(self, case: Case):
        nm = case.numerics
        self.tol, self.dt_min, self.dt_max = nm.tolerance, nm.dt_min, nm.dt_max
        self.dt = self.dt_floor = min(nm.dt, nm.dt_max)
        self.beat = case.beat_period
        self.snapshots = np.sort(np.asarray(case.run.snapshots, dtype=float))
        self.history: list[BeamState] = []  # the last three accepted states, for the error estimate
        self.steady = 0  # accepted steps since the last change of dt or contact switch
        self.rejected = 0

    def arrays(self) -> dict[str, np.ndarray]:
        """What a checkpoint needs to continue exactly: the next dt and the history."""
        h = self.history
        return dict(adaptive_dt=np.float64(self.dt), history_t=np.array([s.t for s in h]),
                    history_q=np.array([s.q for s in h]), history_v=np.array([s.v for s in h]),
                    history_a=np.array([s.a for s in h]), steady=self.steady)

    def restore(self, data, state: BeamState) -> None:
        """Continue from :meth:`arrays` saved with ``state`` (the last state of the history)."""
        self.dt = float(data["adaptive_dt"])
        h = [BeamState(q, v, a, float(t)) for t, q, v, a in
             zip(data["history_t"], data["history_q"], data["history_v"], data["history_a"])]
        self.history = [*h[:-1], state]
        self.steady = int(data["steady"])

    def _landing(self, t: float, t_end: float) -> float:
        """The next beat boundary, snapshot time or the end after ``t``."""
        k = np.floor(t / self.beat * (1.0 + 1e-12)) + 1.0
        later = self.snapshots[self.snapshots > t * (1.0 + 1e-12) + 1e-15]
        return min(k * self.beat, t_end, *later[:1])

    def step(self, model: CoupledModel, state: BeamState, t_end: float):
        if not self.history or self.history[-1] is not state:
            self.history, self.steady = [state], 0
        landing = self._landing(state.t, t_end)
        while True:
            remaining = landing - state.t
            # no sliver steps before a landing: take it in one or two even steps
            dt = remaining if self.dt >= remaining else min(self.dt, 0.5 * remaining)
            new, output = model.step(state, dt)
            settled = dt == self.dt and self.steady >= SETTLE
            err = float(np.max(model.local_errors(self.history, new))) if settled else 0.0
            switched = bool(np.any(model.contact_nodes(state.q) != model.contact_nodes(new.q)))
            factor = SAFETY * np.sqrt(self.tol / max(err, 1e-300))
            if err > self.tol and dt > self.dt_min and not switched:
                self.rejected += 1
                self.dt = max(dt * max(0.2, factor), self.dt_min)
                self.history, self.steady = [state], 0
                continue
            if switched or dt != self.dt:  # a kink in the paths, or a step cut short by a landing
                if switched:  # unseen by the estimate: fall back towards the first step, never up
                    self.dt = min(self.dt, max(CONTACT_CUT * self.dt, self.dt_floor))
                self.history, self.steady = [new], 0
            elif settled and factor >= MIN_GROWTH and self.dt < self.dt_max and self._sees_all(model, new):
                self.dt = min(dt * min(GROWTH, factor), self.dt_max)
                self.history, self.steady = [new], 0
            else:
                self.history, self.steady = [*self.history[-2:], new], self.steady + 1
            return new, output

    def _sees_all(self, model: CoupledModel, new: BeamState) -> bool:
        """Whether the estimate of the step to ``new`` covers at least one node of every cilium."""
        return bool(np.all(np.any(model.estimated_nodes(self.history, new), axis=1)))


def _start(case: Case, model: CoupledModel, out: Path, resume: bool):
    """State, step count, recorder and (for the adaptive step) the checkpoint's arrays."""
    recorder = Recorder(case.run.output_every)
    path = out / CHECKPOINT
    if resume and path.exists():
        data = load_checkpoint(path)
        if str(data["config"]) != case.model_dump_json():
            raise ValueError(f"--resume: the checkpoint in {out} belongs to a different case")
        state = BeamState(data["q"], data["v"], data["a"], float(data["t"]))
        recorder = Recorder.from_arrays(case.run.output_every, data)
        return state, int(data["step"]), recorder, (data if "adaptive_dt" in data else None)
    if resume:
        raise ValueError(f"--resume: no checkpoint in {out}")
    state = model.initial_state()
    recorder.record_shape(0.0, state.q)
    return state, 0, recorder, None


def _write_outputs(case: Case, recorder: Recorder, out: Path, steps: int, wall: float, error: str | None) -> dict:
    groups = case.dimensionless_groups()
    ds, metrics = results_dataset(case, recorder, groups, __version__, wall)
    write_results(out, ds)
    n = metrics["Q_p"].size
    last = (lambda key: float(metrics[key][-1])) if n else (lambda key: None)  # null: no complete cycle
    summary = {
        "case": case.name,
        "net_flow_normalised": last("net_flow"),
        "effectiveness": last("effectiveness"),
        "Q_p_m2": last("Q_p"),
        "Q_n_m2": last("Q_n"),
        "cycles_completed": n,
        "steps": steps,
        "simulated_time_s": float(recorder.t[-1]),
        "wall_time_s": wall,
        "dimensionless": groups,
        "sign_convention": SIGN_CONVENTION,
        "status": "ok" if error is None else f"stopped: {error}",
    }
    write_json(out / "summary.json", summary)
    return summary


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
    """What ``magcilia info`` prints: groups, cell, phase, wave, mesh, cost estimate."""
    cell = case.unit_cell
    velocity, kind = case.wave()
    nx, ny = case.numerics.fluid_elements
    dofs = 2 * (2 * nx * cell.n_cilia) * (2 * ny + 1) + nx * cell.n_cilia * (ny + 1)
    green = 8 * (dofs * 0.5) * (dofs * 0.5 / cell.n_cilia)  # half the velocity DOFs in reach
    return {
        "dimensionless": case.dimensionless_groups(),
        "n_cilia": cell.n_cilia,
        "cell_width_m": cell.width,
        "phase_difference_rad": cell.phase_difference,
        "wave_velocity_cilia_per_s": velocity,
        "wave_type": kind,
        "fluid_unknowns": dofs,
        "steps": case.n_steps,
        "adaptive": case.numerics.adaptive,
        "estimated_memory_GiB": green / 2**30,
        "estimated_wall_time_s": case.n_steps * _step_seconds(cell.n_cilia * (case.numerics.beam_elements + 1)),
    }


def _step_seconds(nodes: int) -> float:
    """Wall time of one coupled step [s] for ``nodes`` beam nodes in the cell, on the 2-core
    machine with one BLAS thread at its speed of 2026-12-15 (1 cilium x 41 nodes: 1.2 ms;
    6 x 41: 11.5 ms; measured then for the code before the compiled kernels, 1.87 and
    15.7 ms, and scaled by the ratios measured for them, docs/performance.md): fixed
    overhead and the dense solves and products, whose size grows with the nodes."""
    return 0.906e-3 + 1.75e-7 * nodes**2


def format_info(info: dict) -> str:
    d = info["dimensionless"]
    return "\n".join([
        f"Mn = {d['Mn']:.4g}   Fn = {d['Fn']:.4g}   In = {d['In']:.4g}",
        f"unit cell: {info['n_cilia']} cilia, width {info['cell_width_m']:.4e} m, "
        f"phase difference {np.degrees(info['phase_difference_rad']):.2f} deg",
        f"metachronal wave: {info['wave_type']}, {info['wave_velocity_cilia_per_s']:.4g} cilia/s",
        f"fluid unknowns ~ {info['fluid_unknowns']}, steps {info['steps']}"
        + (" at the first dt (the adaptive step takes fewer: docs/validation.md)" if info["adaptive"] else ""),
        f"estimate: ~{info['estimated_memory_GiB']:.2f} GiB, ~{info['estimated_wall_time_s']:.0f} s"
        + (" at the first dt" if info["adaptive"] else "")
        + " (a 2-core machine at its 2026-12-15 speed; the same machine has run up to 3.5x slower)",
    ])
