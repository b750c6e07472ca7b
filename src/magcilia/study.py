"""Parameter studies: a base case plus axes, run as independent cases on many cores or a cluster.

A sweep file (TOML) holds a base case (the layout of a case file, under ``[base]``, or
a path to a case file as ``base_file``) and axes over any case key, written dotted::

    name = "phase-and-spacing"
    base_file = "../cases/reference_in_phase.toml"   # optional, relative to this file
    [base.run]
    beats = 3
    [axes]
    "field.phase" = ["in-phase", "12/1", "6/1", "4/1", "12/5"]
    "geometry.spacing" = [167e-6, 250e-6, 500e-6]

The cases are the Cartesian product of the axes. Every case is validated before any
runs (a bad value stops the sweep with the case and key named). Each case runs in its
own directory ``cases/<id>`` with the single-run machinery (checkpoints, atomic files),
so a re-run skips finished cases and resumes interrupted ones; a failing case is
recorded with its error and does not stop the others. The cases run as tasks of a
``dask.distributed`` cluster: a local cluster of one single-threaded worker process per
core by default, or any running scheduler (``address``), e.g. a Slurm or PBS cluster
started with dask-jobqueue (see the sweep tutorial of the documentation).
"""

from __future__ import annotations

import itertools
import json
import logging
import math
import shutil
import time
import tomllib
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from ._atomic import atomic_path
from .config import Case, describe_validation_error
from .cost import case_info
from .resolution import DEFAULT_FACTORS, QUANTITIES, convergence_of, levels
from .summaries import METRICS, SweepCase, summary_value
from .warm_start import CILIA_KEYS, cilia_difference

STUDY_FILE, TABLE_FILE, CASES_DIR = "study.nc", "study.csv", "cases"
GREEN_CACHE_DIR = "green-cache"  # precomputed fluid Green's functions, shared by the cases


class ErrorBars(BaseModel):
    """``[error_bars]`` of a sweep file: the cases to run at more resolutions
    (:mod:`magcilia.converge`) and the refinement factors of their levels."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    cases: tuple[str, ...] | Literal["all"] = Field(..., description="case ids, or \"all\"")
    factors: tuple[float, ...] | None = Field(None, description="refinement factors (default: those of "
                                              "magcilia converge); checked by magcilia.converge.levels")


class SweepSpec(BaseModel):
    """A sweep file, validated: the base case (a dict in the case layout) and the axes."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = "sweep"
    base_file: str | None = None
    base: dict[str, Any] = Field(default_factory=dict)
    axes: dict[str, tuple[Any, ...]] = Field(..., description="dotted case key -> values")
    error_bars: ErrorBars | None = None
    warm_start: bool = Field(True, description="start each case with a phase lag from the beat of the sweep's "
                             "in-phase case that differs from it in field.phase alone (run.start_from)")
    warm_start_along: str | None = Field(None, description="an axis of numbers (e.g. \"geometry.spacing\"): each "
                                         "case not at its first value starts from the beat of the case at the value "
                                         "before it, the other values alike (run.start_from); the cases at its first "
                                         "value start as warm_start says")

    @field_validator("axes")
    @classmethod
    def _axes(cls, v):
        if not v:
            raise ValueError("give at least one axis, e.g. \"field.phase\" = [\"in-phase\", \"12/1\"]")
        for key, values in v.items():
            if len(key.split(".")) != 2:
                raise ValueError(f"{key!r} must be a dotted case key 'section.key', e.g. 'field.phase'")
            if not values:
                raise ValueError(f"{key!r} has no values")
            seen = [repr(x) for x in values]
            repeated = next((values[i] for i, x in enumerate(seen) if x in seen[:i]), None)
            if repeated is not None:
                raise ValueError(f"{key!r} gives the value {repeated!r} twice; each value once")
        return v

    @model_validator(mode="after")
    def _along(self):
        key = self.warm_start_along
        if key is None:
            return self
        if not self.warm_start:
            raise ValueError("warm_start_along needs warm_start = true")
        if key not in self.axes:
            raise ValueError(f"warm_start_along = {key!r} is not an axis of this sweep; its axes are {list(self.axes)}")
        if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in self.axes[key]):
            raise ValueError(f"warm_start_along = {key!r}: its values {list(self.axes[key])} must all be numbers")
        return self


def _merge(base: dict, overrides: dict) -> dict:
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in base.items()}
    for key, value in overrides.items():
        section, name = key.split(".")
        out.setdefault(section, {})
        out[section] = {**out[section], name: value}
    return out


