"""The ``magcilia`` command line (typer). Each command is a thin layer over the package API."""

from __future__ import annotations

import json
from pathlib import Path

import typer
from rich.console import Console

from . import __version__

app = typer.Typer(help="Magnetic artificial cilia pumping fluid in a periodic microchannel.", no_args_is_help=True)
console = Console()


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
def channel(
    out: Path = typer.Option(Path("out/channel"), help="Output directory."),
    n_cells: int = typer.Option(2, min=1, help="Identical cells (one cilium each) in the periodic cell."),
    nx: int = typer.Option(28, min=1, help="Elements per cell along x."),
    ny: int = typer.Option(30, min=1, help="Elements per cell along y."),
) -> None:
    """Fluid alone: the flow driven by point forces along straight, tilted rows in the channel.

    Uses the reference geometry (L = 100 um, H = 2L, a = 1.67L, mu = 1 mPa s), checks the
    flux against the exact identity, and writes the field for ParaView.
    """
    from .examples_fluid import run_point_force_example

    result = run_point_force_example(out, n_cells=n_cells, elements_per_cell=(nx, ny))
    console.print_json(json.dumps(result))
