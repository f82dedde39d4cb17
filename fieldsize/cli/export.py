"""`fieldsize export`: size distributions of one or many survey runs (or batch folders of runs) as CSV, JSON and a PNG
histogram."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rich.markup import escape

from fieldsize.cli.edge import console, err_console, handle_errors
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
    runs: Annotated[list[Path], typer.Argument(metavar="RUN", help="Survey run folders (each with fruits.csv, or detections.csv: one fruit per trusted detection), or batch folders (with batch.json: each of its runs).")],
    out: Annotated[Path, typer.Option("--out", "-o", help="FILE.csv, .json, .png or .svg: the one file written, in the format of its suffix (see --also).")],
    bands: Annotated[str | None, typer.Option("--bands", help="Class bounds, e.g. 40,50,60,70,80 (overrides --scheme).")] = None,
    axis: Annotated[str | None, typer.Option("--axis", help="width, height, max, mean (mm) or mass (g). Default: the scheme's, or width.")] = None,
    scheme: Annotated[str | None, typer.Option("--scheme", help="A grades scheme of a profile. Default: the run profile's first.")] = None,
    error_mm: Annotated[float, typer.Option("--error-mm", min=0.0, help="Accepted error of the mean for the sample size, mm.")] = 2.0,
    error_g: Annotated[float, typer.Option("--error-g", min=0.0, help="The same for the mass axis, g.")] = 40.0,
    plot: Annotated[Path | None, typer.Option("--plot", help="Also write the histogram here (.png or .svg).")] = None,
    also: Annotated[str | None, typer.Option(
        "--also", help="Also write these formats beside FILE, comma-separated: csv,json,png,svg (e.g. --also json,png).",
    )] = None,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace output files that exist (default: refuse).")] = False,
    reference: Annotated[
        Path | None,
        typer.Option("--reference", help="CSV of fruit measured another way (height_mm, width_mm, mass_g per row), "
                     "counted per class beside the survey's."),
    ] = None,
) -> None:
    """Counts, shares, mean, SD, percentiles, mass, CI and sample size per fruit class and size class."""
    from fieldsize.export import build_report, choose_scheme, read_runs, write_outputs
    from fieldsize.export.batch_dirs import expand_batch_dirs
    from fieldsize.export.reference import read_reference
    from fieldsize.export.writers import output_paths, parse_also, refuse_existing

    formats = parse_also(also)
    if not overwrite:  # before any work: one line, nothing written
        refuse_existing(output_paths(out, plot, formats))
    expanded = expand_batch_dirs(runs)
    for line in expanded.notes:
        err_console.print(f"note: {escape(line)}", emoji=False)
    for batch_dir, members in expanded.batches.items():
        names = ", ".join(m.name for m in members)
        err_console.print(f"batch {escape(str(batch_dir))}: {len(members)} runs ({escape(names)})", emoji=False)
    loaded = read_runs(expanded.runs)
    inputs = {(r.path / name).resolve() for r in loaded for name in ("fruits.csv", "detections.csv", "manifest.json")}
    inputs |= {reference.resolve()} if reference is not None else set()
    for path in output_paths(out, plot, formats):  # --overwrite never replaces what is being read
        if path.resolve() in inputs:
            raise ConfigError(f"{path} is an input of this export: give another --out")
    chosen = choose_scheme(loaded, scheme, parse_bands(bands), axis)
    sample = None
    if reference is not None:
        sample = read_reference(reference, sorted({f.class_name for run in loaded for f in run.fruits}))
    report = build_report(loaded, chosen, error_g if chosen.axis == "mass" else error_mm, sample,
                          str(reference) if reference else None)
    for line in report.warnings():
        err_console.print(f"[yellow]warning:[/] {escape(line)}", emoji=False)
    for line in report.notes():
        err_console.print(f"note: {escape(line)}", emoji=False)
    for path in write_outputs(report, out, plot, formats, overwrite=overwrite):
        console.print(f"wrote {path}", markup=False, emoji=False)
    if report.source != "fruits":
        counted = sum(report.total.counted.values())
        sized = counted - sum(report.total.not_sized.values())
        from_detections = sum(r.source == "detections" for r in loaded)
        console.print(f"source: detections ({from_detections} of {len(loaded)} runs from detections.csv, one fruit "
                      f"per trusted detection): {counted} fruit counted, {sized} sized",
                      markup=False, emoji=False, soft_wrap=True)
