"""Recording a run: time series, cycle metrics, checkpoints, field snapshots and result
files, all written atomically (a crash never leaves a half-written file).

Sign convention: the flux ``q(t)`` is reported in the +x convention. The effective
stroke of the reference set-up (counter-clockwise field, cilium resting along +x) is
towards -x, so ``Q_p = int max(-q, 0) dt`` (flow in the direction of the effective
stroke) and ``Q_n = int max(q, 0) dt`` per beat cycle; the net area flow per cycle is
``(Q_p - Q_n) / (pi L^2 / 2)`` and the effectiveness ``(Q_p - Q_n) / (Q_p + Q_n)``.
"""

from __future__ import annotations

import bisect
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
        #: under way (``phase_states``, by phase index) and of the last complete one, and their
        #: rates (the same layout, [m/s, rad/s]: ``phase_rates``, ``last_cycle_rates``)
        self.phase_states: dict[int, NDArray] = {}
        self.phase_rates: dict[int, NDArray] = {}
        self.last_cycle_states: NDArray | None = None
        self.last_cycle_rates: NDArray | None = None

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

    def record_phases(self, t0: float, q0: NDArray, v0: NDArray, t1: float, q1: NDArray, v1: NDArray,
                      beat_period: float) -> bool:
        """Keep the configuration and its rate at each of the :data:`PHASES` evenly spaced
        times of a beat in ``(t0, t1]`` [s] (and at ``t0 = 0``), linearly interpolated
        between the states ``q0``, ``v0`` at ``t0`` and ``q1``, ``v1`` at ``t1`` (n_cilia,
        n_nodes, 3 each); the samples of a cycle become :attr:`last_cycle_states` and
        :attr:`last_cycle_rates` when the next cycle's first one is taken, and the shape at
        every beat boundary joins :attr:`cycle_shapes`. Second order in the step, and the
        same whatever the steps' sizes; whether a sample was taken."""
        h = beat_period / PHASES
        first = 0 if t0 == 0.0 and not self.phase_states and self.last_cycle_states is None else \
            int(np.floor(t0 / h * (1 + 1e-12) + 1e-9)) + 1
        last = int(np.floor(t1 / h * (1 + 1e-12) + 1e-9))
        for j in range(first, last + 1):
            w = 1.0 if t1 == t0 else min(max((j * h - t0) / (t1 - t0), 0.0), 1.0)
            sample = (1.0 - w) * q0 + w * q1
            if j % PHASES == 0:
                self.cycle_shapes.append(sample[..., :2])
                if j > 0:
                    self.last_cycle_states = np.array([self.phase_states[k] for k in range(PHASES)])
                    self.last_cycle_rates = np.array([self.phase_rates[k] for k in range(PHASES)])
                    self.phase_states, self.phase_rates = {}, {}
            self.phase_states[j % PHASES] = sample
            self.phase_rates[j % PHASES] = (1.0 - w) * v0 + w * v1
        return last >= first

    def last_beat(self, beat_period: float, length: float) -> dict | None:
        """:func:`last_beat` of the beat that ends at the latest phase sample (``end`` [s]
        added; None before a whole beat)."""
        k = self.latest_sample
        if k < PHASES:
            return None
        end = k * beat_period / PHASES
        first = max(bisect.bisect_left(self.t, end - 2 * beat_period) - 1, 0)  # the two beats' steps alone
        return {"end": end, **last_beat(np.asarray(self.t[first:]), np.asarray(self.flux[first:]), end,
                                        self.beat_apart(), beat_period, length)}

    @property
    def latest_sample(self) -> int:
        """The index ``k`` of the latest phase sample, at ``k t_beat / PHASES`` (-1: none)."""
        if not self.phase_states:
            return -1
        return PHASES * (len(self.cycle_shapes) - 1) + max(self.phase_states)

    def beat_apart(self) -> tuple[NDArray, NDArray] | None:
        """The configurations (n_cilia, n_nodes, 3) at the latest phase sample and a beat
        before it; None before the second beat."""
        k = self.latest_sample
        if k < PHASES:
            return None
        return self.phase_states[k % PHASES], self.last_cycle_states[k % PHASES]

    def latest_beat(self) -> tuple[NDArray, NDArray] | None:
        """The configurations and their rates (PHASES, n_cilia, n_nodes, 3 each) at the
        :data:`PHASES` phases of the beat, each the latest sample at its phase: the beat
        that ends at the latest sample (the start of another run); None before every phase
        has been sampled."""
        if self.latest_sample < PHASES - 1:
            return None
        def by_phase(now, last):
            return np.array([now[j] if j in now else last[j] for j in range(PHASES)])
        return (by_phase(self.phase_states, self.last_cycle_states),
                by_phase(self.phase_rates, self.last_cycle_rates))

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
            "rec_phase_rates": np.array([self.phase_rates[k] for k in sorted(self.phase_rates)]),
            "rec_last_cycle_states": np.zeros(0) if self.last_cycle_states is None else self.last_cycle_states,
            "rec_last_cycle_rates": np.zeros(0) if self.last_cycle_rates is None else self.last_cycle_rates,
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
        r.phase_rates = {int(k): v for k, v in zip(data["rec_phase_index"], data["rec_phase_rates"])}
        last, rates = data["rec_last_cycle_states"], data["rec_last_cycle_rates"]
        r.last_cycle_states = None if last.size == 0 else last
        r.last_cycle_rates = None if rates.size == 0 else rates
        return r


