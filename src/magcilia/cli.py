"""The ``magcilia`` command line (typer). Each command is a thin layer over the package API."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import typer
from rich.console import Console
from rich.markup import escape

from . import __version__

# rich_markup_mode=None: the units in brackets ([m], [T], [degrees]) are text, not rich markup
app = typer.Typer(help="Magnetic artificial cilia pumping fluid in a periodic microchannel.", no_args_is_help=True,
                  rich_markup_mode=None)
# Piped into a log, rich would wrap and cut at 80 columns: lines and tables keep their width there.
console = Console(width=None, soft_wrap=False) if sys.stdout.isatty() else Console(width=240, soft_wrap=True)

#: Exit codes: 2 input refused before any work, 3 a computation that could not finish (a run
#: that diverged, a static path lost), 4 a file that could not be written, 1 a sweep or
#: converge with failed cases, 130 Ctrl-C, 143 SIGTERM.
REFUSED, NOT_FINISHED, NOT_WRITTEN, INTERRUPTED, TERMINATED = 2, 3, 4, 130, 143


def _refuse(message: str, err: BaseException | None = None, code: int = REFUSED):
    """Print ``error: message`` (escaped: not markup) and exit with ``code``."""
    console.print(f"[red]error:[/red] {escape(message)}")
    raise typer.Exit(code) from err


def _finite(name: str, low: float | None = None, high: float | None = None):
    """A typer callback refusing a NaN or infinite float option, or one outside ``[low, high]``,
    naming it and the range."""
    def check(value):
        if value is None:
            return value
        if not math.isfinite(value) or (low is not None and value < low) or (high is not None and value > high):
            bound = ("" if low is None and high is None else f" in [{'-inf' if low is None else f'{low:g}'}, "
                     f"{'inf' if high is None else f'{high:g}'}]")
            raise typer.BadParameter(f"{name} must be a finite number{bound}, got {value}")
        return value
    return check


def _check_output_file(path: Path, option: str) -> None:
    """Refuse, before any work, a file ``path`` whose directory cannot be created or written."""
    _check_output_directory(path.parent, f"{option} {path}: its directory")
    if path.is_dir():
        _refuse(f"{option} {path} is a directory; give a file name")


def _version(value: bool) -> None:
    if value:
        console.print(f"magcilia {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version."),
) -> None:
    """magcilia: simulate metachronal magnetic cilia and the flow they pump."""


@app.command()
def static(
    config: Path | None = typer.Argument(None, help="Case TOML file (default: the reference in-phase case): its "
                                         "geometry, material (remanent magnetization included), beam elements, "
                                         "magnetization model and clamp height."),
    angle: float = typer.Option(45.0, callback=_finite("--angle"), help="Field angle from +x [degrees]."),
    field: float | None = typer.Option(None, callback=_finite("--field", 0.0), help="Field strength B0 [T] "
                                       "(default: the case's field peak)."),
    clamp_angle: float = typer.Option(0.0, callback=_finite("--clamp-angle"), help="Clamp angle from +x [degrees]."),
    wall: bool = typer.Option(True, help="Clamp the cilium above a wall that no node goes below (as in a run)."),
    as_json: bool = typer.Option(False, "--json", help="Print tip x, y [m], tip angle [rad], the nodes on the wall "
                                 "and whether the shape was reached continuously, as JSON."),
    plot: Path | None = typer.Option(None, help="Save a plot of the shape to this PNG/PDF file."),
) -> None:
    """Equilibrium of one cilium in a uniform field, no fluid.

    The field grows from zero and the shape is followed from the straight one; where it
    snaps, the shape beyond is found and said to be so."""
    import numpy as np

    from .beam import ContactError
    from .statics import static_shape_of_case

    case = _load(config)
    if plot is not None:
        _check_output_file(plot, "--plot")
    try:
        shape = static_shape_of_case(case, np.deg2rad(angle), field, clamp_angle=np.deg2rad(clamp_angle), wall=wall)
    except ValueError as err:
        _refuse(str(err), err)
    except ContactError as err:
        _refuse(f"no equilibrium found on the path from the straight shape: {err}. The shape snaps or folds "
                "there; a weaker --field, another --angle, or more numerics.beam_elements may pass it", err,
                NOT_FINISHED)
    d = shape.as_dict()
    if as_json:
        print(json.dumps(d))
    else:
        console.print(
            f"tip at x = {d['tip_x_m']:.6e} m, y = {d['tip_y_m']:.6e} m, tip angle = {d['tip_angle_rad']:.6f} rad"
            + (f"; {shape.nodes_on_wall} nodes lie on the wall" if shape.nodes_on_wall else "")
        )
    if shape.snapped_at is not None:
        console.print(escape(f"the shape snapped at {shape.snapped_at:.4f} of the field: the equilibrium found is "
                             "beyond the snap, not the one reached continuously from the straight shape"),
                      style="bold yellow")
    if plot is not None:
        from .post.run_figures import plot_static_shape

        B0 = case.field_peak if field is None else field
        plot_static_shape(shape, B0, np.deg2rad(angle), case.geometry.length, plot)


def _check_output_directory(out: Path, option: str = "--out") -> None:
    """Refuse, before any work, an output directory that cannot be created or written."""
    import tempfile

    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=out, prefix=".magcilia-write-test-"):
            pass
    except OSError as err:
        _refuse(f"{option} {out} cannot be written: {err.strerror or err}", err)


def _load(config: Path | None):
    from pydantic import ValidationError

    from .config import describe_validation_error, load_case

    try:
        return load_case(config)
    except ValidationError as err:
        console.print(f"[red]invalid case[/red] {escape(str(config or '(defaults)'))}:\n"
                      f"{escape(describe_validation_error(err))}")
        raise typer.Exit(2) from err
    except RecursionError as err:
        console.print(f"[red]invalid case[/red] {escape(str(config))}: its tables or arrays are nested too deeply "
                      "to read")
        raise typer.Exit(2) from err
    except (ValueError, OSError) as err:
        console.print(f"[red]invalid case[/red] {escape(str(config))}: {escape(str(err))}")
        raise typer.Exit(2) from err


@app.command()
def info(config: Path | None = typer.Argument(None, help="Case TOML file (default: the reference in-phase case).")):
    """A case's groups, cell, wave and cost, without running it."""
    from .cost import case_info, format_info

    console.print(escape(format_info(case_info(_load(config)))))