def _slug(value: Any) -> str:
    """A value as it stands in a case id: a float by its shortest repr that reads back to
    it (``1e-06``, ``1000000.0``, ``1e20``), other values as text; characters other than
    letters, digits, ``.`` and ``-`` become ``-``."""
    text = repr(value).replace("+", "") if isinstance(value, float) else str(value)
    return "".join(c if c.isalnum() or c in ".-" else "-" for c in text)


def axis_dim(key: str) -> str:
    """Dimension name of an axis in ``study.nc``: the key's last part (``field.phase`` -> ``phase``)."""
    return key.split(".")[-1]


class Sweep:
    """The cases of a sweep file, all validated up front."""

    def __init__(self, spec: SweepSpec, root: Path = Path(".")) -> None:
        self.spec = spec
        base = {}
        if spec.base_file is not None:
            with open(root / spec.base_file, "rb") as fh:
                base = tomllib.load(fh)
        base = _merge_nested(base, spec.base)
        self.axes = {k: list(v) for k, v in spec.axes.items()}
        dims = [axis_dim(k) for k in self.axes]
        if len(set(dims)) != len(dims):
            raise ValueError(f"axes: two axes end in the same key name ({dims}); the dimensions must differ")
        self.cases: list[SweepCase] = []
        shape = [range(len(v)) for v in self.axes.values()]
        for index in itertools.product(*shape):
            values = tuple(self.axes[k][i] for k, i in zip(self.axes, index))
            overrides = dict(zip(self.axes, values))
            cid = "__".join(f"{axis_dim(k)}-{_slug(v)}" for k, v in overrides.items())
            same = next((c for c in self.cases if c.id == cid), None)
            if same is not None:
                raise ValueError(f"axes: the cases {dict(zip(self.axes, same.values))} and {overrides} would share the "
                                 f"directory cases/{cid}; give the values of an axis distinct text")
            data = _merge(base, overrides)
            data["name"] = f"{spec.name}:{cid}"
            try:
                case = Case(**data)
            except ValidationError as err:
                raise ValueError(f"sweep case {cid}:\n{describe_validation_error(err)}") from err
            self.cases.append(SweepCase(cid, index, values, case))
        self.levels = self._error_bar_levels(spec.error_bars)
        self.sources = self._beat_sources() if spec.warm_start else {}

    def _beat_sources(self) -> dict[str, str]:
        """Per case id, the id of the case whose beat it starts from (:mod:`magcilia.warm_start`),
        for the cases that set no ``run.start_from`` of their own: along ``warm_start_along``
        the case at the value before (the other values alike); else the sweep's in-phase
        case that differs from it in ``field.phase`` and ``material.remanent_phase`` alone.
        ``ValueError`` naming ``warm_start_along`` where its neighbours' cilia differ (a
        beat is passed on between cilia of one geometry and beam mesh only)."""
        def without_phase(case: Case) -> str:
            data = case.model_dump()
            data["field"].pop("phase")
            data["material"].pop("remanent_phase")
            data.pop("name")
            return json.dumps(data, sort_keys=True, default=list)

        in_phase = {without_phase(c.case): c.id for c in self.all_cases if c.case.unit_cell.n_cilia == 1
                    and c.case.unit_cell.phase_difference == 0.0 and c.case.unit_cell.magnet_offset == 0.0}
        sources = {c.id: in_phase[without_phase(c.case)] for c in self.all_cases
                   if c.case.run.start_from is None and c.id not in in_phase.values()
                   and without_phase(c.case) in in_phase}
        along = self.spec.warm_start_along
        if along is not None:
            axis = list(self.axes).index(along)
            by_index = {c.index: c for c in self.cases}
            for c in self.cases:
                if c.index[axis] == 0 or c.case.run.start_from is not None:
                    continue
                before = by_index[c.index[:axis] + (c.index[axis] - 1,) + c.index[axis + 1:]]
                difference = cilia_difference(before.case, c.case)
                if difference is not None:
                    raise ValueError(f"warm_start_along = {along!r}: the cases {before.id} and {c.id} have other "
                                     f"cilia ({difference}; {', '.join(CILIA_KEYS)} must agree for one to start "
                                     "from the other's beat)")
                sources[c.id] = before.id
        return sources

    def _error_bar_levels(self, spec: ErrorBars | None) -> dict[str, list[SweepCase]]:
        """Per case with error bars, its levels (the case itself at factor 1), ids ``<case>__<level>``."""

        if spec is None:
            return {}
        factors = spec.factors or DEFAULT_FACTORS
        ids = [c.id for c in self.cases]
        chosen = ids if spec.cases == "all" else list(spec.cases)
        unknown = [c for c in chosen if c not in ids]
        if unknown:
            raise ValueError(f"error_bars.cases: no case {unknown[0]!r} in this sweep; its cases are {ids}")
        out = {}
        for c in self.cases:
            if c.id in chosen:
                try:
                    found = levels(c.case, factors)
                except ValueError as err:
                    raise ValueError(f"error_bars of case {c.id}: {err}") from err
                own = c.case.numerics.beam_elements
                out[c.id] = [c if lv.case.numerics.beam_elements == own else
                             SweepCase(f"{c.id}__{lv.id}", c.index, c.values, lv.case) for lv in found]
        return out

    @property
    def all_cases(self) -> list[SweepCase]:
        """The cases and the extra levels of those with error bars, each once."""
        extra = [lv for group in self.levels.values() for lv in group if lv.id not in {c.id for c in self.cases}]
        return self.cases + extra

    @classmethod
    def load(cls, path: str | Path) -> Sweep:
        path = Path(path)
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
        try:
            spec = SweepSpec(**data)
        except ValidationError as err:
            raise ValueError(describe_validation_error(err, SweepSpec)) from err
        return cls(spec, path.parent)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(v) for v in self.axes.values())


