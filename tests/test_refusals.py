"""What a user meets through the command line: refusals of bad input before any work,
with the key and the allowed range, and runs that keep their work when stopped.

Each case here is a mistake a user can make; the test asserts the exit code, that the
message names the key, and that nothing was computed (no results written)."""

import json
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from typer.testing import CliRunner

from magcilia.cli import app
from magcilia.config import Case

COARSE = """
[numerics]
beam_elements = 10
fluid_elements = [10, 10]
dt = 5e-6
magnetics = "local"
"""


def run_cli(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


def case_file(tmp_path, text, name="case.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize("toml, key", [
    ("[numerics]\ncontact_gap = 1e-12", "numerics.contact_gap"),          # a cilium that could never move
    ("[field]\nperiod = 2e-3\n[numerics]\ndt = 1e-4", "numerics.dt"),      # fewer than 100 steps a beat
    ("[run]\nbeats = 1e-9", "run.beats"),                                  # not one step
    ("[geometry]\nspacing = inf", "geometry.spacing"),
    ("[geometry]\nheight = nan", "geometry.height"),
    ("[fluid]\npressure_gradient = nan", "fluid.pressure_gradient"),
    ("[numerics]\nmin_separation = inf", "numerics.min_separation"),
    ("[field]\nperiod = inf", "field.period"),
    ("[field]\nphase = nan", "field.phase"),
    ("[field]\nphase = 0.5", "field.phase"),                               # no cell of at most 64 cilia
    ("[run]\nsnapshots = [-1.0]", "run.snapshots"),
    ("[run]\nsnapshots = [nan]", "run.snapshots"),
    ('[geometry]\nlength = "1e-4"', "geometry.length"),                     # a string is not a number
    ("[run]\nbeats = true", "run.beats"),
    ("[numerics]\nfluid_elements = [10, 1000000000]", "fluid_elements"),
    ("a = " + "[" * 2000 + "]" * 2000, "nested"),
    ("[numerics]\narc_nodes = 20", "numerics.arc_nodes"),                 # a singular nodal resistance
    ("[numerics]\narc_nodes = 96\narc_fine_nodes = 64", "numerics.arc_fine_nodes"),
    ('[numerics]\ncoupling = "mortar"', "coupling"),
])
def test_bad_case_files_are_refused_before_any_work_naming_the_key(tmp_path, toml, key):
    out = tmp_path / "out"
    res = run_cli("run", case_file(tmp_path, toml), "--out", out, "--no-progress")
    assert res.exit_code == 2, res.output
    assert key in res.output.replace("\n", " ")
    assert not (out / "results.nc").exists()


def test_a_case_too_large_for_the_memory_is_refused_with_its_estimate(tmp_path):
    res = run_cli("run", case_file(tmp_path, '[field]\nphase = "1000/1"'), "--out", tmp_path / "out",
                  "--max-memory", "4", "--no-progress")
    assert res.exit_code == 2
    assert "GiB" in res.output and "field.phase" in res.output and "--max-memory" in res.output


def test_an_output_directory_that_cannot_be_written_is_refused_first(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    res = run_cli("run", case_file(tmp_path, COARSE), "--out", blocker / "out", "--no-progress")
    assert res.exit_code == 2 and "--out" in res.output
    assert "fluid unknowns" not in res.output  # refused before the case was even described


def test_resume_with_another_case_names_the_keys_that_differ(tmp_path):
    first = case_file(tmp_path, COARSE + "[run]\nbeats = 0.01\n")
    assert run_cli("run", first, "--out", tmp_path / "out", "--no-progress").exit_code == 0
    other = case_file(tmp_path, COARSE + "[field]\namplitude = 0.02\n[run]\nbeats = 0.01\n", "other.toml")
    res = run_cli("run", other, "--resume", tmp_path / "out", "--no-progress")
    assert res.exit_code == 2 and "field.amplitude" in res.output


def test_info_speaks_of_one_cilium_and_gives_the_wave_in_cilia_per_beat(tmp_path):
    single = run_cli("info").output
    assert "1 cilium," in single and "0 cilia/s" not in single and "reference-in-phase" in single
    six = run_cli("info", case_file(tmp_path, '[field]\nphase = "12/1"')).output
    assert "6 cilia" in six and "+6 cilia per beat" in six  # omega / dphi = 600 cilia/s, t_beat = 10 ms


def _arrays(directory: Path):
    with xr.open_dataset(directory / "results.nc") as ds:
        return ds.flux.values.copy(), ds.nodes.values.copy()


def _start_run(case: Path, out: Path) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "magcilia.cli", "run", str(case), "--out", str(out), "--no-progress"]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)


