"""The study layer: sweeps on a real local dask cluster, resume after a kill, study figures,
flow snapshots, particle paths and animations."""

import json
import os
import signal
import subprocess
import sys
import time
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from PIL import Image

from magcilia.cell import unit_cell_from_angle, unit_cell_from_ratio, wave_velocity
from magcilia.config import Case
from magcilia.post.flow import FieldSeries, animate, particle_paths, plot_snapshots
from magcilia.post.study_figures import plot_study
from magcilia.simulation import run_case
from magcilia.study import Sweep, SweepSpec, run_sweep

#: the paper's method (point collocation, a fixed step): the sweeps here test the machinery,
#: the green cache of the point mobility and the fixed step counts with it
COARSE = {"beam_elements": 10, "fluid_elements": [10, 10], "dt": 5e-6, "magnetics": "local", "coupling": "points",
          "adaptive": False}


def sweep_file(tmp_path: Path, axes: str, beats: float = 1.0, extra: str = "") -> Path:
    path = tmp_path / "sweep.toml"
    path.write_text(f"""
name = "tiny"
[base.numerics]
beam_elements = 10
fluid_elements = [10, 10]
dt = 5e-6
magnetics = "local"
coupling = "points"
adaptive = false
[base.run]
beats = {beats}
output_every = 20
checkpoint_every = 100
figures = false
{extra}
[axes]
{axes}
""")
    return path


@pytest.mark.parametrize("p, q, cilia, dphi", [
    (10, 3, 5, 3 * np.pi / 5),   # W = 5 a
    (12, 5, 6, 5 * np.pi / 6),   # even p: W = p a / 2
    (8, 3, 4, 3 * np.pi / 4),
    (7, 2, 7, 4 * np.pi / 7),    # odd p: W = p a
    (4, 1, 2, np.pi / 2),        # the standing wave: two cilia in anti-phase
    (12, 1, 6, np.pi / 6),
])
def test_unit_cell_rule_including_even_p(p, q, cilia, dphi):
    cell = unit_cell_from_ratio(Fraction(p, q), 2.0)
    assert cell.n_cilia == cilia and cell.width == pytest.approx(2.0 * cilia)
    assert cell.phase_difference == pytest.approx(dphi)
    # the couple ~ sin(2 w t - 2 phi_i) must be periodic over the cell: 2 n dphi = 0 mod 2 pi
    assert np.sin(cilia * cell.phase_difference) == pytest.approx(0.0, abs=1e-12)
    assert unit_cell_from_angle(dphi, 2.0).n_cilia == cilia


def test_wave_velocity_and_classification():
    w = 2 * np.pi / 20e-3
    for dphi in np.linspace(0.05, np.pi / 2 - 0.05, 7):
        v_am, kind_am = wave_velocity(dphi, w)
        v_sm, kind_sm = wave_velocity(np.pi - dphi, w)
        assert (kind_am, kind_sm) == ("AM", "SM")
        assert v_am == pytest.approx(w / dphi) and v_sm == pytest.approx(-v_am)  # equal speed, opposite way
    assert wave_velocity(np.pi / 2, w) == (0.0, "standing")
    assert wave_velocity(0.0, w)[1] == wave_velocity(np.pi, w)[1] == "in-phase"


def test_bad_sweeps_are_refused_before_any_work(tmp_path):
    with pytest.raises(ValueError, match="axes"):
        SweepSpec(axes={})
    with pytest.raises(ValueError, match="dotted"):
        SweepSpec(axes={"phase": ["4/1"]})
    bad = sweep_file(tmp_path, '"field.phase" = ["4/1", "3/2"]')
    with pytest.raises(ValueError, match=r"phase-3-2[\s\S]*field.phase.*> 2"):
        Sweep.load(bad)
    bad = sweep_file(tmp_path, '"geometry.spacing" = [167e-6, 90e-6]')
    with pytest.raises(ValueError, match=r"spacing-9e-05[\s\S]*spacing"):
        Sweep.load(bad)


