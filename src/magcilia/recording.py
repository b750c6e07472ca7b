"""Recording a run: time series, cycle metrics, checkpoints, field snapshots and result
files, all written atomically (a crash never leaves a half-written file).

Sign convention: the flux ``q(t)`` is reported in the +x convention. The effective
stroke of the reference set-up (counter-clockwise field, cilium resting along +x) is
towards -x, so ``Q_p = int max(-q, 0) dt`` (flow in the direction of the effective
stroke) and ``Q_n = int max(q, 0) dt`` per beat cycle; the net area flow per cycle is
``(Q_p - Q_n) / (pi L^2 / 2)`` and the effectiveness ``(Q_p - Q_n) / (Q_p + Q_n)``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ._atomic import atomic_path

SIGN_CONVENTION = (
    "flux q in the +x convention; the effective stroke is towards -x, so Q_p counts flow towards -x "
    "and Q_n flow towards +x"
)


#: configurations kept per beat cycle, evenly spaced in time (:meth:`Recorder.record_phases`):
#: the start of another run (``run.start_from``, :mod:`magcilia.warm_start`)
PHASES = 64


class Recorder:
    """Collects per-step scalars and, every ``shape_every`` steps, the beam shapes."""

    def __init__(self, shape_every: int) -> None:
        self.shape_every = shape_every
        self.t: list[float] = [0.0]
        self.flux: list[float] = [0.0]
        self.power: list[float] = [0.0]
        self.field_power: list[float] = [0.0]
        self.shape_t: list[float] = []
        self.shapes: list[NDArray] = []
        self.check_t: list[float] = []
        self.check_flux: list[tuple[float, float, float]] = []
        self.cycle_shapes: list[NDArray] = []  # the shape (n_cilia, n_nodes, 2) at each beat boundary, from t = 0
        #: the configurations (n_cilia, n_nodes, 3) at PHASES evenly spaced times of the cycle
        #: under way (``phase_states``, by phase index) and of the last complete one
        self.phase_states: dict[int, NDArray] = {}
        self.last_cycle_states: NDArray | None = None

    def record_step(self, step: int, t: float, out, q: NDArray, checks=None) -> None:
        """Record a step; at shape steps also the flux checks ``checks(out) -> (field, identity)``."""
        self.t.append(t)
        self.flux.append(out.flux)
        self.power.append(out.power)
        self.field_power.append(out.load_power)
        if step % self.shape_every == 0:
            self.record_shape(t, q)
            if checks is not None:
                self.check_t.append(t)
                self.check_flux.append((out.flux, *checks(out)))

    def record_shape(self, t: float, q: NDArray) -> None:
        self.shape_t.append(t)
        self.shapes.append(q[..., :2].copy())

    def record_phases(self, t0: float, q0: NDArray, t1: float, q1: NDArray, beat_period: float) -> bool:
        """Keep the configuration at each of the :data:`PHASES` evenly spaced times of a beat
        in ``(t0, t1]`` [s] (and at ``t0 = 0``), linearly interpolated between the states
        ``q0`` at ``t0`` and ``q1`` at ``t1`` (n_cilia, n_nodes, 3); the samples of a cycle
        become :attr:`last_cycle_states` when the next cycle's first one is taken, and the
        shape at every beat boundary joins :attr:`cycle_shapes`. Second order in the step,
        and the same whatever the steps' sizes; whether a beat boundary after ``t = 0`` was
        reached."""
        h = beat_period / PHASES
        first = 0 if t0 == 0.0 and not self.phase_states and self.last_cycle_states is None else \
            int(np.floor(t0 / h * (1 + 1e-12) + 1e-9)) + 1
        boundary = False
        for j in range(first, int(np.floor(t1 / h * (1 + 1e-12) + 1e-9)) + 1):
            w = 1.0 if t1 == t0 else min(max((j * h - t0) / (t1 - t0), 0.0), 1.0)
            sample = (1.0 - w) * q0 + w * q1
            if j % PHASES == 0:
                self.cycle_shapes.append(sample[..., :2])
                if j > 0:
                    self.last_cycle_states = np.array([self.phase_states[k] for k in range(PHASES)])
                    self.phase_states = {}
                    boundary = True
            self.phase_states[j % PHASES] = sample
        return boundary

    # --- checkpoint round trip ---------------------------------------------------------
    def arrays(self) -> dict[str, NDArray]:
        return {
            "rec_t": np.asarray(self.t), "rec_flux": np.asarray(self.flux), "rec_power": np.asarray(self.power),
            "rec_field_power": np.asarray(self.field_power), "rec_shape_t": np.asarray(self.shape_t),
            "rec_shapes": np.asarray(self.shapes), "rec_check_t": np.asarray(self.check_t),
            "rec_check_flux": np.asarray(self.check_flux).reshape(-1, 3),
            "rec_cycle_shapes": np.asarray(self.cycle_shapes),
            "rec_phase_index": np.array(sorted(self.phase_states), dtype=np.int64),
            "rec_phase_states": np.array([self.phase_states[k] for k in sorted(self.phase_states)]),
            "rec_last_cycle_states": np.zeros(0) if self.last_cycle_states is None else self.last_cycle_states,
        }

    @classmethod
    def from_arrays(cls, shape_every: int, data) -> Recorder:
        r = cls(shape_every)
        r.t, r.flux = list(data["rec_t"]), list(data["rec_flux"])
        r.power, r.field_power = list(data["rec_power"]), list(data["rec_field_power"])
        r.shape_t, r.shapes = list(data["rec_shape_t"]), list(data["rec_shapes"])
        r.check_t, r.check_flux = list(data["rec_check_t"]), [tuple(x) for x in data["rec_check_flux"]]
        r.cycle_shapes = list(data["rec_cycle_shapes"])
        r.phase_states = {int(k): q for k, q in zip(data["rec_phase_index"], data["rec_phase_states"])}
        last = data["rec_last_cycle_states"]
        r.last_cycle_states = None if last.size == 0 else last
        return r


def accumulated(t: NDArray, q: NDArray) -> NDArray:
    """``Q(t) = int_0^t q dt`` by the trapezoidal rule [m^2]."""
    return np.concatenate([[0.0], np.cumsum(0.5 * (q[1:] + q[:-1]) * np.diff(t))])


#: A cycle whose flows ``Q_p + Q_n`` stay below this fraction of ``pi L^2 / 2`` moves nothing
#: but round-off (no field: about 1e-13; a field of 0.1 mT, Mn = 2e-4: about 1e-7): its net
#: flow and effectiveness are undefined (NaN; null in ``summary.json``, with a warning).
ROUND_OFF_FLOW = 1e-10


def cycle_metrics(t: NDArray, q: NDArray, beat_period: float, length: float) -> dict[str, NDArray]:
    """Per complete beat cycle: ``Q_p``, ``Q_n`` [m^2], normalised net flow, effectiveness
    (NaN for a cycle whose flows are at round-off, :data:`ROUND_OFF_FLOW`), ``at_round_off``,
    and the change of the net flow from the previous cycle (periodicity check)."""
    n = int(np.floor(t[-1] / beat_period + 1e-9))
    qp, qn = np.zeros(n), np.zeros(n)
    for k in range(n):
        sel = (t >= k * beat_period - 1e-15) & (t <= (k + 1) * beat_period + 1e-15)
        tt, qq = t[sel], q[sel]
        qp[k] = np.trapezoid(np.maximum(-qq, 0.0), tt)
        qn[k] = np.trapezoid(np.maximum(qq, 0.0), tt)
    scale = np.pi * length**2 / 2
    round_off = (qp + qn) < ROUND_OFF_FLOW * scale
    net = np.where(round_off, np.nan, (qp - qn) / scale)
    with np.errstate(invalid="ignore", divide="ignore"):
        eff = np.where(round_off, np.nan, (qp - qn) / (qp + qn))
    change = np.concatenate([[np.nan], np.diff(net)]) if n else np.zeros(0)
    return {"Q_p": qp, "Q_n": qn, "net_flow": net, "effectiveness": eff, "net_flow_change": change,
            "at_round_off": round_off}


def periodicity(metrics: dict[str, NDArray], cycle_shapes: NDArray, length: float) -> dict[str, NDArray]:
    """How far each complete cycle is from repeating the one before, (n_cycles,) each:

    * ``flow_change``: the largest of the relative changes of ``Q_p``, ``Q_n`` and ``Q_p -
      Q_n`` from the cycle before, each relative to its own size in this cycle, or to 1 % of
      the flow moved ``Q_p + Q_n`` where that is larger (a flow near zero has no relative
      change of its own); NaN for the first cycle, 0 where both cycles move nothing but
      round-off (:data:`ROUND_OFF_FLOW`);
    * ``shape_change``: the largest distance of a beam node at the end of the cycle from
      where it was at its start, in units of ``length`` [m].

    ``metrics``: :func:`cycle_metrics`; ``cycle_shapes`` (n_cycles + 1, ..., 2) [m]: the
    shapes at the beat boundaries, from the start."""
    qp, qn = metrics["Q_p"], metrics["Q_n"]
    n = qp.size
    flow = np.full(n, np.nan)
    floor = 0.01 * (qp + qn)
    for key_values in (qp, qn, qp - qn):
        change = np.abs(np.diff(key_values)) / np.maximum(np.abs(key_values[1:]), floor[1:])
        flow[1:] = np.fmax(flow[1:], change)
    still = metrics["at_round_off"]
    flow[1:][still[1:] & still[:-1]] = 0.0
    shapes = np.asarray(cycle_shapes)[: n + 1]
    moved = np.linalg.norm(np.diff(shapes, axis=0), axis=-1).reshape(shapes.shape[0] - 1, -1) if n else np.zeros((0, 1))
    return {"flow_change": flow, "shape_change": moved.max(axis=1) / length}


def periodic_cycles(changes: dict[str, NDArray], tolerance: float) -> NDArray:
    """Mask (n_cycles,) of the cycles that repeat the one before within ``tolerance``
    (:func:`periodicity`): flows and the end shape both."""
    return (changes["flow_change"] < tolerance) & (changes["shape_change"] < tolerance)


def results_dataset(case, recorder: Recorder, groups: dict, version: str, wall_time: float):
    """The results as an xarray Dataset (CF-style names and units)."""
    import xarray as xr

    t = np.asarray(recorder.t)
    q = np.asarray(recorder.flux)
    shapes = np.asarray(recorder.shapes)
    metrics = cycle_metrics(t, q, case.beat_period, case.geometry.length)
    changes = periodicity(metrics, recorder.cycle_shapes, case.geometry.length)
    ds = xr.Dataset(
        {
            "flux": ("time", q, {"long_name": "instantaneous flux int u_x dy (+x convention)", "units": "m2 s-1"}),
            "accumulated_flow": ("time", accumulated(t, q), {"long_name": "accumulated flow Q(t)", "units": "m2"}),
            "power": ("time", np.asarray(recorder.power),
                      {"long_name": "mechanical power into the fluid", "units": "W m-1"}),
            "field_power": ("time", np.asarray(recorder.field_power),
                            {"long_name": "rate of work of the loads on the beams (the magnetic couple)",
                             "units": "W m-1"}),
            "nodes": (("shape_time", "cilium", "node", "xy"), shapes,
                      {"long_name": "beam node positions", "units": "m"}),
            "tip_x": (("shape_time", "cilium"), shapes[:, :, -1, 0], {"units": "m"}),
            "tip_y": (("shape_time", "cilium"), shapes[:, :, -1, 1], {"units": "m"}),
            "Q_p": ("cycle", metrics["Q_p"],
                    {"long_name": "flow along the effective stroke per cycle", "units": "m2"}),
            "Q_n": ("cycle", metrics["Q_n"],
                    {"long_name": "flow against the effective stroke per cycle", "units": "m2"}),
            "net_flow": ("cycle", metrics["net_flow"], {"long_name": "(Q_p - Q_n) / (pi L^2 / 2)", "units": "1"}),
            "effectiveness": ("cycle", metrics["effectiveness"], {"units": "1"}),
            "flux_check": (("check_time", "method"), np.asarray(recorder.check_flux).reshape(-1, 3),
                           {"long_name": "flux at output times from the multipliers, the reconstructed field, "
                            "and the exact identity", "units": "m2 s-1"}),
            "net_flow_change": ("cycle", metrics["net_flow_change"],
                                {"long_name": "change of net_flow from the previous cycle", "units": "1"}),
            "flow_change": ("cycle", changes["flow_change"],
                            {"long_name": "largest relative change of Q_p, Q_n, Q_p - Q_n from the previous cycle",
                             "units": "1"}),
            **({} if recorder.last_cycle_states is None else {"cycle_states": (
                ("phase", "cilium", "node", "dof"), recorder.last_cycle_states,
                {"long_name": "beam configuration (x [m], y [m], angle [rad]) at evenly spaced times of the last "
                 "complete cycle, from its start"})}),
            "shape_change": ("cycle", changes["shape_change"],
                             {"long_name": "largest node distance between the cycle's end and start shapes / L",
                              "units": "1"}),
        },
        coords={
            "time": ("time", t, {"units": "s"}),
            "shape_time": ("shape_time", np.asarray(recorder.shape_t), {"units": "s"}),
            "cycle": ("cycle", np.arange(metrics["Q_p"].size)),
            "check_time": ("check_time", np.asarray(recorder.check_t), {"units": "s"}),
            "method": ("method", ["multipliers", "field", "identity"]),
        },
        attrs={
            "title": f"magcilia results: {case.name}",
            "code_version": version,
            "config_json": case.model_dump_json(),
            "sign_convention": SIGN_CONVENTION,
            "wall_time_s": wall_time,
            **{f"dimensionless_{k}": v for k, v in groups.items()},
        },
    )
    return ds, metrics


def write_results(out: Path, ds) -> Path:
    path = out / "results.nc"
    with atomic_path(path) as tmp:
        ds.to_netcdf(tmp)
    return path


def write_json(path: Path, data: dict) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2))
    return path


def save_checkpoint(path: Path, step: int, state, recorder: Recorder, config_json: str,
                    extra: dict | None = None) -> None:
    """State (with the state before it that a two-step scheme steps from, ``previous_*``,
    empty where there is none), step, recorded series and ``extra`` arrays (the adaptive
    step's) in one ``.npz``, written atomically."""
    before = state.previous
    previous = ({"previous_t": np.float64(before.t), "previous_q": before.q, "previous_v": before.v,
                 "previous_a": before.a} if before is not None else
                {k: np.zeros(0) for k in ("previous_t", "previous_q", "previous_v", "previous_a")})
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, step=step, t=state.t, q=state.q, v=state.v, a=state.a, config=config_json, **previous,
                     **(extra or {}), **recorder.arrays())


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: unreadable, incomplete, or of another shape."""


#: What every checkpoint holds (the adaptive step adds its own arrays).
CHECKPOINT_KEYS = ("step", "t", "q", "v", "a", "previous_t", "previous_q", "previous_v", "previous_a", "config",
                   "rec_t", "rec_flux", "rec_power", "rec_field_power",
                   "rec_shape_t", "rec_shapes", "rec_check_t", "rec_check_flux", "rec_cycle_shapes",
                   "rec_phase_index", "rec_phase_states", "rec_last_cycle_states")


def load_checkpoint(path: Path) -> dict:
    """The arrays of the checkpoint ``path``, read whole; :class:`CheckpointError`, naming
    the file, where it cannot be read (truncated, empty, not a checkpoint) or lacks an
    array (``FileNotFoundError`` where there is none)."""
    import zipfile

    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise
    except ValueError as err:
        if "allow_pickle" not in str(err):
            raise CheckpointError(f"the checkpoint {path} cannot be read ({err}): it is incomplete or not a "
                                  "checkpoint") from err
        raise CheckpointError(f"the checkpoint {path} holds Python objects, where a checkpoint holds plain arrays "
                              "only: it is not a magcilia checkpoint, and is not read") from err
    except (OSError, EOFError, KeyError, zipfile.BadZipFile) as err:
        raise CheckpointError(f"the checkpoint {path} cannot be read ({type(err).__name__}: {err}): it is "
                              "incomplete or not a checkpoint") from err
    missing = [k for k in CHECKPOINT_KEYS if k not in data]
    if missing:
        raise CheckpointError(f"the checkpoint {path} lacks {', '.join(missing)}: it is incomplete")
    return data


SNAPSHOT_DIR = "fields"


def snapshot_stem(t: float) -> str:
    """The time stamp of a snapshot file: ``<t>`` in ms to 10 ns, e.g. ``0002.50000ms``."""
    return f"{t * 1e3:010.5f}ms"


def snapshot_time(path: Path) -> float:
    """The time [s] of a snapshot file ``field_<ms>ms.vtu`` / ``beams_<ms>ms.vtu``."""
    return float(path.stem.split("_", 1)[1].removesuffix("ms")) * 1e-3


def write_snapshot(directory: Path, t: float, solution, q: NDArray) -> None:
    """A snapshot for ParaView at time ``t`` [s]: the velocity and pressure field
    ``solution`` (a :class:`~magcilia.fluid.ChannelSolution`) as ``field_<t>.vtu`` and the
    beam shapes ``q`` (n_cilia, n_nodes, 3) as polylines in ``beams_<t>.vtu``."""
    import meshio

    directory = Path(directory)
    stamp = snapshot_stem(t)
    solution.write(directory / f"field_{stamp}.vtu")
    n_cilia, nn = q.shape[:2]
    nodes = q[..., :2].reshape(-1, 2)
    first = (np.arange(n_cilia)[:, None] * nn + np.arange(nn - 1)[None, :]).ravel()
    beams = meshio.Mesh(np.column_stack([nodes, np.zeros(len(nodes))]), [("line", np.column_stack([first, first + 1]))])
    with atomic_path(directory / f"beams_{stamp}.vtu") as tmp:
        meshio.write(tmp, beams, file_format="vtu")


def write_collection(directory: Path) -> Path:
    """A ParaView collection ``fields.pvd`` listing the field snapshots with their times
    (ParaView opens it as one time series)."""
    rows = []
    for path in sorted(directory.glob("field_*.vtu")):
        rows.append(f'    <DataSet timestep="{snapshot_time(path):.9e}" file="{path.name}"/>')
    text = "\n".join(['<?xml version="1.0"?>', '<VTKFile type="Collection" version="0.1">', "  <Collection>",
                      *rows, "  </Collection>", "</VTKFile>", ""])
    target = directory / "fields.pvd"
    with atomic_path(target) as tmp:
        tmp.write_text(text)
    return target
