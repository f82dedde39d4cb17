"""`fieldsize export`: size distributions of one or many survey runs as CSV, JSON and a PNG histogram."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from fieldsize.cli.edge import console, handle_errors
from fieldsize.errors import ConfigError


def parse_bands(text: str | None) -> list[float] | None:
    if text is None:
        return None
    try:
        return [float(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise ConfigError(f"--bands: give comma-separated numbers, e.g. 40,50,60, got '{text}'") from None


@handle_errors
def export_command(
    runs: Annotated[list[Path], typer.Argument(help="Survey run folders (each with fruits.csv).")],
    out: Annotated[Path, typer.Option("--out", "-o", help="FILE.csv or FILE.json; the other and FILE.png go beside it.")],
    bands: Annotated[str | None, typer.Option("--bands", help="Class bounds, e.g. 40,50,60,70,80 (overrides --scheme).")] = None,
    axis: Annotated[str | None, typer.Option("--axis", help="width, height, max, mean (mm) or mass (g). Default: the scheme's, or width.")] = None,
    scheme: Annotated[str | None, typer.Option("--scheme", help="A grades scheme of a profile. Default: the run profile's first.")] = None,
    error_mm: Annotated[float, typer.Option("--error-mm", min=0.0, help="Accepted error of the mean for the sample size, mm.")] = 2.0,
    error_g: Annotated[float, typer.Option("--error-g", min=0.0, help="The same for the mass axis, g.")] = 40.0,
    plot: Annotated[Path | None, typer.Option("--plot", help="Where the PNG histogram goes (default FILE.png).")] = None,
    reference: Annotated[
        Path | None,
        typer.Option("--reference", help="CSV of fruit measured another way (height_mm, width_mm, mass_g per row), "
                     "counted per class beside the survey's."),
    ] = None,
) -> None:
    """Counts, shares, mean, SD, percentiles, mass, CI and sample size per fruit class and size class."""
    from fieldsize.export import build_report, choose_scheme, read_runs, write_outputs
    from fieldsize.export.reference import read_reference

    loaded = read_runs(runs)
    chosen = choose_scheme(loaded, scheme, parse_bands(bands), axis)
    sample = None
    if reference is not None:
        sample = read_reference(reference, sorted({f.class_name for run in loaded for f in run.fruits}))
    report = build_report(loaded, chosen, error_g if chosen.axis == "mass" else error_mm, sample,
                          str(reference) if reference else None)
    for path in write_outputs(report, out, plot):
        console.print(f"wrote {path}")
