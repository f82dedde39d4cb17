"""`fieldsize fuse`: rebuild a run's fruits.csv and the manifest's fruit counts from its detections.csv
(after a kill -9 or a lost fruits.csv), with the run's own tracker and the survey's fruit stage."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from fieldsize.cli.edge import console, handle_errors


@handle_errors
def fuse_command(
    run: Annotated[Path, typer.Argument(metavar="RUN", help="The survey's --out folder.")],
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="Replace the run's fruits.csv (default: write it only where there is none).")
    ] = False,
) -> None:
    """Rebuild RUN/fruits.csv from RUN/detections.csv (its track ids), as the survey would have made it, and
    record the rebuild and its counts in RUN/manifest.json. What detections.csv does not hold is said."""
    from rich.markup import escape

    from fieldsize.rebuild import RebuildError, read_run, rebuild_fruit_table, write_rebuilt

    manifest, rows, notes = read_run(run)
    if (run / "fruits.csv").exists() and not overwrite:  # before any work: one line, nothing written
        raise RebuildError(f"{run / 'fruits.csv'} exists: give --overwrite to replace it with the table rebuilt "
                           "from detections.csv")
    rebuilt = rebuild_fruit_table(manifest, rows)
    written = write_rebuilt(run, manifest, rebuilt, overwrite)
    table = rebuilt.table
    for note in notes:
        console.print(f"note: {escape(note)}", soft_wrap=True)
    console.print(
        f"rebuilt {escape(str(written))} from {rebuilt.detections} detections ({rebuilt.tracked} tracked, up to "
        f"frame {rebuilt.last_frame}): {len(table)} fruit, {table.sized} sized; left out {table.not_fruit} tracks "
        f"not fruit, {table.unverified} unverified", soft_wrap=True)
    for line in rebuilt.approximations:
        console.print(f"approximation: {escape(line)}", soft_wrap=True)
    console.print(f"recorded in {escape(str(run / 'manifest.json'))} (fruit_table: rebuilt from detections.csv)",
                  soft_wrap=True)