def _wait_for(path: Path, proc: subprocess.Popen, timeout: float = 120.0) -> None:
    deadline = time.time() + timeout
    while not path.exists():
        assert proc.poll() is None, "the run ended before its first checkpoint"
        assert time.time() < deadline, f"no {path.name} within {timeout} s"
        time.sleep(0.05)


POINTS = 'coupling = "points"\n'


@pytest.mark.parametrize("how, numerics", [
    (signal.SIGKILL, ""), (signal.SIGTERM, ""), (signal.SIGINT, ""),
    (signal.SIGKILL, POINTS + "adaptive = false\n"),  # the point mobility's buffer layout follows its history
    (signal.SIGKILL, POINTS),
])
def test_a_killed_or_terminated_run_resumes_to_the_same_bits(tmp_path, how, numerics):
    """Killed (-9), terminated (what a batch scheduler sends first) or interrupted (Ctrl-C)
    after its first checkpoint, the run resumes and ends with the arrays of an
    uninterrupted run, equal to the last bit, with either coupling and either step, and
    the same count of steps and rejected steps; a terminated or interrupted run writes a
    checkpoint as it stops (exit 143, 130) and says where it is."""
    case = case_file(tmp_path, COARSE + numerics + "[run]\nbeats = 1.5\ncheckpoint_every = 40\noutput_every = 10\n"
                     "figures = false\n")  # 3000 steps: seconds, so that the signal comes mid-run
    assert run_cli("run", case, "--out", tmp_path / "full", "--no-progress").exit_code == 0
    cut = tmp_path / "cut"
    proc = _start_run(case, cut)
    try:
        _wait_for(cut / "checkpoint.npz", proc)
        first = (cut / "checkpoint.npz").stat().st_mtime_ns
        time.sleep(0.1)
        assert proc.poll() is None, "the run ended before the signal"
        proc.send_signal(how)
        code = proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    if how != signal.SIGKILL:
        assert code == {signal.SIGTERM: 143, signal.SIGINT: 130}[how]
        assert (cut / "checkpoint.npz").stat().st_mtime_ns >= first
        assert "a checkpoint is in" in proc.stdout.read().decode()
    res = run_cli("run", "--resume", cut, "--no-progress")
    assert res.exit_code == 0, res.output
    for uninterrupted, resumed in zip(_arrays(tmp_path / "full"), _arrays(cut)):
        assert np.array_equal(uninterrupted, resumed)
    full, resumed = (json.loads((d / "summary.json").read_text()) for d in (tmp_path / "full", cut))
    assert (full["steps"], full["rejected_steps"]) == (resumed["steps"], resumed["rejected_steps"])


