"""`fieldsize record`: record a live RealSense camera to a .db3 file for a later survey."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from fieldsize.cli.edge import console, handle_errors


@handle_errors
def record_command(
    out: Annotated[Path, typer.Option("--out", "-o", help="The .db3 file to write.")],
    seconds: Annotated[float | None, typer.Option("--seconds", "-s", min=0.1, help="Stop after this long.")] = None,
    frames: Annotated[int | None, typer.Option("--frames", "-n", min=1, help="Stop after this many frames.")] = None,
) -> None:
    """Record colour and depth from a connected D4xx camera (Ctrl-C stops and keeps the file)."""
    from fieldsize.sources.realsense import record_live

    written = record_live(out, seconds=seconds, frames=frames)
    console.print(f"recorded {written} frames to {out}")
