"""Running one case: the time loop with progress, checkpoints, resume and result files."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from . import __version__
from .beam import BeamState, ContactError
from .config import Case
from .coupling import CoupledModel, DivergenceError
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


class RunStopped(RuntimeError):
    """The run stopped early (divergence, contact failure); finished work was written."""


def run_case(case: Case, out: str | Path, resume: bool = False, progress: bool = True, max_steps: int | None = None):
    """Run ``case`` into directory ``out`` and return the summary dict.

    Writes ``results.nc``, ``summary.json`` and, every ``run.checkpoint_every`` steps,
    ``checkpoint.npz``. With ``resume`` the run continues from the checkpoint in ``out``
    (the case must be the same). ``max_steps`` stops after that many steps of this call
    (for tests of interruption). A diverging run raises :class:`RunStopped` after writing
    everything up to the last good step.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    wall0 = time.perf_counter()
    model = CoupledModel(case)
    state, step, recorder = _start(case, model, out, resume)
    n_steps = case.n_steps
    last = n_steps if max_steps is None else min(n_steps, step + max_steps)
    error = None
    snapshots = sorted(t for t in case.run.snapshots if t > state.t + 0.5 * case.numerics.dt)
    with _progress(progress, n_steps, step) as advance:
        try:
            while step < last:
                state, output = model.step(state)
                step += 1
                recorder.record_step(step, state.t, output, state.q, model.flux_checks)
                if snapshots and state.t >= snapshots[0] - 0.5 * case.numerics.dt:
                    model.write_snapshot(out / "fields", snapshots.pop(0), state, output)
                if step % case.run.checkpoint_every == 0:
                    save_checkpoint(out / CHECKPOINT, step, state, recorder, case.model_dump_json())
                advance(step, state.t)
        except (DivergenceError, ContactError) as err:
            error = str(err)
        except KeyboardInterrupt:
            save_checkpoint(out / CHECKPOINT, step, state, recorder, case.model_dump_json())
            raise
    save_checkpoint(out / CHECKPOINT, step, state, recorder, case.model_dump_json())
    summary = _write_outputs(case, recorder, out, step, time.perf_counter() - wall0, error)
    if case.run.figures:
        from .plots import plot_run

        plot_run(out / "results.nc")
    if error is not None:
        raise RunStopped(f"run stopped: {error}; results up to t = {state.t:.6e} s are in {out}")
    return summary


def _start(case: Case, model: CoupledModel, out: Path, resume: bool):
    recorder = Recorder(case.run.output_every)
    path = out / CHECKPOINT
    if resume and path.exists():
        data = load_checkpoint(path)
        if str(data["config"]) != case.model_dump_json():
            raise ValueError(f"--resume: the checkpoint in {out} belongs to a different case")
        state = BeamState(data["q"], data["v"], data["a"], float(data["t"]))
        return state, int(data["step"]), Recorder.from_arrays(case.run.output_every, data)
    if resume:
        raise ValueError(f"--resume: no checkpoint in {out}")
    state = model.initial_state()
    recorder.record_shape(0.0, state.q)
    return state, 0, recorder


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
    """A rich progress bar over steps (simulated time, steps per second, time left)."""

    def __init__(self, enabled: bool, total: int, done: int):
        self.enabled, self.total, self.done = enabled, total, done

    def __enter__(self):
        if not self.enabled:
            return lambda step, t: None
        from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

        self.bar = Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                            TextColumn("{task.fields[rate]:.0f} steps/s"), TimeRemainingColumn())
        self.bar.__enter__()
        self.task = self.bar.add_task("t = 0 s", total=self.total, completed=self.done, rate=0.0)
        self.t0, self.s0 = time.perf_counter(), self.done

        def advance(step, t):
            if step % 50 == 0 or step == self.total:
                rate = (step - self.s0) / max(time.perf_counter() - self.t0, 1e-9)
                self.bar.update(self.task, completed=step, description=f"t = {t:.4e} s", rate=rate)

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
        "estimated_memory_GiB": green / 2**30,
        # measured here: 13 ms a step for one cilium of 40 elements at 28 x 30 (docs/performance.md)
        "estimated_wall_time_s": case.n_steps * (2e-3 + 2.7e-4 * cell.n_cilia * (case.numerics.beam_elements + 1)),
    }


def format_info(info: dict) -> str:
    d = info["dimensionless"]
    return "\n".join([
        f"Mn = {d['Mn']:.4g}   Fn = {d['Fn']:.4g}   In = {d['In']:.4g}",
        f"unit cell: {info['n_cilia']} cilia, width {info['cell_width_m']:.4e} m, "
        f"phase difference {np.degrees(info['phase_difference_rad']):.2f} deg",
        f"metachronal wave: {info['wave_type']}, {info['wave_velocity_cilia_per_s']:.4g} cilia/s",
        f"fluid unknowns ~ {info['fluid_unknowns']}, steps {info['steps']}",
        f"estimate: ~{info['estimated_memory_GiB']:.2f} GiB, ~{info['estimated_wall_time_s']:.0f} s",
    ])