@app.command()
def run(
    config: Path | None = typer.Argument(None, help="Case TOML file (default: the reference in-phase case)."),
    out: Path = typer.Option(Path("out/run"), help="Output directory."),
    resume: Path | None = typer.Option(None, "--resume", help="Continue the interrupted run in this directory "
                                       "(its case is read from the checkpoint; CONFIG, if given, must match)."),
    progress: bool = typer.Option(True, help="Show a progress bar."),
    green_cache: Path | None = typer.Option(None, help="Directory to keep the fluid's precomputed Green's "
                                            "function in, and load it from for a case with the same channel."),
    max_memory: float | None = typer.Option(None, callback=_finite("--max-memory", 0.0),
                                            help="Memory [GiB] the run may take (default: what is available now); "
                                            "a case estimated to need more is refused."),
    max_hours: float = typer.Option(24.0, callback=_finite("--max-hours", 0.0),
                                    help="Wall time [h] the run may take; a case estimated to take longer is "
                                    "refused."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace the files of an earlier run in --out "
                                   "(results, summary, checkpoint, figures, fields); nothing else there is touched."),
) -> None:
    """Run one case: results.nc, summary.json and figures in --out.

    Checkpoints are written as it goes; --resume continues an interrupted run."""
    from pydantic import ValidationError

    from .config import Case
    from .cost import case_info, format_info
    from .recording import CheckpointError, load_checkpoint
    from .rundir import CHECKPOINT
    from .simulation import Interrupted, RunStopped, Terminated, run_case

    if resume is not None:
        out = resume
        if config is None:
            try:
                case = Case.model_validate_json(str(load_checkpoint(resume / CHECKPOINT)["config"]))
            except FileNotFoundError as err:
                _refuse(f"--resume: no checkpoint in {resume}", err)
            except (CheckpointError, ValidationError) as err:
                _refuse(f"--resume: {err}", err)
        else:
            case = _load(config)
    else:
        case = _load(config)
    _check_output_directory(out)
    if green_cache is not None:
        _check_output_directory(green_cache, "--green-cache")
    console.print(escape(format_info(case_info(case))))
    stopped = None
    try:
        summary = run_case(case, out, resume=resume is not None, progress=progress, green_cache=green_cache,
                           max_memory_gib=max_memory, overwrite=overwrite, max_hours=max_hours)
    except RunStopped as err:
        stopped = err
    except (Terminated, Interrupted) as err:
        how, code = ("terminated", TERMINATED) if isinstance(err, Terminated) else ("interrupted", INTERRUPTED)
        if err.checkpoint is None:
            console.print(f"[red]{how}[/red] before the first step: nothing was computed, and there is no checkpoint")
        else:
            console.print(f"[red]{how}:[/red] a checkpoint is in {escape(str(out))}; continue with magcilia run "
                          f"--resume {escape(str(out))}")
        raise typer.Exit(code) from None
    except (ValueError, CheckpointError) as err:
        _refuse(str(err), err)
    except OSError as err:
        _refuse(f"writing into {out} failed: {err.strerror or err} ({getattr(err, 'filename', None) or out}); the "
                f"steps up to the last checkpoint are kept: free space or fix the permissions, then magcilia run "
                f"--resume {out}", err, NOT_WRITTEN)
    if case.run.figures:
        from .post.run_figures import plot_run

        plot_run(out / "results.nc")
    if stopped is not None:
        console.print(f"[red]{escape(str(stopped))}[/red]")
        raise typer.Exit(NOT_FINISHED)
    console.print_json(json.dumps(summary))
    verdict = summary["periodicity"]
    console.print(escape(verdict["verdict"]), style="green" if verdict["periodic"] else "bold yellow")
    if "warning" in summary:
        console.print(escape("warning: " + summary["warning"]), style="bold yellow")