def test_cases_start_from_their_neighbour_along_the_warm_start_axis():
    """``warm_start_along = "geometry.spacing"``: a case at the second or third spacing
    starts from the same phase at the spacing before; at the first spacing a phase-lagged
    case starts from its in-phase case, which starts from rest. An axis that changes the
    cilia, or one that is not of the sweep, is refused naming the key."""
    base = {"numerics": COARSE}
    axes = {"field.phase": ("in-phase", "4/1"), "geometry.spacing": (167e-6, 250e-6, 500e-6)}
    sweep = Sweep(SweepSpec(name="s", base=base, axes=axes, warm_start_along="geometry.spacing"))
    ids = {c.values: c.id for c in sweep.cases}
    expected = {ids[("4/1", 167e-6)]: ids[("in-phase", 167e-6)],
                **{ids[(p, b)]: ids[(p, a)] for p in ("in-phase", "4/1") for a, b in ((167e-6, 250e-6),
                                                                                    (250e-6, 500e-6))}}
    assert sweep.sources == expected
    plain = Sweep(SweepSpec(name="s", base=base, axes=axes))
    assert plain.sources == {ids[("4/1", s)]: ids[("in-phase", s)] for s in (167e-6, 250e-6, 500e-6)}
    with pytest.raises(ValueError, match="warm_start_along.*other cilia"):
        Sweep(SweepSpec(name="s", base=base, axes={"numerics.beam_elements": (10, 12)},
                        warm_start_along="numerics.beam_elements"))
    with pytest.raises(ValueError, match="warm_start_along.*not an axis"):
        SweepSpec(name="s", base=base, axes=axes, warm_start_along="field.amplitude")
    with pytest.raises(ValueError, match="warm_start_along.*numbers"):
        SweepSpec(name="s", base=base, axes=axes, warm_start_along="field.phase")


def test_tiny_sweep_on_a_local_distributed_cluster(tmp_path):
    """Two worker processes; the cases at B0 = 0.5 T fail (the step is too large for so strong
    a field) and are recorded as failed while the others finish; the table holds what the
    cases' own files say; the cases of one channel share its Green's function; the 4/1 case
    starts from the beat of the in-phase case of its field, once that has finished, and
    from rest where that one failed."""
    path = sweep_file(tmp_path, '"field.phase" = ["in-phase", "4/1"]\n"field.amplitude" = [22.6e-3, 0.5]', beats=1.0)
    sweep = Sweep.load(path)
    out = tmp_path / "out"
    study = run_sweep(sweep, out, workers=2, progress=False)
    ds = xr.open_dataset(study)
    assert dict(ds.sizes) == {"phase": 2, "amplitude": 2}
    assert list(ds.phase.values) == ["in-phase", "4/1"]
    status = ds.status.values
    assert np.all(status[:, 0] == "ok") and all(s.startswith("failed") for s in status[:, 1])
    for i in range(2):  # in phase, 4/1
        case_dir = out / "cases" / str(ds.case_id.values[i, 0])
        summary = json.loads((case_dir / "summary.json").read_text())
        with xr.open_dataset(case_dir / "results.nc") as r:
            assert ds.net_flow.values[i, 0] == pytest.approx(float(r.net_flow.values[-1]), rel=1e-12)
        assert ds.effectiveness.values[i, 0] == pytest.approx(summary["effectiveness"], rel=1e-12)
    assert list(ds.wave_type.values[:, 0]) == ["in-phase", "standing"]
    starts = [Case.model_validate_json(json.loads((out / "cases" / str(ds.case_id.values[1, j]) / "summary.json")
                                                  .read_text())["config_json"]).run.start_from for j in range(2)]
    assert starts == [str(out / "cases" / str(ds.case_id.values[0, 0])), None]
    assert list(ds.n_cilia.values[:, 0]) == [1, 2]
    # one precomputed Green's function per channel (1 and 2 cilia per cell), shared by the
    # two field amplitudes of each, and kept: two cases failed, a re-run will retry them
    assert len(list((out / "green-cache").glob("green-*.npz"))) == 2
    table = (out / "study.csv").read_text().splitlines()
    assert len(table) == 1 + 4 and "net_flow" in table[0] and "status" in table[0]
    # study figures, read from the saved files
    paths = plot_study(out)
    names = {p.name for p in paths}
    assert {"net_flow_effectiveness.pdf", "net_flow_effectiveness.png", "flows_Qp_Qn.pdf", "flows_Qp_Qn.png",
            "flux_in_phase_standing_AM.png"} <= names
    assert all(p.stat().st_size > 5_000 for p in paths if p.suffix in (".png", ".pdf"))
    flows, cost = (part.splitlines() for part in (out / "table.md").read_text().split("\n\n"))
    assert len(flows) == 2 + 2 and "failed" in flows[2] and flows[3].count("standing") == 1
    # the cost of each case: its beats (one, as asked), accepted and rejected steps (a fixed step)
    steps = {c: json.loads((out / "cases" / c / "summary.json").read_text())["steps"]
             for c in ds.case_id.values[:, 0]}
    assert len(cost) == 2 + 2 and "failed" in cost[2]
    assert cost[2].split("|")[3].strip() == f"1.00, {steps[ds.case_id.values[0, 0]]} (0)"