def _merge_nested(a: dict, b: dict) -> dict:
    out = dict(a)
    for k, v in b.items():
        out[k] = _merge_nested(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


# --- running one case (in a worker process) --------------------------------------------------
def run_sweep_case(case_json: str, directory: str, green_cache: str | None = None) -> dict:
    """Run (or resume, or skip when finished) one case in ``directory``; never raises.
    ``green_cache``: the sweep's directory of precomputed fluid Green's functions.

    Returns the case's summary dict with ``status`` ``"ok"`` or ``"failed: <error>"``.
    Runs in a dask worker: imports here, arguments and result plain JSON-able data.
    """
    from .simulation import RunStopped, run_case

    case = Case.model_validate_json(case_json)
    out = Path(directory)
    summary_path = out / "summary.json"
    if summary_path.exists():
        done = json.loads(summary_path.read_text())
        if done.get("status") == "ok" and _finished_config(out, done) == case_json:
            return done
    from .recording import CheckpointError

    resume, restarted = _resumable(out, case_json)
    t0 = time.perf_counter()
    # the wall-time limit is the sweep's, checked for every case before any ran
    run = dict(progress=False, green_cache=green_cache, overwrite=True, max_hours=None)
    try:
        try:
            summary = run_case(case, out, resume=resume, **run)
        except CheckpointError as err:  # kept aside; the case starts again from rest
            restarted = _set_aside(out, err)
            summary = run_case(case, out, resume=False, **run)
        if case.run.figures:
            from .post.run_figures import plot_run

            plot_run(out / "results.nc")
    except RunStopped as err:
        summary = {"status": f"failed: {err}"}
    except Exception as err:  # noqa: BLE001 - a failing case is recorded, the others go on
        summary = {"status": f"failed: {type(err).__name__}: {err}"}
    summary.setdefault("wall_time_s", time.perf_counter() - t0)
    summary["config_json"] = case_json
    if restarted is not None:
        summary["restarted"] = restarted
    with atomic_path(summary_path) as tmp:
        tmp.write_text(json.dumps(summary, indent=2))
    return summary


def _finished_config(out: Path, summary: dict) -> str | None:
    """The case a finished run was made with (from its summary, or the results.nc of a run
    made by ``magcilia run``), as the JSON of the current :class:`Case` (keys added since
    take their defaults)."""
    text = summary.get("config_json")
    if text is None:
        import xarray as xr

        try:
            with xr.open_dataset(out / "results.nc") as ds:
                text = ds.attrs.get("config_json")
        except (OSError, ValueError):
            return None
    try:
        return Case.model_validate_json(text).model_dump_json()
    except (ValidationError, TypeError):
        return None


def _set_aside(out: Path, err: Exception) -> str:
    """Move an unusable checkpoint to ``checkpoint.npz.bad``; the reason, for the summary."""
    (out / "checkpoint.npz").replace(out / "checkpoint.npz.bad")
    return f"restarted from the beginning: {err} (kept as checkpoint.npz.bad)"


def _resumable(out: Path, case_json: str) -> tuple[bool, str | None]:
    """Whether the case in ``out`` resumes from its checkpoint (one of this case), and why
    it restarts where the checkpoint cannot be read (set aside as ``checkpoint.npz.bad``)."""
    from .recording import CheckpointError, load_checkpoint

    if not (out / "checkpoint.npz").exists():
        return False, None
    try:
        return str(load_checkpoint(out / "checkpoint.npz")["config"]) == case_json, None
    except CheckpointError as err:
        return False, _set_aside(out, err)


# --- the sweep on a dask cluster ---------------------------------------------------------------
def run_sweep(sweep: Sweep, out: str | Path, address: str | None = None, workers: int | None = None,
              progress: bool = True, green_cache: bool = True) -> Path:
    """Run every case of ``sweep`` into ``out/cases/<id>`` and write ``study.nc`` and ``study.csv``.

    The cases run as :func:`run_cases` runs them. Returns the path of ``study.nc``.
    """
    out = Path(out)
    (out / CASES_DIR).mkdir(parents=True, exist_ok=True)
    with atomic_path(out / "sweep.json") as tmp:
        tmp.write_text(json.dumps(sweep.spec.model_dump(), indent=2, default=list))
    results = run_cases(sweep.all_cases, out, address, workers, progress, green_cache, sweep.sources)
    return write_study(sweep, out, results)


def run_cases(cases: list[SweepCase], out: str | Path, address: str | None = None, workers: int | None = None,
              progress: bool = True, green_cache: bool = True,
              sources: dict[str, str] | None = None) -> dict[str, dict]:
    """Run ``cases`` into ``out/cases/<id>`` as tasks of a dask cluster; their summaries by id.

    ``address``: a running dask scheduler (``tcp://host:8786``); otherwise a local cluster
    of ``workers`` single-threaded processes (default: one per core). ``green_cache``: keep
    each channel's precomputed fluid Green's function in ``out/green-cache`` for the other
    cases with the same channel (same cilia per cell and spacing, mesh, viscosity); the
    directory is removed once every case has finished ok, and kept for the re-run
    otherwise. A case that fails is recorded with its error; the others go on.
    ``sources``: per case id, the id of a case whose beat it starts from
    (``run.start_from``, :attr:`Sweep.sources`): it is submitted when that case has
    finished, from rest where that case failed or completed no beat.
    """
    from distributed import Client, as_completed

    out = Path(out)
    (out / CASES_DIR).mkdir(parents=True, exist_ok=True)
    cluster = None
    if address is None:
        cluster = local_cluster(workers)
        client = Client(cluster)
    else:
        client = Client(address)
    results: dict[str, dict] = {}
    cache = str(out / GREEN_CACHE_DIR) if green_cache else None
    sources = sources or {}
    waiting: dict[str, list[SweepCase]] = {}
    for c in cases:
        if c.id in sources:
            waiting.setdefault(sources[c.id], []).append(c)

    def submit(c: SweepCase, cost: int, source: str | None = None):
        case = c.case
        done = results.get(source, {}) if source is not None else {}
        if done.get("status") == "ok" and (done.get("cycles_completed") or 0) >= 1:  # it has a beat to give
            case = case.model_copy(update={"run": case.run.model_copy(
                update={"start_from": str(out / CASES_DIR / source)})})
        return client.submit(run_sweep_case, case.model_dump_json(), str(out / CASES_DIR / c.id), cache,
                             key=f"magcilia-{c.id}", pure=False, priority=cost)

    try:
        ordered = longest_first(cases)
        costs = {c.id: cost for c, cost in ordered}
        futures = {submit(c, cost): c.id for c, cost in ordered if c.id not in sources}
        pending = as_completed(futures)
        with _CaseProgress(progress, len(cases)) as bar:
            for future in pending:
                cid = futures[future]
                try:
                    results[cid] = future.result()
                except Exception as err:  # noqa: BLE001 - e.g. a worker killed: recorded, resumable
                    results[cid] = {"status": f"failed: {type(err).__name__}: {err}"}
                bar.update(results[cid])
                for c in waiting.pop(cid, []):  # the cases that start from this one's beat
                    follower = submit(c, costs[c.id], cid)
                    futures[follower] = c.id
                    pending.add(follower)
    finally:
        _close_quietly(client, cluster)
    if cache is not None and all(r.get("status") == "ok" for r in results.values()):
        shutil.rmtree(cache, ignore_errors=True)  # ~0.18 GB a cilium of a cell: kept only for a retry
    return results


def _close_quietly(client, cluster) -> None:
    """Close the client and the local cluster. After Ctrl-C they may already be half
    closed, and closing raises (``ConnectionPool is closed``): that hides nothing the user
    needs (the finished cases are on disk), so it is not shown."""
    import contextlib

    with contextlib.suppress(Exception):
        client.close()
    if cluster is not None:
        with contextlib.suppress(Exception):
            cluster.close()


class _CaseProgress:
    """Progress over cases: done / failed / running, and an estimate of the time left."""

    def __init__(self, enabled: bool, total: int) -> None:
        self.enabled, self.total, self.ok, self.failed = enabled, total, 0, 0

    def __enter__(self):
        if self.enabled:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

            self.bar = Progress(TextColumn("cases"), BarColumn(), MofNCompleteColumn(),
                                TextColumn("{task.description}"), TimeRemainingColumn())
            self.bar.__enter__()
            self.task = self.bar.add_task(self._text(), total=self.total)
        return self

    def _text(self) -> str:
        return f"ok {self.ok}, failed {self.failed}, running/queued {self.total - self.ok - self.failed}"

    def update(self, summary: dict) -> None:
        if summary.get("status") == "ok":
            self.ok += 1
        else:
            self.failed += 1
        if self.enabled:
            self.bar.update(self.task, advance=1, description=self._text())

    def __exit__(self, *exc):
        if self.enabled:
            self.bar.__exit__(*exc)
        return False


# --- the combined dataset ------------------------------------------------------------------------
def study_dataset(sweep: Sweep, results: dict[str, dict]):
    """The per-case table as an xarray Dataset with one dimension per axis."""
    import xarray as xr

    dims = [axis_dim(k) for k in sweep.axes]
    shape = sweep.shape
    data = {name: np.full(shape, np.nan) for name in METRICS}
    wave = np.full(shape, np.nan)
    dphi = np.full(shape, np.nan)
    dalpha = np.full(shape, np.nan)
    kind = np.full(shape, "", dtype=object)
    status = np.full(shape, "not run", dtype=object)
    n_cilia = np.zeros(shape, dtype=int)
    case_id = np.full(shape, "", dtype=object)
    for c in sweep.cases:
        case_id[c.index] = c.id
        r = results.get(c.id, {})
        for name, (key, _, _) in METRICS.items():
            value = summary_value(r, key)
            data[name][c.index] = np.nan if value is None else float(value)
        velocity, wave_kind = c.case.wave()
        wave[c.index], kind[c.index] = velocity, wave_kind
        dphi[c.index] = c.case.unit_cell.phase_difference
        dalpha[c.index] = c.case.unit_cell.magnet_offset
        n_cilia[c.index] = c.case.unit_cell.n_cilia
        status[c.index] = r.get("status", "not run")
    variables = {name: (dims, data[name], {"long_name": text, "units": units})
                 for name, (_, text, units) in METRICS.items()}
    variables.update(_error_bar_variables(sweep, results, dims))
    variables.update({
        "phase_difference": (dims, dphi, {"long_name": "phase difference between neighbours", "units": "rad"}),
        "magnet_offset": (dims, dalpha, {"long_name": "turn of the remanent magnetization between neighbours",
                                         "units": "rad"}),
        "wave_velocity": (dims, wave, {"long_name": "metachronal wave velocity (+x positive)", "units": "cilia s-1"}),
        "wave_type": (dims, kind.astype(str), {"long_name": "AM, SM, standing or in-phase"}),
        "n_cilia": (dims, n_cilia, {"long_name": "cilia in the periodic cell"}),
        "status": (dims, status.astype(str)),
        "case_id": (dims, case_id.astype(str), {"long_name": f"the case's directory under {CASES_DIR}/"}),
    })
    coords = {axis_dim(k): (axis_dim(k), [v if isinstance(v, (int, float, str)) else str(v) for v in values],
                            {"long_name": k})  # list values (e.g. fluid_elements) as text
              for k, values in sweep.axes.items()}
    ds = xr.Dataset(variables, coords=coords, attrs={
        "title": f"magcilia study: {sweep.spec.name}",
        "sweep_json": json.dumps(sweep.spec.model_dump(), default=list),
        "base_length_m": sweep.cases[0].case.geometry.length,
    })
    length = sweep.cases[0].case.geometry.length
    if "spacing" in coords:
        ds = ds.assign_coords(a_over_L=("spacing", np.asarray(sweep.axes["geometry.spacing"], float) / length))
    elif "geometry.length" not in sweep.axes:  # one spacing for all cases: a scalar coordinate
        ds = ds.assign_coords(a_over_L=sweep.cases[0].case.geometry.spacing / length)
    return ds


def _error_bar_variables(sweep: Sweep, results: dict[str, dict], dims: list[str]) -> dict:
    """``<q>_extrapolated``, ``<q>_band`` and ``<q>_error_bound`` of the cases with error bars
    (NaN elsewhere, and where a level did not finish)."""

    if not sweep.levels:
        return {}
    kinds = {"extrapolated": ("extrapolated", "extrapolated to h -> 0 (magcilia converge)"),
             "band": ("band", "half-width of the band on the extrapolated value"),
             "error_bound": ("case_error_bound", "bound of the case's relative discretisation error")}
    fields = {(q, kind): np.full(sweep.shape, np.nan) for q in QUANTITIES for kind in kinds}
    by_id = {c.id: c for c in sweep.cases}
    for cid, group in sweep.levels.items():
        try:
            result = convergence_of(by_id[cid].case, group, results)
        except RuntimeError:
            continue  # a level did not finish: no error bar for this case yet
        for row in result.rows():
            for kind, (key, _) in kinds.items():
                fields[row["quantity"], kind][by_id[cid].index] = row[key]
    return {f"{q}_{kind}": (dims, v, {"long_name": f"{q}: {kinds[kind][1]}"}) for (q, kind), v in fields.items()}


def write_study(sweep: Sweep, out: Path, results: dict[str, dict]) -> Path:
    """``study.nc`` and ``study.csv`` (one row per case), both written atomically."""
    ds = study_dataset(sweep, results)
    path = out / STUDY_FILE
    with atomic_path(path) as tmp:
        ds.to_netcdf(tmp)
    table = ds.to_dataframe().reset_index()
    with atomic_path(out / TABLE_FILE) as tmp:
        table.to_csv(tmp, index=False, float_format="%.6g")
    return path


def collect_results(sweep: Sweep, out: str | Path) -> dict[str, dict]:
    """Summaries already on disk under ``out/cases`` (for re-writing the table without running)."""
    results = {}
    for c in sweep.all_cases:
        p = Path(out) / CASES_DIR / c.id / "summary.json"
        if p.exists():
            results[c.id] = json.loads(p.read_text())
    return results


def local_cluster(workers: int | None = None):
    """A dask ``LocalCluster`` of ``workers`` single-threaded worker processes (default: one
    per core), with glibc's default memory allocation in the workers.

    dask's nanny starts workers with ``MALLOC_TRIM_THRESHOLD_=65536``, which also freezes
    glibc's mmap threshold at 128 KiB: every temporary array above that (a step makes many)
    is then mapped and unmapped afresh, which made a six-cilium case 1.6 times slower. The
    workers here start without it: it is left out of the nanny's environment and, while
    they spawn, out of this process's (where an earlier nanny of the same process leaves
    it behind). The dashboard listens on the loopback interface only.
    """
    import os

    import dask
    from distributed import LocalCluster

    n = workers or os.cpu_count() or 1
    inherited = os.environ.pop("MALLOC_TRIM_THRESHOLD_", None)
    try:
        with dask.config.set({"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}):
            return LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address="127.0.0.1:0",
                                silence_logs=logging.WARNING)
    finally:
        if inherited is not None:
            os.environ["MALLOC_TRIM_THRESHOLD_"] = inherited


def longest_first(cases) -> list[tuple]:
    """``(case, estimated seconds)`` in the order a sweep submits them: longest first, as
    dask runs higher priorities first, so that the longest cases are not the last ones
    left, each on one worker while the others idle."""
    costs = [(c, int(case_info(c.case)["estimated_wall_time_s"])) for c in cases]
    return sorted(costs, key=lambda pair: -pair[1])


def estimate_cost(sweep: Sweep) -> tuple[float, int]:
    """Sum of the cases' estimated wall times [s] and their number (``magcilia info``'s estimate)."""
    cases = sweep.all_cases
    return math.fsum(case_info(c.case)["estimated_wall_time_s"] for c in cases), len(cases)