def test_a_sweep_with_failed_cases_exits_non_zero_and_counts_them(tmp_path):
    """One case of two diverges (a field far too strong for its step): the other finishes,
    the failure is recorded, and the sweep says so with a non-zero exit."""
    sweep = tmp_path / "sweep.toml"
    sweep.write_text('name = "failing"\n[base.numerics]\nbeam_elements = 10\nfluid_elements = [10, 10]\n'
                     'dt = 1e-4\nmagnetics = "local"\n[base.run]\nbeats = 0.3\nfigures = false\n'
                     '[axes]\n"field.amplitude" = [0.005, 0.3]\n')
    res = run_cli("sweep", sweep, "--out", tmp_path / "out", "--workers", "1", "--no-progress")
    assert res.exit_code == 1
    assert "1 of 2 cases did not finish ok" in res.output.replace("\n", " ")
    summaries = [json.loads(p.read_text()) for p in (tmp_path / "out" / "cases").glob("*/summary.json")]
    assert sorted(s["status"][:6] for s in summaries) == ["failed", "ok"] or \
        sorted(s["status"][:7] for s in summaries) == ["ok", "stopped"]


def test_a_local_sweep_cluster_serves_its_dashboard_on_the_loopback_interface_only():
    """The dashboard's sockets listen on 127.0.0.1, not on every interface of the machine."""
    from magcilia.study import local_cluster

    with local_cluster(1) as cluster:
        addresses = {s.getsockname()[0] for s in cluster.scheduler.http_server._sockets.values()}
    assert addresses == {"127.0.0.1"}


def test_static_follows_the_physical_path_of_a_strong_field_at_80_degrees():
    """The equilibrium at 22.6 mT and 80 degrees, followed from the straight shape as the
    field grows: the tip lies above the wall it is clamped to, within 1e-3 L of a load
    continuation in 80 equal increments (not on the mirror branch below the wall)."""
    from magcilia.statics import static_shape

    res = run_cli("static", "--field", "0.0226", "--angle", "80", "--json")
    assert res.exit_code == 0, res.output
    tip = json.loads(res.output.strip().splitlines()[-1])
    L, gap = 100e-6, 1e-6
    assert tip["tip_y_m"] > 0.5 * L
    tip["tip_y_m"] -= gap  # the clamp is at h0 / 2 above the wall
    reference = static_shape(field_strength=0.0226, field_angle=np.deg2rad(80.0), wall=False, load_steps=80)
    assert tip["nodes_on_wall"] == 0
    assert np.hypot(tip["tip_x_m"] - reference.tip[0], tip["tip_y_m"] - reference.tip[1]) < 1e-3 * L


def test_static_lays_a_cilium_that_the_field_presses_down_on_its_wall():
    """At 100 degrees the field turns a straight cilium into the wall it is clamped to (at
    h0 / 2 above it): the shape lies on the wall, every node at or above the clamp height
    (without the wall the solver would find a shape below it)."""
    res = run_cli("static", "--angle", "100", "--json")
    assert res.exit_code == 0, res.output
    shape = json.loads(res.output.strip().splitlines()[-1])
    gap, L = 1e-6, 100e-6
    assert shape["nodes_on_wall"] > 0
    assert abs(shape["tip_y_m"] - gap) < 1e-9 * L and shape["tip_x_m"] > 0.999 * L
    free = run_cli("static", "--angle", "100", "--no-wall", "--json")
    assert json.loads(free.output.strip().splitlines()[-1])["tip_y_m"] < -0.1 * L


def test_a_sweep_with_a_bad_axis_value_is_refused_before_any_case_runs(tmp_path):
    sweep = tmp_path / "sweep.toml"
    sweep.write_text('name = "bad"\n[axes]\n"field.phase" = [0.5]\n')
    res = run_cli("sweep", sweep, "--out", tmp_path / "out", "--no-progress")
    assert res.exit_code == 2 and "field.phase" in res.output
    assert not (tmp_path / "out" / "cases").exists()


def _checkpointed_run(tmp_path) -> tuple[Path, Path]:
    """A short coarse run that stopped after its first checkpoints: (case file, directory)."""
    from magcilia.config import load_case
    from magcilia.simulation import run_case

    case = case_file(tmp_path, COARSE + "[run]\nbeats = 0.05\ncheckpoint_every = 20\nfigures = false\n")
    out = tmp_path / "out"
    run_case(load_case(case), out, progress=False, max_steps=30)
    return case, out