def test_sweep_on_an_existing_scheduler_by_address(tmp_path):
    """The --scheduler path: a separately started cluster (worker processes), reached by address;
    a list-valued axis (the fluid mesh) becomes a text coordinate."""
    from distributed import LocalCluster

    path = sweep_file(tmp_path, '"numerics.fluid_elements" = [[10, 10], [12, 10]]', beats=0.1)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster:
        study = run_sweep(Sweep.load(path), tmp_path / "out", address=cluster.scheduler_address, progress=False)
    ds = xr.open_dataset(study)
    assert list(ds.fluid_elements.values) == ["[10, 10]", "[12, 10]"]
    assert np.all(ds.status.values == "ok") and np.all(ds.wall_time.values > 0)


def test_a_killed_sweep_resumes_skips_finished_cases_and_matches_an_uninterrupted_run(tmp_path):
    path = sweep_file(tmp_path, '"field.phase" = ["in-phase", "4/1"]', beats=0.5)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "magcilia.cli", "sweep", str(path), "--out", str(out), "--workers", "1",
           "--no-progress"]
    proc = subprocess.Popen(cmd, process_group=0, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    cases = out / "cases"
    deadline = time.time() + 120
    try:  # kill the sweep (client and worker) once one case finished and the other has a checkpoint
        while time.time() < deadline:
            done = list(cases.glob("*/summary.json")) if cases.exists() else []
            ckpt = [p for p in cases.glob("*/checkpoint.npz") if not (p.parent / "summary.json").exists()] \
                if cases.exists() else []
            if done and ckpt:
                break
            time.sleep(0.05)
        else:
            pytest.fail("the sweep never reached a finished case plus a checkpointed one")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    finished = done[0]
    stamp = finished.stat().st_mtime_ns
    interrupted = ckpt[0].parent
    sweep = Sweep.load(path)
    run_sweep(sweep, out, workers=1, progress=False)
    assert finished.stat().st_mtime_ns == stamp  # skipped, not re-run
    case = next(c.case for c in sweep.cases if c.id == interrupted.name)
    run_case(case, tmp_path / "reference", progress=False)
    a = xr.open_dataset(tmp_path / "reference" / "results.nc")
    b = xr.open_dataset(interrupted / "results.nc")
    assert a.sizes["time"] == b.sizes["time"] == case.n_steps + 1
    assert np.allclose(a.flux.values, b.flux.values, rtol=1e-9, atol=1e-9 * np.abs(a.flux.values).max())
    ds = xr.open_dataset(out / "study.nc")
    assert np.all(ds.status.values == "ok")
    assert not (out / "green-cache").exists()  # every case ok: the precompute files are gone


def linear_series(gamma=50.0, c=2e-3, T=4e-3, n=9) -> FieldSeries:
    """u = ((1 + t / T) gamma y, c): bilinear in space and linear in time, so the snapshot
    interpolation is exact and the paths are known in closed form."""
    x, y = np.linspace(0, 1e-3, 11), np.linspace(0, 2e-4, 7)
    times = np.linspace(0, 2e-3, n)
    X, Y = np.meshgrid(x, y)
    vel = np.stack([np.stack([(1 + t / T) * gamma * Y, np.full_like(Y, c)], axis=-1) for t in times])
    case = json.loads(Case().model_dump_json())
    return FieldSeries(times, x, y, vel, np.zeros((n, 1, 2, 2)), case)


def test_particle_paths_follow_the_exact_solution():
    gamma, c, T = 2000.0, 2e-3, 4e-3
    s = linear_series(gamma, c, T)
    seeds = np.array([[1e-4, 2e-5], [9.5e-4, 5e-5]])
    times, pos = particle_paths(s, seeds, steps_per_snapshot=2)
    t = times[:, None]
    y0, x0 = seeds[None, :, 1], seeds[None, :, 0]
    y = y0 + c * t
    # x' = (1 + t/T) gamma (y0 + c t)
    x = x0 + gamma * (y0 * t + (c + y0 / T) * t**2 / 2 + c * t**3 / (3 * T))
    assert np.allclose(pos[..., 1], y, rtol=0, atol=1e-15)
    assert np.allclose(pos[..., 0], x, rtol=0, atol=1e-13)  # RK4 is exact for this cubic path
    assert pos[-1, 1, 0] > s.width  # x is unwrapped: the particle crossed the periodic seam


@pytest.fixture(scope="module")
def saved_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    case = Case(name="snap", numerics=COARSE, field={"phase": "4/1"},
                run={"beats": 0.3, "output_every": 20, "snapshot_every": 100, "figures": False})
    run_case(case, out, progress=False)
    return out


def test_snapshots_and_animations_come_from_the_saved_fields(saved_run):
    series = FieldSeries.load(saved_run)
    assert series.times.size == 6 and series.beams.shape[1:] == (2, 11, 2)
    assert (saved_run / "fields" / "fields.pvd").read_text().count("<DataSet") == 6
    pictures = plot_snapshots(saved_run, times=[series.times[1], series.times[-1]])
    assert len(pictures) == 2 and all(p.stat().st_size > 20_000 for p in pictures)
    gif = animate(saved_run, saved_run / "flow.gif", fps=4)
    with Image.open(gif) as im:
        assert im.n_frames == 6
        im.seek(0)
        first = np.asarray(im.convert("RGB"), dtype=float)
        im.seek(im.n_frames - 1)
        last = np.asarray(im.convert("RGB"), dtype=float)
    assert np.mean(np.abs(first - last)) > 1.0  # the frames differ
    mp4 = animate(saved_run, saved_run / "flow.mp4", fps=4)
    assert mp4.stat().st_size > 10_000
    with pytest.raises(ValueError, match=".gif or .mp4"):
        animate(saved_run, saved_run / "flow.avi")


def test_cli_plot_and_animate_read_a_saved_run(saved_run, tmp_path):
    from typer.testing import CliRunner

    from magcilia.cli import app

    runner = CliRunner()
    res = runner.invoke(app, ["plot", str(saved_run)])
    assert res.exit_code == 0, res.output
    assert "flux.png" in res.output and "snapshot_" in res.output
    res = runner.invoke(app, ["animate", str(saved_run), "--out", str(tmp_path / "a.gif"), "--no-particles"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "a.gif").stat().st_size > 10_000
    frames = len(list((saved_run / "fields").glob("field_*.vtu")))
    assert "rendering frames" in res.output and f"{frames}/{frames}" in res.output  # progress was shown
    res = runner.invoke(app, ["animate", str(saved_run), "--out", str(tmp_path / "b.gif"), "--vmax", "-1"])
    assert res.exit_code == 2 and "--vmax" in res.output
    res = runner.invoke(app, ["plot", str(tmp_path)])
    assert res.exit_code == 2 and "neither" in res.output


def test_shipped_sweep_files_are_valid():
    root = Path(__file__).resolve().parents[1] / "examples"
    files = sorted(root.glob("study/*.toml")) + sorted(root.glob("validation/sensitivity_*.toml"))
    assert len(files) >= 6
    sizes = {f.stem: len(Sweep.load(f).cases) for f in files}
    assert sizes["reference_study"] == sizes["quick_study"] == 30  # 10 x 3
    assert sizes["reference_study_default"] == 60  # 10 x 3, each with both couplings
    phases = Sweep.load(root / "study" / "reference_study.toml").axes["field.phase"]
    kinds = {Case(field={"phase": p}).wave()[1] for p in phases}
    assert kinds == {"in-phase", "AM", "standing", "SM"}


def test_sweeps_submit_the_cases_with_most_cilia_first():
    """Longest first: the six-cilium cells before the in-phase case, whatever the axis order."""
    from magcilia.study import longest_first

    root = Path(__file__).resolve().parents[1] / "examples"
    sweep = Sweep.load(root / "study" / "reference_study.toml")
    order = longest_first(sweep.cases)
    cilia = [c.case.unit_cell.n_cilia for c, _ in order]
    assert [cost for _, cost in order] == sorted((cost for _, cost in order), reverse=True)
    assert cilia[:6] == [6] * 6 and cilia[-3:] == [1] * 3


def test_time_series_figures_take_the_first_spacing_whose_cases_were_saved(tmp_path):
    """A study table may hold a row run elsewhere (no case files here): the flux-in-time
    figures then come from the first spacing whose cases are all on disk."""
    from magcilia.post.study_figures import _group_with_series
    from magcilia.study import study_dataset

    axes = '"field.phase" = ["in-phase", "4/1"]\n"geometry.spacing" = [167e-6, 250e-6]'
    sweep = Sweep.load(sweep_file(tmp_path, axes))
    ds = study_dataset(sweep, {})
    assert _group_with_series(ds, tmp_path)[0] == "a/L = 1.67"  # none saved: the first
    for cid in ds.case_id.values[:, 1]:
        (tmp_path / "cases" / str(cid)).mkdir(parents=True)
        (tmp_path / "cases" / str(cid) / "results.nc").write_bytes(b"")
    label, g = _group_with_series(ds, tmp_path)
    assert label == "a/L = 2.5" and list(g.case_id.values) == list(ds.case_id.values[:, 1])


def _page_faults_of_temporaries() -> int:
    """Minor page faults of 100 temporaries of 1 MiB (the size of a step's arrays), each
    written and freed, after one to warm glibc's allocator."""
    import resource

    a = np.ones(2**17)
    del a
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(100):
        a = np.ones(2**17)
        del a
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's allocator")
def test_local_cluster_workers_reuse_memory_for_temporaries():
    """A worker of the sweep's local cluster reuses freed memory for the next temporary:
    100 temporaries of 1 MiB fault in far fewer pages than 100 fresh mappings would (256
    pages each). dask's nanny starts its workers with MALLOC_TRIM_THRESHOLD_, which makes
    glibc map every such array afresh, also when this process inherited it."""
    import os

    from distributed import Client

    from magcilia.study import local_cluster

    os.environ["MALLOC_TRIM_THRESHOLD_"] = "65536"  # as an earlier nanny of this process leaves it
    try:
        with local_cluster(1) as cluster, Client(cluster) as client:
            faults = list(client.run(_page_faults_of_temporaries).values())
    finally:
        os.environ.pop("MALLOC_TRIM_THRESHOLD_", None)
    assert faults[0] < 0.1 * 100 * 256


def test_a_sweep_over_the_phase_alone_labels_its_spacing_in_the_table_and_the_figure(tmp_path):
    """One axis: the table's column and the figure's legend say a/L, and matplotlib draws
    no legend without labels (that warning is an error here)."""
    import warnings

    from magcilia.post.study_figures import _plot_net_flow, study_table
    from magcilia.study import study_dataset

    sweep = Sweep.load(sweep_file(tmp_path, '"field.phase" = ["in-phase", "4/1"]'))
    ds = study_dataset(sweep, {})
    assert "| a/L = 1.67: net flow, effectiveness |" in study_table(ds)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        paths = _plot_net_flow(ds, tmp_path, 2 * np.pi / 0.02, 0.01)
    assert all(p.stat().st_size > 0 for p in paths)


def test_the_colour_scale_of_the_flow_is_set_by_most_frames_not_by_one_peak():
    """Two hundred snapshots of a flow of speed at most 1 L/t_beat and one of a hundred
    times that (the flip of a beat): the scale follows the two hundred, and 100 % gives
    the peak."""
    rng = np.random.default_rng(1)
    velocity = rng.uniform(0.5, 1.0, (201, 4, 5, 2)) / np.sqrt(2)
    velocity[100] *= 100.0
    L, t_beat = 1e-4, 1e-2
    case = {"geometry": {"length": L}, "field": {"period": 2 * t_beat}}
    series = FieldSeries(np.arange(201) * 1e-4, np.linspace(0, 1.67 * L, 5), np.linspace(0, 2 * L, 4),
                         velocity * L / t_beat, np.zeros((201, 1, 3, 2)), case)
    assert series.speed_scale() <= 1.0 + 1e-12
    peak = np.max(np.hypot(velocity[100, ..., 0], velocity[100, ..., 1]))
    assert series.speed_scale(100.0) == pytest.approx(peak)


@pytest.mark.slow
def test_a_sweep_runs_error_bars_on_the_cases_it_names_and_its_table_carries_them(tmp_path):
    from magcilia.validation.orders import extrapolate

    path = sweep_file(tmp_path, '"field.phase" = ["4/1", "in-phase"]',
                      extra='[error_bars]\ncases = ["phase-in-phase"]\nfactors = [0.75, 1.0, 1.25, 1.5]')
    sweep = Sweep.load(path)
    assert len(sweep.all_cases) == 2 + 3  # the case itself is its own level at factor 1
    out = tmp_path / "out"
    ds = xr.open_dataset(run_sweep(sweep, out, workers=2, progress=False))
    assert np.isnan(ds.net_flow_extrapolated.values[0]) and np.isfinite(ds.net_flow_extrapolated.values[1])
    ids = ["phase-in-phase__beam_elements-008", "phase-in-phase", "phase-in-phase__beam_elements-013",
           "phase-in-phase__beam_elements-015"]
    levels = [json.loads((out / "cases" / cid / "summary.json").read_text())["net_flow_normalised"] for cid in ids]
    fit = extrapolate(10 / np.array([8, 10, 13, 15]), levels)
    assert float(ds.net_flow_extrapolated.values[1]) == pytest.approx(fit.value, rel=1e-12)
    assert float(ds.net_flow_error_bound.values[1]) == pytest.approx(fit.relative_error(levels[1])[1], rel=1e-12)
    from magcilia.post.study_figures import study_table

    rows = study_table(ds).splitlines()
    assert "in-phase" in rows[2] and rows[2].count("≤") == 2 and "≤" not in rows[3]


def test_case_ids_are_faithful_to_their_values_and_a_repeated_value_is_refused(tmp_path):
    """Values that printed alike at six digits, or with the sign of the exponent lost
    (``1e6`` and ``1e-6``), get distinct case directories; a value given twice on an axis
    is refused before any work, through the CLI, naming the axis."""
    from typer.testing import CliRunner

    from magcilia.cli import app

    path = sweep_file(tmp_path, '"fluid.pressure_gradient" = [1e-6, 1e6, 1.0000001, 1.0000002]')
    ids = [c.id for c in Sweep.load(path).cases]
    assert len(set(ids)) == 4 and "pressure_gradient-1000000.0" in ids and "pressure_gradient-1e-06" in ids
    path = sweep_file(tmp_path, '"field.amplitude" = [0.02, 0.02]')
    res = CliRunner().invoke(app, ["sweep", str(path), "--out", str(tmp_path / "out"), "--no-progress"])
    assert res.exit_code == 2 and "field.amplitude" in res.output and "twice" in res.output
    assert not (tmp_path / "out" / "cases").exists()
