"""`fieldsize bench speed|accuracy`: the benchmarks whose output is saved in docs/benchmarks/."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path
from typing import Annotated

import typer

from fieldsize.cli.edge import console, handle_errors
from fieldsize.profile import DEFAULT_PROFILE

app = typer.Typer(help="Benchmarks: speed and accuracy (results go to docs/benchmarks/).", no_args_is_help=True)


def _command_line() -> str:
    return "fieldsize " + " ".join(shlex.quote(a) for a in sys.argv[1:])


@app.command("speed")
@handle_errors
def speed(
    input: Annotated[str | None, typer.Argument(help="Recording to survey (default: a cached synthetic 300-frame row).")] = None,
    profile: Annotated[str, typer.Option("--profile", "-p")] = DEFAULT_PROFILE,
    frames: Annotated[int, typer.Option("--frames", "-n", min=1)] = 300,
    write: Annotated[Path | None, typer.Option("--write", help="Also write the Markdown report here.")] = None,
) -> None:
    """Survey with logging on; print frames/s and ms per stage (decode, align, detect, sample, size, log)."""
    from fieldsize.bench.speed import run_speed

    result = run_speed(input, profile, frames)
    report = result.markdown(_command_line())
    console.print(report, markup=False)
    if write is not None:
        write.parent.mkdir(parents=True, exist_ok=True)
        write.write_text(report, encoding="utf-8")
        console.print(f"wrote {write}")