def _truncate(path):
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def _empty(path):
    path.write_bytes(b"")


def _random(path):
    path.write_bytes(np.random.default_rng(0).bytes(4096))


def _without_q(path):
    data = dict(np.load(path))
    del data["q"]
    np.savez(path, **data)


def _other_shape(path):
    data = dict(np.load(path))
    data["q"] = data["q"][:, :5]
    np.savez(path, **data)


def _without_adaptive(path):
    data = dict(np.load(path))
    del data["adaptive_dt"]
    np.savez(path, **data)


def _short_series(path):
    data = dict(np.load(path))
    data["rec_flux"] = data["rec_flux"][:-1]
    np.savez(path, **data)


def _other_history(path):
    data = dict(np.load(path))
    data["history_v"] = data["history_v"][..., :-3]
    np.savez(path, **data)


def _other_previous(path):
    data = dict(np.load(path))
    data["previous_v"] = data["previous_v"][..., :-3]
    np.savez(path, **data)


def _pickled(path):
    data = dict(np.load(path))
    data["q"] = np.array([{"not": "an array"}], dtype=object)
    np.savez(path, **data)


@pytest.mark.parametrize("spoil, named", [
    (_truncate, ""), (_empty, ""), (_random, ""), (_without_q, "lacks q"), (_other_shape, "q has shape"),
    (_without_adaptive, "adaptive_dt is missing"), (_short_series, "rec_t"), (_other_history, "history_v has shape"),
    (_other_previous, "previous_v has shape"), (_pickled, "Python objects"),
])
def test_a_bad_checkpoint_is_refused_naming_the_file(tmp_path, spoil, named):
    """Unreadable, incomplete or of another case: refused before any step, naming the file
    and, where it reads, the array that does not fit (never a traceback after the rest of
    the run, nor numpy's advice to load the file unsafely)."""
    case, out = _checkpointed_run(tmp_path)
    spoil(out / "checkpoint.npz")
    written = (out / "results.nc").stat().st_mtime_ns  # the results of the steps before the stop
    for args in (["run", "--resume", out], ["run", case, "--resume", out]):
        res = run_cli(*args, "--no-progress")
        assert res.exit_code == 2, res.output
        text = res.output.replace("\n", "")
        assert "checkpoint.npz" in text and named in text
        assert "allow_pickle" not in text and "unsafe" not in text
        assert (out / "results.nc").stat().st_mtime_ns == written  # nothing ran


def test_an_interrupted_first_checkpoint_write_is_cleaned_and_said(tmp_path):
    """A kill during the first checkpoint write leaves only its temporary file: resuming
    says so and tells how to go on, and the temporary file is removed."""
    case, out = _checkpointed_run(tmp_path)
    (out / "checkpoint.npz").rename(out / ".checkpoint.abc123.npz")  # as a write cut short leaves it
    res = run_cli("run", case, "--resume", out, "--no-progress")
    assert res.exit_code == 2 and "interrupted" in res.output and "without --resume" in res.output
    assert not list(out.glob(".checkpoint.*.npz"))


@pytest.mark.parametrize("spoil", [_random, _without_adaptive, _short_series])
def test_a_sweep_restarts_a_case_whose_checkpoint_is_bad_and_says_so(tmp_path, spoil):
    """A case's checkpoint that cannot be read, or that is its own but incomplete: kept as
    ``checkpoint.npz.bad`` and the case starts again, on the first re-run."""
    sweep = tmp_path / "sweep.toml"
    sweep.write_text('name = "spoilt"\n[base.numerics]\nbeam_elements = 10\nfluid_elements = [10, 10]\n'
                     'dt = 5e-6\nmagnetics = "local"\n[base.run]\nbeats = 0.05\nfigures = false\n'
                     '[axes]\n"field.amplitude" = [0.02]\n')
    out = tmp_path / "out"
    from magcilia.simulation import run_case
    from magcilia.study import Sweep

    case = Sweep.load(sweep).cases[0]
    directory = out / "cases" / case.id
    run_case(case.case, directory, progress=False, max_steps=30)
    (directory / "summary.json").unlink()  # as a killed worker leaves it: a checkpoint, no summary
    spoil(directory / "checkpoint.npz")
    res = run_cli("sweep", sweep, "--out", out, "--workers", "1", "--no-progress")
    assert res.exit_code == 0, res.output
    assert "restarted from the beginning" in res.output.replace("\n", " ")
    assert json.loads((directory / "summary.json").read_text())["status"] == "ok"
    assert (directory / "checkpoint.npz.bad").exists()


