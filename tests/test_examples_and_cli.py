"""Examples and the command line run end to end (as a user would run them)."""

import importlib.util
import json
import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from magcilia import __version__
from magcilia.cli import app

ROOT = Path(__file__).resolve().parents[1]


def load_example(name):
    spec = importlib.util.spec_from_file_location(name, ROOT / "examples" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_example_01_flux_matches_identity(tmp_path):
    result = load_example("01_channel_point_forces").main(str(tmp_path), elements_per_cell=(8, 8))
    assert result["flux"] == pytest.approx(result["identity"], rel=1e-10)
    assert (tmp_path / "field.vtu").stat().st_size > 1000


def test_cli_version_and_help():
    runner = CliRunner()
    assert __version__ in runner.invoke(app, ["--version"]).output
    assert "channel" in runner.invoke(app, ["--help"]).output


def test_cli_channel_example(tmp_path):
    res = CliRunner().invoke(app, ["channel", "--out", str(tmp_path), "--nx", "8", "--ny", "8"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.output)
    assert data["flux_m2_per_s"] == pytest.approx(data["flux_identity_m2_per_s"], rel=1e-10)


def test_ci_runs_exactly_the_readme_test_command():
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    commands = re.findall(r"```(?:bash|sh)\n(.*?)\n```", readme, flags=re.S)
    test_command = next(c for c in commands if "pytest" in c)
    assert test_command.strip() in ci