def _refuse_long_cases(cases, max_hours: float) -> None:
    """Refuse, before any case runs, the cases of a sweep or a convergence study whose
    estimated wall time exceeds ``max_hours`` [h] (:func:`magcilia.cost.check_cost`)."""
    from .cost import check_cost

    for c in cases:
        try:
            check_cost(c.case, limit_gib=math.inf, limit_hours=max_hours)
        except ValueError as err:
            _refuse(f"case {c.id}: {err}", err)


@app.command()
def sweep(
    config: Path = typer.Argument(..., help="Sweep TOML file: a base case and axes (see magcilia.study)."),
    out: Path = typer.Option(Path("out/sweep"), help="Output directory (cases/<id>, study.nc, study.csv)."),
    scheduler: str | None = typer.Option(None, help="Address of a running dask scheduler (tcp://host:8786); "
                                         "default: a local cluster."),
    workers: int | None = typer.Option(None, min=1, help="Local worker processes (default: one per core)."),
    progress: bool = typer.Option(True, help="Show progress over cases."),
    green_cache: bool = typer.Option(True, help="Keep each channel's precomputed fluid Green's function in "
                                     "OUT/green-cache for the cases that share it (~0.18 GB a cilium of a cell; "
                                     "removed when every case finished ok)."),
    max_hours: float = typer.Option(24.0, callback=_finite("--max-hours", 0.0),
                                    help="Wall time [h] one case may take; a sweep with a case estimated to take "
                                    "longer is refused."),
) -> None:
    """Run a parameter study over the axes of a sweep file.

    A re-run skips finished cases and resumes interrupted ones."""
    from .study import Sweep, collect_results, estimate_cost, run_sweep

    try:
        study = Sweep.load(config)
    except RecursionError as err:
        _refuse(f"invalid sweep {config}: its tables or arrays are nested too deeply to read", err)
    except (ValueError, OSError) as err:
        console.print(f"[red]invalid sweep[/red] {escape(str(config))}:\n{escape(str(err))}")
        raise typer.Exit(REFUSED) from err
    _refuse_long_cases(study.all_cases, max_hours)
    cost, n = estimate_cost(study)
    extra = n - len(study.cases)
    console.print(f"{n} cases, axes {escape(str(dict(zip(study.axes, study.shape))))}"
                  + (f" and {extra} more resolutions for error bars on {len(study.levels)}" if extra else "") + "; "
                  f"estimated {cost / 3600:.2f} core-hours in total")
    _check_output_directory(out)
    try:
        path = run_sweep(study, out, address=scheduler, workers=workers, progress=progress, green_cache=green_cache)
    except KeyboardInterrupt:
        console.print(f"[red]interrupted:[/red] the finished cases are kept in {escape(str(out))}; run the sweep "
                      "again to go on (it skips them and resumes the others from their checkpoints)")
        raise typer.Exit(INTERRUPTED) from None
    console.print(f"wrote {escape(str(path))} and {escape(str(path.with_suffix('.csv')))}")
    results = collect_results(study, out)
    for cid, r in results.items():
        if "restarted" in r:
            console.print(f"case {escape(str(cid))} {escape(str(r['restarted']))}")
    failed = [cid for cid, r in results.items() if r.get("status") != "ok"]
    missing = n - len(results)
    if failed or missing:
        console.print(f"[red]{len(failed) + missing} of {n} cases did not finish ok[/red]"
                      + (f": {escape(', '.join(failed[:10]))}" if failed else "") + "; run the sweep again to retry "
                      "them")
        raise typer.Exit(1)