def test_a_second_case_into_an_earlier_runs_directory_is_refused_unless_overwritten(tmp_path):
    """The earlier run's results, figures and snapshots are never mixed with a new case's:
    refused, or with --overwrite cleared first (a file of the user's own is kept)."""
    first = case_file(tmp_path, COARSE + "[run]\nbeats = 0.02\nsnapshots = [0.0001]\n")
    out = tmp_path / "out"
    assert run_cli("run", first, "--out", out, "--no-progress").exit_code == 0
    assert list((out / "fields").glob("field_*.vtu"))
    (out / "notes.txt").write_text("mine")
    second = case_file(tmp_path, COARSE + "[field]\namplitude = 0.02\n[run]\nbeats = 0.02\n", "second.toml")
    res = run_cli("run", second, "--out", out, "--no-progress")
    assert res.exit_code == 2 and "--overwrite" in res.output
    res = run_cli("run", second, "--out", out, "--overwrite", "--no-progress")
    assert res.exit_code == 0, res.output
    assert not (out / "fields").exists()  # the first case's snapshots are gone, not listed as the second's
    assert (out / "notes.txt").read_text() == "mine"
    with xr.open_dataset(out / "results.nc") as ds:
        assert json.loads(ds.attrs["config_json"])["field"]["amplitude"] == 0.02


def test_a_second_run_into_a_directory_in_use_is_refused_naming_the_holder(tmp_path):
    holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        out = tmp_path / "out"
        out.mkdir()
        (out / ".magcilia-run.lock").write_text(str(holder.pid))
        res = run_cli("run", case_file(tmp_path, COARSE + "[run]\nbeats = 0.02\n"), "--out", out, "--no-progress")
        assert res.exit_code == 2 and str(holder.pid) in res.output
    finally:
        holder.kill()
        holder.wait()
    res = run_cli("run", case_file(tmp_path, COARSE + "[run]\nbeats = 0.02\n"), "--out", out, "--no-progress")
    assert res.exit_code == 0, res.output  # a stale lock (its process gone) is taken over
    assert not (out / ".magcilia-run.lock").exists()


@pytest.mark.parametrize("sig, raised", [("SIGTERM", "Terminated"), ("SIGINT", "KeyboardInterrupt")])
def test_a_stop_signal_in_the_middle_of_a_step_is_acted_on_only_after_it(sig, raised):
    """A signal that arrived mid-step raises nothing there: the step and its recording run
    to their end, and the stop comes at the step boundary, where the checkpoint is whole.
    Before the time loop (nothing to save yet) the same signal stops the run at once."""
    import os

    from magcilia import simulation

    expected = {"Terminated": simulation.Terminated, "KeyboardInterrupt": KeyboardInterrupt}[raised]
    with simulation._stop_signals() as stops, stops.between_steps() as stop:
        os.kill(os.getpid(), getattr(signal, sig))
        time.sleep(0.05)  # the handler has run: a raising one would have raised by now
        finished = True
        with pytest.raises(expected):
            stop.raise_if_requested()
    assert finished
    with simulation._stop_signals(), pytest.raises(expected):
        os.kill(os.getpid(), getattr(signal, sig))
        time.sleep(1.0)  # interrupted by the handler's exception