def accumulated(t: NDArray, q: NDArray) -> NDArray:
    """``Q(t) = int_0^t q dt`` by the trapezoidal rule [m^2]."""
    return np.concatenate([[0.0], np.cumsum(0.5 * (q[1:] + q[:-1]) * np.diff(t))])


#: A cycle whose flows ``Q_p + Q_n`` stay below this fraction of ``pi L^2 / 2`` moves nothing
#: but round-off (no field: about 1e-13; a field of 0.1 mT, Mn = 2e-4: about 1e-7): its net
#: flow and effectiveness are undefined (NaN; null in ``summary.json``, with a warning).
ROUND_OFF_FLOW = 1e-10


def beat_flows(t: NDArray, q: NDArray, starts: NDArray, beat_period: float) -> tuple[NDArray, NDArray]:
    """``Q_p``, ``Q_n`` [m^2] of the beats ``(s, s + t_beat)`` for each start ``s`` in
    ``starts`` [s]: the trapezoidal rule over the per-step flux ``q`` [m^2/s] at the times
    ``t``, linearly interpolated at the beat's two ends (where no step ends; the steps land
    on the beat boundaries, so a cycle's ends are steps)."""
    starts = np.atleast_1d(np.asarray(starts, dtype=float))
    qp, qn = np.zeros(starts.size), np.zeros(starts.size)
    for k, a in enumerate(starts):
        b = a + beat_period
        inside = (t > a * (1 + 1e-12) + 1e-15) & (t < b * (1 - 1e-12) - 1e-15)
        tt = np.concatenate([[a], t[inside], [b]])
        qq = np.concatenate([[np.interp(a, t, q)], q[inside], [np.interp(b, t, q)]])
        qp[k] = np.trapezoid(np.maximum(-qq, 0.0), tt)
        qn[k] = np.trapezoid(np.maximum(qq, 0.0), tt)
    return qp, qn


def flow_metrics(qp: NDArray, qn: NDArray, length: float) -> dict[str, NDArray]:
    """From the flows ``Q_p``, ``Q_n`` [m^2] of beats: the normalised net flow ``(Q_p - Q_n) /
    (pi L^2 / 2)`` and the effectiveness ``(Q_p - Q_n) / (Q_p + Q_n)``, NaN for a beat whose
    flows are at round-off (``at_round_off``, :data:`ROUND_OFF_FLOW`)."""
    scale = np.pi * length**2 / 2
    round_off = (qp + qn) < ROUND_OFF_FLOW * scale
    net = np.where(round_off, np.nan, (qp - qn) / scale)
    with np.errstate(invalid="ignore", divide="ignore"):
        eff = np.where(round_off, np.nan, (qp - qn) / (qp + qn))
    return {"Q_p": qp, "Q_n": qn, "net_flow": net, "effectiveness": eff, "at_round_off": round_off}


def cycle_metrics(t: NDArray, q: NDArray, beat_period: float, length: float) -> dict[str, NDArray]:
    """Per complete beat cycle ``(k t_beat, (k + 1) t_beat)``: :func:`flow_metrics` of its
    :func:`beat_flows`, and the change of the net flow from the previous cycle."""
    n = int(np.floor(t[-1] / beat_period + 1e-9))
    metrics = flow_metrics(*beat_flows(t, q, beat_period * np.arange(n), beat_period), length)
    metrics["net_flow_change"] = np.concatenate([[np.nan], np.diff(metrics["net_flow"])]) if n else np.zeros(0)
    return metrics


