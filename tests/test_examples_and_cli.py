"""Examples and the command line run end to end (as a user would run them)."""

import importlib.util
import json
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
    help_text = runner.invoke(app, ["--help"]).output
    assert all(command in help_text for command in ("run", "sweep", "static", "plot", "animate", "validate"))


def test_cli_static_json_matches_the_python_function(tmp_path):
    import numpy as np

    from magcilia.config import Case
    from magcilia.statics import static_shape_of_case

    plot = tmp_path / "shape.png"
    case = tmp_path / "case.toml"
    case.write_text('[numerics]\nmagnetics = "local"\nbeam_elements = 20\n')
    res = CliRunner().invoke(app, ["static", str(case), "--field", "0.01", "--angle", "60", "--json",
                                   "--plot", str(plot)])
    assert res.exit_code == 0, res.output
    data = json.loads(res.output.strip().splitlines()[-1])
    ref = static_shape_of_case(Case(numerics=dict(magnetics="local", beam_elements=20)), np.deg2rad(60), 0.01)
    assert data["tip_x_m"] == pytest.approx(ref.tip[0], rel=1e-9)
    assert data["tip_angle_rad"] == pytest.approx(ref.tip_angle, rel=1e-9)
    assert plot.stat().st_size > 5000


def test_cli_static_refuses_bad_input_naming_the_field(tmp_path):
    case = tmp_path / "case.toml"
    case.write_text("[geometry]\nh0 = -1e-6\n")
    res = CliRunner().invoke(app, ["static", str(case)])
    assert res.exit_code == 2
    assert "h0" in res.output


def test_cli_help_keeps_the_units_in_brackets():
    """Units written as ``[m]``, ``[degrees]``, ``[T]`` reach the user as written (not read
    as markup and dropped)."""
    text = CliRunner().invoke(app, ["static", "--help"], env={"COLUMNS": "120"}).output
    for fragment in ("Clamp angle from +x [degrees]", "Field angle from +x [degrees]", "Field strength B0 [T]"):
        assert fragment in text