def test_bracketed_text_reaches_the_console_as_written(tmp_path):
    """Console messages are not read as markup: a case named like a markup tag runs `info`,
    and a refusal that quotes a range in brackets keeps it."""
    res = run_cli("info", case_file(tmp_path, 'name = "[/red]"'))
    assert res.exit_code == 0, res.output
    assert "[/red]" in res.output
    res = run_cli("run", case_file(tmp_path, "[numerics]\ncontact_gap = 1e-12"), "--out", tmp_path / "out",
                  "--no-progress")
    assert res.exit_code == 2 and "[h0 / 4, h0] = [5e-07, 2e-06]" in " ".join(res.output.split())


# --- setup, cost and the messages a user reads -------------------------------------------------
def test_a_case_estimated_to_run_for_days_is_refused_naming_the_limit(tmp_path):
    """500 cilia a cell, let through the memory check: its estimated wall time is beyond
    --max-hours, refused before any setup (which would hold gigabytes for minutes)."""
    case = case_file(tmp_path, '[field]\nphase = "1000/1"')
    start = time.perf_counter()
    res = run_cli("run", case, "--out", tmp_path / "out", "--max-memory", "1000", "--no-progress")
    assert res.exit_code == 2
    text = res.output.replace("\n", " ")
    assert "--max-hours" in text and "500 cilia per cell" in text
    assert time.perf_counter() - start < 30 and not (tmp_path / "out" / "checkpoint.npz").exists()


def test_the_step_estimate_of_an_adaptive_run_is_within_a_factor_of_two_of_its_steps(tmp_path):
    """``info`` estimates an adaptive run's steps from measured steps per beat; a first beat
    from rest takes within a factor of two of them: the coarse case with the boundary
    integral, and the point collocation at the resolution its estimate was fitted at (its
    steps follow the element edges its nodes cross)."""
    for numerics in (COARSE, "[numerics]\n" + POINTS):
        case = case_file(tmp_path, numerics + "[run]\nbeats = 1\nfigures = false\n")
        estimate = int(re.search(r"steps ~(\d+)", run_cli("info", case).output).group(1))
        out = tmp_path / f"out{len(numerics)}"
        assert run_cli("run", case, "--out", out, "--no-progress").exit_code == 0
        steps = json.loads((out / "summary.json").read_text())["steps"]
        assert 0.5 < steps / estimate < 2.0, (numerics, steps, estimate)


def test_sigterm_during_setup_says_there_is_no_checkpoint(tmp_path):
    """Terminated while the point collocation precomputes its Green's function, before any
    step: exit 143, and the message says nothing was computed (no --resume to suggest)."""
    case = case_file(tmp_path, COARSE.replace("[10, 10]", "[40, 60]") + POINTS + "[run]\nbeats = 0.1\n")
    proc = _start_run(case, tmp_path / "out")
    time.sleep(3.0)  # the interpreter and the imports; the precompute takes longer
    assert proc.poll() is None, "the setup ended before the signal"
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) == 143
    text = proc.stdout.read().decode()
    assert "no checkpoint" in text and "--resume" not in text
    assert not (tmp_path / "out" / "checkpoint.npz").exists()


@pytest.mark.parametrize("toml, said", [
    ("[geometry]\nlenght = 1e-4", "did you mean 'length'"),
    ("[numerics]\nbeam_element = 12", "did you mean 'beam_elements'"),
    ("[numerics]\nbeam_elements = 2", "numerics.beam_elements = 2 must be >= 3"),
    ("[field]\nphase = 0.785", "the nearest is '8/1'"),
])
def test_a_refusal_says_what_to_write_instead(tmp_path, toml, said):
    res = run_cli("run", case_file(tmp_path, toml), "--out", tmp_path / "out", "--no-progress")
    assert res.exit_code == 2 and said in res.output.replace("\n", " "), res.output