def flow_changes(qp: NDArray, qn: NDArray, at_round_off: NDArray) -> NDArray:
    """How far the flows of each beat of a sequence are from those of the beat before: the
    largest of the relative changes of ``Q_p``, ``Q_n`` and ``Q_p - Q_n``, each relative to
    its own size in this beat, or to 1 % of the flow moved ``Q_p + Q_n`` where that is
    larger (a flow near zero has no relative change of its own); NaN for the first beat, 0
    where both beats move nothing but round-off (:data:`ROUND_OFF_FLOW`)."""
    flow = np.full(qp.size, np.nan)
    floor = 0.01 * (qp + qn)
    for values in (qp, qn, qp - qn):
        change = np.abs(np.diff(values)) / np.maximum(np.abs(values[1:]), floor[1:])
        flow[1:] = np.fmax(flow[1:], change)
    flow[1:][at_round_off[1:] & at_round_off[:-1]] = 0.0
    return flow


def shape_distance(a: NDArray, b: NDArray, length: float) -> float:
    """The largest distance between the nodes of two shapes (..., 2) [m], in units of ``length``."""
    return float(np.linalg.norm(np.asarray(a)[..., :2] - np.asarray(b)[..., :2], axis=-1).max() / length)


def periodicity(metrics: dict[str, NDArray], cycle_shapes: NDArray, length: float) -> dict[str, NDArray]:
    """How far each complete cycle is from repeating the one before, (n_cycles,) each:
    ``flow_change`` (:func:`flow_changes`) and ``shape_change``, the largest distance of a
    beam node at the end of the cycle from where it was at its start, in units of
    ``length`` [m]. ``metrics``: :func:`cycle_metrics`; ``cycle_shapes`` (n_cycles + 1, ...,
    2) [m]: the shapes at the beat boundaries, from the start."""
    n = metrics["Q_p"].size
    shapes = np.asarray(cycle_shapes)[: n + 1]
    return {"flow_change": flow_changes(metrics["Q_p"], metrics["Q_n"], metrics["at_round_off"]),
            "shape_change": np.array([shape_distance(shapes[k + 1], shapes[k], length) for k in range(n)])}


def last_beat(t: NDArray, q: NDArray, end: float, shapes: tuple[NDArray, NDArray] | None, beat_period: float,
              length: float) -> dict:
    """The beat ``(end - t_beat, end)`` [s] of a run: its :func:`flow_metrics` (scalars),
    and how far it is from repeating the beat before it (``flow_change``,
    :func:`flow_changes`, and ``shape_change``, :func:`shape_distance` of the ``shapes`` at
    ``end`` and a beat before; None where the run has no beat before it, or no shapes)."""
    two = end >= 2 * beat_period * (1 - 1e-12)
    starts = [end - 2 * beat_period, end - beat_period] if two else [end - beat_period]
    metrics = flow_metrics(*beat_flows(t, q, starts, beat_period), length)
    out = {key: value[-1].item() for key, value in metrics.items()}
    out["flow_change"] = float(flow_changes(metrics["Q_p"], metrics["Q_n"], metrics["at_round_off"])[-1]) \
        if two else None
    out["shape_change"] = shape_distance(*shapes, length) if two and shapes is not None else None
    return out


def results_dataset(case, recorder: Recorder, groups: dict, version: str, wall_time: float):
    """The results as an xarray Dataset (CF-style names and units)."""
    import xarray as xr

    t = np.asarray(recorder.t)
    q = np.asarray(recorder.flux)
    shapes = np.asarray(recorder.shapes)
    metrics = cycle_metrics(t, q, case.beat_period, case.geometry.length)
    changes = periodicity(metrics, recorder.cycle_shapes, case.geometry.length)
    beat = recorder.latest_beat()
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
            **({} if beat is None else {
                "cycle_states": (("phase", "cilium", "node", "dof"), beat[0],
                                 {"long_name": "beam configuration (x [m], y [m], angle [rad]) at evenly spaced phases "
                                  "of the beat, each the latest sample at its phase: the beat that ends at the "
                                  "latest sample"}),
                "cycle_rates": (("phase", "cilium", "node", "dof"), beat[1],
                                {"long_name": "rate of cycle_states (dx/dt [m/s], dy/dt [m/s], d angle/dt [rad/s])"})}),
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
                   "rec_phase_index", "rec_phase_states", "rec_phase_rates", "rec_last_cycle_states",
                   "rec_last_cycle_rates")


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
