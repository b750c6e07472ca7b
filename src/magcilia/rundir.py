"""A run's directory: the files a run writes there, the claim and the lock on it, and the
checkpoint that a resumed run continues from.

* :func:`claim_directory`: a directory holding another run's files (:data:`RUN_FILES`) is
  refused unless the run resumes it or ``overwrite`` clears them;
* :class:`run_lock`: one run at a time writes into a directory;
* :func:`write_checkpoint`, :func:`resume`: every array a step reads, saved and read back
  whole and checked against the case before the run goes on, so that a resumed run
  repeats the uninterrupted one to the last bit.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np

from ._atomic import remove_interrupted
from .beam import BeamState
from .config import Case, changed_keys
from .coupling import StepOutput
from .recording import (
    PHASES,
    SNAPSHOT_DIR,
    CheckpointError,
    Recorder,
    load_checkpoint,
    save_checkpoint,
)
from .timestepping import AdaptiveSteps

CHECKPOINT = "checkpoint.npz"
#: What a run writes into its directory: all that ``overwrite`` clears.
RUN_FILES = ("results.nc", "summary.json", CHECKPOINT, "flux.png", "tips.png", "shapes.png", SNAPSHOT_DIR)
LOCK = ".magcilia-run.lock"


def claim_directory(out: Path, resume: bool, overwrite: bool) -> None:
    """Refuse an ``out`` that holds another run's files (unless resuming it), or clear them."""
    if not resume:
        remove_interrupted(out / CHECKPOINT)  # what a killed checkpoint write left behind
    present = [name for name in RUN_FILES if (out / name).exists() or (out / name).is_symlink()]
    if not present or resume:
        return
    if not overwrite:
        raise ValueError(f"--out {out} holds the files of another run ({', '.join(present)}): --resume to continue "
                         "it, --overwrite to replace them, or another --out")
    for name in present:
        target = out / name
        if target.is_dir() and not target.is_symlink():
            shutil.rmtree(target)
        else:
            target.unlink()  # a file, or a link (to a directory or not): the link goes, not what it points to


class run_lock:
    """A lock file in ``out`` with this process's id for the run's lifetime; a live holder
    refuses the run, a stale one (its process gone) is taken over."""

    def __init__(self, out: Path) -> None:
        self.path = out / LOCK

    def __enter__(self):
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
        try:
            self.path.unlink(missing_ok=True)
        except OSError:
            if exc[0] is None:
                raise
            # the run's own error (a full disk, say) is the one to report, not this one
        return False


def _alive(pid: int) -> bool:
    """Whether process ``pid`` runs (a zombie, killed and not yet reaped, does not)."""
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


# --- the checkpoint ------------------------------------------------------------------------------
def write_checkpoint(out: Path, case: Case, step: int, state: BeamState, recorder: Recorder, stepper, model,
                     last_output: StepOutput | None) -> Path:
    """Everything the next step reads, in ``out/checkpoint.npz`` (atomically): the state and
    step, the recorder, the stepper's arrays, the coupled step's own state
    (:meth:`~magcilia.coupling.CoupledStep.state_arrays`) and the last step's output."""
    path = out / CHECKPOINT
    save_checkpoint(path, step, state, recorder, case.model_dump_json(),
                    {**stepper.arrays(), **model.state_arrays(), **_output_arrays(last_output)})
    return path


def resume(out: Path, case: Case, model, stepper) -> tuple[BeamState, int, Recorder, StepOutput | None]:
    """State, step count, recorder and last step's output as the checkpoint in ``out`` left
    them, with the stepper and the model restored; ``ValueError`` where there is no complete
    checkpoint or it is another case's, :class:`~magcilia.recording.CheckpointError` where
    an array of it does not fit the case (:func:`check_checkpoint`)."""
    path = out / CHECKPOINT
    interrupted = remove_interrupted(path)
    if not path.exists():
        why = " (a checkpoint write was interrupted before it finished)" if interrupted else ""
        raise ValueError(f"--resume: no complete checkpoint in {out}{why}; run the case without --resume to start "
                         "it again")
    data = load_checkpoint(path)
    if str(data["config"]) != case.model_dump_json():
        try:
            saved = Case.model_validate_json(str(data["config"]))
        except ValueError as err:
            raise CheckpointError(f"the checkpoint {path} holds a case that does not read ({err})") from err
        raise ValueError(f"--resume: the checkpoint in {out} belongs to a different case "
                         f"(these keys differ: {', '.join(changed_keys(saved, case)) or 'none'})")
    check_checkpoint(data, case, path)
    previous = None
    if data["previous_q"].size:
        previous = BeamState(data["previous_q"], data["previous_v"], data["previous_a"], float(data["previous_t"]))
    state = BeamState(data["q"], data["v"], data["a"], float(data["t"]), previous)
    recorder = Recorder.from_arrays(case.run.output_every, data)
    if isinstance(stepper, AdaptiveSteps):
        stepper.restore(data, state)
    try:
        model.restore_state(data)
    except (KeyError, ValueError) as err:
        raise CheckpointError(f"the checkpoint {path}: {err}; it is not this case's, or it is damaged") from err
    return state, int(data["step"]), recorder, _output_from(data)