@pytest.mark.parametrize("args, named", [
    (["run", "--max-memory", "nan"], "--max-memory must be a finite number"),
    (["run", "--max-hours", "inf"], "--max-hours must be a finite number"),
    (["static", "--field", "nan"], "--field"),
    (["static", "--plot", "{file}/shape.png"], "--plot"),
    (["validate", "cantilever", "--levels", "0"], "--levels"),
    (["validate", "cantilever", "--amplitude", "nan"], "--amplitude"),
    (["validate", "cantilever", "--out", "{file}/out"], "--out"),
    (["run", "--green-cache", "{file}", "--out", "{tmp}/out"], "--green-cache"),
])
def test_bad_options_are_refused_naming_the_option(tmp_path, args, named):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    res = run_cli(*(a.format(file=blocker, tmp=tmp_path) for a in args))
    assert res.exit_code == 2, res.output
    assert named in res.output.replace("\n", " ") and "Traceback" not in res.output
    assert res.exception is None or isinstance(res.exception, SystemExit)


def test_an_animation_into_a_path_that_cannot_be_written_is_refused_before_rendering(tmp_path):
    case = case_file(tmp_path, COARSE + "[run]\nbeats = 0.01\nsnapshot_every = 200\nfigures = false\n")
    out = tmp_path / "run"
    assert run_cli("run", case, "--out", out, "--no-progress").exit_code == 0
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    res = run_cli("animate", out, "--out", blocker / "flow.gif")
    assert res.exit_code == 2 and "--out" in res.output and "rendering" not in res.output, res.output


def test_a_static_path_that_is_lost_has_its_own_exit_code_and_a_hint():
    res = run_cli("static", "--angle", "90")
    assert res.exit_code == 3, res.output
    text = res.output.replace("\n", " ")
    assert "load factor" in text and "weaker --field" in text and "bifurcation" in text


def test_a_sweep_nested_too_deeply_or_without_axes_is_refused_once(tmp_path):
    deep = tmp_path / "deep.toml"
    deep.write_text("a = " + "[" * 3000 + "]" * 3000 + "\n")
    res = run_cli("sweep", deep, "--out", tmp_path / "out")
    assert res.exit_code == 2 and "nested too deeply" in res.output
    empty = tmp_path / "empty.toml"
    empty.write_text('name = "s"\n[axes]\n')
    res = run_cli("sweep", empty, "--out", tmp_path / "out")
    assert res.exit_code == 2 and res.output.count("invalid sweep") == 1 and "axes: axes" not in res.output


def test_a_full_disk_is_said_with_its_cause_and_the_work_kept(tmp_path, monkeypatch):
    """Writing the results fails as on a full disk: exit 4, the cause (not the lock's
    error), and the checkpoint to resume from, which then finishes the run."""
    import errno

    import magcilia.simulation

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device", "results.nc")

    case = case_file(tmp_path, COARSE + "[run]\nbeats = 0.01\nfigures = false\n")
    out = tmp_path / "out"
    monkeypatch.setattr(magcilia.simulation, "write_results", full)
    res = run_cli("run", case, "--out", out, "--no-progress")
    assert res.exit_code == 4, res.output
    text = res.output.replace("\n", " ")
    assert "No space left on device" in text and "--resume" in text and "magcilia-run.lock" not in text
    assert (out / "checkpoint.npz").exists() and not (out / ".magcilia-run.lock").exists()
    monkeypatch.undo()
    assert run_cli("run", "--resume", out, "--no-progress").exit_code == 0


def test_overwrite_removes_a_fields_link_and_not_what_it_points_to(tmp_path):
    case = case_file(tmp_path, COARSE + "[run]\nbeats = 0.01\nfigures = false\n")
    out = tmp_path / "out"
    assert run_cli("run", case, "--out", out, "--no-progress").exit_code == 0
    kept = tmp_path / "elsewhere"
    kept.mkdir()
    (kept / "precious.vtu").write_text("keep")
    (out / "fields").symlink_to(kept, target_is_directory=True)
    res = run_cli("run", case, "--out", out, "--no-progress", "--overwrite")
    assert res.exit_code == 0, res.output
    assert (kept / "precious.vtu").read_text() == "keep" and not (out / "fields").exists()