@app.command()
def converge(
    config: Path | None = typer.Argument(None, help="Case TOML file (default: the reference in-phase case)."),
    out: Path = typer.Option(Path("out/converge"), help="Output directory (cases/<level>, converge.*)."),
    factors: str | None = typer.Option(None, help="Refinement factors of the levels relative to the case, "
                                       "comma-separated (at least four, one of them 1; beam and fluid elements "
                                       "scale together). Default: five levels, 0.5 to 1.5."),
    scheduler: str | None = typer.Option(None, help="Address of a running dask scheduler (tcp://host:8786); "
                                         "default: a local cluster."),
    workers: int | None = typer.Option(None, min=1, help="Local worker processes (default: one per core)."),
    progress: bool = typer.Option(True, help="Show progress over the levels."),
    max_hours: float = typer.Option(24.0, callback=_finite("--max-hours", 0.0),
                                    help="Wall time [h] one level may take; a finer level estimated to take "
                                    "longer is refused."),
) -> None:
    """Error bars: a case at several resolutions, extrapolated.

    The levels refine the beam and the fluid together; the results are fitted to h -> 0."""
    from .converge import format_convergence, run_converge
    from .cost import case_info
    from .resolution import DEFAULT_FACTORS, levels

    case = _load(config)
    try:
        chosen = DEFAULT_FACTORS if factors is None else tuple(float(f) for f in factors.split(","))
        cases = levels(case, chosen)
    except ValueError as err:
        _refuse(f"--factors {factors}: {err}", err)
    _refuse_long_cases(cases, max_hours)
    cost = sum(case_info(c.case)["estimated_wall_time_s"] for c in cases)
    console.print(f"{len(cases)} levels, beam elements {[c.case.numerics.beam_elements for c in cases]}, "
                  f"{'the adaptive tolerance' if case.numerics.adaptive else 'dt'} of the case held; "
                  f"estimated {cost / 3600:.2f} core-hours in total")
    _check_output_directory(out)
    try:
        result = run_converge(case, out, chosen, address=scheduler, workers=workers, progress=progress)
    except KeyboardInterrupt:
        console.print(f"[red]interrupted:[/red] the finished levels are kept in {escape(str(out))}; run the command "
                      "again to go on")
        raise typer.Exit(INTERRUPTED) from None
    except RuntimeError as err:
        console.print(f"[red]error:[/red] {escape(str(err))}")
        raise typer.Exit(1) from err
    console.print(format_convergence(result))
    if result.not_periodic:
        console.print(escape(f"NOT PERIODIC: the last beat of the levels of {list(result.not_periodic)} beam "
                             "elements differs from the one before by more than run.periodic_tolerance; their "
                             "difference mixes the transient with the discretisation error (run.beats = "
                             "\"periodic\")"), style="bold yellow")
    console.print(f"wrote {escape(str(out / 'converge.csv'))}, converge.nc, converge.json, converge.png")