def check_checkpoint(data: dict, case: Case, path: Path) -> None:
    """Every array of a checkpoint against ``case``, before any is used: its kind, shape
    and finiteness, the recorder's series of one length per step, and the adaptive step's
    arrays where the case adapts. :class:`~magcilia.recording.CheckpointError` naming the
    first array that does not fit."""
    c, nn = case.unit_cell.n_cilia, case.numerics.beam_elements + 1

    def fail(key: str, what: str):
        raise CheckpointError(f"the checkpoint {path}: {key} {what}; it is not this case's, or it is damaged")

    def array(key: str, shape: tuple, kind: str = "f", empty_ok: bool = False) -> np.ndarray:
        """``data[key]``, checked: ``shape`` with None for any length; ``kind`` the numpy
        dtype kinds allowed; finite where float. ``empty_ok``: also an empty array."""
        if key not in data:
            fail(key, "is missing")
        a = data[key]
        if empty_ok and a.size == 0:
            return a
        if a.dtype.kind not in kind:
            fail(key, f"has type {a.dtype}")
        if a.ndim != len(shape) or any(n is not None and m != n for m, n in zip(a.shape, shape)):
            want = "(" + ", ".join("n" if n is None else str(n) for n in shape) + ("," if len(shape) == 1 else "") + ")"
            fail(key, f"has shape {a.shape}, where this case's is {want}")
        if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
            fail(key, "is not finite")
        return a

    step = int(array("step", (), "iu"))
    if step < 0:
        fail("step", f"= {step} is negative")
    t = float(array("t", ()))
    t_end = case.run.most_beats * case.beat_period
    if not 0.0 <= t <= t_end * (1 + 1e-9):
        fail("t", f"= {t:.6e} s lies outside the run, [0, {t_end:.6e}] s")
    free = 3 * (nn - 1)  # the clamped node has none
    array("q", (c, nn, 3))
    for key in ("v", "a"):
        array(key, (c, free))
    if array("previous_q", (c, nn, 3), empty_ok=True).size:
        for key in ("previous_v", "previous_a"):
            array(key, (c, free))
        if not float(array("previous_t", ())) < t:
            fail("previous_t", "does not lie before the checkpoint's time t")
    series = [array(key, (None,)) for key in ("rec_t", "rec_flux", "rec_power", "rec_field_power")]
    if any(s.size != step + 1 for s in series):
        fail("rec_t", f"and the other per-step series have {[s.size for s in series]} entries, where {step} steps "
             f"record {step + 1}")
    if np.any(np.diff(series[0]) < 0) or series[0][-1] != t:
        fail("rec_t", "does not rise to the checkpoint's time t")
    k = array("rec_shape_t", (None,)).size
    array("rec_shapes", (k, c, nn, 2), empty_ok=k == 0)
    j = array("rec_check_t", (None,)).size
    array("rec_check_flux", (j, 3))
    array("rec_cycle_shapes", (None, c, nn, 2), empty_ok=True)
    index = array("rec_phase_index", (None,), "iu")
    if np.any((index < 0) | (index >= PHASES)):
        fail("rec_phase_index", f"holds phases outside [0, {PHASES})")
    array("rec_phase_states", (index.size, c, nn, 3), empty_ok=index.size == 0)
    array("rec_phase_rates", (index.size, c, nn, 3), empty_ok=index.size == 0)
    last = array("rec_last_cycle_states", (PHASES, c, nn, 3), empty_ok=True)
    if array("rec_last_cycle_rates", (PHASES, c, nn, 3), empty_ok=True).size != last.size:
        fail("rec_last_cycle_rates", "does not match rec_last_cycle_states")
    f = array("last_forces", (None, 2), empty_ok=True).reshape(-1, 2).shape[0]
    array("last_points", (f, 2), empty_ok=f == 0)
    array("last_drive", ())
    if case.numerics.adaptive:
        dt = float(array("adaptive_dt", ()))
        if not case.numerics.dt_min <= dt <= case.numerics.dt_max * (1 + 1e-12) and dt != case.numerics.dt:
            fail("adaptive_dt", f"= {dt:.3e} s lies outside [numerics.dt_min, numerics.dt_max]")
        if int(array("adaptive_rejected", (), "iu")) < 0:
            fail("adaptive_rejected", "is negative")
        h = array("history_t", (None,)).size
        array("history_q", (h, c, nn, 3), empty_ok=h == 0)
        for key in ("history_v", "history_a"):
            array(key, (h, c, free), empty_ok=h == 0)


def _output_arrays(output: StepOutput | None) -> dict:
    """What a checkpoint keeps of the last step's output, for the snapshots interpolated in
    the next step: its forces on the fluid, their points and the imposed flow's drive."""
    if output is None:
        return {"last_forces": np.zeros((0, 2)), "last_points": np.zeros((0, 2)), "last_drive": np.float64(0.0)}
    return {"last_forces": output.forces, "last_points": output.points, "last_drive": np.float64(output.drive)}


def _output_from(data) -> StepOutput | None:
    """The last step's output as :func:`_output_arrays` kept it (None where it kept none)."""
    if data["last_forces"].size == 0:
        return None
    return StepOutput(0.0, 0.0, data["last_forces"], data["last_points"], 0.0, drive=float(data["last_drive"]))