def test_plot_draws_a_sweep_over_another_axis_and_refuses_a_damaged_file(tmp_path):
    """A sweep without a field.phase axis gets net flow and effectiveness against its own
    axis; a damaged results.nc is refused naming the directory, not a traceback."""
    sweep = tmp_path / "sweep.toml"
    sweep.write_text('name = "amplitude"\n[base.numerics]\nbeam_elements = 10\nfluid_elements = [10, 10]\n'
                     'dt = 5e-6\nmagnetics = "local"\n[base.run]\nbeats = 4\nfigures = false\n'
                     '[axes]\n"field.amplitude" = [0.015, 0.0226]\n')
    out = tmp_path / "sweep"
    assert run_cli("sweep", sweep, "--out", out, "--workers", "1", "--no-progress").exit_code == 0
    res = run_cli("plot", out)
    assert res.exit_code == 0, res.output
    assert (out / "net_flow_effectiveness.png").stat().st_size > 1000
    damaged = tmp_path / "damaged"
    damaged.mkdir()
    (damaged / "results.nc").write_bytes(b"CDF\x01" + bytes(100))
    res = run_cli("plot", damaged)
    assert res.exit_code == 2 and "cannot be plotted" in res.output


def test_the_help_and_the_header_speak_of_the_method_and_its_sizes(tmp_path):
    """``magcilia --help`` gives every command's summary whole; the boundary integral's
    header counts its own unknowns (2 c N) and its memory in a unit that shows it, and the
    memory refusal counts cilia in words."""
    for args in (["--help"], ["validate", "--help"]):
        commands = run_cli(*args).output.split("Commands:")[1].strip().splitlines()
        assert len(commands) >= 2 and not any(line.rstrip().endswith("...") for line in commands), commands
    header = run_cli("info").output
    nodes = 2 * Case().arc_nodes[0]  # one cilium: x and y of the density at each Chebyshev node
    assert f"{nodes} fluid unknowns" in header and "MiB" in header and "0.00 GiB" not in header
    res = run_cli("run", case_file(tmp_path, ""), "--out", tmp_path / "out", "--max-memory", "1e-9")
    assert res.exit_code == 2 and "1 cilium per cell" in res.output and "1 cilia" not in res.output


def test_ctrl_c_on_a_sweep_keeps_the_finished_cases_and_says_so(tmp_path):
    """Ctrl-C while a local cluster runs the cases (four beats each, so that the signal
    comes while one runs): exit 130 with a sentence, not ``ConnectionPool is closed``; a
    re-run finishes the sweep. The sweep starts with SIGINT at its default, as from a
    terminal, whatever the test suite inherited (a background job ignores it)."""
    sweep = tmp_path / "sweep.toml"
    sweep.write_text('name = "stopped"\n[base.numerics]\nbeam_elements = 10\nfluid_elements = [10, 10]\n'
                     'dt = 5e-6\nmagnetics = "local"\n[base.run]\nbeats = 4\nfigures = false\n'
                     '[axes]\n"field.amplitude" = [0.015, 0.02, 0.0226]\n')
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "magcilia.cli", "sweep", str(sweep), "--out", str(out), "--workers", "1",
           "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        _wait_for(out / "cases", proc)
        time.sleep(2.0)  # the cluster is up and a case runs
        assert proc.poll() is None, "the sweep ended before the signal"
        proc.send_signal(signal.SIGINT)
        code = proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    text = proc.stdout.read().decode()
    assert code == 130, text
    assert "interrupted" in text and "run the sweep again" in text and "ConnectionPool" not in text
    res = run_cli("sweep", sweep, "--out", out, "--workers", "1", "--no-progress")
    assert res.exit_code == 0, res.output