@app.command()
def plot(
    directory: Path = typer.Argument(..., help="A sweep directory (study.nc) or a run directory (results.nc)."),
    snapshots: bool = typer.Option(True, help="For a run with saved fields: also draw flow snapshots."),
) -> None:
    """Figures from saved results of a run or a sweep; never re-runs."""
    from .study import STUDY_FILE

    try:
        if (directory / STUDY_FILE).exists():
            from .post.study_figures import plot_study

            paths = plot_study(directory)
        elif (directory / "results.nc").exists():
            from .post.run_figures import plot_run

            paths = plot_run(directory / "results.nc")
            if snapshots and (directory / "fields").is_dir():
                from .post.flow import plot_snapshots

                paths += plot_snapshots(directory)
        else:
            _refuse(f"{directory} holds neither {STUDY_FILE} nor results.nc")
    except (OSError, ValueError, KeyError) as err:
        _refuse(f"the files in {directory} cannot be plotted: {type(err).__name__}: {err} (a damaged or "
                "incomplete file, or one of another program)", err)
    for p in paths:
        console.print(escape(str(p)))


@app.command()
def animate(
    directory: Path = typer.Argument(..., help="A run directory with saved field snapshots."),
    out: Path | None = typer.Option(None, help="Animation file, .gif or .mp4 (default: DIR/flow.gif)."),
    particles: bool = typer.Option(True, help="Draw fluid particle paths."),
    fps: int = typer.Option(12, min=1, help="Frames per second."),
    vmax: float | None = typer.Option(None, callback=_finite("--vmax"), help="Top of the colour scale of the "
                                      "speed [L / t_beat] (default: the --percentile of the speed over all "
                                      "snapshots)."),
    percentile: float = typer.Option(99.0, help="Percentile of the speed that sets the colour scale, in (0, 100]."),
) -> None:
    """Animate the cilia and the flow over a run's saved snapshots."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from .post.flow import animate as make_animation

    if out is not None:
        _check_output_file(out, "--out")
    try:
        with Progress(TextColumn("rendering frames"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                      console=console) as bar:
            task = bar.add_task("frames", total=None)
            path = make_animation(directory, out, particles=particles, fps=fps, vmax=vmax, percentile=percentile,
                                  progress=lambda done, total: bar.update(task, completed=done, total=total))
    except (FileNotFoundError, ValueError) as err:
        _refuse(str(err), err)
    console.print(escape(str(path)))


validate_app = typer.Typer(help="Validation cases: convergence, a cantilever in flow.",
                           no_args_is_help=True, rich_markup_mode=None)
app.add_typer(validate_app, name="validate")


@validate_app.command("convergence")
def validate_convergence(
    out: Path = typer.Option(Path("out/validation"), help="Output directory (cases/<level>, figures, JSON)."),
    beats: float = typer.Option(3.0, callback=_finite("--beats", 0.5, 100.0), help="Beat cycles per level, in "
                                "[0.5, 100]."),
) -> None:
    """In-phase cilia at four steps and three meshes (~20 min).

    dt = 4, 2, 1, 0.5 us and 30, 40, 60 beam elements at a/L = 1.67."""
    from .validation.convergence import run_convergence

    _check_output_directory(out)
    console.print_json(json.dumps(run_convergence(out, beats=beats)))


@validate_app.command("cantilever")
def validate_cantilever(
    out: Path = typer.Option(Path("out/cantilever"), help="Output directory."),
    levels: list[int] = typer.Option([12, 24, 48], min=4, max=400, help="Beam elements per level, each in "
                                     "[4, 400] (fluid mesh in proportion)."),
    periods: float = typer.Option(2.0, callback=_finite("--periods", 0.1, 100.0),
                                  help="Periods of the pulsating flow, in [0.1, 100]."),
    amplitude: float = typer.Option(10.0, callback=_finite("--amplitude", 0.0, 100.0),
                                    help="Flux amplitude q0, in [0, 100] (10 in Baaijens 2001)."),
    steps_per_period: int = typer.Option(800, min=20, help="Time steps per period of the flow."),
) -> None:
    """A flexible cantilever in pulsating flow (Baaijens 2001).

    Dimensionless units; the tip path at each level and their convergence."""
    from .validation.cantilever import cantilever_study

    _check_output_directory(out)
    summary = cantilever_study(out, levels=tuple(levels), periods=periods, amplitude=amplitude,
                               steps_per_period=steps_per_period)
    console.print_json(json.dumps(summary))


if __name__ == "__main__":
    app()
