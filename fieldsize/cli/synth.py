"""`fieldsize synth`: render a synthetic scene to a RealSense recording with ground truth."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from fieldsize.cli.edge import console, err_console, handle_errors


@handle_errors
def synth_command(
    scenario: Annotated[str, typer.Argument(help="lab, field, row or wall.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="The .db3 recording to write (truth CSV and scene JSON beside it).")],
    frames: Annotated[int | None, typer.Option("--frames", "-n", min=1, help="Number of frames (default: the scenario's).")] = None,
    seed: Annotated[int, typer.Option("--seed", help="Random seed; the same seed gives the same recording.")] = 0,
) -> None:
    """Render a synthetic scene through a D435-like depth model into a real .db3 recording."""
    from fieldsize.synth import generate

    with Progress(
        TextColumn(f"[bold]synth {scenario}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
        console=err_console, transient=True,
    ) as bar:
        task = bar.add_task("synth", total=frames)
        result = generate(scenario, out, frames=frames, seed=seed,
                          progress=lambda done, total: bar.update(task, completed=done, total=total))
    console.print(f"wrote {result.frames} frames, {result.fruit} fruit: {result.recording}")
    console.print(f"ground truth: {result.truth}")
    console.print(f"scene: {result.scene}")
