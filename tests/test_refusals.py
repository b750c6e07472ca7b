"""What a user meets through the command line: refusals of bad input before any work,
with the key and the allowed range, and runs that keep their work when stopped.

Each case here is a mistake a user can make; the test asserts the exit code, that the
message names the key, and that nothing was computed (no results written)."""

import json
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
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _wait_for(path: Path, proc: subprocess.Popen, timeout: float = 120.0) -> None:
    deadline = time.time() + timeout
    while not path.exists():
        assert proc.poll() is None, "the run ended before its first checkpoint"
        assert time.time() < deadline, f"no {path.name} within {timeout} s"
        time.sleep(0.05)


@pytest.mark.parametrize("how", [signal.SIGKILL, signal.SIGTERM])
def test_a_killed_or_terminated_run_resumes_to_the_same_bits(tmp_path, how):
    """Killed (-9) or terminated (what a batch scheduler sends first) after its first
    checkpoint, the run resumes and ends with the arrays of an uninterrupted run, equal
    to the last bit; a terminated run writes a checkpoint as it stops (exit 143)."""
    case = case_file(tmp_path, COARSE + "[run]\nbeats = 1.5\ncheckpoint_every = 40\noutput_every = 10\n"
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
    if how == signal.SIGTERM:
        assert code == 143
        assert (cut / "checkpoint.npz").stat().st_mtime_ns >= first
    res = run_cli("run", "--resume", cut, "--no-progress")
    assert res.exit_code == 0, res.output
    for uninterrupted, resumed in zip(_arrays(tmp_path / "full"), _arrays(cut)):
        assert np.array_equal(uninterrupted, resumed)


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


@pytest.mark.parametrize("spoil", [_truncate, _empty, _random, _without_q, _other_shape])
def test_a_bad_checkpoint_is_refused_naming_the_file(tmp_path, spoil):
    case, out = _checkpointed_run(tmp_path)
    spoil(out / "checkpoint.npz")
    for args in (["run", "--resume", out], ["run", case, "--resume", out]):
        res = run_cli(*args, "--no-progress")
        assert res.exit_code == 2, res.output
        assert "checkpoint.npz" in res.output.replace("\n", "")


def test_an_interrupted_first_checkpoint_write_is_cleaned_and_said(tmp_path):
    """A kill during the first checkpoint write leaves only its temporary file: resuming
    says so and tells how to go on, and the temporary file is removed."""
    case, out = _checkpointed_run(tmp_path)
    (out / "checkpoint.npz").rename(out / ".checkpoint.abc123.npz")  # as a write cut short leaves it
    res = run_cli("run", case, "--resume", out, "--no-progress")
    assert res.exit_code == 2 and "interrupted" in res.output and "without --resume" in res.output
    assert not list(out.glob(".checkpoint.*.npz"))


def test_a_sweep_restarts_a_case_whose_checkpoint_is_bad_and_says_so(tmp_path):
    sweep = tmp_path / "sweep.toml"
    sweep.write_text('name = "spoilt"\n[base.numerics]\nbeam_elements = 10\nfluid_elements = [10, 10]\n'
                     'dt = 5e-6\nmagnetics = "local"\n[base.run]\nbeats = 0.05\nfigures = false\n'
                     '[axes]\n"field.amplitude" = [0.02]\n')
    out = tmp_path / "out"
    from magcilia.study import Sweep

    case = Sweep.load(sweep).cases[0]
    directory = out / "cases" / case.id
    directory.mkdir(parents=True)
    _random(directory / "checkpoint.npz")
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
